"""The detector block (mmdesign/detector.py) replayed on synthetic records, and the detection
claims of issue 16 on drawn and perturbed reactor plants that the calibration did not see."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmdesign.detector import DetectorDesign, replay

SIGMA = 0.05


def _det(arming: str, **kw) -> DetectorDesign:
    base = DetectorDesign(0.02, 0.25, 0.15, 20, 30, SIGMA, SIGMA, 0.1, 1e-6, 1, 0, arming=arming,
                          arm_bound=0.05 if arming == "evidence" else 0.0,
                          arm_forgetting=0.1 if arming == "evidence" else 0.0)
    return dataclasses.replace(base, **kw)


def _transient(steps: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r, y, y_ref: a reference step at k = 0 to 35, a measurement settling as 35 (1 - exp(-k/60)),
    a residual settling to -2 with the same time constant, noise SIGMA on both."""
    rng = np.random.default_rng(seed)
    k = np.arange(steps)
    slow = 1.0 - np.exp(-k / 60.0)
    y = 35.0 * slow + rng.normal(0.0, SIGMA, steps)
    r = -2.0 * slow + rng.normal(0.0, SIGMA, steps)
    return r, y, np.full(steps, 35.0)


def test_fixed_arming_arms_settle_samples_after_each_reference_change():
    y_ref = np.array([0.0] * 5 + [1.0] * 30 + [2.0] * 10 + [2.0] * 40)
    rep = replay(_det("fixed"), np.zeros(len(y_ref)), y_ref, y_ref)
    since, expect = 0, []
    for k, yc in enumerate(y_ref):  # the documented rule: since = 0 at a change, else min(since + 1, settle)
        since = 0 if yc != (y_ref[k - 1] if k else 0.0) else min(since + 1, 20)
        expect.append(since >= 20)
    assert rep.armed.tolist() == expect and rep.armed.any()


def test_evidence_arming_waits_until_the_measurement_has_settled():
    r, y, y_ref = _transient()
    armed = replay(_det("evidence"), r, y, y_ref).armed
    first = int(np.argmax(armed))
    assert armed.any() and armed[first:].all()  # latched once armed
    # not before the slope of 35 exp(-k/60)/60 K per sample is within a few noise sigmas of zero
    assert first > 200, first
    assert first < 400, first
    # a fixed count of 20 would arm at k = 20, in the middle of the transient
    assert int(np.argmax(replay(_det("fixed"), r, y, y_ref).armed)) == 20


def test_a_sensor_step_once_settled_is_detected_at_once_and_compensated_from_the_learned_baseline():
    r, y, y_ref = _transient()
    r[450:] += 3.0  # the sensor fault moves the residual and the measurement together
    y[450:] += 3.0
    rep = replay(_det("evidence"), r, y, y_ref)
    assert not rep.detected[:450].any()
    assert rep.detected[450] == 1 and rep.detected[450:].all()
    # the compensation is f-hat minus the baseline learned before the fault: the model error (-2)
    # is not compensated, the fault is
    assert abs(float(np.mean(rep.correction[460:])) - 3.0) < 0.05


def test_a_step_of_the_residual_during_the_transient_is_not_armed_on():
    r, y, y_ref = _transient()
    r[100:] -= 1.0  # model error that moves with the operating point while it still moves
    y[100:] += 0.0
    det = _det("evidence")
    assert not replay(det, r, y, y_ref).detected.any()
    assert replay(_det("fixed"), r, y, y_ref).detected.any()  # a fixed count of 20 would alarm


def _creeping(creep: float, steps: int = 700, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transient of :func:`_transient` with a residual that keeps moving by ``creep`` per sample
    from k = 250 on (a plant whose model error still creeps when the measurement has settled)."""
    r, y, y_ref = _transient(steps, seed)
    k = np.arange(steps)
    r = r + creep * np.clip(k - 250, 0, None)
    return r, y, y_ref


def test_adaptive_threshold_is_set_at_arming_from_the_residuals_creep_and_frozen():
    """nu + kappa |m_r| at the sample detection arms, m_r the residual's smoothed lag: zero gain is the
    fixed threshold, sample for sample; a creeping residual gets a larger drift than a flat one; a
    drift of the residual after arming does not raise it."""
    flat, creep = _transient(700), _creeping(-0.004)
    fixed = _det("evidence")
    adaptive = dataclasses.replace(fixed, threshold="adaptive", creep_gain=1.5)
    zero = dataclasses.replace(adaptive, creep_gain=0.0)
    for rec in (flat, creep):
        a, b = replay(fixed, *rec), replay(zero, *rec)
        assert np.array_equal(a.detected, b.detected) and np.array_equal(a.state[:13], b.state[:13])
        assert not b.nu_added.any()
    added = []
    for rec in (flat, creep):
        rep = replay(adaptive, *rec)
        first = int(np.argmax(rep.armed))
        assert rep.armed.any() and rep.nu_added[first] == pytest.approx(1.5 * abs(rep.creep[first]), rel=1e-12)
        assert np.all(rep.nu_added[first:] == rep.nu_added[first])  # frozen until the next arming
        assert not rep.nu_added[:first].any()
        added.append(rep.nu_added[first])
    assert added[1] > added[0] + 0.02
    # the fixed nu alarms on the creep, the adaptive one does not
    assert replay(fixed, *creep).detected.any() and not replay(adaptive, *creep).detected.any()
    # a drift that starts after arming is found, and the threshold stays what it was at arming
    r, y, y_ref = creep
    rep0 = replay(adaptive, r, y, y_ref)
    k0 = int(np.argmax(rep0.armed)) + 100
    drift = np.clip(np.arange(len(r)) - k0, 0, None) * 0.03
    rep = replay(adaptive, r + drift, y + drift, y_ref)
    assert rep.detected[k0:].any() and not rep.detected[:k0].any()
    assert np.all(rep.nu_added[k0:] == rep0.nu_added[k0])


def _with_test(det: DetectorDesign, window: int = 30, pole: float = 0.95) -> DetectorDesign:
    return dataclasses.replace(det, disturbance_window=window, disturbance_pole=pole,
                               disturbance_margin=25.0 * SIGMA ** 2, disturbance_fit=2.0 * window * SIGMA ** 2)


def test_disturbance_test_withdraws_a_free_response_and_keeps_steps_and_ramps():
    """Over the first W samples of a detection the residual is fitted as a sensor fault's step or ramp
    (alpha + beta n) and as an input disturbance's free response (alpha + beta p^n): a residual that
    settles with the pole p is withdrawn at the W-th sample (released, nothing reported, disarmed until
    the measurement has settled again); a step, a ramp and an intermittent fault stay detected; W = 0 is
    the detector without the test, sample for sample."""
    r0, y0, y_ref = _transient(900)
    k0, det = 450, _det("evidence")
    tested = _with_test(det)
    n = np.clip(np.arange(len(r0)) - k0, 0, None)
    free = -2.0 * (1.0 - 0.95 ** n)  # a heat loss: the residual settles with the plant's pole
    step, ramp = 3.0 * (n > 0) + 3.0 * (np.arange(len(r0)) == k0), 0.03 * n
    on = (np.arange(len(r0)) >= k0) & ((np.arange(len(r0)) - k0) % 60 < 30) & (np.arange(len(r0)) < k0 + 240)
    for fault in (free, step, ramp, 3.0 * on):
        a, b = replay(det, r0 + fault, y0, y_ref), replay(dataclasses.replace(tested, disturbance_window=0),
                                                        r0 + fault, y0, y_ref)
        assert np.array_equal(a.detected, b.detected) and np.array_equal(a.state[:15], b.state[:15])
        assert not b.window_count.any()
    rep = replay(tested, r0 + free, y0, y_ref)
    onset = int(np.argmax(rep.detected))
    assert k0 <= onset < k0 + 10, onset
    assert rep.detected[onset:onset + 29].all() and not rep.detected[onset + 29:].any()  # withdrawn at n = W - 1
    assert rep.correction[onset + 29] == 0.0 and not rep.armed[onset + 30:onset + 40].any()  # and disarmed
    assert rep.armed[-100:].all()  # re-armed once settled, at the new level, without a new alarm
    assert np.array_equal(replay(det, r0 + free, y0, y_ref).detected[onset:], np.ones(len(r0) - onset))  # untested
    for fault in (step, ramp, 3.0 * on):  # sensor faults: the detection is kept, as without the test
        a, b = replay(det, r0 + fault, y0, y_ref), replay(tested, r0 + fault, y0, y_ref)
        assert a.detected[k0:k0 + 60].any() and np.array_equal(a.detected, b.detected), fault[k0 + 5]
        assert np.allclose(a.correction, b.correction, rtol=0, atol=0)


# ---------------------------------------------------------------------------------------------
# Issue 16 on the nonlinear reactor: plants the calibration did not see


def _perturbed(spec, **values):
    from mmdesign.plant import NonlinearPlant
    from mmdesign.uncertainty import with_parameters

    return NonlinearPlant(with_parameters(spec.plant, values), spec.sampling_time)


def _rms(t, a: int, b: int) -> float:
    return float(np.sqrt(np.mean(np.square((t.y_true - t.y_ref)[a:b]))))


@pytest.mark.slow
def test_detection_holds_on_drawn_and_perturbed_reactor_plants(gated_reactor):
    """The issue's perturbed plants (film -10 %, outer area +10 %; -20 % / +20 % with 25 W of
    reaction heat) and 4 plants drawn from plant.uncertainty with seeds the calibration does not
    use: no false alarm and gated as off without a fault; a +3 K step at k = 300 detected within
    10 samples, RMS over the next 4 h at most 0.3 K and below off's."""
    from mmdesign.calibrate import CALIBRATION_SEED
    from mmdesign.campaign import plant_cases
    from mmdesign.plant import NonlinearPlant
    from mmdesign.reference import simulate
    from mmdesign.uncertainty import draw_plant

    d, _ = gated_reactor
    spec = d.spec
    p = dict(spec.plant.parameters)
    plants = [_perturbed(spec, hA_i0=0.9 * p["hA_i0"], A_o=1.1 * p["A_o"]),
              _perturbed(spec, hA_i0=0.8 * p["hA_i0"], A_o=1.2 * p["A_o"], Qr_ref=25.0)]
    for seed in (7, 8, 9, 10):
        assert not CALIBRATION_SEED <= seed < CALIBRATION_SEED + spec.detector.plants
        plants.append(NonlinearPlant(draw_plant(spec.plant, seed)[0], spec.sampling_time))
    cases = {sc.name: dataclasses.replace(sc, seed=3) for sc in plant_cases(spec)}
    base, step = cases["no_fault"], cases["sensor_step"]
    assert step.fault is not None and step.fault.shape == "step" and step.fault.magnitude == 3.0
    k0 = step.fault.start
    for i, plant in enumerate(plants):
        off, gated = (simulate(d, base, ftc=m, plant=plant) for m in ("off", "gated"))
        assert not gated.detected.any(), i
        assert _rms(gated, 0, base.steps) <= _rms(off, 0, base.steps) + 0.05, i
        off, gated = (simulate(d, step, ftc=m, plant=plant) for m in ("off", "gated"))
        onsets = np.nonzero(np.diff(np.concatenate([[0], gated.detected])) == 1)[0]
        assert len(onsets) and onsets[0] >= k0 and onsets[0] - k0 <= 10, (i, onsets[:3])
        assert _rms(gated, k0, k0 + 120) <= 0.3, i
        assert _rms(gated, k0, k0 + 120) < _rms(off, k0, k0 + 120), i


@pytest.mark.slow
def test_heat_loss_is_withdrawn_and_sensor_drifts_kept_on_drawn_and_perturbed_reactor_plants(gated_reactor):
    """The disturbance test (detector.disturbance_window) on the spec's plant, the issue's perturbed plant
    and two drawn ones the calibration did not see: the 30 W heat loss is detected, withdrawn at the end
    of the window and left to the integrator (no detection afterwards; the hold after it within 0.5 K RMS
    of off, against about 3 K when compensated as a sensor fault); a 1 K/h drift and a +3 K step stay
    detected from their onset to the cooling, as without the test."""
    from mmdesign.campaign import plant_cases
    from mmdesign.reference import simulate

    d, plant = gated_reactor
    spec, w = d.spec, d.detector.disturbance_window
    assert w > 0 and d.detector.disturbance_pole == pytest.approx(
        max(float(np.max(np.abs(np.linalg.eigvals(np.asarray(m.A))))) for m in spec.partial_models))
    untested = dataclasses.replace(d, detector=dataclasses.replace(d.detector, disturbance_window=0))
    p = dict(spec.plant.parameters)
    from mmdesign.plant import NonlinearPlant
    from mmdesign.uncertainty import draw_plant

    plants = [plant, _perturbed(spec, hA_i0=0.8 * p["hA_i0"], A_o=1.2 * p["A_o"], Qr_ref=25.0)]
    plants += [NonlinearPlant(draw_plant(spec.plant, seed)[0], spec.sampling_time) for seed in (7, 8)]
    cases = {sc.name: dataclasses.replace(sc, seed=4) for sc in plant_cases(spec)}
    heat = cases["heat_loss"]
    k0 = heat.disturbance.start
    for i, pl in enumerate(plants):
        off, gated, held = (simulate(dd, heat, ftc=m, plant=pl) for dd, m in ((d, "off"), (d, "gated"),
                                                                              (untested, "gated")))
        onsets = np.nonzero(np.diff(np.concatenate([[0], gated.detected])) == 1)[0]
        assert len(onsets) == 1 and k0 <= onsets[0] < k0 + 10, (i, onsets)  # taken for a sensor fault at first
        assert not gated.detected[onsets[0] + w:].any(), i  # then withdrawn: not a sensor fault
        assert held.detected[onsets[0]:600].all(), i  # without the test it is compensated to the end
        assert _rms(gated, k0, 600) <= _rms(off, k0, 600) + 0.5, (i, _rms(gated, k0, 600), _rms(off, k0, 600))
        assert _rms(held, k0, 600) > _rms(off, k0, 600) + 2.0, i
        for name in ("slow_drift", "sensor_step"):
            sc = cases[name]
            a, b = simulate(d, sc, ftc="gated", plant=pl), simulate(untested, sc, ftc="gated", plant=pl)
            assert np.array_equal(a.detected, b.detected) and a.detected[sc.fault.start + 15:600].all(), (i, name)


@pytest.mark.slow
def test_fixed_arming_detector_in_c_matches_the_reference(gated_reactor):
    """The shipped specs arm on evidence; the fixed-count detector (arming: fixed, the default) is
    generated and verified too: C against Python at 1e-9, every scenario and mode."""
    from mmdesign.calibrate import calibrate
    from mmdesign.verify import verify_design

    d, _ = gated_reactor
    spec = dataclasses.replace(d.spec, detector=dataclasses.replace(d.spec.detector, arming="fixed", settle=150,
                                                                      plants=0))
    base = dataclasses.replace(d, spec=spec, detector=None)
    fixed = dataclasses.replace(base, detector=calibrate(base))
    assert fixed.detector.arming == "fixed" and fixed.detector.calibration_plants == 1
    report = verify_design(fixed)
    assert report.ok and {r.ftc for r in report.runs} == {True, False, "gated"}, report.text()


@pytest.mark.slow
def test_evidence_arming_detector_in_c_matches_the_reference_on_a_drawn_plant(gated_reactor):
    """The shipped detector arms on evidence: the generated C against Python at 1e-9 on every
    scenario and mode, on the spec's plant and on a drawn plant, whose arming comes at another
    sample than a fixed count would give (so the settling test, not a counter, is what is compared)."""
    from mmdesign.plant import NonlinearPlant
    from mmdesign.reference import simulate
    from mmdesign.uncertainty import draw_plant
    from mmdesign.verify import verify_design

    from mmdesign.build import compiled_controller
    from mmdesign.campaign import plant_cases
    from mmdesign.reference import simulate_with

    d, plant = gated_reactor
    assert d.detector.arming == "evidence"
    assert d.detector.threshold == "adaptive" and d.detector.creep_gain > 0  # the adaptive threshold runs too
    drawn = NonlinearPlant(draw_plant(d.spec.plant, 3)[0], d.spec.sampling_time)
    c = compiled_controller(d, "double")
    for p in (plant, drawn):
        report = verify_design(d, c, plant=p)
        assert report.ok and {r.ftc for r in report.runs} == {True, False, "gated"}, report.text()
        for sc in d.spec.scenarios:  # and `detected` identical, sample for sample
            py, cc = simulate(d, sc, ftc="gated", plant=p), simulate_with(c, d, sc, ftc="gated", plant=p)
            assert np.array_equal(py.detected, cc.detected), sc.name
        heat = next(sc for sc in plant_cases(d.spec) if sc.name == "heat_loss")  # the disturbance test's path
        py, cc = simulate(d, heat, ftc="gated", plant=p), simulate_with(c, d, heat, ftc="gated", plant=p)
        onset = int(np.argmax(py.detected))
        assert py.detected.any() and not py.detected[onset + d.detector.disturbance_window:].any()  # withdrawn
        assert np.array_equal(py.detected, cc.detected)
        span = float(np.ptp(py.u))
        assert np.max(np.abs(py.u - cc.u)) <= 1e-9 * span and np.max(np.abs(py.f_hat - cc.f_hat)) <= 1e-9 * np.ptp(py.f_hat)
        sc = d.spec.scenarios[0]
        tr = simulate(d, sc, ftc="gated", plant=p)
        rep = replay(d.detector, tr.f_hat, tr.y_meas, tr.y_ref)
        assert rep.armed.any() and int(np.argmax(rep.armed)) != d.detector.settle
        assert rep.nu_added[rep.armed].max() > 0  # the drift was adapted at arming


def test_committed_monte_carlo_study_meets_the_acceptance_of_issue_16():
    """The reactor's Monte Carlo study in docs/campaign.md (`mmdesign campaign --runs 500`, run by `make
    campaign`; its results.csv, one row per run) meets the acceptance of issue 16, so a regression of
    the committed figures cannot pass unseen: gated against off on the same drawn plant and noise."""
    import csv

    from .conftest import ROOT

    with open(ROOT / "docs" / "campaign" / "reactor_identified_mc" / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    by = {(r["scenario"], r["mode"], int(r["run"])): r for r in rows}
    runs = sorted({int(r["run"]) for r in rows})
    assert len(runs) >= 200

    def fig(sc: str, mode: str, name: str) -> np.ndarray:
        return np.array([float(by[(sc, mode, i)][name]) for i in runs])

    # no fault: at most 1 % of the runs with a false alarm; gated within off + 0.05 K in every run
    assert np.mean(fig("no_fault", "gated", "false_alarm") > 0) <= 0.01
    for name in ("rms", "rms_settled"):
        assert np.all(fig("no_fault", "gated", name) <= fig("no_fault", "off", name) + 0.05), name
    # +3 K step during the hold: within 10 samples in 99 %; RMS over the 4 h after it <= 0.3 K in 95 %,
    # below off's in every run
    delay = fig("sensor_step", "gated", "detection_delay")
    assert np.mean(np.nan_to_num(delay, nan=np.inf) <= 10) >= 0.99
    after = fig("sensor_step", "gated", "rms_after")
    assert np.mean(after <= 0.3) >= 0.95 and np.all(after < fig("sensor_step", "off", "rms_after"))
    # 1 K/h drift: detected in every run (its delay quantiles are in the summary), gated no worse than off
    assert np.all(np.isfinite(fig("slow_drift", "gated", "detection_delay")))
    for name in ("rms", "rms_after"):
        assert np.all(fig("slow_drift", "gated", name) <= fig("slow_drift", "off", name)), name
    summary = (ROOT / "docs" / "campaign" / "reactor_identified_mc" / "summary.md").read_text()
    assert "## Gated against off, run by run" in summary and "| slow_drift | " in summary


def test_calibration_runs_on_the_corners_of_the_declared_box_and_the_drawn_plants():
    """The false alarm of the last session came from the corner of large A_o and small Qr_ref, which
    16 random draws missed: the calibration set holds the spec's plant, the 2^p corners, then the
    drawn plants; with detector.plants = 0 the spec's plant alone."""
    from mmdesign.calibrate import calibration_plants
    from mmdesign.spec import load_spec
    from mmdesign.uncertainty import vertices

    from .conftest import SPECS

    spec = load_spec(SPECS / "reactor_identified.yaml")
    corners = vertices(spec.plant)
    bounds = {name: dist.bounds for name, dist in spec.plant.uncertainty}
    assert len(corners) == 2 ** len(bounds) == 8 and len({tuple(c.values()) for c in corners}) == 8
    assert all(c[n] in bounds[n] for c in corners for n in bounds)
    plants = calibration_plants(spec)
    assert len(plants) == 1 + 8 + spec.detector.plants
    for plant, corner in zip(plants[1:9], corners):
        p = dict(plant.spec.parameters)
        assert all(p[n] == v for n, v in corner.items())
    alone = dataclasses.replace(spec, detector=dataclasses.replace(spec.detector, plants=0))
    assert len(calibration_plants(alone)) == 1
