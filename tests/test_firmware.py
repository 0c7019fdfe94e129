"""Firmware target: single precision, Cortex-M4F build, PIL under QEMU, static checks.

Every shipped spec in both precisions:

* the float C has only ``f`` literals and float math, compiles under
  ``-Wdouble-promotion -Wconversion -Werror`` (host and Cortex-M4F) and its object has no
  ``__aeabi_d*`` soft-double symbol; the host float build matches the double Python
  reference within the documented tolerance (docs/firmware.md);
* the Cortex-M4F object: no static mutable data, every ``-fstack-usage`` entry static,
  no heap function when linked alone with newlib;
* PIL: the harness of every scenario under ``qemu-system-arm -machine mps2-an386`` matches
  the Python reference (1e-9 in double, the float tolerance in float); a crash on the
  target is a non-zero QEMU status and fails the run;
* cppcheck is clean; a host build under ``-fsanitize=address,undefined`` runs every
  scenario without a report.

Each check has a negative control showing that it can fail. A missing tool skips the
test locally and fails it when CI is set (``tests.conftest.require_tool``).
"""
from __future__ import annotations

import dataclasses
import re
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from mmdesign.codegen import render
from mmdesign.reference import simulate
from mmdesign.verify import (FLOAT_TIE_MARGIN, FLOAT_TOLERANCE_CAP, TOLERANCE, compare, float_tolerance,
                             tie_samples, tolerances, verify_design)

from .conftest import ROOT, SHIPPED, require_tool

sys.path.insert(0, str(ROOT / "firmware"))
import target  # noqa: E402  (firmware/target.py)

pytestmark = pytest.mark.slow  # cross-compiles for the Cortex-M4F and runs QEMU

CROSS_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")
PRECISIONS = ("double", "float")
COMBOS = [(s, p) for s in SHIPPED for p in PRECISIONS]
CPPCHECK = ["cppcheck", "--enable=warning,style,performance,portability", "--error-exitcode=1", "--std=c99",
            "--quiet"]


def _ids(combo) -> str:
    return "-".join(combo)


def _parallel(fn, items):
    """Run ``fn`` on every item in two threads (the work is in subprocesses); keep exceptions."""
    def guarded(item):
        try:
            return fn(item)
        except Exception as exc:  # noqa: BLE001 - reported by the test that needs the item
            return exc

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(items, pool.map(guarded, items)))


def _value(x):
    if isinstance(x, Exception):
        raise x
    return x


@pytest.fixture(scope="module")
def references(designs):
    """The Python reference run of every scenario, in the compensation mode of <name>_init()."""
    return {(name, sc.name): simulate(d, sc, ftc=target.reference_ftc(d))
            for name, d in designs.items() for sc in d.spec.scenarios}


@pytest.fixture(scope="module")
def objects(designs, tmp_path_factory):
    """The Cortex-M4F object of every spec and precision, built once."""
    require_tool(*CROSS_TOOLS)
    root = tmp_path_factory.mktemp("firmware")
    return _parallel(lambda c: target.cross_object(designs[c[0]], c[1], root / f"{c[0]}-{c[1]}"), COMBOS)


@pytest.fixture(scope="module")
def pil_runs(designs, objects):
    """(spec, precision, scenario) -> the PIL trajectory printed under QEMU."""
    items = [(s, p, sc.name) for s, p in COMBOS for sc in designs[s].spec.scenarios]

    def run(item):
        name, precision, scenario = item
        d = designs[name]
        sc = d.spec.scenario(scenario)
        return target.run_pil(target.pil_elf(d, sc, _value(objects[(name, precision)])), d, sc)

    return _parallel(run, items)


# ------------------------------------------------------------------ single precision source


def _code(text: str) -> str:
    """C text without comments and string literals."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    return re.sub(r'"(\\.|[^"\\])*"', '""', text)


FLOAT_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*|\.\d+|\d+(?=[eE]))([eE][+-]?\d+)?([fFlL]?)")
DOUBLE_MATH = re.compile(r"\b(exp|fmin|fmax|fabs|sqrt|pow|log|floor|ceil)\s*\(")


def float_source_problems(text: str) -> list[str]:
    code = _code(text)
    problems = [f"literal {m.group(0)} without f suffix" for m in FLOAT_LITERAL.finditer(code) if m.group(3) != "f"]
    problems += [f"double math call {m.group(1)}()" for m in DOUBLE_MATH.finditer(code)]
    problems += ["the type double" for _ in re.finditer(r"\bdouble\b", code)]
    return problems


@pytest.mark.parametrize("name", SHIPPED)
def test_float_source_has_only_float_literals_and_math(designs, name):
    files = render(designs[name], "float")
    for fname in (f"{name}.c", f"{name}.h"):
        assert float_source_problems(files[fname]) == [], fname
    assert f"{name}_exp(" in files[f"{name}.c"] and "fminf(" in files[f"{name}.c"]
    # the scanner itself: the double source is full of what it looks for
    double = render(designs[name], "double")[f"{name}.c"]
    found = float_source_problems(double)
    assert any("literal" in p for p in found) and any("fmin()" in p for p in found)


def test_float_tolerance_and_tie_margin_are_the_documented_ones(designs):
    doc = (ROOT / "docs" / "firmware.md").read_text()
    assert FLOAT_TOLERANCE_CAP <= 1e-4 and FLOAT_TIE_MARGIN > 0
    for name, d in designs.items():
        tol, tie = tolerances(d, "float")
        assert tol == float_tolerance(d) <= 1e-4 and tie == FLOAT_TIE_MARGIN
        assert tolerances(d, "double") == (TOLERANCE, 0.0)
        assert f"{tol:.3g}" in doc, f"the float tolerance of {name} is not in docs/firmware.md"
    assert f"{FLOAT_TIE_MARGIN:g}" in doc


@pytest.mark.parametrize("name", SHIPPED)
def test_host_float_build_matches_python_reference(designs, name):
    require_tool("gcc")
    d = designs[name]
    # compiled_controller(d, "float") builds with -Wconversion -Wdouble-promotion -Werror
    report = verify_design(d, precision="float")
    assert report.ok, report.text()
    assert len(report.runs) == 2 * len(d.spec.scenarios)
    print(report.text())
    # the check discriminates: single precision is far from the double tolerance
    strict = verify_design(d, precision="float", tolerance=TOLERANCE, tie_margin=0.0)
    assert not strict.ok


def test_active_differs_only_at_ties(designs, references):
    d = designs["reactor"]
    h, m = d.spec.supervisor.hysteresis, FLOAT_TIE_MARGIN
    py = references[("reactor", "step_fault")]
    J, active = py.J.copy(), py.active.copy()
    # the decision of sample k is made on J(k-1) and active(k-1)
    k_tie, k_far, k_switch = 100, 200, 300
    J[[k_tie - 1, k_far - 1, k_switch - 1], :] = 1e9
    J[k_tie - 1, :2] = (1000.0, 1000.0 * (1 + m / 2))  # two smallest within the margin
    J[k_far - 1, :2] = (1000.0, 1000.0 * (1 + 10 * m))  # clearly apart
    active[k_switch - 1] = 1  # candidate 0 right at the hysteresis threshold of the applied 1
    J[k_switch - 1, :2] = ((1 - h) * 1000.0 * (1 + m / 2), 1000.0)
    py = dataclasses.replace(py, J=J, active=active)
    ties = tie_samples(py, m, h)
    assert ties[0] and ties[k_tie] and ties[k_switch] and not ties[k_far]  # J(-1) = 0: all equal at k = 0
    for k, excused in ((k_tie, True), (k_far, False), (k_switch, True)):
        other = dataclasses.replace(py, active=py.active.copy())
        other.active[k] = 1 - py.active[k] if py.active[k] in (0, 1) else 0
        rc = compare(py, other, d, 1.0, m)
        assert (rc.ties_excused, rc.active_mismatches) == ((1, 0) if excused else (0, 1)), k
        assert rc.ok is excused
        assert not compare(py, other, d, 1.0, 0.0).ok  # double: no tie allowance


# ------------------------------------------------------------------ Cortex-M4F object


@pytest.mark.parametrize("combo", COMBOS, ids=_ids)
def test_cortex_m4f_object(objects, combo):
    name, precision = combo
    co = _value(objects[combo])  # compiled with -Wdouble-promotion -Wconversion -Werror
    assert co.flash > 0 and co.ram == 0, "the controller has no static mutable state"
    assert {f"{name}_init", f"{name}_step", f"{name}_set_compensation"} <= set(co.defined)
    stack = co.stack()
    assert stack.all_static, stack.frames
    assert stack.bytes > 0 and stack.path[0] == f"{name}_step"
    assert target.heap_symbols(co.undefined) == []
    linked = target.elf_symbols(target.link_alone(co))
    assert f"{name}_step" in linked
    assert target.heap_symbols(linked) == []
    # the step's exponential is the library's own: no libm function that sets errno (issue 21)
    assert [s for s in linked if "errno" in s or s == "_impure_ptr"] == []
    assert not {"exp", "expf"} & set(co.undefined)
    if precision == "float":
        assert target.soft_double_symbols(co.undefined) == []
        assert target.soft_double_symbols(linked) == []
        assert {"fminf", "fmaxf"} <= set(co.undefined)
    else:
        assert target.soft_double_symbols(co.undefined)  # double on an FPv4-SP core is soft


def test_object_checks_can_fail(tmp_path):
    """Negative controls: a double constant, a heap call and a VLA are all caught."""
    require_tool(*CROSS_TOOLS)
    src = tmp_path / "bad.c"
    src.write_text("#include <stdlib.h>\n"
                   "float bad_step(float x, int n);\nvoid *bad_new(void);\nvoid bad_delete(void *p);\n"
                   "float bad_step(float x, int n)\n{\n    volatile float v[n];\n    v[0] = x * 0.1;\n    return v[0];\n}\n"
                   "void *bad_new(void)\n{\n    return malloc(4u);\n}\n"
                   "void bad_delete(void *p)\n{\n    free(p);\n}\n")
    obj = tmp_path / "bad.o"
    target.checked(["arm-none-eabi-gcc", *target.pil.BASE_CFLAGS, "-fstack-usage", "-fcallgraph-info=su",
                     "-c", str(src), "-o", str(obj)], "bad.c", cwd=tmp_path)
    undefined = target.nm_symbols(obj, "-u")
    assert target.soft_double_symbols(undefined)
    assert target.heap_symbols(undefined) == ["free", "malloc"]
    co = target.ControllerObject("bad", "float", tmp_path, src, obj, frames=target.parse_su(tmp_path / "bad.su"),
                                 edges=target.parse_ci(tmp_path / "bad.ci"))
    assert not co.stack("bad_step").all_static
    with pytest.raises(target.pil.CrossCompileError, match="double-promotion"):
        target.pil.cross_compile([src], [], tmp_path / "bad.elf", ["-Wdouble-promotion", "-Werror"])


def test_errno_check_can_fail(tmp_path):
    """Negative control of the errno check: newlib's expf, linked alone, brings errno in."""
    require_tool(*CROSS_TOOLS)
    src = tmp_path / "libm.c"
    src.write_text("#include <math.h>\nfloat libm_step(float x);\nfloat libm_step(float x)\n{\n"
                   "    return expf(x);\n}\n")
    obj = tmp_path / "libm.o"
    target.checked(["arm-none-eabi-gcc", *target.pil.BASE_CFLAGS, "-c", str(src), "-o", str(obj)], "libm.c",
                   cwd=tmp_path)
    co = target.ControllerObject("libm", "float", tmp_path, src, obj)
    linked = target.elf_symbols(target.link_alone(co))
    assert [s for s in linked if "errno" in s or s == "_impure_ptr"]


# ------------------------------------------------------------------ PIL


@pytest.mark.parametrize("combo", COMBOS, ids=_ids)
def test_pil_matches_python_reference(designs, references, pil_runs, combo):
    name, precision = combo
    d = designs[name]
    tol, _ = tolerances(d, precision)
    lines = []
    for sc in d.spec.scenarios:
        traj = _value(pil_runs[(name, precision, sc.name)])
        assert len(traj.u) == sc.steps
        rc = target.compare_to_reference(d, sc, traj, precision, references[(name, sc.name)])
        worst = rc.worst()
        lines.append(f"{sc.name}: worst {worst.relative:.3g} ({worst.signal}), ties {rc.ties_excused}")
        assert rc.tolerance == tol
        assert rc.ok, f"{name} {precision} {sc.name}: {[(s.signal, s.relative) for s in rc.signals]}, " \
                      f"active mismatches {rc.active_mismatches}"
    print(f"PIL {name} {precision} (tolerance {tol:.3g}): " + "; ".join(lines))


def test_icount_counts_a_known_loop(tmp_path):
    """The M4 instruction-count method (QEMU -icount shift=0, SysTick on the 25 MHz processor clock,
    the PIL harness's window): N iterations of a 4-instruction loop give 4 N plus the window's fixed
    part (the first read, the call and return: 6 at -O2), to a tenth of a 40-instruction tick on the
    mean of 200 windows; the slope is 4 per iteration."""
    require_tool("arm-none-eabi-gcc", "qemu-system-arm")
    iterations = (1, 10, 37, 100, 1000, 5000)
    got = target.pil.icount_probe(tmp_path, iterations, windows=200)
    assert sorted(got) == sorted(iterations)
    body = target.pil.ICOUNT_PROBE_BODY
    assert target.pil.INSTRUCTIONS_PER_TICK == 40.0
    for n, ticks in got.items():
        assert ticks.calls == 200
        fixed = ticks.mean_instructions - body * n
        assert 6 - 4 <= fixed <= 6 + 4, f"N={n}: mean {ticks.mean_instructions} against {body} N + 6"
        # one window is known to a tick: the longest is the true count rounded up, at most one tick more
        assert body * n + 6 <= ticks.largest_instructions + 40 and ticks.largest_instructions <= body * n + 6 + 40
    slope = (got[5000].mean_instructions - got[100].mean_instructions) / (5000 - 100)
    assert abs(slope - body) < 0.01, slope


def test_icount_probe_can_fail(tmp_path):
    """Without -icount the virtual clock follows the host: two runs of the same image do not both
    give 4 N + 6 to a tick (the count is host time, not instructions)."""
    require_tool("arm-none-eabi-gcc", "qemu-system-arm")
    target.pil.icount_probe(tmp_path, (5000,), windows=20)  # builds the ELF
    means = []
    for _ in range(2):
        res = target.pil.run_qemu_full(tmp_path / "icount_probe.elf", timeout_s=60, icount=False)
        fields = next(line.split() for line in res.stdout.splitlines() if line.startswith("# loop"))
        means.append(int(fields[3]) * target.pil.INSTRUCTIONS_PER_TICK / int(fields[4]))
    assert means[0] != means[1] or abs(means[0] - (4 * 5000 + 6)) > 40, means


@pytest.mark.parametrize("combo", COMBOS, ids=_ids)
def test_pil_runs_count_m4_instructions(designs, pil_runs, combo):
    """Every PIL run under -icount reports the SysTick ticks of its <name>_step calls: one window per
    sample, the mean in the range the known loop calibrates, float far cheaper than double (soft double)."""
    name, precision = combo
    means = []
    for sc in designs[name].spec.scenarios:
        ticks = _value(pil_runs[(name, precision, sc.name)]).meta["step_ticks"]
        assert ticks is not None and ticks.calls == sc.steps
        assert 0 < ticks.mean_instructions <= ticks.largest_instructions + 40
        means.append(ticks.mean_instructions)
    print(f"M4 instructions per step {name} {precision}: " + ", ".join(f"{m:.0f}" for m in means))
    if precision == "double":
        floats = [_value(pil_runs[(name, "float", sc.name)]).meta["step_ticks"].mean_instructions
                  for sc in designs[name].spec.scenarios]
        assert min(means) > 4 * max(floats)


def test_pil_junit_has_one_case_per_scenario_mode_and_precision(designs, references, pil_runs, tmp_path):
    """`make firmware` --junit: what firmware/report.py writes from the PIL comparisons."""
    import xml.etree.ElementTree as ET

    from mmdesign.junit import Suite, write_junit
    from mmdesign.verify import VerifyReport

    suites = []
    for name, precision in COMBOS:
        d = designs[name]
        runs = [target.compare_to_reference(d, sc, _value(pil_runs[(name, precision, sc.name)]), precision,
                                            references[(name, sc.name)]) for sc in d.spec.scenarios]
        suites.append(Suite(VerifyReport(name, runs), precision, precision_in_name=True))
    write_junit(tmp_path / "pil.xml", suites)
    names = [c.get("name") for c in ET.parse(tmp_path / "pil.xml").getroot().iter("testcase")]
    assert names == [f"{name}.{sc.name}.{target.reference_ftc(designs[name])}.{precision}"
                     for name, precision in COMBOS for sc in designs[name].spec.scenarios]


def test_pil_comparison_can_fail(designs, references, pil_runs):
    d = designs["numerical"]
    sc = d.spec.scenarios[0]
    traj = _value(pil_runs[("numerical", "float", sc.name)])
    # a float run is no double run
    assert not target.compare_to_reference(d, sc, traj, "double", references[("numerical", sc.name)]).ok
    bad = dataclasses.replace(traj, u=traj.u + 1e-3 * (d.spec.controller.u_max - d.spec.controller.u_min))
    assert not target.compare_to_reference(d, sc, bad, "float", references[("numerical", sc.name)]).ok


def test_crash_on_target_is_a_nonzero_qemu_status(designs, objects, tmp_path):
    """A controller that faults at sample 5 ends QEMU with the HardFault status; run_pil raises."""
    d = designs["numerical"]
    sc = d.spec.scenarios[0]
    co = _value(objects[("numerical", "double")])
    trap = tmp_path / "trap.c"
    trap.write_text('#include "numerical.h"\n'
                    "void numerical_trap_step(numerical_state_t *s, numerical_real_t y, numerical_real_t r,"
                    " numerical_out_t *out);\n"
                    "void numerical_trap_step(numerical_state_t *s, numerical_real_t y, numerical_real_t r,"
                    " numerical_out_t *out)\n{\n"
                    "    static unsigned int k = 0u;\n    if (++k > 5u) { __builtin_trap(); }\n"
                    "    numerical_step(s, y, r, out);\n}\n")
    main_c = target.write_harness(d, sc, "double", tmp_path)
    main_c.write_text(main_c.read_text().replace("numerical_step(&pil_ctrl_state", "numerical_trap_step(&pil_ctrl_state")
                      .replace('#include "numerical.h"', '#include "numerical.h"\nvoid numerical_trap_step('
                               'numerical_state_t *s, numerical_real_t y, numerical_real_t r, numerical_out_t *out);'))
    elf = tmp_path / "trap.elf"
    target.pil.cross_compile([main_c, trap, co.obj], [co.folder], elf, [])
    status, out = target.pil.run_qemu(elf, timeout_s=60)
    assert status == target.pil.EXIT_HARDFAULT, out[-500:]
    with pytest.raises(target.FirmwareError, match="QEMU status 97"):
        target.run_pil(elf, d, sc)


# ------------------------------------------------------------------ static quality


@pytest.mark.parametrize("combo", COMBOS, ids=_ids)
def test_cppcheck_clean(designs, combo, tmp_path):
    require_tool("cppcheck")
    name, precision = combo
    c_file, h_file = target.write_sources(designs[name], precision, tmp_path)
    res = target.run([*CPPCHECK, f"-I{tmp_path}", str(c_file), str(h_file)])
    assert res.returncode == 0, res.stdout + res.stderr


def test_cppcheck_can_fail(tmp_path):
    require_tool("cppcheck")
    src = tmp_path / "bad.c"
    src.write_text("int bad(int i);\nint bad(int i)\n{\n    int a[4] = {0, 1, 2, 3};\n"
                   "    if (i == 0) { return a[4]; }\n    return a[i & 3];\n}\n")
    res = target.run([*CPPCHECK, str(src)])
    assert res.returncode != 0 and "arrayIndexOutOfBounds" in res.stderr + res.stdout


@pytest.fixture(scope="module")
def sanitized_runs(designs, tmp_path_factory):
    """(spec, precision, scenario) -> the host harness run built with -fsanitize=address,undefined."""
    require_tool("gcc")
    root = tmp_path_factory.mktemp("asan")
    items = [(s, p, sc.name) for s, p in COMBOS for sc in designs[s].spec.scenarios]

    def run(item):
        name, precision, scenario = item
        d = designs[name]
        exe = target.host_harness(d, d.spec.scenario(scenario), precision, root / "-".join(item), sanitize=True)
        return target.run_host(exe)

    return _parallel(run, items)


@pytest.mark.parametrize("combo", COMBOS, ids=_ids)
def test_sanitized_host_build_runs_every_scenario(designs, references, sanitized_runs, combo):
    name, precision = combo
    d = designs[name]
    for sc in d.spec.scenarios:
        run = _value(sanitized_runs[(name, precision, sc.name)])
        assert run.status == 0 and "runtime error" not in run.stderr and "Sanitizer" not in run.stderr, \
            run.stderr[-3000:]
        traj = target.trajectory_from_output(run.stdout, d, sc, target.reference_ftc(d), "host-asan")
        assert target.compare_to_reference(d, sc, traj, precision, references[(name, sc.name)]).ok


SANITIZER_BUGS = {
    "AddressSanitizer": "    int a[4] = {0, 1, 2, 3};\n    const int *p = a;\n    return p[argc + 3];",
    "runtime error": "    int big = 2147483647;\n    (void)argv;\n    big += argc;\n    return big & 1;",
}


@pytest.mark.parametrize("report", sorted(SANITIZER_BUGS))
def test_sanitizers_can_fail(tmp_path, report):
    require_tool("gcc")
    src = tmp_path / "bug.c"
    src.write_text("int main(int argc, char **argv);\nint main(int argc, char **argv)\n{\n"
                   + SANITIZER_BUGS[report].replace("const int *p", "(void)argv;\n    const int *p") + "\n}\n")
    exe = tmp_path / "bug"
    target.checked([target.host_compiler(), *target.SANITIZE_FLAGS, str(src), "-o", str(exe)], "bug.c")
    run = target.run_host(exe)
    assert run.status != 0 and report in run.stderr, run.stderr
