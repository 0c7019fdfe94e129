"""Smoke version of ``make bench-detection`` (bench/detection.py) at a tiny size, so that the bench cannot rot.

One synthesized design of the shipped identified reactor, two detector variants calibrated on its own
plant only (cheap: one calibration plant), 3 drawn plants on the campaign engine's compiled loop, and
the nominal-plant table on one noise seed. The figures are checked against what they count, not against
stored numbers.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from .conftest import SPECS

pytestmark = pytest.mark.slow  # designs and calibrates

RUNS = 3


@pytest.fixture(scope="module")
def variants():
    from bench.detection import variant
    from mmdesign.design import synthesize
    from mmdesign.spec import load_spec

    base = synthesize(load_spec(SPECS / "reactor_identified.yaml"))
    return {arming: variant(base, {"arming": arming, "settle": settle}, False, 0)
            for arming, settle in (("evidence", 20), ("fixed", 150))}


def test_variants_are_recalibrated_with_their_own_settings(variants):
    ev, fx = variants["evidence"].detector, variants["fixed"].detector
    assert (ev.arming, ev.settle, ev.calibration_plants) == ("evidence", 20, 1)
    assert (fx.arming, fx.settle, fx.calibration_plants) == ("fixed", 150, 1)
    assert ev.arm_bound > 0 and fx.arm_bound == 0
    for det in (ev, fx):  # nu = the model error on armed samples + 2 sigma_d, raised until no run alarms
        assert det.calibration_alarms == 0 and det.h > 0 and det.nu >= det.nu_model + 2 * det.sigma_d - 1e-12


def test_figures_on_drawn_plants_count_what_they_say(variants):
    from bench.detection import PROMPT, figures

    for d in variants.values():
        f, seconds = figures(d, RUNS, 1)
        assert seconds > 0 and f["nu"] == d.detector.nu
        assert 0 <= f["false_alarm_runs"] <= RUNS
        assert f["step_within"] + f["step_undetected"] <= RUNS
        assert 0 <= f["drift_undetected"] <= RUNS
        # the worst step RMS after the fault: at least the noise-free error of a detected and removed step
        assert math.isfinite(f["step_after_max"]) and f["step_after_max"] > 0
        if f["drift_undetected"] < RUNS:  # "50% / 95% / max", in samples, ordered
            q = [float(v) for v in f["drift_delay"].split(" / ")]
            assert q == sorted(q) and q[0] >= 0
        else:
            assert f["drift_delay"] == "-"
    assert PROMPT == 10  # the acceptance's "within 10 samples" (issue 16)


def test_nominal_table_side_by_side(variants):
    from bench.detection import nominal, nominal_table
    from mmdesign.campaign import plant_cases

    d = variants["evidence"]
    rows = nominal(d, seeds=(1,))
    cases = [sc.name for sc in plant_cases(d.spec)]
    assert [r.case for r in rows] == cases and all(r.mode == "gated" for r in rows)
    by = {r.case: r for r in rows}
    # on the plant it was calibrated on: no false alarm without a fault, the +3 K step detected at once
    assert by["no_fault"].false_alarms == 0 and by["sensor_step"].delay is not None
    assert by["sensor_step"].rms_fault < 0.3 and np.isnan(by["no_fault"].rms_fault)
    lines = nominal_table(d.spec, [("a", rows), ("b", rows)])
    body = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| case")]
    assert len(body) == 2 * len(cases) and body[0].split(" | ")[1] == "a" and body[1].split(" | ")[1] == "b"
    assert body[0].split(" | ")[2:] == body[1].split(" | ")[2:]
