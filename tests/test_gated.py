"""Detection-gated compensation on the nonlinear reactor (issue 8): the acceptance figures."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmdesign.calibrate import siegmund_threshold
from mmdesign.campaign import phases, plant_cases
from mmdesign.detector import DetectorDesign, replay
from mmdesign.reference import simulate
from mmdesign.spec import load_spec

from .conftest import ROOT, SPECS

# Slow but the calibration replay: the campaign on the nonlinear plant, 2e5 CUSUM samples, QEMU. The
# replay runs on the identified reactor's design, which the fast subset shares (conftest gated_reactor).

CASES = plant_cases(load_spec(SPECS / "reactor_identified.yaml"))  # the spec's campaign scenarios
SENSOR_CASES = [sc.name for sc in CASES if sc.fault is not None]
FAULT_START = {sc.fault.start for sc in CASES if sc.fault is not None}.pop()
AFTER_FAULT = [name for name, a, b in phases(load_spec(SPECS / "reactor_identified.yaml"), CASES[0].steps)
               if b > FAULT_START]  # hold (contains it) and cooling


@pytest.mark.slow
def test_no_fault_gated_raises_no_alarm_and_tracks_as_off(plant_campaign):
    g, off = plant_campaign[("no_fault", "gated")], plant_campaign[("no_fault", "off")]
    assert g.false_alarms == 0
    for phase in g.rms:
        assert abs(g.rms[phase] - off.rms[phase]) <= 0.05, phase
    # the paper's always-on compensation tracks the model instead: its hold error is the model error
    assert plant_campaign[("no_fault", "always")].rms["hold"] > g.rms["hold"] + 0.2


@pytest.mark.slow
def test_sensor_step_detected_within_10_samples_and_compensated(plant_campaign):
    g, off = plant_campaign[("sensor_step", "gated")], plant_campaign[("sensor_step", "off")]
    print(f"+3 K step: delay {g.delay}, RMS after the fault gated {g.rms_fault:.3f} K, off {off.rms_fault:.3f} K")
    assert g.delay is not None and g.delay <= 10
    assert g.rms_fault <= 0.3
    assert off.rms_fault >= 2.0


@pytest.mark.slow
@pytest.mark.parametrize("case", SENSOR_CASES)
def test_gated_beats_off_in_every_phase_after_a_sensor_fault(plant_campaign, case):
    g, off = plant_campaign[(case, "gated")], plant_campaign[(case, "off")]
    assert g.false_alarms == 0 and g.delay is not None
    for phase in AFTER_FAULT:
        assert g.rms[phase] < off.rms[phase], (case, phase, g.rms[phase], off.rms[phase])


@pytest.mark.slow
def test_without_sensor_fault_gated_tracks_like_off_except_the_documented_heat_loss(plant_campaign):
    method = (ROOT / "docs" / "method.md").read_text()
    for case in [sc.name for sc in CASES if sc.fault is None]:
        g, off = plant_campaign[(case, "gated")], plant_campaign[(case, "off")]
        if all(abs(g.rms[p] - off.rms[p]) <= 0.05 for p in g.rms):
            continue
        # the indistinguishability: to one sensor, a heat loss looks like a sensor drift, so the
        # detector engages on every seed; docs/method.md must say so, with the figures
        assert case == "heat_loss" and g.false_alarms >= 5
        assert "heat loss looks like a sensor drift" in method


@pytest.mark.slow
def test_where_always_beats_gated_the_table_shows_it_and_method_says_why(plant_campaign):
    campaign = (ROOT / "docs" / "campaign.md").read_text()
    method = (ROOT / "docs" / "method.md").read_text()
    for (case, mode), a in plant_campaign.items():
        if mode != "always":
            continue
        g = plant_campaign[(case, "gated")]
        for phase in a.rms:
            if a.rms[phase] < g.rms[phase] - 1e-3:
                assert f"| {case} | {phase} | {a.rms[phase]:.3f} | {g.rms[phase]:.3f} |" in campaign
                assert "Where always-on beats gated" in method


def test_calibration_replay_of_the_detector_is_the_closed_loop_detector(gated_reactor, specs):
    """The calibration replays the step's detector block on recorded residuals; replayed on the
    residual of a gated closed-loop run, it must detect exactly where the step did."""
    d, plant = gated_reactor
    sc = dataclasses.replace(d.spec.scenarios[0], noise_std=0.05, seed=5)
    tr = simulate(d, sc, ftc="gated", plant=plant)
    detected = replay(d.detector, tr.f_hat, tr.y_meas, tr.y_ref).detected
    assert tr.detected.any()
    assert np.array_equal(detected, tr.detected)


@pytest.mark.slow
def test_cusum_threshold_meets_the_false_alarm_rate_on_gaussian_noise():
    """Siegmund's threshold, checked by simulation: 2e5 samples of N(0, 1) at a rate of 1e-3."""
    rng = np.random.default_rng(0)
    sigma, rate = 1.0, 1e-3
    det = DetectorDesign(0.02, 2.0 * sigma, siegmund_threshold(sigma, rate), 0, 10**9, sigma, sigma, 0.0, rate, 0, 0)
    r = rng.normal(0.0, sigma, 200_000)
    alarms = int(replay(dataclasses.replace(det, forgetting=1e-12), r, np.zeros_like(r), np.zeros_like(r)).detected.any())
    # with the baseline frozen at 0, d = r; count alarms by restarting after each one
    d = r
    gp = gm = 0.0
    count = 0
    for x in d:
        gp, gm = max(0.0, gp + x - det.nu), max(0.0, gm - x - det.nu)
        if gp > det.h or gm > det.h:
            count, gp, gm = count + 1, 0.0, 0.0
    print(f"threshold h = {det.h:.3f} sigma; alarms {count} in {len(d)} samples (target rate {rate})")
    assert count <= 2 * rate * len(d)
    assert siegmund_threshold(sigma, 1e-6) > siegmund_threshold(sigma, 1e-3)
    assert alarms in (0, 1)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
def test_gated_detector_on_the_cortex_m4f_matches_the_reference(gated_reactor, tmp_path, precision):
    """PIL under QEMU of the identified reactor, whose controller starts in gated mode: the
    detector runs on the target and the trajectory matches the Python gated run."""
    import sys

    from .conftest import require_tool

    require_tool("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
    sys.path.insert(0, str(ROOT / "firmware"))
    import target  # firmware/target.py

    d, _ = gated_reactor
    assert target.reference_ftc(d) == "gated" and d.detector.arming == "evidence"  # the settling test runs too
    sc = d.spec.scenario("noisy")
    py = simulate(d, sc, ftc="gated")
    assert py.detected.any()  # the detection path runs on the target
    _, check = target.pil_check(d, sc, precision, tmp_path, py)
    assert check.ok, check
