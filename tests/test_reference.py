"""Reference closed loop: the acceptance figures of the fault-tolerant design (issue 2)."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from mmdesign.model import activations
from mmdesign.reference import STATUS_INPUT_INVALID, StateLayout, controller_step, initial_state, simulate


def _post_fault_window(sc) -> slice:
    """The last 200 samples before the next reference change after the fault (or the end)."""
    later = [k for k, _ in sc.reference if k > sc.fault.start]
    end = later[0] if later else sc.steps
    return slice(end - 200, end)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_step_fault_is_compensated_and_not_without_ftc(specs, designs, name):
    sc = specs[name].scenario("step_fault")
    assert sc.fault.shape == "step" and sc.noise_std == 0.0
    win = _post_fault_window(sc)
    ftc = simulate(designs[name], sc, ftc=True)
    nominal = simulate(designs[name], sc, ftc=False)
    mag = abs(sc.fault.magnitude)
    rms_ftc = _rms(ftc.y_true[win] - ftc.y_ref[win])
    rms_nom = _rms(nominal.y_true[win] - nominal.y_ref[win])
    print(f"{name}: RMS/|f| with FTC {rms_ftc / mag:.2e}, without {rms_nom / mag:.3f}")
    assert rms_ftc <= 0.05 * mag
    assert rms_nom >= 0.80 * mag
    est = slice(sc.fault.start + 50, sc.steps)
    assert np.max(np.abs(ftc.f_hat[est] - ftc.f[est])) <= 0.01 * mag


@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_noise_and_initial_mismatch_keep_estimates_bounded_and_ftc_better(specs, designs, name):
    sc = specs[name].scenario("noisy_mismatch")
    assert sc.noise_std > 0 and sc.x0 is not None
    d = designs[name]
    ftc = simulate(d, sc, ftc=True)
    nominal = simulate(d, sc, ftc=False)
    err = ftc.x - ftc.xhat[:, :-1]
    e0 = np.linalg.norm(err[0])
    assert e0 > 0
    settled = slice(sc.steps // 4, sc.steps)
    # bounded: by the certificate, |e(k)| <= sqrt(cond X) |e(0)| (plus the small noise injected
    # through K-bar), and by the end of the run it has decayed below 1% of e0 despite the noise;
    # the fault-estimate error is then the measurement noise, not a drift
    norms = np.linalg.norm(err, axis=1)
    assert np.max(norms) <= np.sqrt(d.certificate.X_cond) * e0
    assert np.max(norms[-sc.steps // 10:]) <= 0.01 * e0
    f_err = ftc.f_hat[settled] - ftc.f[settled]
    assert abs(np.mean(f_err)) <= 0.5 * sc.noise_std
    assert np.std(f_err) <= 3 * sc.noise_std
    win = _post_fault_window(sc)
    rms_ftc = _rms(ftc.y_true[win] - ftc.y_ref[win])
    rms_nom = _rms(nominal.y_true[win] - nominal.y_ref[win])
    print(f"{name} noisy: RMS with FTC {rms_ftc:.4g}, without {rms_nom:.4g}; "
          f"state error {e0:.3g} -> {np.linalg.norm(err[-1]):.3g}; f-hat error std {np.std(f_err):.3g}")
    assert rms_ftc < rms_nom


@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_certified_rate_holds_in_simulation(specs, designs, name):
    d = designs[name]
    sc = dataclasses.replace(specs[name].scenario("noisy_mismatch"), noise_std=0.0)
    tr = simulate(d, sc, ftc=True)
    xbar = np.column_stack([tr.x, tr.f])
    e = xbar - tr.xhat
    V = np.einsum("ki,ij,kj->k", e, d.observer.X, e)
    rate = 1 - 2 * d.observer.alpha
    live = V[:-1] > 1e-20 * V[0]
    assert live.sum() > 10
    ratio = V[1:][live] / V[:-1][live]
    print(f"{name}: worst V(k+1)/V(k) = {ratio.max():.6f} <= 1 - 2 alpha = {rate:.6f}")
    assert np.all(ratio <= rate * (1 + 1e-9))


def test_activations_are_finite_far_outside_the_centers():
    nu = ca.SX.sym("nu")
    f = ca.Function("mu", [nu], [activations(nu, np.array([0.25, 0.75]), 0.01)])
    for v in (1e3, -1e3, 1e6, 0.5):
        plain = np.exp(-((v - np.array([0.25, 0.75])) ** 2) / 1e-4)
        mu = np.array(f(v)).ravel()
        assert np.all(np.isfinite(mu)) and abs(mu.sum() - 1) < 1e-15
        if abs(v) >= 1e3:
            assert np.all(plain == 0.0)  # where every plain exponential underflows
            assert mu[0 if v < 0 else 1] == 1.0


def test_non_finite_measurement_is_a_lost_sample_and_a_bad_reference_the_last_one(designs):
    """Issue 21: a lost y(k) is replaced by the observer's prediction (f-hat held, the same u as a
    measurement equal to that prediction would give); a lost y_c(k) by the last valid reference."""
    d = designs["numerical"]
    step = controller_step(d)
    s = initial_state(d)
    for _ in range(5):
        s = np.array(step(s, 0.1, 0.2, 1.0)[0]).ravel()
    f_last = float(s[StateLayout(d.mm.n, d.mm.Nm).f_hat])
    good = step(s, 0.1, 0.2, 1.0)
    for bad in (np.nan, np.inf, -np.inf):
        out = step(s, bad, 0.2, 1.0)
        assert float(out[2]) == f_last  # f-hat held
        assert int(out[4]) & STATUS_INPUT_INVALID and all(np.all(np.isfinite(np.array(o))) for o in out)
        same_ref = step(s, 0.1, bad, 1.0)  # y_c replaced by the last valid one, 0.2
        assert int(same_ref[4]) & STATUS_INPUT_INVALID
        assert float(same_ref[1]) == float(good[1]) and float(same_ref[2]) == float(good[2])
