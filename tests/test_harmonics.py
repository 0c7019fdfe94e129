"""observer.harmonics: oscillator states in x-bar, so that a sinusoidal disturbance of a declared period is
estimated by the PI multiobservers instead of being taken for a sensor fault (docs/method.md, "Harmonic
disturbances"). specs/numerical_harmonic.yaml is the paper's numerical example with a period-50 input
harmonic whose open-loop effect on y is about 0.03, 10% of the 0.30 reference.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmdesign.errors import DesignError
from mmdesign.spec import FaultSignal, parse_spec

from .conftest import ROOT, run_cli
from .test_observers import _problem, assert_c_verifies, assert_runs_processor_in_the_loop
from .test_spec import mutate

OBSERVER = "observer:\n  decay_rate: 0.1\n"


@pytest.mark.parametrize("observer, message", [
    ("{decay_rate: 0.1, kind: pimo, harmonics: [50, 1.5]}", "observer.harmonics[1]: is 1.5, expected a period of at least 2"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: [0]}", "observer.harmonics[0]: is 0, expected a period of at least 2"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: 50}", "observer.harmonics: is the number 50, expected a list of 1 to 8"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: []}", "observer.harmonics: is a list of 0 entries, expected a list of 1 to 8"),
    ("{decay_rate: 0.1, kind: filtered, harmonics: [50, fifty]}", "observer.harmonics[1]: is a string ('fifty')"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: [50, 50.0]}", "observer.harmonics[1]: repeats the period 50"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: [2, 3, 4, 5, 6, 7, 8, 9, 10]}", "is a list of 9 entries, expected a list of 1 to 8"),
    ("{decay_rate: 0.1, kind: pimo, harmonics: [50], disturbance_input: [[1.0], [1.0, 0.5]]}",
     "observer.disturbance_input: is not used by observer kind 'pimo'"),
    ("{decay_rate: 0.1, harmonics: [50]}", "observer.harmonics: is not used by observer kind 'uimo' (the default)"),
])
def test_bad_harmonics_are_one_located_line(observer, message):
    line = _problem(mutate(OBSERVER, f"observer: {observer}\n"))
    assert line.startswith("s.yaml:16:") and message in line, line


def test_a_period_below_2_exits_2_with_one_line(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(mutate(OBSERVER, "observer: {decay_rate: 0.1, kind: pimo, harmonics: [1.9]}\n"))
    r = run_cli("check", path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and f"{path}:16:" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_the_oscillators_sit_after_the_fault_in_x_bar():
    from mmdesign.model import build_multimodel

    spec = parse_spec(mutate(OBSERVER, "observer: {decay_rate: 0.1, kind: pimo, harmonics: [50, 2, 7.5]}\n"), "s.yaml")
    mm = build_multimodel(spec)
    n = mm.n
    assert (mm.nh, mm.N1) == (5, n + 6) and mm.Abar.shape == (n + 6, n + 6)
    assert np.array_equal(mm.Abar[:n + 1, :n + 1], np.block([[mm.Acf, np.zeros((n, 1))], [np.zeros((1, n)), 1.0]]))
    assert mm.Abar[n + 3, n + 3] == -1.0  # period 2: one state of mode -1
    for period, blk in zip((50.0, 2.0, 7.5), mm.harmonic_blocks):
        R = mm.Abar[blk, blk]
        modes = np.linalg.eigvals(R)
        assert np.allclose(np.abs(modes), 1.0) and np.allclose(np.max(np.angle(modes)), 2 * np.pi / period)
        assert np.array_equal(mm.Abar[:n, blk.start], mm.Bcf)  # d(k) enters along B_i without disturbance_input
    assert all(c[n] == mm.F and not np.any(c[n + 1:]) for c in mm.Cbar) and mm.Tbar[n] == mm.T
    along = parse_spec(mutate(OBSERVER, "observer: {decay_rate: 0.1, kind: filtered, harmonics: [50],\n"
                                        "           disturbance_input: [[2.0], [0.0, 3.0]]}\n"), "s.yaml")
    mh = build_multimodel(along)
    assert np.array_equal(mh.Abar[:n, n + 1], [2.0, 0.0, 3.0]) and not np.any(mh.Abar[:n, n + 2])


def test_a_harmonic_the_sensor_cannot_see_is_refused_with_what_to_change(tmp_path):
    """disturbance_input with no entry into partial model 0: where model 0 is active the oscillator cannot be
    observed, so no gain makes its error decay. The design says so before any LMI (exit 3)."""
    text = mutate(OBSERVER, "observer: {decay_rate: 0.1, kind: filtered, harmonics: [20],\n"
                            "           disturbance_input: [[0.0], [1.0, 0.5]]}\n")
    from mmdesign.design import synthesize

    with pytest.raises(DesignError, match="cannot be told from the sensor fault where partial model 0 is active"):
        synthesize(parse_spec(text, "s.yaml"))
    path = tmp_path / "s.yaml"
    path.write_text(text)
    r = run_cli("design", path, "--out", tmp_path / "out")
    assert r.returncode == 3 and "observer.disturbance_input" in r.stderr and "remove the period 20" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out" / "design.json").exists()


# ----------------------------------------------------------------- the acceptance, measured


@pytest.fixture(scope="module")
def harmonic_of():
    """``harmonic_of(kind)``: the design of specs/numerical_harmonic.yaml (kind pimo) or of the same spec with
    another observer kind, detector calibrated."""
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    spec = load_spec(ROOT / "specs" / "numerical_harmonic.yaml")
    cache: dict = {}

    def get(kind: str):
        if kind not in cache:
            cache[kind] = design(dataclasses.replace(spec, observer=dataclasses.replace(spec.observer, kind=kind)))
        return cache[kind]

    return get


@pytest.fixture(scope="module")
def harmonic(harmonic_of):
    return harmonic_of("pimo")


def _without_harmonics(spec, disturbance: bool = True):
    obs = dataclasses.replace(spec.observer, harmonics=())
    scenarios = spec.scenarios if disturbance else tuple(dataclasses.replace(s, disturbance=None) for s in spec.scenarios)
    return dataclasses.replace(spec, observer=obs, scenarios=scenarios)


def _amplitude(x: np.ndarray, period: float) -> float:
    """The amplitude of the component of x at the period (a window of whole periods)."""
    k = np.arange(len(x))
    return float(2 * np.hypot(np.mean(x * np.sin(2 * np.pi * k / period)), np.mean(x * np.cos(2 * np.pi * k / period))))


@pytest.mark.slow
@pytest.mark.parametrize("kind, alpha_min", [("pimo", 0.14), ("filtered", 0.1)])
def test_the_harmonic_is_certified_in_numpy(harmonic_of, kind, alpha_min):
    """Every block in numpy on the N1 = n + 3 matrices; the filtered one's H2 blocks too. Measured alpha: 0.1473
    (pimo, of the bound 0.148 = (1 - rho^2) / 2) and 0.1014 (filtered)."""
    from mmdesign.design.certificate import vertex_matrices
    from mmdesign.design.pimo import h2_blocks

    d = harmonic_of(kind)
    g, X = d.observer, d.observer.X
    assert d.mm.N1 == d.mm.n + 3 and g.synthesis == kind and not np.any(g.Ebar)
    assert np.linalg.eigvalsh(X)[0] > 0
    for row in vertex_matrices(d.mm, g):
        for N in row:
            D = (1 - 2 * g.alpha) * X - N.T @ X @ N
            assert np.linalg.eigvalsh(0.5 * (D + D.T))[0] > 0
            assert np.max(np.abs(np.linalg.eigvals(N))) < np.sqrt(1 - 2 * g.alpha)
    if kind == "filtered":
        assert all(np.linalg.eigvalsh(B)[0] > 0 for B in h2_blocks(d.mm, g))
        assert d.certificate.noise_gain == pytest.approx(float(np.sqrt(g.Kbar @ g.X @ g.Kbar)), rel=1e-12)
    assert g.alpha > alpha_min


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pimo", "filtered"])
def test_f_hat_recovers_the_step_through_the_harmonic_and_the_detector_does_not_flag_it(harmonic_of, kind):
    """Issue 18's acceptance: period 50, a 0.1 sensor step at k = 600. With harmonics: [50], f-hat is within 5%
    of the step from 50 samples after it on; the gated detector, calibrated on this observer, reports the step
    at once and no fault in fault-free runs with the harmonic (another amplitude and phase than the
    calibration's, and another noise seed). Without the oscillator the same observer takes the harmonic for a
    fault: f-hat carries it at 0.03 (30% of the step), and its detector, calibrated without the harmonic,
    flags it as soon as it is armed."""
    from mmdesign.pipeline import design
    from mmdesign.reference import simulate

    d = harmonic_of(kind)
    sc, noisy = d.spec.scenarios
    tr = simulate(d, sc, "gated")
    err = np.abs(tr.f_hat - tr.f)[650:]
    assert np.max(err) <= 0.05 * 0.1, np.max(err)  # measured 5.6e-7 (pimo) and 1.4e-6 (filtered)
    assert not tr.detected[:600].any() and tr.detected[601:603].all()
    free = dataclasses.replace(sc, fault=None, disturbance=FaultSignal("sine", 17, 0.1, period=50.0))
    assert not simulate(d, free, "gated").detected.any()
    assert not simulate(d, dataclasses.replace(noisy, fault=None, seed=7), "gated").detected.any()

    plain = design(_without_harmonics(d.spec, disturbance=False))
    tp = simulate(plain, sc, "gated")
    assert _amplitude((tp.f_hat - tp.f)[300:600], 50.0) > 0.02  # measured 0.029 (pimo)
    assert simulate(plain, free, "gated").detected.any()
    # calibrated without the harmonic in its runs (nu 0.0287 against 0.0289 with it for pimo, 0.00496 against
    # 0.00526 for filtered), the detector of the observer with the oscillator does not flag it either
    blind = design(dataclasses.replace(d.spec, scenarios=_without_harmonics(d.spec, disturbance=False).scenarios))
    assert not simulate(blind, free, "gated").detected.any()
    assert simulate(blind, sc, "gated").detected[601:603].all()


@pytest.mark.slow
def test_the_harmonic_is_estimated_on_a_perturbed_plant():
    """The plant is not the model: A_i 3% larger and B_i 5% smaller. The model error biases f-hat by about
    0.01 with or without the oscillator; the harmonic's share of f-hat - f stays below 1e-3 with it (measured
    4e-6), against 0.028 without."""
    from mmdesign.design import synthesize
    from mmdesign.reference import MultimodelPlant, simulate
    from mmdesign.spec import load_spec

    spec = dataclasses.replace(load_spec(ROOT / "specs" / "numerical_harmonic.yaml"), compensation="always")
    perturbed = dataclasses.replace(spec, partial_models=tuple(
        dataclasses.replace(m, A=1.03 * m.A, B=0.95 * m.B) for m in spec.partial_models))
    plant = MultimodelPlant(synthesize(perturbed))
    sc = spec.scenarios[0]
    amp = {}
    for label, s in (("with", spec), ("without", _without_harmonics(spec))):
        tr = simulate(synthesize(s), sc, "always", plant=plant)
        amp[label] = _amplitude((tr.f_hat - tr.f)[650:900], 50.0)
    assert amp["with"] < 1e-3 and amp["without"] > 0.02, amp


@pytest.mark.slow
def test_the_harmonic_is_estimated_on_a_plant_it_was_not_tuned_for():
    """specs/tank.yaml (identified, three models of order 2, T = 60 s), with a PIMO and harmonics: [50] and a
    0.1 L/s input harmonic of period 50 added to its step-fault scenario: f-hat is within 5% of the step 100
    samples after it (measured 4.5e-3; 5.8e-3 after 50 samples, the tank's observer is slower), and the
    harmonic's share of f-hat - f is below a tenth of the one without the oscillator (measured 3.6e-4 and 0.040)."""
    from mmdesign.design import synthesize
    from mmdesign.reference import simulate
    from mmdesign.spec import load_spec

    tank = load_spec(ROOT / "specs" / "tank.yaml")
    spec = dataclasses.replace(tank, observer=dataclasses.replace(tank.observer, kind="pimo", harmonics=(50.0,)))
    sc = dataclasses.replace(tank.scenarios[0], disturbance=FaultSignal("sine", 0, 0.1, period=50.0))
    k0, k1 = sc.fault.start, sc.reference[1][0]
    tr = simulate(synthesize(spec), sc, "always")
    e = tr.f_hat - tr.f
    assert np.max(np.abs(e[k0 + 100:k1])) <= 0.05 * sc.fault.magnitude
    tp = simulate(synthesize(_without_harmonics(spec)), sc, "always")
    assert _amplitude(e[k0 + 50:k1], 50.0) < 0.1 * _amplitude((tp.f_hat - tp.f)[k0 + 50:k1], 50.0)


@pytest.mark.slow
def test_the_harmonic_design_verifies_c_against_python(harmonic_of):
    assert_c_verifies(harmonic_of)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_harmonic_design_runs_processor_in_the_loop(harmonic_of, precision, tmp_path):
    assert_runs_processor_in_the_loop(harmonic_of, precision, tmp_path)


@pytest.mark.slow
def test_the_api_designs_saves_and_runs_the_harmonic_spec_in_python_and_c(tmp_path):
    """The public API on specs/numerical_harmonic.yaml: design.json round-trips the N1 = n + 3 gains (and
    is certified again on load), and the compiled C run equals the reference's."""
    import mmdesign
    from mmdesign.design.artifact import design_json

    path = ROOT / "specs" / "numerical_harmonic.yaml"
    d = mmdesign.design(mmdesign.load_spec(path))
    back = mmdesign.load_design(d.save(tmp_path / "design.json"), path)
    assert design_json(back) == design_json(d) and back.observer.Kbar.shape == (d.mm.n + 3,)
    py, c = mmdesign.simulate(back, "harmonic_noisy"), mmdesign.simulate(back, "harmonic_noisy", backend="c")
    assert py.xhat.shape == (py.steps, d.mm.n + 3) and np.max(np.abs(c.u - py.u)) < 1e-12
    assert np.max(np.abs(c.xhat - py.xhat)) < 1e-12 and np.array_equal(c.detected, py.detected)


@pytest.mark.slow
def test_a_monte_carlo_campaign_runs_on_the_harmonic_spec(tmp_path):
    r = run_cli("campaign", ROOT / "specs" / "numerical_harmonic.yaml", "--runs", "8", "--workers", "1",
                "--out", tmp_path / "mc")
    assert r.returncode == 0, r.stderr
    import csv

    with open(tmp_path / "mc" / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    gated = [row for row in rows if row["mode"] == "gated"]
    assert len(rows) == 8 * 2 * 3 and len(gated) == 16  # 8 runs x 2 scenarios x off/always/gated
    # every run: the step detected within 2 samples, no false alarm from the harmonic
    assert all(row["detected"] == "1" and float(row["detection_delay"]) <= 2 and row["false_alarm"] == "0"
               for row in gated), gated
