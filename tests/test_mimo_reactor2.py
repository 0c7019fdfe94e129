"""The two-sensor reactor (issue 19): specs/reactor2_plant.yaml, the reactor of
specs/reactor_plant.yaml with the jacket temperature as a second sensor (m = 1, p = 2, q = 2, theta_r
tracked), against its nonlinear plant and one drawn from its uncertainty. Its design with the
calibration on 13 plants takes about 50 s: the closed-loop tests are marked slow."""
from __future__ import annotations

import numpy as np
import pytest

from mmdesign.cli import main
from mmdesign.plant import MimoNonlinearPlant, NonlinearPlant
from mmdesign.reference_mimo import simulate_mimo
from mmdesign.spec import load_spec

from .conftest import SPECS

REACTOR2 = SPECS / "reactor2_plant.yaml"


def test_the_two_sensor_reactor_is_the_reactor_plant_with_the_jacket_measured(tmp_path):
    spec, one = load_spec(REACTOR2), load_spec(SPECS / "reactor_plant.yaml")
    assert (spec.inputs, spec.outputs, spec.faults, spec.tracked) == (1, 2, 2, (0,))
    assert spec.plant.outputs == ("theta_r", "theta_j") and spec.plant.inputs == one.plant.inputs
    assert spec.plant.derivatives == one.plant.derivatives and spec.plant.parameters == one.plant.parameters
    assert spec.plant.uncertainty == one.plant.uncertainty
    # its partial models are what `mmdesign linearize` writes from its plant: section (the header's command)
    out = tmp_path / "reactor2_plant.yaml"
    assert main(["linearize", str(REACTOR2), "--out", str(out)]) == 0
    for a, b in zip(spec.partial_models, load_spec(out).partial_models, strict=True):
        for key in ("A", "B", "C"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        assert a.operating_point.u == b.operating_point.u
        np.testing.assert_array_equal(a.operating_point.y, b.operating_point.y)


@pytest.fixture(scope="module")
def reactor2():
    from mmdesign.pipeline import design

    return design(load_spec(REACTOR2))


def _plant(spec, which: str) -> MimoNonlinearPlant:
    from mmdesign.uncertainty import draw_plant

    p = spec.plant if which == "nominal" else draw_plant(spec.plant, 777)[0]  # a draw outside the calibration's
    return MimoNonlinearPlant(NonlinearPlant(p, spec.sampling_time))


def _rms_after(run, start: int) -> float:
    return float(np.sqrt(np.mean((run.y_true[start:, 0] - run.y_ref[start:, 0]) ** 2)))


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
def test_the_30_w_heat_loss_triggers_no_sensor_compensation_and_does_no_worse_than_off(reactor2, plant):
    sc = reactor2.spec.scenario("heat_loss")
    p = _plant(reactor2.spec, plant)
    run, off = simulate_mimo(reactor2, sc, "gated", plant=p), simulate_mimo(reactor2, sc, "off", plant=p)
    assert not run.detected.any()
    # the detectors see it; the gate compensates it while it confirms (detector.confirm samples), then withdraws
    assert 0 < np.count_nonzero(np.abs(run.correction).sum(axis=1)) <= reactor2.spec.detector.confirm
    start = sc.disturbance.start
    assert _rms_after(run, start) <= _rms_after(off, start) + 1e-3  # measured: equal to 1e-4 K
    always = simulate_mimo(reactor2, sc, "always", plant=p)
    assert _rms_after(always, start) > 3 * _rms_after(off, start)  # what compensating it as sensor faults costs


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
@pytest.mark.parametrize("sensor", [0, 1])
def test_a_3_k_fault_on_either_sensor_is_detected_and_isolated_within_10_samples(reactor2, plant, sensor):
    sc = reactor2.spec.scenario(("step_r", "step_j")[sensor])
    run = simulate_mimo(reactor2, sc, "gated", plant=_plant(reactor2.spec, plant))
    onset = int(np.flatnonzero(run.detected)[0])
    assert sc.fault.start <= onset < sc.fault.start + 10
    assert set(run.detected.tolist()) == {0, 1 << sensor} and np.all(run.detected[onset:] == 1 << sensor)
    assert abs(run.correction[sc.fault.start + 50:, sensor].mean() - 3.0) < 0.05 * 3.0
    assert abs(run.y_true[-50:, 0] - run.y_ref[-50:, 0]).max() < 0.02 * 35.0


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
def test_the_two_sensor_reactor_raises_no_false_alarm(reactor2, plant):
    import dataclasses

    for seed in (11, 12):
        run = simulate_mimo(reactor2, dataclasses.replace(reactor2.spec.scenario("no_fault"), seed=seed), "gated",
                            plant=_plant(reactor2.spec, plant))
        assert not run.detected.any() and not np.abs(run.correction).any()
