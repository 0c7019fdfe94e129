"""A MIMO plant: section (issue 19): m input names, p output expressions, through the reader, the
simulator, linearize, simulate --plant and the detectors' calibration on the plant; the three-tank
benchmark against its own nonlinear plant (specs/three_tank_plant.yaml).

The fast tests read and refuse sections and linearise (seconds); the three-tank design with its
calibration on 13 plants takes about 20 s and the closed-loop tests are marked slow.
"""
from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest

from mmdesign.cli import main
from mmdesign.plant import MimoNonlinearPlant, NonlinearPlant, parse_plant
from mmdesign.reference_mimo import simulate_mimo
from mmdesign.spec import load_spec

from .conftest import SPECS
from .test_plant import _problems

TANKS = SPECS / "three_tank_plant.yaml"

TWO = textwrap.dedent("""\
    plant:
      parameters:
        tau: 10.0
      input: [u1, u2]
      states:
        x1: 0.0
        x2: 0.0
      derivatives:
        x1: (u1 - x1)/tau
        x2: (u2 + x1 - x2)/tau
      output: [x1, x1 + x2]
    """)


def test_a_mimo_plant_section_reads_its_input_names_and_output_expressions():
    p = parse_plant(TWO)
    assert p.inputs == ("u1", "u2") and p.outputs == ("x1", "x1 + x2") and not p.is_siso
    plant = NonlinearPlant(p, 1.0)
    x, u, _, y = plant.symbols
    assert u.shape == (2, 1) and y.shape == (2, 1)
    # one sample of the held input against the exact solution of x1' = (u1 - x1)/tau from 0
    xn = np.array(plant.update()(np.zeros(2), np.array([1.0, 0.0])).full()).ravel()
    assert xn[0] == pytest.approx(1 - np.exp(-0.1), rel=1e-8)
    X, Y = plant.simulate(np.ones((5, 2)))
    assert X.shape == (6, 2) and Y.shape == (5, 2)
    np.testing.assert_allclose(Y[:, 1], X[:-1, 0] + X[:-1, 1], atol=1e-12)
    m = MimoNonlinearPlant(plant)
    np.testing.assert_allclose(m.update(np.zeros(2), [1.0, 0.0]), xn, atol=0)
    np.testing.assert_allclose(m.output(np.array([1.0, 2.0]), None), [1.0, 3.0], atol=0)
    np.testing.assert_allclose(plant.steady_state([2.0, 1.0]), [2.0, 3.0], atol=1e-9)


def test_a_siso_plant_section_is_read_as_before():
    p = load_spec(SPECS / "reactor_plant.yaml").plant
    assert p.inputs == ("Q",) and p.input == "Q" and p.outputs == ("theta_r",) and p.output == "theta_r"
    x, u, _, y = NonlinearPlant(p, 120.0).symbols
    assert u.shape == (1, 1) and y.shape == (1, 1) and str(u) == "Q"


@pytest.mark.parametrize("edit,where,message", [
    (("input: [u1, u2]", "input: [u1]"), "plant.input", "has 1 names"),
    (("input: [u1, u2]", "input: [u1, 3]"), "plant.input[1]", "is the number 3"),
    (("input: [u1, u2]", "input: [u1, x1]"), "plant.input[1]", "already defined as a state"),
    (("input: [u1, u2]", "input: [u1, exp]"), "plant.input[1]", "reserved"),
    (("input: [u1, u2]", "input: {a: 1}"), "plant.input", "is a mapping"),
    (("output: [x1, x1 + x2]", "output: [x1, x1 + u2]"), "plant.output[1]", "depends on the input"),
    (("output: [x1, x1 + x2]", "output: [x1, y9]"), "plant.output[1]", "unknown name 'y9'"),
    (("output: [x1, x1 + x2]", "output: [x1]"), "plant.output", "has 1 expressions"),
])
def test_a_bad_mimo_plant_shape_is_located(edit, where, message):
    text = TWO.replace(*edit)
    assert text != TWO
    problems = _problems(text)
    assert any(p.path == where and message in p.message for p in problems), problems
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if ln.strip().startswith(where.split(".")[1][:5]))
    assert all(p.line == line for p in problems if p.path == where)


@pytest.mark.parametrize("old,new,expected", [
    ("  input: [Q1, Q2]", "  input: [Q1, Q2, Q3]",
     "plant.input: has 3 input names where the partial models have 2 inputs"),
    ("  output: [h1, h2, h3]", "  output: [h1, h2]",
     "plant.output: has 2 output expressions where the partial models have 3 outputs"),
])
def test_a_plant_whose_sizes_differ_from_the_models_is_one_located_line(tmp_path, capsys, old, new, expected):
    text = TANKS.read_text()
    assert old in text
    bad = tmp_path / "t.yaml"
    bad.write_text(text.replace(old, new))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    line = next(i for i, ln in enumerate(bad.read_text().splitlines(), 1) if ln.startswith(new))
    assert len(err) == 1 and err[0].startswith(f"{bad}:{line}:") and expected in err[0], err


def test_the_three_tank_models_are_mmdesign_linearize_of_its_plant(tmp_path):
    """The partial models are what `mmdesign linearize` writes from the plant: section (the command in
    the spec's header): re-linearising reproduces them, and they are the ZOH of the Jacobians."""
    out = tmp_path / "three_tank_plant.yaml"
    assert main(["linearize", str(TANKS), "--out", str(out)]) == 0
    old, new = load_spec(TANKS), load_spec(out)
    for a, b in zip(old.partial_models, new.partial_models, strict=True):
        for key in ("A", "B", "C"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        np.testing.assert_array_equal(a.operating_point.x, b.operating_point.x)
    plant = NonlinearPlant(old.plant, old.sampling_time)
    for m, c in zip(old.partial_models, old.activation.centers):
        assert np.abs(np.array(plant._rhs(m.operating_point.x, np.array(c)).full())).max() < 1e-12
        np.testing.assert_array_equal(m.operating_point.u, c)
    assert max(np.abs(np.linalg.eigvals(m.A)).max() for m in old.partial_models) < 1


def test_the_plant_section_is_the_torricelli_plant_of_the_three_tank_tests():
    from .test_mimo import Torricelli

    spec = load_spec(TANKS)
    plant, ref = NonlinearPlant(spec.plant, spec.sampling_time), Torricelli()
    rng = np.random.default_rng(3)
    for _ in range(20):
        h, u = rng.uniform(1.0, 60.0, 3), rng.uniform(0.0, 100.0, 2)
        np.testing.assert_allclose(np.array(plant.rhs()(h, u).full()).ravel(), ref.f(h, u), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(spec.plant.x0, ref.equilibrium([30.0, 30.0]), rtol=1e-9)


def test_linearize_refuses_the_offset_free_form_of_a_mimo_plant(capsys):
    assert main(["linearize", str(TANKS), "--max-offset", "1e-6"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--max-offset" in err[0] and "MIMO" in err[0]


def test_a_mimo_plant_given_to_a_siso_spec_is_refused(tmp_path, capsys):
    siso = tmp_path / "reactor5.yaml"  # the reactor sampled at the tanks' T: only the sizes differ
    siso.write_text((SPECS / "reactor.yaml").read_text().replace("sampling_time: 120.0", "sampling_time: 5.0"))
    code = main(["simulate", str(siso), "--plant", str(TANKS), "--out", str(tmp_path / "r.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--plant" in err[0] and "m = 1" in err[0], err
    assert not (tmp_path / "r.csv").exists()


# --------------------------------------------------------------------------- the three-tank on its plant

@pytest.fixture(scope="module")
def tanks():
    from mmdesign.pipeline import design

    return design(load_spec(TANKS))


def _plants(spec):
    """The nominal plant and one drawn from plant.uncertainty outside the calibration's (seed 777)."""
    from mmdesign.uncertainty import draw_plant

    drawn, _ = draw_plant(spec.plant, 777)
    return {"nominal": MimoNonlinearPlant(NonlinearPlant(spec.plant, spec.sampling_time)),
            "perturbed": MimoNonlinearPlant(NonlinearPlant(drawn, spec.sampling_time))}


@pytest.mark.slow
def test_the_three_tank_detectors_are_calibrated_on_the_plant_and_its_uncertainty(tanks):
    # the plant, the 2^3 corners of its box and detector.plants = 4 drawn plants
    assert len(tanks.detector) == 3 and all(det.calibration_plants == 13 for det in tanks.detector)
    assert all(det.calibration_runs == 3 + 12 for det in tanks.detector)


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
@pytest.mark.parametrize("sensor", [0, 1, 2])
def test_three_tank_on_its_plant_each_sensor_fault_is_isolated_estimated_and_compensated(tanks, plant, sensor):
    """Gated, against the nonlinear plant (and one drawn from its uncertainty): the fault's own bit only
    within 10 samples; noise-free, the correction (f-hat_j minus the detector's baseline) is within 5%
    of the fault from 50 samples after the step on, and with the spec's 0.05 cm noise its mean; h1 and
    h2 are within 2% of their references over the last 50 samples."""
    sc = tanks.spec.scenario(f"fault_h{sensor + 1}")
    start, M = sc.fault.start, np.asarray(sc.fault.magnitude)
    p = _plants(tanks.spec)[plant]
    run = simulate_mimo(tanks, sc, "gated", plant=p)
    onset = int(np.flatnonzero(run.detected)[0])
    assert start <= onset < start + 10
    assert set(run.detected.tolist()) == {0, 1 << sensor}
    assert np.all(run.detected[onset:] == 1 << sensor)
    ref = run.y_ref[-1]
    assert np.all(np.abs(run.y_true[-50:, :2] - ref).max(axis=0) < 0.02 * ref)
    clean = simulate_mimo(tanks, dataclasses.replace(sc, noise_std=0.0), "gated", plant=p)
    assert np.abs(clean.correction[start + 50:] - clean.f[start + 50:]).max() < 0.05 * abs(M[sensor])
    assert np.abs(run.correction[start + 50:].mean(axis=0) - M).max() < 0.05 * abs(M[sensor])


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
def test_three_tank_on_its_plant_raises_no_false_alarm_without_a_fault(tanks, plant):
    p = _plants(tanks.spec)[plant]
    for seed in (5, 6):  # noise seeds the calibration did not use
        sc = dataclasses.replace(tanks.spec.scenario("fault_h1"), fault=None, seed=seed)
        run = simulate_mimo(tanks, sc, "gated", plant=p)
        assert not run.detected.any(), (plant, seed)
        assert np.all(np.abs(run.y_true[-50:, :2] - run.y_ref[-1]).max(axis=0) < 0.02 * run.y_ref[-1])


@pytest.mark.slow
def test_simulate_runs_the_three_tank_against_its_plant(tmp_path, capsys, tanks):
    from mmdesign.design.artifact import design_json

    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "design.json").write_text(design_json(tanks))
    out = tmp_path / "run.csv"
    assert main(["simulate", str(TANKS), "--design", str(tmp_path / "d"), "--plant", str(TANKS),
                 "--scenario", "fault_h2", "--out", str(out)]) == 0
    rows = np.genfromtxt(out, delimiter=",", names=True)
    ref = simulate_mimo(tanks, tanks.spec.scenario("fault_h2"), "gated", plant=_plants(tanks.spec)["nominal"])
    np.testing.assert_array_equal(rows["detected"], ref.detected)
    np.testing.assert_allclose(rows["y_true_2"], ref.y_true[:, 2], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- leak isolation (detector.confirm)

def test_the_isolation_gate_keeps_a_steady_lone_residual_and_refuses_a_spreading_one():
    from mmdesign.detector_mimo import ISO_SIZE, isolate

    W, iso = 3, np.zeros((ISO_SIZE, 3))
    on = np.array([1, 0, 0])
    # a step of sensor 0: its deviation stays, the others flat -> compensated while confirmed, bit at onset + W
    bits, kept = [], []
    for D in ([2.0, 0.01, -0.02], [1.95, 0.0, 0.03], [2.02, 0.02, 0.0], [1.9, -0.03, 0.05], [1.98, 0.0, 0.0]):
        iso, b, c = isolate(iso, on, np.array(D), W, 0.2, 0.25)
        bits.append(int(b[0]))
        kept.append(int(c[0]))
    assert bits == [0, 0, 0, 1, 1] and kept == [1, 1, 1, 1, 1]
    # a ramp (a process fault): refused at onset + W, and the refusal holds while the detector reports
    iso = np.zeros((ISO_SIZE, 3))
    for k, D in enumerate(([1.0, 0.0, 0.1], [1.2, 0.0, 0.15], [1.4, 0.05, 0.2], [1.6, 0.05, 0.25], [1.6, 0, 0])):
        iso, b, c = isolate(iso, on, np.array(D), W, 0.2, 0.25)
        assert b[0] == 0 and c[0] == (1 if k < W else 0)
    # a lone steady residual whose neighbour has moved a third as much: not a sensor fault alone
    iso = np.zeros((ISO_SIZE, 3))
    for D in ([1.0, 0.0, 0.35],) * 5:
        iso, b, _ = isolate(iso, on, np.array(D), W, 0.2, 0.25)
    assert b[0] == 0
    # a second detector whose onset comes during a refused event is refused at once, never compensated
    iso = np.zeros((ISO_SIZE, 3))
    for k in range(W + 3):
        both = np.array([1, 1 if k > W else 0, 0])
        iso, b, c = isolate(iso, both, np.array([1.0 + 0.2 * k, 0.5, 0.0]), W, 0.2, 0.25)
        assert not b.any() and (c[1] == 0)
    # two detectors at once: neither is isolated; the detector's end clears the gate
    iso = np.zeros((ISO_SIZE, 3))
    for _ in range(5):
        iso, b, _ = isolate(iso, np.array([1, 1, 0]), np.array([1.0, 1.0, 0.0]), W, 0.2, 0.25)
    assert not b.any()
    iso, b, c = isolate(iso, np.array([0, 0, 0]), np.zeros(3), W, 0.2, 0.25)
    assert not iso.any() and not b.any() and not c.any()


def test_detector_confirm_is_refused_for_a_siso_spec(tmp_path, capsys):
    text = (SPECS / "numerical.yaml").read_text()
    assert "\ndetector:" not in text
    bad = tmp_path / "numerical.yaml"
    bad.write_text(text + "detector: {confirm: 5}\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "detector.confirm: is for specs with several sensor faults" in err[0], err


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
@pytest.mark.parametrize("leak", [-5.0, -2.0, -12.0])  # ml/s: the spec's, and two it was not tuned on
def test_three_tank_a_leak_in_tank_1_flags_no_sensor_and_does_no_worse_than_off(tanks, plant, leak):
    sc = tanks.spec.scenario("leak_t1")
    sc = dataclasses.replace(sc, disturbance=dataclasses.replace(sc.disturbance, magnitude=(leak, 0.0)))
    p = _plants(tanks.spec)[plant]
    run = simulate_mimo(tanks, sc, "gated", plant=p)
    off = simulate_mimo(tanks, sc, "off", plant=p)
    assert not run.detected.any()
    # compensated only while a detection is confirmed (at most detector.confirm samples), then withdrawn
    assert np.count_nonzero(np.abs(run.correction).sum(axis=1)) <= tanks.spec.detector.confirm
    ref = run.y_ref[-1]
    err, err_off = np.abs(run.y_true[-50:, :2] - ref).max(axis=0), np.abs(off.y_true[-50:, :2] - ref).max(axis=0)
    assert np.all(err < 0.02 * ref) and np.all(err <= err_off + 0.01)
    # the detectors did see it: without the gate the leak is compensated as sensor faults
    ungated = dataclasses.replace(tanks, spec=dataclasses.replace(
        tanks.spec, detector=dataclasses.replace(tanks.spec.detector, confirm=0)))
    assert simulate_mimo(ungated, sc, "gated", plant=p).detected.any()


@pytest.mark.slow
@pytest.mark.parametrize("magnitude", [-1.5, 4.0])
@pytest.mark.parametrize("sensor", [0, 1, 2])
def test_three_tank_faults_of_other_sizes_and_signs_are_isolated_too(tanks, sensor, magnitude):
    sc = tanks.spec.scenario(f"fault_h{sensor + 1}")
    mag = [0.0, 0.0, 0.0]
    mag[sensor] = magnitude
    sc = dataclasses.replace(sc, fault=dataclasses.replace(sc.fault, magnitude=tuple(mag)))
    run = simulate_mimo(tanks, sc, "gated", plant=_plants(tanks.spec)["perturbed"])
    onset = int(np.flatnonzero(run.detected)[0])
    assert sc.fault.start <= onset < sc.fault.start + 10 and set(run.detected.tolist()) == {0, 1 << sensor}


@pytest.mark.slow
def test_the_mimo_c_with_the_isolation_gate_equals_the_reference_on_the_plant_and_its_perturbation(tanks):
    """The MIMO C implements detector.confirm (templates/controller_mimo.c.j2, <name>_isolate): against the
    nominal plant and a drawn one, C = Python at 1e-9 with the gate (gated), the isolated bit and no other
    (every mode on the multimodel: mmdesign verify, tests/test_codegen_mimo.py)."""
    from mmdesign.build_mimo import compiled_mimo
    from mmdesign.verify_mimo import c_stepper, closed_loop_mimo, compare_mimo, python_stepper

    lib = compiled_mimo(tanks)
    sc = next(s for s in tanks.spec.scenarios if s.name == "fault_h1")
    for plant in _plants(tanks.spec).values():
        py = closed_loop_mimo(tanks, sc, python_stepper(tanks, "gated"), "gated", plant)
        c = closed_loop_mimo(tanks, sc, c_stepper(lib, "gated"), "gated", plant)
        assert compare_mimo(py, c, tanks, 1e-9).ok
        assert set(c.detected.tolist()) == {0, 1}
