"""``make firmware``: Cortex-M4F build, size, stack and PIL report of every shipped spec.

For each spec (default: ``specs/*.yaml``, SISO and MIMO, as the Makefile's SPECS) and each
precision (double, float) this

1. renders the controller and cross-compiles it with arm-none-eabi-gcc
   (``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -O2``, strict warnings,
   ``-Wdouble-promotion -Werror``, ``-fstack-usage -fcallgraph-info=su``);
2. prints flash (text + data) and RAM (data + bss) of the object (``arm-none-eabi-size``),
   the worst-case stack of ``<name>_step`` from the .su/.ci files (every entry must be
   ``static``), and the stack measured under QEMU with newlib's libm included;
3. links the object alone with newlib and checks it for ``malloc``/``calloc``/``realloc``/
   ``free`` and, in float, for ``__aeabi_d*`` soft-double helpers;
4. runs the PIL harness of every scenario under QEMU and compares it with the Python
   reference (:func:`mmdesign.verify.compare`, the tolerance of the precision; a MIMO spec:
   ``firmware/target_mimo.py``, in the mode its spec's ``compensation`` selects);
5. counts the Cortex-M4 instructions per ``<name>_step`` on the PIL runs (QEMU ``-icount
   shift=0``: one instruction per ns of virtual time, read with SysTick around every call; mean
   over every sample of every scenario, and the longest call to one 40-instruction tick), and the
   host instructions with ``valgrind --tool=callgrind`` (first scenario, callees included);
6. runs the host float verification (``mmdesign verify --precision float``; MIMO:
   :func:`mmdesign.verify_mimo.verify_mimo` in float).

The figures are printed and written between the markers of ``docs/firmware.md``.
Exit status 0 when every check passed, 1 when one failed, 2 when a tool is missing.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "firmware")]  # this checkout's mmdesign, firmware/target.py

import mmdesign.blas  # noqa: E402,F401  (before target imports numpy: the pinned OpenBLAS kernel, mmdesign/blas.py)
import target  # noqa: E402  (firmware/target.py)
import target_mimo  # noqa: E402  (firmware/target_mimo.py)

from mmdesign.codegen import render  # noqa: E402
from mmdesign.codegen_mimo import type_sizes_mimo  # noqa: E402
from mmdesign.figures import type_sizes  # noqa: E402
from mmdesign.pipeline import design  # noqa: E402
from mmdesign.reference import simulate  # noqa: E402
from mmdesign.spec import load_spec  # noqa: E402
from mmdesign.junit import Suite, write_junit  # noqa: E402
from mmdesign.verify import VerifyReport, float_amplification, tolerances, verify_design  # noqa: E402
from mmdesign.verify_mimo import verify_mimo  # noqa: E402

PRECISIONS = ("double", "float")
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm", "gcc", "valgrind")
BEGIN, END = "<!-- firmware-figures:begin (make firmware) -->", "<!-- firmware-figures:end -->"


@dataclass
class Row:
    spec: str
    precision: str
    flash: int = 0
    ram: int = 0
    state_out: int = 0
    state: int = 0  # sizeof(<name>_state_t) on the target
    out: int = 0  # sizeof(<name>_out_t) on the target
    stack_static: int = 0
    stack_path: str = ""
    stack_all_static: bool = False
    stack_external: str = ""
    stack_measured: int = 0
    instructions: float = 0.0  # host x86-64, callgrind
    m4_instructions: float = 0.0  # Cortex-M4 under QEMU -icount, mean per call
    m4_largest: float = 0.0  # the longest call, to one tick (40 instructions)
    pil_worst: float = 0.0
    pil_worst_signal: str = ""
    pil_tolerance: float = 0.0
    pil_ok: bool = False
    pil_active_mismatches: int = 0
    pil_ties: int = 0
    heap: list[str] = field(default_factory=list)
    soft_double: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    pil_runs: list = field(default_factory=list)  # RunCheck of every scenario under QEMU, for --junit


def default_specs() -> list[Path]:
    """Every shipped spec with its C under generated/: the Makefile's SPECS (specs/*.yaml, SISO and MIMO;
    specs/mimo/ only links to the MIMO ones under their paths of before)."""
    return [p for p in sorted((ROOT / "specs").glob("*.yaml")) if (ROOT / "generated" / p.stem).is_dir()]


def pil_runs(d, precision: str, co, refs: dict) -> list[tuple]:
    """(scenario, RunCheck, StepTicks) of every scenario's PIL run under QEMU -icount, in the mode
    ``<name>_init()`` selects (SISO: against the reference runs ``refs``; MIMO: target_mimo)."""
    if not d.spec.is_siso:
        return [(sc, rc, run.ticks) for sc in d.spec.scenarios
                for run, rc in [target_mimo.pil_check_mimo(d, sc, d.spec.compensation, precision, co.folder, co)]]
    out = []
    for sc in d.spec.scenarios:
        traj = target.run_pil(target.pil_elf(d, sc, co), d, sc)
        out.append((sc, target.compare_to_reference(d, sc, traj, precision, refs[(d.spec.name, sc.name)]),
                    traj.meta["step_ticks"]))
    return out


def measure(d, precision: str, build: Path, refs: dict) -> Row:
    name = d.spec.name
    row = Row(name, precision)
    folder = build / f"{name}-{precision}"
    co = target.cross_object(d, precision, folder)
    row.flash, row.ram = co.flash, co.ram
    st = co.stack()
    row.stack_static, row.stack_path = st.bytes, " > ".join(st.path)
    row.stack_all_static, row.stack_external = st.all_static, ", ".join(
        s for s in st.external if not s.startswith("__aeabi_"))
    if not st.all_static:
        row.problems.append("a stack entry is not static: " + ", ".join(
            f"{f.function} {f.qualifier}" for f in st.frames if f.qualifier != "static"))
    siso = d.spec.is_siso
    probe = target.stack_probe(d, co) if siso else target_mimo.stack_probe_mimo(d, co)
    row.stack_measured, row.state_out = probe.stack, probe.state + probe.out
    row.state, row.out = probe.state, probe.out
    stated = type_sizes(d, precision) if siso else type_sizes_mimo(d, precision)  # what README and header state
    if (row.state, row.out) != (stated["state"], stated["out"]):
        row.problems.append(f"sizeof state/out on the target {row.state}/{row.out} B, stated "
                            f"{stated['state']}/{stated['out']} B")
    alone = target.elf_symbols(target.link_alone(co))
    row.heap = target.heap_symbols(alone)
    if row.heap:
        row.problems.append("heap functions linked: " + ", ".join(row.heap))
    if precision == "float":
        row.soft_double = target.soft_double_symbols(list(co.undefined) + alone)
        if row.soft_double:
            row.problems.append("soft-double helpers in the float build: " + ", ".join(row.soft_double))
    row.pil_ok = True
    worst = None
    ticks = []
    for sc, rc, step_ticks in pil_runs(d, precision, co, refs):
        row.pil_runs.append(rc)
        ticks.append(step_ticks)
        w = rc.worst()
        if worst is None or w.relative > worst[0]:
            worst = (w.relative, f"{w.signal}, {sc.name}")
        row.pil_tolerance = rc.tolerance
        row.pil_active_mismatches += rc.active_mismatches
        row.pil_ties += rc.ties_excused
        if not rc.ok:
            row.pil_ok = False
            row.problems.append(f"PIL {sc.name}: worst relative {w.relative:.3g} ({w.signal}), tolerance "
                                f"{rc.tolerance:.3g}, active mismatches {rc.active_mismatches}")
    if worst is not None:
        row.pil_worst, row.pil_worst_signal = worst
    if ticks:
        calls = sum(t.calls for t in ticks)
        row.m4_instructions = sum(t.mean_instructions * t.calls for t in ticks) / calls
        row.m4_largest = max(t.largest_instructions for t in ticks)
    if d.spec.scenarios:
        sc = d.spec.scenarios[0]
        exe = (target.host_harness(d, sc, precision, folder / "host") if siso else
               target_mimo.host_harness_mimo(d, sc, precision, d.spec.compensation, folder / "host"))
        row.instructions = target.callgrind_instructions(exe, name, sc.steps)
    return row


def pil_suites(rows: list[Row]) -> list[Suite]:
    """One JUnit suite per spec and precision; the test case names carry the precision."""
    return [Suite(VerifyReport(r.spec, list(r.pil_runs)), r.precision, precision_in_name=True) for r in rows]


def markdown(rows: list[Row], float_checks: dict, designs: dict, stale: list[str]) -> str:
    lines = [
        BEGIN,
        "",
        "Generated by `make firmware` (`firmware/report.py`); do not edit by hand.",
        "Flash = text + data and RAM = data + bss of the controller object (`arm-none-eabi-size`);",
        "the caller owns `<name>_state_t` and `<name>_out_t` (their `sizeof` on the target is the",
        "\"state + out\" column). Stack: worst case of `<name>_step` from `-fstack-usage` and",
        "`-fcallgraph-info=su` (every entry static), and the high-water mark measured under QEMU",
        "with newlib's libm (`firmware/stack_probe.c`). M4 instructions: per `<name>_step` call on",
        "the emulated Cortex-M4F (QEMU `-icount shift=0`, one instruction per ns of virtual time, SysTick",
        "on the 25 MHz processor clock read around every call of every PIL run: the mean, and the",
        "longest call to one 40-instruction tick; the window holds the call, its argument moves and",
        "return; the method is checked on a known loop, `tests/test_firmware.py`). Host: mean `Ir` per",
        "call on x86-64 (gcc -O2, `valgrind --tool=callgrind`, callees included, first scenario).",
        "PIL: the largest deviation from the Python reference over every scenario,",
        "relative to the signal's range (u, f_hat, y_true), and the tolerance it is held to.",
        "A MIMO spec (issue 19; `firmware/target_mimo.py`) runs in the mode its `compensation` selects,",
        "its signals per channel (`u_0`, `f_hat_2`, ...); its stack probe sweeps every output.",
        "",
        "| spec | precision | flash (B) | RAM (B) | state + out (B) | stack static (B) | stack measured (B) "
        "| M4 instructions / step (mean) | M4 longest step | instructions / step (host) | worst PIL deviation "
        "| tolerance | PIL |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---|",
    ]
    for r in rows:
        lines.append(f"| {r.spec} | {r.precision} | {r.flash} | {r.ram} | {r.state_out} | {r.stack_static} "
                     f"| {r.stack_measured} | {r.m4_instructions:.0f} | {r.m4_largest:.0f} | {r.instructions:.0f} "
                     f"| {r.pil_worst:.2e} ({r.pil_worst_signal}) "
                     f"| {r.pil_tolerance:.3g} | {'pass' if r.pil_ok else 'FAIL'} |")
    lines += ["", "Static stack path and the library leaves it calls (not compiled with -fstack-usage):", ""]
    for r in rows:
        lines.append(f"- {r.spec} {r.precision}: {r.stack_path}; leaves: {r.stack_external}"
                     + ("" if r.precision == "double" else "; no `__aeabi_d*` symbol") + "; no heap symbol")
    lines += ["", "Host float build against the Python reference (`mmdesign verify --precision float`, every",
              "scenario, with and without compensation): worst deviation relative to the signal's range.", "",
              "| spec | kappa | tolerance | u | y_true | f_hat | x-hat | active mismatches | ties excused | result |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, rep in float_checks.items():
        w = rep.worst()
        xh = max((v for k, v in w.items() if k.startswith("xhat")), default=0.0)
        lines.append(f"| {name} | {float_amplification(designs[name]):.1f} | {rep.runs[0].tolerance:.3g} "
                     f"| {worst_of(w, 'u'):.2e} | {worst_of(w, 'y_true'):.2e} | {worst_of(w, 'f_hat'):.2e} | {xh:.2e} "
                     f"| {sum(r.active_mismatches for r in rep.runs)} | {sum(r.ties_excused for r in rep.runs)} "
                     f"| {'pass' if rep.ok else 'FAIL'} |")
    if stale:
        lines += ["", "Note: generated/ differs from the render of: " + ", ".join(stale) + " (run `make generate`)."]
    lines += ["", END]
    return "\n".join(lines)


def worst_of(worst: dict[str, float], signal: str) -> float:
    """The worst relative deviation of ``signal``: itself (SISO), or over its channels ``signal_0``,
    ``signal_1``, ... (MIMO)."""
    return max(v for k, v in worst.items() if re.fullmatch(re.escape(signal) + r"(_\d+)?", k))


def figures_json(rows: list[Row], designs: dict) -> str:
    """docs/firmware.json: per spec, its SHA-256 and per precision flash, RAM, stack, instructions per step
    (``instructions``: host x86-64; ``instructions_m4``: Cortex-M4 mean, ``instructions_m4_max``: the
    longest call; the design report, the generated README and header show them when the SHA-256 is
    the one they are generated from)."""
    out: dict = {}
    for r in rows:
        entry = out.setdefault(r.spec, {"spec_sha256": designs[r.spec].spec.sha256, "rows": []})
        entry["rows"].append({"precision": r.precision, "flash": r.flash, "ram": r.ram,
                              "stack": max(r.stack_static, r.stack_measured), "stack_static": r.stack_static,
                              "stack_measured": r.stack_measured, "state": r.state, "out": r.out,
                              "instructions": round(r.instructions), "instructions_m4": round(r.m4_instructions),
                              "instructions_m4_max": round(r.m4_largest)})
    return json.dumps(out, indent=2, sort_keys=True) + "\n"


def write_doc(doc: Path, block: str) -> None:
    text = doc.read_text() if doc.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + block + tail
    else:
        text = text.rstrip("\n") + ("\n\n" if text else "") + "## Figures\n\n" + block + "\n"
    doc.write_text(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("specs", nargs="*", type=Path, help="spec files (default: specs/*.yaml)")
    ap.add_argument("--build", type=Path, default=ROOT / "build" / "firmware", help="build folder")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "firmware.md", help="document to update")
    ap.add_argument("--no-doc", action="store_true", help="print only, do not update the document")
    ap.add_argument("--junit", type=Path, metavar="FILE.xml",
                    help="also write the PIL comparisons as JUnit XML: <spec>.<scenario>.<mode>.<precision>")
    ap.add_argument("--json", type=Path, default=ROOT / "docs" / "firmware.json",
                    help="machine-readable figures per spec, shown by the design report")
    args = ap.parse_args(argv)
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        print("make firmware: missing tool(s): " + ", ".join(missing) + " (Debian/Ubuntu: apt-get install "
              "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind gcc)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    specs = [load_spec(p) for p in (args.specs or default_specs())]
    designs = {s.name: design(s) for s in specs}
    stale = []
    for name, d in designs.items():
        gen = ROOT / "generated" / name / f"{name}.c"
        if gen.exists() and gen.read_text() != render(d, d.spec.precision)[f"{name}.c"]:
            stale.append(name)
    refs = {(name, sc.name): simulate(d, sc, ftc=target.reference_ftc(d))
            for name, d in designs.items() if d.spec.is_siso for sc in d.spec.scenarios}
    jobs = [(d, p) for d in designs.values() for p in PRECISIONS]
    with ThreadPoolExecutor(max_workers=2) as pool:
        rows = list(pool.map(lambda job: measure(job[0], job[1], args.build, refs), jobs))
    float_checks = {name: verify_design(d, precision="float") if d.spec.is_siso else verify_mimo(d, precision="float")
                    for name, d in designs.items()}

    print(f"{'spec':<10} {'prec':<6} {'flash':>6} {'RAM':>4} {'st+out':>6} {'stack':>6} {'meas.':>6} "
          f"{'M4/step':>8} {'M4 max':>7} {'Ir/step':>8}  worst PIL deviation (tolerance)")
    for r in rows:
        print(f"{r.spec:<10} {r.precision:<6} {r.flash:>6} {r.ram:>4} {r.state_out:>6} {r.stack_static:>6} "
              f"{r.stack_measured:>6} {r.m4_instructions:>8.0f} {r.m4_largest:>7.0f} {r.instructions:>8.0f}  "
              f"{r.pil_worst:.2e} {r.pil_worst_signal} "
              f"({r.pil_tolerance:.3g}) {'pass' if r.pil_ok else 'FAIL'}")
        print(f"{'':<18}stack {r.stack_path} ({'all static' if r.stack_all_static else 'NOT STATIC'}); "
              f"libm leaves: {r.stack_external}")
    for name, rep in float_checks.items():
        w = rep.worst()
        tol, tie = tolerances(designs[name], "float")
        print(f"host float verify {name}: {'pass' if rep.ok else 'FAIL'}, tolerance {tol:.3g}, tie margin {tie:g}; "
              "worst " + ", ".join(f"{k} {v:.2e}" for k, v in w.items()))
    problems = [f"{r.spec} {r.precision}: {p}" for r in rows for p in r.problems]
    problems += [f"{name} float: host verification failed" for name, rep in float_checks.items() if not rep.ok]
    for p in problems:
        print("FAIL " + p)
    if stale:
        print("note: generated/ is stale for " + ", ".join(stale) + "; run `make generate`")
    if args.junit:
        write_junit(args.junit, pil_suites(rows))
        print(f"wrote {args.junit}")
    if not args.no_doc:
        write_doc(args.doc, markdown(rows, float_checks, designs, stale))
        args.json.write_text(figures_json(rows, designs))
        print(f"wrote {args.doc.relative_to(ROOT) if args.doc.is_relative_to(ROOT) else args.doc}")
    print(f"firmware report: {'FAILED' if problems else 'ok'} ({time.perf_counter() - t0:.1f} s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
