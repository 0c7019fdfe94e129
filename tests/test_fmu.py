"""FMU export: valid for FMPy, and driven through FMPy it equals the Python reference sample by sample."""
from __future__ import annotations

import io
import zipfile
from contextlib import redirect_stdout

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from mmdesign.cli import main
from mmdesign.fmu import VR, FmuController, build_fmu, fmu_sources, verify_fmu
from mmdesign.reference import simulate, simulate_with

from .conftest import SPECS, require_tool


@pytest.fixture(scope="module", params=["2", "3"])
def numerical_fmu(request, designs, tmp_path_factory):
    require_tool("gcc")
    d = designs["numerical"]
    path = tmp_path_factory.mktemp(f"fmi{request.param}") / "numerical.fmu"
    return request.param, d, build_fmu(d, path, fmi=request.param)


def test_the_fmu_holds_its_description_its_sources_and_a_linux64_binary_and_passes_fmpy_validation(numerical_fmu):
    fmi, d, path = numerical_fmu
    platform = {"2": "linux64", "3": "x86_64-linux"}[fmi]
    names = set(zipfile.ZipFile(path).namelist())
    assert {"modelDescription.xml", "sources/numerical.c", "sources/numerical.h", f"sources/numerical_fmi{fmi}.c",
            f"binaries/{platform}/numerical.so"} <= names
    assert not any(n.endswith(("fmi2Functions.h", "fmi3Functions.h")) for n in names)  # headers from FMPy, not copies
    assert validate_fmu(str(path)) == []
    out = io.StringIO()
    with redirect_stdout(out):
        fmpy.dump(str(path))
    text = out.getvalue()
    assert f"FMI Version        {fmi}.0" in text and "Co-Simulation" in text and "Step Size          1.0" in text
    for var in ("y_meas", "y_ref", "u", "f_hat", "active", "detected", "status"):
        assert var in text
    md = fmpy.read_model_description(str(path))
    byname = {v.name: v for v in md.modelVariables}
    assert byname["compensation"].causality == "parameter" and byname["y_meas"].causality == "input"
    assert md.defaultExperiment.stepSize == str(d.mm.T) or float(md.defaultExperiment.stepSize) == d.mm.T
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False


def test_the_binary_exports_the_fmi_functions_only(numerical_fmu, tmp_path):
    import subprocess

    require_tool("nm")
    fmi, _, path = numerical_fmu
    platform = {"2": "linux64", "3": "x86_64-linux"}[fmi]
    so = tmp_path / "numerical.so"
    so.write_bytes(zipfile.ZipFile(path).read(f"binaries/{platform}/numerical.so"))
    res = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True)
    names = {line.split()[-1] for line in res.stdout.splitlines() if line.strip()}
    assert names and all(n.startswith(f"fmi{fmi}") for n in names), sorted(n for n in names if not n.startswith("fmi"))
    assert {f"fmi{fmi}DoStep", f"fmi{fmi}GetVersion", f"fmi{fmi}FreeInstance"} <= names
    assert len(names) == {"2": 34, "3": 75}[fmi]  # every function of the FMI API, as FMPy loads them all


def test_through_fmpy_the_fmu_equals_the_reference_on_the_multimodel(numerical_fmu):
    """Every scenario, with and without compensation: u, f-hat and y to 1e-9 of their range,
    active, detected and status identical at every sample."""
    fmi, d, path = numerical_fmu
    report = verify_fmu(path, d)
    assert report.ok, report.text()
    assert len(report.runs) == 2 * len(d.spec.scenarios)
    worst = max(s.relative for r in report.runs for s in r.signals)
    print(f"\nFMI {fmi}.0 FMU vs reference, numerical: worst relative deviation {worst:.3g}")
    assert worst <= 1e-9 and all(r.active_mismatches == 0 for r in report.runs) and report.flag_mismatches == 0


def test_verification_catches_an_fmu_of_another_design(designs, tmp_path):
    """Can fail: the FMU of a controller with another input weight R, checked against this design."""
    import yaml

    import mmdesign

    doc = yaml.safe_load((SPECS / "numerical.yaml").read_text())
    doc["controller"]["R"], doc["observer"]["decay_rate"] = 2.0, 0.1
    other = build_fmu(mmdesign.design(doc), tmp_path / "numerical.fmu")
    report = verify_fmu(other, designs["numerical"])
    assert not report.ok and "FMU VERIFICATION FAILED" in report.text()
    assert all(not r.ok for r in report.runs)


def test_two_instances_of_one_fmu_in_one_process_do_not_interfere(numerical_fmu, tmp_path):
    """Two instances of the same loaded binary, and a second extraction loaded beside them, run
    interleaved sample by sample with different modes and inputs; each equals its own reference."""
    fmi, d, path = numerical_fmu
    unzip = fmpy.extract(str(path), unzipdir=str(tmp_path / "one"))
    a = FmuController(path, d, unzipdir=unzip, instance="a")  # the same .so twice: dlopen shares it
    b = FmuController(path, d, unzipdir=unzip, instance="b")
    c = FmuController(path, d, instance="c")  # a second copy of the FMU, loaded again
    try:
        runs = {"a": ("step_fault", True), "b": ("noisy_mismatch", False), "c": ("ramp_fault", True)}
        ctrls = {"a": a, "b": b, "c": c}
        plants, refs, rows = {}, {}, {k: [] for k in runs}
        for key, (name, mode) in runs.items():
            sc = d.spec.scenario(name)
            refs[key] = simulate(d, sc, ftc=mode)
            ctrls[key].reset(mode)
            plants[key] = sc
        for k in range(d.spec.scenarios[0].steps):
            for key in ("a", "b", "c"):  # interleaved: each instance steps once per sample
                ref = refs[key]
                out = ctrls[key].step(float(ref.y_meas[k]), float(ref.y_ref[k]))
                rows[key].append((out[0], out[1], out[2]))
        for key, ref in refs.items():
            u, f_hat, active = (np.array(col) for col in zip(*rows[key]))
            assert np.max(np.abs(u - ref.u)) <= 1e-12, key
            assert np.max(np.abs(f_hat - ref.f_hat)) <= 1e-12, key
            assert np.array_equal(active, ref.active), key
    finally:
        for x in (a, b, c):
            x.close()


def test_the_communication_step_must_be_the_sampling_time(numerical_fmu):
    fmi, d, path = numerical_fmu
    ctrl = FmuController(path, d)
    try:
        ctrl.reset(True)
        with pytest.raises(Exception, match="DoStep"):
            ctrl.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2.0 * d.mm.T)
        with pytest.raises(Exception, match="Set"):
            ctrl._set_int(VR["compensation"], 2)  # fixed after initialization
    finally:
        ctrl.close()


@pytest.mark.slow
def test_against_the_nonlinear_reactor_plant_the_fmu_equals_the_reference(gated_reactor, tmp_path):
    """The identified reactor with gated compensation, against its first-principles plant (a plant
    the multimodel only approximates): off, always and gated, to 1e-9, active identical."""
    d, plant = gated_reactor
    path = build_fmu(d, tmp_path / "reactor_identified.fmu")
    import dataclasses

    one = dataclasses.replace(d, spec=dataclasses.replace(d.spec, scenarios=d.spec.scenarios[:1]))
    report = verify_fmu(path, one, plant=plant)
    assert report.ok, report.text()
    assert {r.ftc for r in report.runs} == {True, False, "gated"}
    worst = max(s.relative for r in report.runs for s in r.signals)
    print(f"\nFMI 2.0 FMU vs reference, identified reactor on its nonlinear plant: worst relative {worst:.3g}")


@pytest.mark.slow
def test_mmdesign_fmu_writes_a_verified_fmu_and_refuses_bad_arguments(tmp_path, capsys):
    out = tmp_path / "num.fmu"
    assert main(["fmu", str(SPECS / "numerical.yaml"), "--out", str(out), "--fmi", "3", "--precision", "float"]) == 0
    printed = capsys.readouterr().out
    assert "FMI 3.0 co-simulation, float" in printed and "fmpy.validation: no problem" in printed
    assert "verified" in printed and zipfile.ZipFile(out).testzip() is None
    before = out.read_bytes()
    assert main(["fmu", str(SPECS / "numerical.yaml"), "--out", str(tmp_path / "num.zip")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected NAME.fmu" in err
    with pytest.raises(SystemExit) as exc:
        main(["fmu", str(SPECS / "numerical.yaml"), "--fmi", "4"])
    assert exc.value.code == 2
    assert out.read_bytes() == before


def test_the_committed_text_of_the_fmu_is_its_render(designs):
    """generated/<name>/ holds the FMU's modelDescription.xml and FMI wrapper (the golden test of
    test_codegen checks every spec); they are the archive's members, byte for byte."""
    from .conftest import ROOT

    d = designs["numerical"]
    files = fmu_sources(d)
    assert (ROOT / "generated" / "numerical" / "modelDescription.xml").read_text() == files["modelDescription.xml"]
    assert (ROOT / "generated" / "numerical" / "numerical_fmi2.c").read_text() == files["sources/numerical_fmi2.c"]
    assert files["sources/numerical.c"] == (ROOT / "generated" / "numerical" / "numerical.c").read_text()
