"""The controller under bad conditions (issue 5): actuator limits, bad measurements, extreme inputs."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmdesign.reference import STATUS_INPUT_INVALID, STATUS_INTEGRATOR_HELD, STATUS_SATURATED, simulate

from .conftest import SHIPPED


def _settle(y: np.ndarray, target: float, start: int, band: float) -> int:
    """Samples after ``start`` until |y - target| stays within ``band``."""
    bad = np.nonzero(np.abs(y[start:] - target) > band)[0]
    return int(bad[-1] + 1) if len(bad) else 0


def test_integrator_does_not_wind_up_at_the_actuator_limit(specs, designs):
    """The reference asks 0.6 where u_max = 1 gives at most 0.427; then 0.2, reachable again."""
    d = designs["numerical"]
    base = specs["numerical"].scenario("step_fault")
    unreachable = dataclasses.replace(base, name="windup", steps=700, fault=None,
                                      reference=((0, 0.2), (100, 0.6), (400, 0.2)))
    # the same step down from just below the largest reachable output (0.427)
    reachable = dataclasses.replace(unreachable, reference=((0, 0.2), (100, 0.42), (400, 0.2)))
    tr = simulate(d, unreachable)
    assert np.all(tr.u <= 1.0) and np.all(tr.u >= 0.0)
    sat = tr.status[150:400]
    assert np.all(sat & STATUS_SATURATED) and np.all(sat & STATUS_INTEGRATOR_HELD)
    ref = simulate(d, reachable)
    band = 0.02 * 0.2
    rec, normal = _settle(tr.y_true, 0.2, 400, band), _settle(ref.y_true, 0.2, 400, band)
    print(f"recovery after the unreachable reference: {rec} samples; after a reachable one: {normal}")
    # without anti-windup the integrator would have gathered T * 300 * 0.17 = 52 and needed hundreds
    assert rec <= normal + 10


@pytest.mark.parametrize("name", SHIPPED)
def test_no_output_is_ever_nan_with_bad_measurements(specs, designs, name):
    """NaN and inf measurements in the middle of a run: they are flagged, nothing becomes NaN, u
    stays within its limits, the run goes on."""
    from mmdesign.reference import controller_step, initial_state

    d = designs[name]
    step = controller_step(d)
    s = initial_state(d)
    rng = np.random.default_rng(0)
    ref = specs[name].scenarios[0].reference_signal()
    for k in range(300):
        y = float(rng.normal(ref[k], 0.01 * abs(ref[k]) + 1e-3))
        if k % 17 == 5:
            y = [np.nan, np.inf, -np.inf][k % 3]
        out = step(s, y, ref[k], 1.0)
        vals = [np.array(o, dtype=float) for o in out]
        assert all(np.all(np.isfinite(v)) for v in vals), k
        if not np.isfinite(y):
            assert int(out[4]) & STATUS_INPUT_INVALID
        assert d.spec.controller.u_min <= float(out[1]) <= d.spec.controller.u_max
        s = vals[0].ravel()


@pytest.mark.slow
def test_activations_do_not_break_far_outside_the_centers(specs, designs):
    """u(k-1) far beyond the centers (sigma small): every plain exponential underflows."""
    d = designs["numerical"]
    text_spec = dataclasses.replace(d.spec, activation=dataclasses.replace(d.spec.activation, sigma=1e-3))
    from mmdesign.pipeline import design

    d2 = design(text_spec)
    sc = dataclasses.replace(d.spec.scenarios[0], steps=200)
    tr = simulate(d2, sc)
    c = np.array(d2.spec.activation.centers)
    plain = np.exp(-((tr.u[:, None] - c[None, :]) ** 2) / 1e-6).sum(axis=1)
    assert np.any(plain == 0.0)  # the run visits points where the plain normalisation is 0/0
    assert np.all(np.isfinite(tr.u)) and np.all(np.isfinite(tr.f_hat)) and np.all(np.isfinite(tr.y_true))


CHATTER = """name: chatter
sampling_time: 1.0
partial_models:
  - {A: [[0.8]], B: [[0.2]], C: [[1.0]]}
  - {A: [[0.8]], B: [[0.2001]], C: [[1.0]]}
activation: {variable: u, centers: [0.4, 0.6], sigma: 0.3}
fault: {F: 1.0}
compensation: off
observer: {decay_rate: 0.1}
controller: {Q: {state: 1.0, integral: 0.1}, R: 1.0, u_min: -2.0, u_max: 2.0, u_initial: 0.0}
supervisor: {criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 2.0SUPERVISOR}
scenarios:
  - {name: run, steps: 600, reference: [[0, 0.5]], noise_std: 0.02, seed: 4}
"""


def _chatter_design(extra: str):
    from mmdesign.pipeline import design
    from mmdesign.spec import parse_spec

    return design(parse_spec(CHATTER.replace("SUPERVISOR", extra), "chatter.yaml"))


@pytest.mark.slow
def test_hysteresis_and_dwell_remove_chattering():
    """Two near-identical partial models under noise: the plain argmin of (50) switches every few
    samples; hysteresis and a minimum dwell time make the switching rare."""
    runs = {}
    for label, extra in (("plain", ""), ("hysteresis", ", hysteresis: 0.2"), ("dwell", ", dwell: 20"),
                         ("both", ", hysteresis: 0.2, dwell: 20")):
        d = _chatter_design(extra)
        tr = simulate(d, d.spec.scenarios[0], ftc=False)
        runs[label] = np.nonzero(np.diff(tr.active))[0]
        print(label, "switches", len(runs[label]))
    plain = runs["plain"]
    assert len(plain) >= 100 and np.median(np.diff(plain)) <= 3  # chattering
    assert len(runs["hysteresis"]) <= len(plain) / 5
    assert len(runs["dwell"]) <= len(plain) / 5 and np.min(np.diff(runs["dwell"])) >= 20
    assert len(runs["both"]) <= 20 and np.min(np.diff(runs["both"])) >= 20


@pytest.mark.slow
def test_c_switching_with_hysteresis_and_dwell_matches_python():
    from mmdesign.verify import verify_design

    report = verify_design(_chatter_design(", hysteresis: 0.2, dwell: 20"))
    assert report.ok, report.text()
    report = verify_design(_chatter_design(""))  # the chattering case too: active identical at every sample
    assert report.ok, report.text()


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_c_flags_non_finite_measurements_and_outputs_no_nan(designs, libs, name):
    """The compiled C, not only the reference: NaN/inf inputs raise the flag, f-hat is held, no NaN
    out."""
    lib = libs[name]
    lib.reset(True)
    ref = designs[name].spec.scenarios[0].reference_signal()
    f_prev = None
    for k in range(60):
        y = [np.nan, np.inf, -np.inf, 1e300][k % 4] if k % 7 == 3 else 0.5 * ref[k]
        u, f_hat, active, status, xhat, u_i, J, _ = lib.step(y, ref[k])
        assert all(np.all(np.isfinite(v)) for v in (u, f_hat, xhat, u_i, J))
        if k % 7 == 3:
            assert status & STATUS_INPUT_INVALID and f_hat == f_prev
        else:
            assert not status & STATUS_INPUT_INVALID
        f_prev = f_hat
