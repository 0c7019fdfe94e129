"""MIMO specs (issue 19): m inputs, p outputs, q sensor faults, through spec -> model -> design -> reference.

The fast tests use a small two-model spec (m = p = q = 2); the three-tank benchmark
(specs/three_tank.yaml: m = 2, p = 3, q = 3) designs in about 15 s and is marked slow.
Every SISO spec keeps its types and its generated C (tests/test_codegen.py, the golden test).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mmdesign.cli import main
from mmdesign.design import synthesize
from mmdesign.design.certificate import vertex_matrices
from mmdesign.design.mimo import MimoDesign, ebar_general
from mmdesign.errors import DesignError, SpecError
from mmdesign.model_mimo import activations_mimo
from mmdesign.reference_mimo import simulate_mimo
from mmdesign.spec import load_spec, parse_spec

SPECS = Path(__file__).resolve().parent.parent / "specs"

# Line numbers: 4-6 model 0, 7-9 model 1, 10 activation, 11 fault, 13-18 controller, 20-24 the scenario.
DUO = """\
name: duo
sampling_time: 1.0
partial_models:
  - A: [[0.5, 0.1], [0.0, 0.6]]
    B: [[1.0, 0.2], [0.1, 0.8]]
    C: [[1.0, 0.0], [0.0, 1.0]]
  - A: [[0.7, 0.0], [0.1, 0.4]]
    B: [[0.5, 0.4], [0.0, 0.6]]
    C: [[1.0, 0.0], [0.5, 1.0]]
activation: {variable: u, centers: [[0, 0], [0.3, 0.3]], sigma: [0.15, 0.2]}
fault: {F: [[1, 0], [0, 1]]}
observer: {decay_rate: 0.1}
controller:
  Q: {state: 1.0, integral: 0.1}
  R: [1.0, 2.0]
  u_min: -5
  u_max: [5, 4]
  u_initial: 0
supervisor: {hysteresis: 0.1}
scenarios:
  - name: run
    steps: 300
    reference: [[0, [0.5, 0.2]], [60, [0.8, 0.6], 10]]
    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}
"""


def duo(old: str = "", new: str = ""):
    assert old in DUO
    return parse_spec(DUO.replace(old, new, 1), "duo.yaml")


def problem(old: str, new: str) -> str:
    with pytest.raises(SpecError) as exc:
        duo(old, new)
    lines = str(exc.value).splitlines()
    assert len(lines) == 1, lines  # one located line
    return lines[0]


@pytest.fixture(scope="module")
def duo_design() -> MimoDesign:
    return synthesize(duo())


# --------------------------------------------------------------------------- spec

def test_a_mimo_spec_reads_with_its_sizes_and_matrix_forms():
    s = duo()
    assert (s.inputs, s.outputs, s.faults, s.tracked, s.is_siso) == (2, 2, 2, (0, 1), False)
    assert s.partial_models[0].B.shape == (2, 2) and s.partial_models[1].C.shape == (2, 2)
    assert s.activation.center_matrix.tolist() == [[0, 0], [0.3, 0.3]] and s.activation.sigma == (0.15, 0.2)
    np.testing.assert_array_equal(s.controller.R, np.diag([1.0, 2.0]))
    np.testing.assert_array_equal(s.controller.u_min, [-5, -5])
    np.testing.assert_array_equal(s.controller.u_max, [5, 4])
    assert s.controller.Q[0].shape == (4, 4) and np.diag(s.controller.Q[1]).tolist() == [1.0, 1.0, 0.1, 0.1]
    sc = s.scenarios[0]
    assert sc.reference_signal().shape == (300, 2) and sc.reference_signal()[69].tolist() == [0.8, 0.6]
    assert sc.reference_signal()[64, 0] == pytest.approx(0.5 + 0.3 * 5 / 10)
    assert sc.fault_signal()[120].tolist() == [0.1, -0.05] and sc.fault_signal()[119].tolist() == [0, 0]


def test_every_shipped_siso_spec_keeps_its_scalar_types():
    shipped = [load_spec(p) for p in sorted(SPECS.glob("*.yaml"))]
    siso = [(s, s.source) for s in shipped if s.is_siso]
    # specs/ holds both (issue 19): every spec that is not SISO is one of the MIMO examples, named here
    assert sorted(s.name for s in shipped if not s.is_siso) == ["reactor2_plant", "three_tank", "three_tank_identified",
                                                                 "three_tank_plant"]
    assert len(siso) >= 9
    for s, path in siso:
        assert s.is_siso and isinstance(s.F, float) and isinstance(s.controller.R, float), path
        assert all(m.B.ndim == 1 and m.C.ndim == 1 for m in s.partial_models), path
        assert all(isinstance(c, float) for c in s.activation.centers) and isinstance(s.activation.sigma, float)
        assert all(isinstance(v, float) for sc in s.scenarios for _, v in sc.reference), path


@pytest.mark.parametrize("old, new, where, expected", [
    ("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: [[1, 2], [2, 4]]}", "duo.yaml:11:", "rank condition (31)"),
    ("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: [[1, 0, 0], [0, 1, 0]]}", "duo.yaml:11:", "rank condition (31)"),
    ("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: 1.0}", "duo.yaml:11:", "a 2 x q matrix F"),
    ("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: [[1, 0]]}", "duo.yaml:11:", "2 rows, one per output"),
    ("centers: [[0, 0], [0.3, 0.3]]", "centers: [[0, 0], [1]]", "duo.yaml:10:", "2 coordinates"),
    ("centers: [[0, 0], [0.3, 0.3]]", "centers: [[0, 0], [0, 0]]", "duo.yaml:10:", "distinct centers"),
    ("sigma: [0.15, 0.2]", "sigma: [0.5, 0.6, 1]", "duo.yaml:10:", "2 dispersions"),
    ("sigma: [0.15, 0.2]", "sigma: [0.5, -1]", "duo.yaml:10:", "a dispersion sigma > 0"),
    ("R: [1.0, 2.0]", "R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "duo.yaml:15:", "2 x 2 positive definite"),
    ("R: [1.0, 2.0]", "R: [[1, 2], [2, 1]]", "duo.yaml:15:", "2 x 2 positive definite"),
    ("u_max: [5, 4]", "u_max: [5, 4, 3]", "duo.yaml:17:", "2 input values"),
    ("u_max: [5, 4]", "u_max: [5, -6]", "duo.yaml:17:", "u_min < u_max"),
    ("u_initial: 0", "u_initial: [0, 4.5]", "duo.yaml:18:", "u_initial in [-5, 4]"),
    ("[0, [0.5, 0.2]]", "[0, [0.5, 0.2, 1]]", "duo.yaml:23:", "2 references (one per tracked output)"),
    ("magnitude: [0.1, -0.05]", "magnitude: [0.1]", "duo.yaml:24:", "2 magnitudes (one per sensor fault)"),
    ("    B: [[0.5, 0.4], [0.0, 0.6]]", "    B: [[0.5], [0.0]]", "duo.yaml:8:", "the same number of inputs"),
    ("    C: [[1.0, 0.0], [0.5, 1.0]]", "    C: [[1.0, 0.0]]", "duo.yaml:9:", "the same number of outputs"),
    ("    C: [[1.0, 0.0], [0.5, 1.0]]", "    C: [[1.0, 0.0], [2.0, 0.0]]", "duo.yaml:7:",
     "rank below the 2 tracked output(s)"),
    ("  Q: {state: 1.0, integral: 0.1}", "  Q: {state: 1.0, integral: 0.1}\n  tracked: [1, 0]", "duo.yaml:15:",
     "increasing output indices"),
])
def test_a_wrong_mimo_shape_is_one_located_line(old, new, where, expected):
    line = problem(old, new)
    assert line.startswith(where) and expected in line.split(", expected ", 1)[1] + line, line


def test_a_wrong_b_or_c_in_the_first_model_is_one_line_at_that_model():
    """m and p are what most partial models have, not what model 0 has: a third column typed into model 0's
    B (or a missing row of its C) was 10 problems at every correct m-sized key and none at model 0's B."""
    line = problem("    B: [[1.0, 0.2], [0.1, 0.8]]", "    B: [[1.0, 0.2, 0.0], [0.1, 0.8, 0.0]]")
    assert line.startswith("duo.yaml:5:") and "partial_models[0].B: has 3 input columns where partial model 1 has 2" in line
    line = problem("    C: [[1.0, 0.0], [0.0, 1.0]]", "    C: [[1.0, 0.0]]")
    assert line.startswith("duo.yaml:6:") and "partial_models[0].C: has 1 output row where partial model 1 has 2" in line


def test_check_warns_at_controller_when_there_are_fewer_inputs_than_tracked_outputs(tmp_path, capsys):
    """check said "ok" on a spec that design then refused (m < p_t): it now says so at its line."""
    text = (DUO.replace("    B: [[1.0, 0.2], [0.1, 0.8]]", "    B: [[1.0], [0.1]]")
            .replace("    B: [[0.5, 0.4], [0.0, 0.6]]", "    B: [[0.5], [0.3]]").replace("centers: [[0, 0], [0.3, 0.3]]", "centers: [0, 1]")
            .replace("sigma: [0.15, 0.2]", "sigma: 0.5").replace("R: [1.0, 2.0]", "R: 1.0").replace("u_max: [5, 4]", "u_max: 5"))
    path = tmp_path / "simo.yaml"
    path.write_text(text)
    assert main(["check", str(path)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(err) == 1 and err[0].startswith(f"{path}:14:3: warning: controller.tracked: has 2 tracked output(s)"), err
    assert "expected at most 1 tracked output(s), e.g. controller.tracked: [0]" in err[0]
    path.write_text(text.replace("  Q: {state", "  tracked: [1]\n  Q: {state").replace("[0.5, 0.2]", "0.2")
                    .replace("[0.8, 0.6]", "0.6"))
    assert main(["check", str(path)]) == 0
    assert "controller.tracked" not in capsys.readouterr().err


def test_a_list_of_references_with_one_tracked_output_says_why_a_number_is_expected():
    """[k, [a, b]] with controller.tracked: [1] said only 'expected a finite reference value y_c', which reads
    as a type error to someone who has two outputs; it now names the one tracked output."""
    with pytest.raises(SpecError) as exc:
        duo("  Q: {state", "  tracked: [1]\n  Q: {state")
    lines = str(exc.value).splitlines()
    assert len(lines) == 1 and "one number: the spec has one tracked output, controller.tracked" in lines[0], lines
    assert lines[0].startswith("duo.yaml:24:") and "scenarios[0].reference[0][1]: is a list of 2 entries" in lines[0]


def test_the_three_tank_spec_is_valid_for_the_schema_and_its_old_path_still_works():
    """The MIMO examples live in specs/ beside the SISO ones (issue 19 names specs/three_tank_plant.yaml);
    specs/mimo/ keeps links to them under the paths of before."""
    import json

    import jsonschema

    from mmdesign.yamlpos import load_located

    path = SPECS / "three_tank.yaml"
    schema = json.loads((SPECS.parent / "mmdesign" / "spec.schema.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(load_located(path.read_text()).data)
    s = load_spec(path)
    assert (s.inputs, s.outputs, s.faults, s.tracked) == (2, 3, 3, (0, 1)) and not s.is_siso
    assert path.read_text().startswith("# yaml-language-server: $schema=../mmdesign/spec.schema.json")
    for old in sorted((SPECS / "mimo").glob("*.yaml")):  # the paths of before read the same spec
        assert old.is_symlink() and old.resolve() == (SPECS / old.name).resolve() and load_spec(old).name == old.stem
    assert len(list((SPECS / "mimo").glob("*.yaml"))) == 4


def test_a_number_still_means_one_output_and_one_fault():
    s = parse_spec(DUO.replace("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: [[2.0]]}").replace(
        "    C: [[1.0, 0.0], [0.0, 1.0]]", "    C: [[1.0, 0.0]]").replace("    C: [[1.0, 0.0], [0.5, 1.0]]", "    C: [[1.0, 0.5]]")
        .replace("[0.5, 0.2]", "0.5").replace("[0.8, 0.6]", "0.8").replace("[0.1, -0.05]", "0.1"), "miso.yaml")
    assert (s.inputs, s.outputs, s.faults, s.F) == (2, 1, 1, 2.0) and not s.is_siso


# --------------------------------------------------------------------------- model

def test_activations_in_r_m_are_normalised_gaussians_with_one_dispersion_per_input():
    c, sig = np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([0.5, 0.6])
    nu = np.array([0.3, 0.8])
    w = np.exp(-np.sum(((nu - c) / sig) ** 2, axis=1))
    np.testing.assert_allclose(activations_mimo(nu, c, sig), w / w.sum(), rtol=1e-14)
    assert activations_mimo(np.array([1e6, -1e6]), c, sig).sum() == pytest.approx(1.0)  # no underflow


# --------------------------------------------------------------------------- design

def test_a_mimo_design_is_certified_with_e_bar_solving_30(duo_design):
    d, mm, g = duo_design, duo_design.mm, duo_design.observer
    assert g.Ebar.shape == (mm.n + mm.q, mm.p) and g.Kbar.shape == (mm.n + mm.q, mm.p)
    for C in mm.Cbar:  # (30): T-bar + E-bar C-bar_i T-bar = 0, and (24)
        assert np.abs(mm.Tbar + g.Ebar @ C @ mm.Tbar).max() < 1e-12
        assert np.abs(g.X @ mm.Tbar + g.S @ C @ mm.Tbar).max() < 1e-9 * np.abs(g.X).max()
    rho = max(np.abs(np.linalg.eigvals(N)).max() for row in vertex_matrices(mm, g) for N in row)
    assert rho < np.sqrt(1 - 2 * g.alpha) and d.certificate.max_spectral_radius == pytest.approx(rho)
    for b, A, B in zip(d.bank, mm.Aa, mm.Ba):
        assert b.K.shape == (2, A.shape[0]) and np.abs(np.linalg.eigvals(A - B @ b.K)).max() < 1
        assert np.linalg.matrix_rank(b.k_e) == 2


def test_e_bar_uses_the_free_part_of_32_when_there_are_more_outputs_than_faults():
    s = parse_spec(DUO.replace("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: [[1], [1]]}")
                   .replace("magnitude: [0.1, -0.05]", "magnitude: 0.1"), "duo.yaml")
    d = synthesize(s)
    E0, Pi = ebar_general(d.mm)
    assert np.abs(Pi).max() > 0.1  # p = 2 > q = 1: Pi = I - F F^+ is a projector of rank 1
    assert np.abs(d.observer.Ebar - E0).max() > 1e-6  # the solver used Phi
    for C in d.mm.Cbar:
        assert np.abs(d.mm.Tbar + d.observer.Ebar @ C @ d.mm.Tbar).max() < 1e-12


def test_fewer_inputs_than_tracked_outputs_is_refused_with_what_to_change():
    s = parse_spec(DUO.replace("    B: [[1.0, 0.2], [0.1, 0.8]]", "    B: [[1.0], [0.1]]")
                   .replace("    B: [[0.5, 0.4], [0.0, 0.6]]", "    B: [[0.5], [0.3]]").replace("centers: [[0, 0], [0.3, 0.3]]", "centers: [0, 1]")
                   .replace("sigma: [0.15, 0.2]", "sigma: 0.5").replace("R: [1.0, 2.0]", "R: 1.0")
                   .replace("u_max: [5, 4]", "u_max: 5"), "simo.yaml")
    with pytest.raises(DesignError, match=r"m = 1 input\(s\) for 2 tracked output\(s\).*controller.tracked"):
        synthesize(s)
    one = parse_spec(DUO.replace("    B: [[1.0, 0.2], [0.1, 0.8]]", "    B: [[1.0], [0.1]]")
                     .replace("    B: [[0.5, 0.4], [0.0, 0.6]]", "    B: [[0.5], [0.3]]").replace("centers: [[0, 0], [0.3, 0.3]]",
                                                                               "centers: [0, 1]")
                     .replace("sigma: [0.15, 0.2]", "sigma: 0.5").replace("R: [1.0, 2.0]", "R: 1.0")
                     .replace("u_max: [5, 4]", "u_max: 5")
                     .replace("  Q: {state", "  tracked: [1]\n  Q: {state").replace("[0.5, 0.2]", "0.2")
                     .replace("[0.8, 0.6]", "0.6"), "simo.yaml")
    assert synthesize(one).bank[0].K.shape == (1, 3)  # tracking one of the two outputs designs


def test_an_unstable_partial_model_is_refused_by_the_observability_condition():
    with pytest.raises(DesignError, match="observability condition fails: partial model 1 has a pole of modulus"):
        synthesize(duo("  - A: [[0.7, 0.0], [0.1, 0.4]]", "  - A: [[1.2, 0.0], [0.1, 0.4]]"))


def test_a_single_model_whose_unstable_mode_only_the_faulty_sensors_see_is_refused():
    single = DUO.split("  - A: [[0.7, 0.0]")[0] + DUO[DUO.index("activation:"):]
    single = single.replace("centers: [[0, 0], [0.3, 0.3]]", "centers: [[0, 0]]").replace("[[0.5, 0.1], [0.0, 0.6]]",
                                                                                      "[[1.05, 0.1], [0.0, 0.6]]")
    with pytest.raises(DesignError, match=r"not observable from the fault-free outputs \(the pair \(A, Pi C\)"):
        synthesize(parse_spec(single, "single.yaml"))


@pytest.mark.parametrize("old, new, what", [
    ("observer: {decay_rate: 0.1}", "observer: {decay_rate: 0.1, kind: pimo}", "observer.kind: pimo"),
    ("observer: {decay_rate: 0.1}", "observer: {decay_rate: 0.1, synthesis: structured}", "synthesis: structured"),
    ("sampling_time: 1.0", "sampling_time: 1.0\ncompensation: gated\ndetector: {arming: evidence}", "arming: evidence"),
])
def test_what_the_mimo_design_does_not_do_yet_is_refused(old, new, what):
    from mmdesign.pipeline import design

    with pytest.raises(DesignError, match=f"{what}.*not implemented for MIMO specs yet"):
        design(duo(old, new))


# --------------------------------------------------------------------------- reference closed loop

def test_the_mimo_loop_tracks_every_output_and_estimates_both_faults(duo_design):
    sc = duo_design.spec.scenarios[0]
    on = simulate_mimo(duo_design, sc, "always")
    off = simulate_mimo(duo_design, sc, "off")
    assert np.abs(on.f_hat[125:] - on.f[125:]).max() < 1e-9  # its own multimodel: exact after the step
    assert np.abs(on.y_true[-20:] - on.y_ref[-20:]).max() < 1e-6  # compensated: the true outputs track
    assert np.abs(off.y_meas[-20:] - off.y_ref[-20:]).max() < 1e-6  # nominal: the faulty measurements do
    np.testing.assert_allclose(off.y_true[-1] - off.y_ref[-1], -np.array([0.1, -0.05]), atol=1e-6)
    assert on.active[0] == 0 and on.active[-1] == 1  # the operating point moved to model 1's zone


@pytest.mark.parametrize("supervisor", [
    "{criterion: prediction, zeta: 1.0, beta: 1.0, delta: 0.2}",
    "{criterion: fictitious_reference, zeta: 1.0, beta: 1.0, delta: 0.2, hysteresis: 0.2, dwell: 3}",
    "{criterion: blend}",
    "{criterion: activation, transfer: none}",
])
def test_every_supervisor_rule_runs_with_vector_errors_and_tracks(supervisor):
    """The criteria of (50) on the squared Euclidean norm of the vector errors, the blend and the
    shared integrator: each loop tracks both outputs and estimates both faults."""
    d = synthesize(duo("supervisor: {hysteresis: 0.1}", f"supervisor: {supervisor}"))
    run = simulate_mimo(d, d.spec.scenarios[0], "always")
    assert np.abs(run.y_true[-20:] - run.y_ref[-20:]).max() < 1e-3, supervisor
    assert np.abs(run.f_hat[-1] - run.f[-1]).max() < 1e-9


def test_the_mimo_loop_holds_on_a_perturbed_plant(duo_design):
    """Against the multimodel with every A_i scaled by 0.97 and B_i by 1.1 (a plant it was not designed
    on): without compensation the integrators track both measured outputs; with it they track the
    compensated output y - F f-hat, and the true outputs are off by f-hat, which carries the model
    error (the limit docs/method.md states for one sensor holds for p sensors too)."""
    from mmdesign.model_mimo import build_mimo_multimodel, MimoPlant

    s = duo_design.spec
    perturbed = dataclasses.replace(s, partial_models=tuple(
        dataclasses.replace(m, A=0.97 * m.A, B=1.1 * m.B) for m in s.partial_models))
    plant = MimoPlant(build_mimo_multimodel(perturbed))
    run = simulate_mimo(duo_design, s.scenarios[0], "always", plant=plant)
    regulated = run.y_meas - run.f_hat @ s.Fm.T
    assert np.abs(regulated[-20:] - run.y_ref[-20:]).max() < 1e-4
    model_error = run.f_hat[-1] - run.f[-1]
    assert np.abs(model_error).max() > 0.01  # the perturbation is not small
    np.testing.assert_allclose(run.y_true[-1] - run.y_ref[-1], model_error, atol=1e-4)
    off = simulate_mimo(duo_design, s.scenarios[0], "off", plant=plant)
    assert np.abs(off.y_meas[-20:] - off.y_ref[-20:]).max() < 1e-4


def test_gated_compensation_detects_and_isolates_each_fault_of_the_duo():
    """One detector per fault estimate: a step on sensor 0 sets bit 0 only, on sensor 1 bit 1 only, in
    the sample it appears; the compensated loop then tracks both true outputs."""
    from mmdesign.pipeline import design

    text = DUO.replace("sampling_time: 1.0", "sampling_time: 1.0\ncompensation: gated\ndetector: {settle: 20}")
    text = text.replace("    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}",
                        "    noise_std: 0.002\n    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}")
    d = design(parse_spec(text, "duo.yaml"))
    assert len(d.detector) == 2 and all(det.calibration_runs == 3 for det in d.detector)
    base = d.spec.scenarios[0]
    quiet = simulate_mimo(d, dataclasses.replace(base, fault=None), "gated")
    assert not quiet.detected.any()  # no false alarm
    for j, M in ((0, (0.1, 0.0)), (1, (0.0, -0.05))):
        run = simulate_mimo(d, dataclasses.replace(base, fault=dataclasses.replace(base.fault, magnitude=M)), "gated")
        onset = int(np.flatnonzero(run.detected)[0])
        assert 120 <= onset < 130 and set(run.detected.tolist()) == {0, 1 << j}, (j, set(run.detected.tolist()))
        assert np.abs(run.y_true[-20:] - run.y_ref[-20:]).max() < 0.01


# --------------------------------------------------------------------------- the command line

def test_design_warns_when_a_gated_detector_never_reports_its_scenarios_fault(tmp_path, capsys):
    """A fault below the calibrated drift was silently never detected nor compensated (the design said
    nothing, and the run tracked 2 K off): design now names the fault, the drift and what to change."""
    text = DUO.replace("sampling_time: 1.0", "sampling_time: 1.0\ncompensation: gated\ndetector: {settle: 20}")
    text = text.replace("    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}",
                        "    noise_std: 0.002\n    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}")
    spec = tmp_path / "duo.yaml"
    spec.write_text(text)
    assert main(["design", str(spec), "--out", str(tmp_path / "d")]) == 0
    assert "never reports" not in capsys.readouterr().err  # both faults are detected (the test above)
    spec.write_text(text.replace("magnitude: [0.1, -0.05]", "magnitude: [0.1, -0.0001]"))
    assert main(["design", str(spec), "--out", str(tmp_path / "d"), "--force"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "never reports" in ln]
    assert len(err) == 1 and err[0].startswith("warning: the detector of fault 1 never reports the fault of scenario run "
                                               "(largest |f_1| = 0.0001; CUSUM drift nu = "), err
    assert "raise detector.settle (now 20)" in err[0]


def test_check_design_and_simulate_run_on_a_mimo_spec(tmp_path, capsys):
    spec = tmp_path / "duo.yaml"
    spec.write_text(DUO)
    assert main(["check", str(spec)]) == 0
    assert main(["design", str(spec), "--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert "MIMO: m = 2 inputs, p = 2 outputs (tracked [0, 1]), q = 2 sensor faults" in out
    import json

    rec = json.loads((tmp_path / "d" / "design.json").read_text())
    assert np.array(rec["Ebar"]).shape == (6, 2) and np.array(rec["K"][0]).shape == (2, 4)
    assert main(["simulate", str(spec), "--out", str(tmp_path / "run.csv")]) == 0
    header = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["k", "y_ref_0", "y_ref_1", "y_meas_0"] and "f_hat_1" in header
    # --design reuses it: the gains read back (and certified again) give the same run, digit for digit
    assert main(["simulate", str(spec), "--design", str(tmp_path / "d"), "--out", str(tmp_path / "again.csv")]) == 0
    assert (tmp_path / "again.csv").read_text() == (tmp_path / "run.csv").read_text()


def test_the_python_api_designs_and_simulates_a_mimo_spec(tmp_path):
    import mmdesign

    d = mmdesign.design(duo())
    assert "MIMO: m = 2 inputs" in d.summary() and d.controller(1).K.shape == (2, 4)
    run = mmdesign.simulate(d, "run")
    assert run.f_hat.shape == (300, 2) and np.abs(run.f_hat[-1] - [0.1, -0.05]).max() < 1e-9
    # python-control out, the table and the figure: tests/test_api.py (the three-tank); the C: test_codegen_mimo.py


# --------------------------------------------------------------------------- the three-tank benchmark

@pytest.fixture(scope="module")
def three_tank() -> MimoDesign:
    from mmdesign.pipeline import design

    return design(load_spec(SPECS / "three_tank.yaml"))


class Torricelli:
    """The three-tank plant the spec's models linearise, written in numpy independently of the tool's MIMO
    plant: section (specs/three_tank_plant.yaml, which tests/test_mimo_plant.py checks against it). Levels h1, h2, h3 in cm, pump flows Q1 (tank 1), Q2 (tank 2) in ml/s,
    outflows q = az Sn sgn(dh) sqrt(2 g |dh|) from tank 1 to 3, 3 to 2, and 2 out; RK4 over T = 5 s."""

    A, SN, AZ, G = 154.0, 0.5, (0.5, 0.5, 0.675), 981.0

    def __init__(self, scale: float = 1.0):
        self.scale = scale  # every outflow coefficient times this: a plant the design was not made on

    def f(self, h: np.ndarray, u: np.ndarray) -> np.ndarray:
        q = [self.scale * a * self.SN * np.sign(dh) * np.sqrt(2 * self.G * abs(dh))
             for a, dh in zip(self.AZ, (h[0] - h[2], h[2] - h[1], max(h[1], 0.0)))]
        return np.array([u[0] - q[0], u[1] + q[1] - q[2], q[0] - q[1]]) / self.A

    def equilibrium(self, u) -> np.ndarray:
        from scipy.optimize import fsolve

        return fsolve(lambda h: self.f(h, np.asarray(u, dtype=float)), np.array([30.0, 16.0, 23.0]), xtol=1e-13)

    def initial_state(self, scenario) -> np.ndarray:
        return self.equilibrium([30.0, 30.0])

    def output(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        return x.copy()

    def update(self, x: np.ndarray, u: np.ndarray, steps: int = 8) -> np.ndarray:
        dt = 5.0 / steps
        for _ in range(steps):
            k1 = self.f(x, u)
            k2 = self.f(x + dt / 2 * k1, u)
            k3 = self.f(x + dt / 2 * k2, u)
            k4 = self.f(x + dt * k3, u)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x


def test_the_three_tank_models_are_the_zoh_linearisation_of_the_torricelli_plant():
    from scipy.linalg import expm

    plant = Torricelli()
    for m in load_spec(SPECS / "three_tank.yaml").partial_models:
        u0, x0 = np.asarray(m.operating_point.u), m.operating_point.x
        np.testing.assert_allclose(plant.equilibrium(u0), x0, rtol=1e-8)
        eps = 1e-6
        Ac = np.column_stack([(plant.f(x0 + e, u0) - plant.f(x0 - e, u0)) / (2 * eps) for e in eps * np.eye(3)])
        Bc = np.column_stack([(plant.f(x0, u0 + e) - plant.f(x0, u0 - e)) / (2 * eps) for e in eps * np.eye(2)])
        M = expm(np.block([[Ac, Bc], [np.zeros((2, 5))]]) * 5.0)
        np.testing.assert_allclose(m.A, M[:3, :3], atol=1e-8)
        np.testing.assert_allclose(m.B, M[:3, 3:], atol=1e-8)


@pytest.mark.slow
def test_three_tank_design_is_certified_within_its_decay_bound(three_tank):
    mm, c = three_tank.mm, three_tank.certificate
    assert (mm.m, mm.p, mm.q, mm.Nm, mm.n) == (2, 3, 3, 3, 9)
    rho = max(np.abs(np.linalg.eigvals(m.A)).max() for m in three_tank.spec.partial_models)
    assert c.alpha == 0.008 < (1 - rho ** 2) / 2 and c.max_spectral_radius < c.rate_bound
    assert c.lmi_min_eig_relative > 1e-10 and c.equality_residual < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("sensor", [0, 1, 2])
def test_three_tank_each_sensor_fault_is_estimated_and_compensated(three_tank, sensor):
    """Compensation always. Noise-free, f-hat is within 5% of every fault from 50 samples after the step
    (exactly the fault: the plant is the multimodel); with the spec's 0.05 cm noise the UIMO's f-hat takes
    all of it (docs/method.md, "Observer kinds"), and its mean from there is within 5%."""
    sc = three_tank.spec.scenario(f"fault_h{sensor + 1}")
    start, M = sc.fault.start, np.asarray(sc.fault.magnitude)
    clean = simulate_mimo(three_tank, dataclasses.replace(sc, noise_std=0.0), "always")
    err = np.abs(clean.f_hat[start + 50:] - clean.f[start + 50:]).max(axis=0)
    assert np.all(err < 0.05 * abs(M[sensor]))
    on = simulate_mimo(three_tank, sc, "always")
    mean_err = np.abs(on.f_hat[start + 50:].mean(axis=0) - M)
    assert np.all(mean_err < 0.05 * abs(M[sensor]))
    tracked = list(three_tank.spec.tracked)
    ref = on.y_ref[-1]
    assert np.all(np.abs(on.y_true[-50:, tracked] - ref).max(axis=0) < 0.02 * np.abs(ref))  # within 2%
    off = simulate_mimo(three_tank, sc, "off")
    if sensor in tracked:  # uncompensated, the faulty level's true value settles one fault away
        j = tracked.index(sensor)
        assert off.y_true[-1, sensor] - ref[j] == pytest.approx(-M[sensor], abs=0.05 * abs(M[sensor]))


@pytest.mark.slow
@pytest.mark.parametrize("sensor", [0, 1, 2])
def test_three_tank_each_sensor_fault_is_detected_and_isolated_within_10_samples(three_tank, sensor):
    """Gated (the spec's mode), with 0.05 cm noise on every level: the fault's own bit only, and from it
    the compensation brings both tracked levels back within 2% of their references."""
    sc = three_tank.spec.scenario(f"fault_h{sensor + 1}")
    run = simulate_mimo(three_tank, sc, "gated")
    onset = int(np.flatnonzero(run.detected)[0])
    assert sc.fault.start <= onset < sc.fault.start + 10
    assert set(run.detected.tolist()) == {0, 1 << sensor}  # isolated: no other sensor flagged
    tracked, ref = list(three_tank.spec.tracked), run.y_ref[-1]
    assert np.all(np.abs(run.y_true[-50:, tracked] - ref).max(axis=0) < 0.02 * np.abs(ref))


@pytest.mark.slow
def test_three_tank_tracking_through_three_zones_raises_no_alarm(three_tank):
    run = simulate_mimo(three_tank, three_tank.spec.scenario("tracking"), "gated")
    assert not run.detected.any() and set(run.active.tolist()) == {0, 1, 2}
    assert np.all(np.abs(run.y_true[-1, [0, 1]] - run.y_ref[-1]) < 0.02 * run.y_ref[-1])


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 0.9])
def test_three_tank_tracks_the_torricelli_plant_without_compensation(three_tank, scale):
    """Against the nonlinear plant (and the plant with every outflow 10% smaller), not the multimodel:
    the integrators track the measured levels; f-hat then carries the linearisation error (about
    0.3-0.6 cm on the nominal plant, 7-10 cm on the perturbed one), which is why gated compensation
    calibrated on the multimodel false-alarms there (docs/method.md, "MIMO")."""
    plant = Torricelli(scale)
    for name in ("tracking", "fault_h1"):
        sc = three_tank.spec.scenario(name)
        run = simulate_mimo(three_tank, sc, "off", plant=plant)
        ref = run.y_ref[-1]
        assert np.all(np.abs(run.y_meas[-50:, [0, 1]] - ref).max(axis=0) < 0.02 * ref), (name, scale)
