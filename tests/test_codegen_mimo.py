"""The MIMO C (issue 19): generation, the C API, C = Python in closed loop, the positive list of what it
covers, and the verbs that now run on a MIMO spec (generate, verify, simulate --backend c)."""
from __future__ import annotations

import csv
import dataclasses
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mmdesign import misra
from mmdesign.build import STRICT_FLAGS, LIBRARY_FLAGS, FLOAT_FLAGS, compiler
from mmdesign.build_mimo import build_mimo_library, compiled_mimo
from mmdesign.cli import main
from mmdesign.codegen import render
from mmdesign.codegen_mimo import refuse_uncovered, type_sizes_mimo
from mmdesign.design.mimo import MimoDesign, synthesize_mimo
from mmdesign.errors import DesignError
from mmdesign.reference_mimo import simulate_mimo
from mmdesign.spec import load_spec
from mmdesign.verify import TOLERANCE
from mmdesign.verify_mimo import c_stepper, closed_loop_mimo, python_stepper, verify_mimo

from .conftest import require_tool
from .test_mimo import DUO, duo

ROOT = Path(__file__).resolve().parent.parent
THREE_TANK = ROOT / "specs" / "three_tank.yaml"

GATED_DUO = ("supervisor: {hysteresis: 0.1}", "supervisor: {hysteresis: 0.1}\ncompensation: gated\n"
             "detector: {settle: 20, noise_std: 0.002}")
"""duo with gated compensation, its detectors calibrated for 0.002 of noise (a noise-free calibration puts
nu_j near 1e-9, below the float rounding of f-hat: a float build would alarm on its own rounding)."""


@pytest.fixture(scope="module")
def duo_d() -> MimoDesign:
    return synthesize_mimo(duo())


@pytest.fixture(scope="module")
def duo_gated() -> MimoDesign:
    from mmdesign.pipeline import design

    return design(duo(*GATED_DUO))


@pytest.fixture(scope="module")
def three_tank_d() -> MimoDesign:
    from mmdesign.pipeline import design

    return design(load_spec(THREE_TANK))


# --------------------------------------------------------------------------- the C text and its API


@pytest.mark.parametrize("precision", ["double", "float"])
def test_mimo_library_compiles_warning_free_with_the_strict_flags_and_has_the_issue_api(duo_gated, tmp_path,
                                                                                        precision):
    files = render(duo_gated, precision)
    assert set(files) == {"duo.h", "duo.c", "README.md"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    flags = [*STRICT_FLAGS, *LIBRARY_FLAGS, *(FLOAT_FLAGS if precision == "float" else [])]
    res = subprocess.run([compiler(), *flags, "-c", str(tmp_path / "duo.c"), "-o", str(tmp_path / "duo.o")],
                         capture_output=True, text=True)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    h = files["duo.h"]
    assert ("void duo_step(duo_state_t *s, const duo_real_t y_meas[DUO_NY], const duo_real_t y_ref[DUO_NY],"
            in h)
    for field in ("duo_real_t u[DUO_NU];", "duo_real_t f_hat[DUO_NF];", "uint32_t detected;"):
        assert field in h, field
    assert "only the entries of the tracked outputs" in h and "Units: y_meas, y_ref and f_hat in" in h
    c = files["duo.c"]
    assert "malloc" not in c and "static " + "duo_real_t s_" not in c
    assert not re.search(r"^static (?!const)[^(]*;", c, re.M), "a file-scope variable (hidden global)"
    # no recursion: no function calls itself
    bodies = re.findall(r"^(?:static )?[\w ]*?\b(duo_\w+)\([^)]*\)\n\{\n(.*?)\n\}\n", c, re.M | re.S)
    assert len(bodies) >= 6
    for fn, body in bodies:
        assert fn + "(" not in body, fn


def test_mimo_struct_sizes_are_the_stated_ones(duo_gated, tmp_path):
    for precision in ("double", "float"):
        lib = compiled_mimo(duo_gated, precision)
        sizes = type_sizes_mimo(duo_gated, precision)
        assert lib.lib.dll.mmd_abi(0) == sizes["state"] and lib.lib.dll.mmd_abi(1) == sizes["out"]
        assert f"sizeof(duo_state_t) = {sizes['state']} B" in render(duo_gated, precision)["duo.h"]


def test_siso_header_and_source_are_untouched_by_the_mimo_templates(designs):
    """A SISO design still renders the scalar signature (its golden files: tests/test_codegen.py)."""
    d = designs["numerical"]
    h = render(d)[f"{d.spec.name}.h"]
    assert f"void {d.spec.name}_step({d.spec.name}_state_t *s, {d.spec.name}_real_t y_meas, " in h


# --------------------------------------------------------------------------- C = Python


def test_the_harness_loop_is_the_reference_loop_sample_for_sample(duo_gated):
    sc = duo_gated.spec.scenarios[0]
    for mode in ("always", "off", "gated"):
        ref = simulate_mimo(duo_gated, sc, mode)
        run = closed_loop_mimo(duo_gated, sc, python_stepper(duo_gated, mode), mode)
        for name in ("u", "f_hat", "xhat", "y_true", "y_meas", "active"):
            assert np.array_equal(getattr(ref, name), getattr(run, name)), (mode, name)
        if mode == "gated":
            assert np.array_equal(ref.detected, run.detected)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_duo_c_equals_python_in_every_mode(duo_gated, precision):
    report = verify_mimo(duo_gated, precision=precision)
    assert report.ok, report.text()
    assert {r.mode for r in report.runs} == {"always", "off", "gated"}
    if precision == "double":
        assert all(s.relative <= TOLERANCE for r in report.runs for s in r.signals)
    assert all(r.active_mismatches == 0 for r in report.runs)


@pytest.mark.parametrize("criterion, transfer", [("prediction", "bumpless"), ("fictitious_reference", "none"),
                                                 ("blend", "bumpless"), ("activation", "none")])
def test_every_supervisor_rule_and_transfer_verifies(criterion, transfer):
    keys = "{zeta: 1.0, beta: 1.0, delta: 0.1, " if criterion in ("prediction", "fictitious_reference") else "{"
    extra = "hysteresis: 0.1, " if criterion != "blend" else ""
    d = synthesize_mimo(duo("supervisor: {hysteresis: 0.1}",
                            f"supervisor: {keys}{extra}criterion: {criterion}, transfer: {transfer}}}"))
    report = verify_mimo(d)
    assert report.ok, report.text()


def test_saturation_anti_windup_and_status_bits_match(duo_d):
    """A reference the inputs cannot reach for a while (k = 40-149): they saturate, the integrators are
    held, and the C's status bits are the reference's (saturated 2, held 4) sample for sample. (A reference
    held beyond reach for good leaves the loop at rest on the anti-windup's decision boundary, where
    rounding decides the sample it flips: no implementation can follow it sample by sample.)"""
    sc = dataclasses.replace(duo_d.spec.scenarios[0], reference=((0, (0.5, 0.2)), (40, (5.0, -2.0)), (150, (0.5, 0.2))),
                             ramps=())
    py = closed_loop_mimo(duo_d, sc, python_stepper(duo_d, "always"), "always")
    lib = compiled_mimo(duo_d)
    c = closed_loop_mimo(duo_d, sc, c_stepper(lib, "always"), "always")
    assert (py.status & 2).any() and (py.status & 4).any()
    assert np.array_equal(py.status, c.status)
    assert np.abs(py.u - c.u).max() <= 1e-9 * 10


def test_untracked_references_are_not_read(three_tank_d):
    lib = compiled_mimo(three_tank_d)
    lib.reset("always")
    y = np.array([30.0, 16.0, 23.0])
    a = lib.step(y, np.array([30.79, 16.11]))  # the harness passes NaN at the untracked output h3
    lib.reset("always")
    L = lib.lib
    L.step_fn(L.state, L.Vec(*y), L.Vec(30.79, 16.11, 1e300), L.out)
    assert np.array_equal(a.u, np.array(L.out.u[:])) and np.isfinite(a.u).all()


def test_a_wrong_c_fails_verification(duo_gated, tmp_path):
    """verify is not vacuous: one integral gain changed by 1e-6 of itself in the C is caught."""
    files = render(duo_gated)
    c = files["duo.c"]
    table = re.search(r"static const duo_real_t DUO_KE\[\d+\]\[\d+\]\[\d+\] = \{\n    \{ \{ ([^,]+),", c)
    assert table
    value = float(table.group(1))
    files["duo.c"] = c.replace(table.group(0), table.group(0).replace(table.group(1), repr(value * (1 + 1e-6))))
    lib = build_mimo_library({k: v for k, v in files.items() if k.endswith((".c", ".h"))}, duo_gated,
                             folder=tmp_path)
    assert not verify_mimo(duo_gated, lib).ok


@pytest.mark.slow
def test_three_tank_c_equals_python_on_every_scenario_and_mode(three_tank_d):
    """In double at 1e-9 (the float build of the three-tank: tests/test_firmware_mimo.py, on the M4F)."""
    report = verify_mimo(three_tank_d)
    assert report.ok, report.text()
    assert len(report.runs) == 3 * len(three_tank_d.spec.scenarios)
    gated = [r for r in report.runs if r.mode == "gated"]
    assert gated and all(r.active_mismatches == 0 for r in report.runs)


def test_misra_finds_nothing_outside_the_deviation_record(duo_gated):
    require_tool("cppcheck")
    for precision in ("double", "float"):
        files = {k: v for k, v in render(duo_gated, precision).items() if k.endswith((".c", ".h"))}
        found = misra.undeviated(misra.check_sources(files))
        assert found == [], (precision, found)


# --------------------------------------------------------------------------- what the MIMO C covers


@pytest.mark.parametrize("old, new, shown", [
    ("  u_initial: 0", "  u_initial: 0\n  max_hold: 10", "static const uint32_t DUO_MAX_HOLD = 10u;"),
    ("  u_initial: 0", "  u_initial: 0\n  u_safe: [1, -1]", "DUO_U_SAFE[2] = { 1.0, -1.0 };"),
    ("  u_initial: 0", "  u_initial: 0\n  input_limit: 100", "DUO_INPUT_LIMIT = 100.0;"),
])
def test_the_sensor_loss_guard_keys_are_covered_by_the_mimo_c(old, new, shown, duo_d):
    """controller.max_hold, u_safe and input_limit were refused until the MIMO C had the guard (they are
    now rendered into it; tests/test_mimo_guard.py checks the guard against the reference)."""
    d = dataclasses.replace(duo_d, spec=duo(old, new))
    assert shown in render(d)["duo.c"]


def test_a_design_field_added_later_is_refused_until_the_c_covers_it(duo_d):
    """The positive list: a MIMO design with a field the C does not know (a feature added since) is
    refused, not rendered without it."""
    Extended = dataclasses.make_dataclass("Extended", [("observer_bank", object, None)], bases=(MimoDesign,),
                                          frozen=True)
    d = Extended(**{f.name: getattr(duo_d, f.name) for f in dataclasses.fields(duo_d)}, observer_bank=("x",))
    with pytest.raises(DesignError, match=r"the design\.observer_bank is not implemented in the MIMO C yet \(issue 19\)"):
        refuse_uncovered(d)
    same = Extended(**{f.name: getattr(duo_d, f.name) for f in dataclasses.fields(duo_d)})  # at its default
    refuse_uncovered(same)
    spec = dataclasses.replace(duo_d.spec, observer=dataclasses.replace(duo_d.spec.observer, harmonics=(12.0,)))
    with pytest.raises(DesignError, match="observer.harmonics"):
        refuse_uncovered(dataclasses.replace(duo_d, spec=spec))


# --------------------------------------------------------------------------- the verbs


def test_generate_verify_and_simulate_c_run_on_a_mimo_spec(tmp_path, capsys):
    spec = tmp_path / "duo.yaml"
    spec.write_text(DUO)
    assert main(["generate", str(spec), "--out", str(tmp_path / "gen")]) == 0
    assert sorted(p.name for p in (tmp_path / "gen").iterdir()) == ["README.md", "design.json", "duo.c", "duo.h",
                                                                     "duo_fmi2.c", "modelDescription.xml",
                                                                     "report.html"]
    out = capsys.readouterr().out
    assert "verified" in out and "MIMO: m = 2, p = 2, q = 2" in out
    assert main(["verify", str(spec)]) == 0
    assert "verified" in capsys.readouterr().out
    rows = {}
    for backend in ("python", "c"):
        target = tmp_path / f"{backend}.csv"
        assert main(["simulate", str(spec), "--backend", backend, "--out", str(target)]) == 0
        with open(target) as fh:
            rows[backend] = list(csv.reader(fh))
    assert rows["c"][0] == rows["python"][0]
    a = np.array(rows["python"][1:], dtype=float)
    b = np.array(rows["c"][1:], dtype=float)
    assert a.shape == b.shape and np.abs(a - b).max() < 1e-9 * max(1.0, np.abs(a).max())


def test_the_python_api_runs_the_mimo_c(tmp_path):
    import mmdesign

    d = mmdesign.design(duo())
    c = mmdesign.simulate(d, "run", backend="c")
    py = mmdesign.simulate(d, "run")
    assert np.abs(c.u - py.u).max() < 1e-9 * 10
    assert mmdesign.verify(d).ok
    gen = mmdesign.generate(duo(), tmp_path / "gen")
    assert gen.header.is_file() and "duo_step" in gen.header.read_text()


# --------------------------------------------------------------------------- the committed MIMO sources


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_the_mimo_fmu_is_verified_through_fmpy(tmp_path, capsys, fmi):
    """mmdesign fmu on a MIMO spec: y_meas_j, y_ref_j inputs, u_l, f_hat_j, active, detected (the mask)
    and status outputs, validated by fmpy and equal to the reference sample by sample."""
    import fmpy

    spec = tmp_path / "duo.yaml"
    spec.write_text(DUO.replace(*GATED_DUO))
    out = tmp_path / "duo.fmu"
    assert main(["fmu", str(spec), "--out", str(out), "--fmi", fmi]) == 0
    text = capsys.readouterr().out
    assert "fmpy.validation: no problem" in text and "verified" in text and text.count("PASS") == 3
    md = fmpy.read_model_description(str(out))
    names = [v.name for v in md.modelVariables]
    for name in ("y_meas_0", "y_meas_1", "y_ref_0", "y_ref_1", "compensation", "u_0", "u_1", "f_hat_0", "f_hat_1",
                 "active", "detected", "status"):
        assert name in names, name


def test_the_isolation_gate_of_detector_confirm_is_in_the_c(tmp_path):
    """detector.confirm (mmdesign.detector_mimo.isolate) in C: the duo with a step on sensor 0 alone,
    confirmed over 3 samples, C = Python in every mode, the fault isolated (bit 0) in both."""
    from mmdesign.pipeline import design

    text = DUO.replace(GATED_DUO[0], GATED_DUO[1].replace("noise_std: 0.002}", "noise_std: 0.002, confirm: 3}"))
    from mmdesign.spec import parse_spec

    d = design(parse_spec(text.replace("magnitude: [0.1, -0.05]", "magnitude: [0.1, 0.0]"), "duo.yaml"))
    assert d.spec.detector.confirm == 3
    h = render(d)["duo.h"]
    assert "iso_verdict" in h and "isolation gate" in h
    report = verify_mimo(d)
    assert report.ok, report.text()
    lib = compiled_mimo(d)
    sc = d.spec.scenarios[0]
    py = closed_loop_mimo(d, sc, python_stepper(d, "gated"), "gated")
    c = closed_loop_mimo(d, sc, c_stepper(lib, "gated"), "gated")
    assert np.array_equal(py.detected, c.detected) and set(c.detected.tolist()) == {0, 1}
