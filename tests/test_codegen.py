"""Code generation: the C contract (strict flags, headers alone, linking, determinism, golden files)."""
from __future__ import annotations

import re
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmdesign.build import LIBRARY_FLAGS, STRICT_FLAGS
from mmdesign.codegen import render
from mmdesign.codes import COMPENSATION, STATUS
from mmdesign.templating import align_comments, c_literal
from mmdesign.design.artifact import design_json
from mmdesign.fmu import committed_sources

from .conftest import ROOT, SHIPPED, require_tool

REQUIRED_JSON = ("alpha", "X", "Kbar", "Ebar", "Abar", "Cbar", "K", "certificate")


def _write(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (folder / name).write_text(text)


def _gcc(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    require_tool("gcc")
    return subprocess.run(["gcc", *args], cwd=cwd, capture_output=True, text=True)


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_double_literals_round_trip(x):
    assert float(c_literal(x)) == x


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_float_literals_round_trip(x):
    text = c_literal(x, "float")
    assert text.endswith("f")
    assert struct.unpack("f", struct.pack("f", float(text[:-1])))[0] == x


def test_literals_are_the_shortest_round_trip_form():
    assert [c_literal(x) for x in (0.4581, 0.0185, 1.0, -3.0, 1e-05, 2.5e20, 0.95)] == \
        ["0.4581", "0.0185", "1.0", "-3.0", "1e-05", "2.5e+20", "0.95"]
    assert [c_literal(x, "float") for x in (0.4581, 1.0, 1e-05, 0.1)] == ["0.4581f", "1.0f", "1e-05f", "0.1f"]
    with pytest.raises(ValueError):
        c_literal(float("nan"))


@pytest.mark.slow
@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=8),
       st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), min_size=1, max_size=8))
def test_literals_are_read_back_by_the_c_compiler_to_the_same_bits(tmp_path_factory, doubles, floats):
    """The C compiler, not only Python, reads every literal back to the same double and float."""
    folder = tmp_path_factory.mktemp("lit")
    (folder / "lit.c").write_text(
        "#include <stdio.h>\n#include <string.h>\n"
        f"static const double D[] = {{ {', '.join(c_literal(x) for x in doubles)} }};\n"
        f"static const float F[] = {{ {', '.join(c_literal(x, 'float') for x in floats)} }};\n"
        "int main(void)\n{\n    unsigned long i;\n"
        "    for (i = 0ul; i < sizeof D / sizeof D[0]; ++i) { printf(\"%a\\n\", D[i]); }\n"
        "    for (i = 0ul; i < sizeof F / sizeof F[0]; ++i) { printf(\"%a\\n\", (double)F[i]); }\n"
        "    return 0;\n}\n")
    res = _gcc([*STRICT_FLAGS, "lit.c", "-o", "lit"], folder)
    assert res.returncode == 0, res.stderr
    got = [float.fromhex(v) for v in subprocess.run([str(folder / "lit")], capture_output=True,
                                                     text=True, check=True).stdout.split()]
    assert got == [float(x) for x in doubles] + [float(x) for x in floats]


def test_align_comments_puts_trailing_comments_in_one_column():
    text = "int a;  /* x */\n    long_name_t bb;   /* y */\n/* whole-line comment */\nint c;\n"
    out = align_comments(text).splitlines()
    assert out[0].index("/*") == out[1].index("/*") == len("    long_name_t bb;") + 2
    assert out[2:] == ["/* whole-line comment */", "int c;"]


@pytest.mark.parametrize("name", SHIPPED)
def test_header_codes_come_from_the_one_python_definition(designs, name):
    header = render(designs[name])[f"{name}.h"]
    NAME = name.upper()
    for code in COMPENSATION:
        assert re.search(rf"^#define {NAME}_{code.macro} {code.value} ", header, re.M)
    for code in STATUS:
        assert re.search(rf"^#define {NAME}_{code.macro} {code.value}u ", header, re.M)
    c = render(designs[name])[f"{name}.c"]
    assert re.search(rf"s->compensation = {NAME}_COMPENSATION_[A-Z]+;", c)
    assert re.search(r"s->compensation = \d", c) is None


@pytest.mark.parametrize("name", SHIPPED)
def test_header_comment_columns_are_aligned_within_each_block(designs, name):
    header = render(designs[name])[f"{name}.h"]
    for block in header.split("\n\n"):
        cols = {line.index("/*") for line in block.splitlines()
                if "/*" in line and not line.lstrip().startswith(("/*", "*"))}
        assert len(cols) <= 1, block


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", SHIPPED)
def test_library_and_header_alone_compile_with_strict_flags(designs, tmp_path, name, precision):
    files = render(designs[name], precision)
    _write(tmp_path, files)
    extra = [*LIBRARY_FLAGS, *(["-Wdouble-promotion"] if precision == "float" else [])]  # -Wpadded: no padding
    res = _gcc([*STRICT_FLAGS, *extra, "-c", f"{name}.c", "-o", f"{name}.o"], tmp_path)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    (tmp_path / "only_header.c").write_text(f'#include "{name}.h"\nint mmd_unused;\n')
    res = _gcc([*STRICT_FLAGS, *extra, "-c", "only_header.c", "-o", "h.o"], tmp_path)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    if precision == "float":
        c = files[f"{name}.c"]
        body = re.sub(r"/\*.*?\*/", "", c, flags=re.S)  # code only, not comments
        literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?f?)", body)
        assert literals and all(lit.endswith("f") for lit in literals)
        assert re.search(r"\bexpf?\(", body) is None and f"{name}_exp(" in body


def test_two_specs_and_two_instances_link_into_one_program(designs, tmp_path):
    for name in SHIPPED:
        _write(tmp_path, {k: v for k, v in render(designs[name]).items() if not k.endswith(".md")})
    (tmp_path / "main.c").write_text(textwrap.dedent("""
        #include <stdio.h>
        #include <string.h>
        #include "numerical.h"
        #include "reactor.h"
        int main(void)
        {
            numerical_state_t a, b;
            reactor_state_t r1, r2;
            numerical_out_t oa, ob;
            reactor_out_t o1, o2;
            int k;
            numerical_init(&a); numerical_init(&b); reactor_init(&r1); reactor_init(&r2);
            for (k = 0; k < 50; ++k) {
                numerical_step(&a, 0.01 * k, 0.2, &oa);
                numerical_step(&b, 0.01 * k, 0.2, &ob);
                reactor_step(&r1, 0.3 * k, 35.0, &o1);
                reactor_step(&r2, 0.0, 12.0, &o2);
            }
            printf("%.17g %.17g %.17g %.17g\\n", oa.u, ob.u, o1.u, o2.u);
            return (memcmp(&oa.u, &ob.u, sizeof oa.u) == 0) ? 0 : 1;  /* bit-identical, -Wfloat-equal clean */
        }
    """))
    res = _gcc([*STRICT_FLAGS, "main.c", "numerical.c", "reactor.c", "-o", "app", "-lm"], tmp_path)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(tmp_path / "app")], capture_output=True, text=True)
    assert run.returncode == 0
    ua, ub, u1, u2 = map(float, run.stdout.split())
    assert ua == ub and u1 != u2  # instances share nothing


@pytest.mark.parametrize("name", SHIPPED)
def test_every_c_function_documents_what_it_computes(designs, name):
    files = render(designs[name])
    for fname in (f"{name}.c", f"{name}.h"):
        lines = files[fname].splitlines()
        for i, line in enumerate(lines):
            if re.match(r"^(static )?(void|int32_t|{0}_real_t) \w+\(".format(name), line):
                before = "\n".join(lines[max(0, i - 8):i])
                assert "*/" in before, f"{fname}: no comment before {line}"
    header = files[f"{name}.h"]
    for fn in ("_init", "_step", "_set_compensation"):
        block = header[:header.index(f" {name}{fn}({name}_state_t")].rsplit("/*", 1)[1]
        assert re.search(r"sample|k = 0|k\+1", block), f"{fn}: timing not documented"
    assert re.search(r"eqs?\. \(\d+\)", header.split(f"void {name}_step(")[0].rsplit("/*", 1)[1])


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_generation_is_deterministic_and_has_no_paths_or_timestamps(designs, specs, name):
    from mmdesign.pipeline import design

    again = design(specs[name])
    a = render(designs[name]) | {"design.json": design_json(designs[name])}
    b = render(again) | {"design.json": design_json(again)}
    assert a == b
    for text in a.values():
        assert str(ROOT) not in text and "/tmp/" not in text and "/home/" not in text
        assert re.search(r"\b20\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text) is None


@pytest.mark.parametrize("spec_file", [
    pytest.param(p.name, marks=pytest.mark.slow) if p.name not in ("numerical.yaml", "reactor.yaml") else p.name
    for p in sorted((ROOT / "specs").glob("*.yaml"))])  # the designs beyond the session's shipped two are slow
def test_committed_generated_sources_are_not_stale(spec_file, design_of):
    """The golden files: generated/<name>/ of every spec in specs/ must equal a fresh render
    (make generate refreshes them, quoting docs/firmware.json when it exists, as here)."""
    d = design_of(Path(spec_file).stem)
    name = d.spec.name
    fresh = render(d, firmware=ROOT / "docs" / "firmware.json") | {"design.json": design_json(d)} | committed_sources(d)
    folder = ROOT / "generated" / name
    for fname, text in fresh.items():
        assert (folder / fname).read_text() == text, f"generated/{name}/{fname} is stale: run make generate"
    # <name>.fmu is built by make generate and ignored by git (.gitignore: generated/*/*.fmu); report.html is
    # checked against these sources by tests/test_report.py and tests/test_campaign_mimo.py
    assert sorted(p.name for p in folder.iterdir() if p.suffix != ".fmu") == sorted([*fresh, "report.html"])


def test_design_json_has_the_contract_fields(designs):
    import json

    rec = json.loads(design_json(designs["reactor"]))
    for key in REQUIRED_JSON:
        assert key in rec
    n1 = designs["reactor"].mm.n + 1
    assert np.array(rec["X"]).shape == (n1, n1)
    assert len(rec["Cbar"]) == 3 and all(len(r) == n1 for r in rec["Cbar"])
    assert [len(k) for k in rec["K"]] == [3, 3, 2]
    assert rec["certificate"]["max_spectral_radius"] < 1


@pytest.mark.slow
def test_installed_package_finds_its_templates(tmp_path, designs):
    """Build a wheel, install it into a bare folder and render from outside the checkout."""
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path / "wheel"), str(ROOT)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    wheel = next((tmp_path / "wheel").glob("mmdesign-*.whl"))
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                          str(tmp_path / "site"), str(wheel)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    code = ("import mmdesign; from mmdesign.templating import environment as e; "
            "assert 'site' in mmdesign.__file__, mmdesign.__file__; "
            "print(min(len(e().loader.get_source(e(), t)[0]) for t in ('controller.c.j2', 'activations.c.j2', "
            "'abi_probe.c.j2')))")
    run = subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(tmp_path / 'site')!r}); "
                          + code], capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert int(run.stdout) > 500


def test_units_of_the_spec_reach_the_header_and_readme(designs):
    """reactor.yaml gives units {u: W, y: K, time: s}; numerical.yaml gives none."""
    files = render(designs["reactor"])
    assert "T = 120 s." in files["reactor.h"] and "f-hat(k) (K)" in files["reactor.h"]
    assert "every T = 120 s:" in files["README.md"] and "[0, 250] W" in files["README.md"]
    plain = render(designs["numerical"])["numerical.h"]
    assert "(the unit of the spec)" in plain and "(output units)" in plain


def test_wpadded_catches_a_padded_state(designs, tmp_path):
    """The can-fail twin of -Wpadded in the strict test: the double state with one 32-bit integer
    moved between its reals (as before issue 21) warns."""
    files = render(designs["reactor"], "double")
    lines = files["reactor.h"].splitlines()
    moved = next(i for i, line in enumerate(lines) if "int32_t active_prev;" in line)
    z = next(i for i, line in enumerate(lines) if "reactor_real_t z[" in line)
    line = lines.pop(moved)
    lines.insert(z + 1, line)
    files["reactor.h"] = "\n".join(lines) + "\n"
    _write(tmp_path, files)
    res = _gcc([*STRICT_FLAGS, *LIBRARY_FLAGS, "-c", "reactor.c", "-o", "reactor.o"], tmp_path)
    assert res.returncode != 0 and "padding struct" in res.stderr


@pytest.mark.parametrize("criterion", ["fictitious_reference", "prediction", "blend"])
def test_the_disturbance_test_compiles_under_every_supervisor_rule(tmp_path, criterion):
    """The detector's disturbance test (detector.disturbance_window) uses the constant ONE, which the C emitted
    only for the rules that read the activations: a spec with the test and a cost rule did not compile (found
    by a campaign of the locked-in reactor_plant, `criterion: fictitious_reference`)."""
    import dataclasses

    from mmdesign.design.artifact import load_design
    from mmdesign.spec import load_spec

    spec = load_spec(ROOT / "specs" / "reactor_identified.yaml")
    d = load_design(ROOT / "generated" / "reactor_identified" / "design.json", spec)
    assert d.detector.disturbance_window > 0
    sup = dataclasses.replace(spec.supervisor, criterion=criterion, hysteresis=0.0 if criterion == "blend" else 0.05)
    files = render(dataclasses.replace(d, spec=dataclasses.replace(spec, supervisor=sup)), "double")
    _write(tmp_path, files)
    res = _gcc([*STRICT_FLAGS, *LIBRARY_FLAGS, "-c", "reactor_identified.c", "-o", "r.o"], tmp_path)
    assert res.returncode == 0 and res.stderr == "", res.stderr
