"""Fault detector for gated compensation: a two-sided CUSUM on the fault estimate.

The residual is r(k) = f-hat(k). With the certified gains K-bar near zero, r is the sensor fault
plus the model error plus the measurement noise. The model error is slow, so a baseline
b(k) = b(k-1) + lambda (r(k) - b(k-1)) follows it, and the CUSUM looks at d(k) = r(k) - b(k-1):

    g+(k) = max(0, g+(k-1) + d(k) - nu),   g-(k) = max(0, g-(k-1) - d(k) - nu),

a detection when either exceeds h. Detection is inhibited for ``settle`` samples after k = 0 and
after every reference change, where the model error moves with the operating point. The baseline
adapts only while the CUSUM is at rest (g+ = g- = 0), so a suspected change does not leak into it.
On detection the compensation uses r - b_s, where b_s is the baseline at the estimated change time
(the last sample at rest). While the operating point moves (the inhibited samples after a reference
change) a change of r is mostly model error, so the compensation is held at its last value and the
frozen baseline is rebased under it (b_f = r - held value): the fault is assumed not to change during
the transient, and the compensation goes on from where it was once the operating point has settled.
The detection ends after ``rearm`` consecutive samples with |r - b_f| < nu (the fault is gone);
the CUSUM restarts from b_f.

:func:`calibrate` designs nu and h from fault-free closed-loop runs: nu covers the largest
|d| that the model error alone produces on armed samples (noise-free runs), plus two noise
standard deviations; h gives the false-alarm rate of the spec by Siegmund's approximation of the
average run length; then the detector is replayed on the noisy calibration runs, and nu is raised
until none of them alarms.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import DesignError

SIEGMUND_SHIFT = 1.166  # Siegmund's correction of the threshold, in noise standard deviations
MEAN_MARGIN = 2.0  # the worst fault-free increment mean, -MEAN_MARGIN sigma below the drift


@dataclass(frozen=True)
class DetectorDesign:
    """The calibrated detector; ``design.json`` stores it under ``detector``."""

    forgetting: float  # lambda
    nu: float  # CUSUM drift, output units
    h: float  # CUSUM threshold, output units
    settle: int
    rearm: int
    noise_std: float  # of the calibration runs
    sigma_d: float  # standard deviation of d(k) from the noise
    nu_model: float  # largest |d(k)| from the model error alone, on armed samples
    false_alarm_rate: float
    calibration_runs: int
    calibration_alarms: int  # with the final nu and h: 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def run_detector(r: np.ndarray, y_ref: np.ndarray, det: DetectorDesign) -> tuple[np.ndarray, np.ndarray]:
    """The detector of the reference and the C, replayed in numpy: (detected(k), r(k) - b_s(k) or 0).

    Same order of operations as ``reference.controller_step`` (used for the calibration only)."""
    b = bs = bf = gp = gm = held = 0.0
    engaged, count = False, 0
    detected = np.zeros(len(r), dtype=int)
    comp = np.zeros(len(r))
    for k, (rk, armed) in enumerate(zip(r, armed_samples(y_ref, det.settle))):
        c = 0.0
        if not engaged:
            d = rk - b
            gp = max(0.0, gp + d - det.nu) if armed else 0.0
            gm = max(0.0, gm - d - det.nu) if armed else 0.0
            if gp > det.h or gm > det.h:
                engaged, bf, count, gp, gm = True, bs, 0, 0.0, 0.0
                c = rk - bf
            elif gp == 0.0 and gm == 0.0:
                b = b + det.forgetting * (rk - b)
                bs = b
        else:
            count = count + 1 if abs(rk - bf) < det.nu else 0
            if count >= det.rearm:
                engaged, count, b, bs = False, 0, bf, bf
            elif armed:
                c = rk - bf
            else:  # the operating point moves: hold the compensation, rebase under it
                c = held
                bf = rk - held
        held = c
        detected[k] = int(engaged)
        comp[k] = c
    return detected, comp


def armed_samples(y_ref: np.ndarray, settle: int) -> np.ndarray:
    """Where detection is armed: ``settle`` samples after k = 0 (y_ref(-1) = 0) and after every
    reference change, as in the reference step and the C."""
    armed = np.zeros(len(y_ref), dtype=bool)
    since, y_prev = 0, 0.0
    for k, yk in enumerate(y_ref):
        since = 0 if yk != y_prev else min(since + 1, settle)
        y_prev = yk
        armed[k] = since >= settle
    return armed


def _baseline_residual(r: np.ndarray, y_ref: np.ndarray, lam: float, settle: int) -> tuple[np.ndarray, np.ndarray]:
    """d(k) = r(k) - b(k-1) with an always-adapting baseline, and the armed mask."""
    d = np.empty(len(r))
    b = 0.0
    for k, rk in enumerate(r):
        d[k] = rk - b
        b = b + lam * (rk - b)
    return d, armed_samples(y_ref, settle)


def siegmund_threshold(sigma: float, false_alarm_rate: float) -> float:
    """h such that a one-sided CUSUM with N(-MEAN_MARGIN sigma, sigma^2) increments has an average
    run length of 2 / false_alarm_rate (two sides share the rate): Siegmund's approximation
    ARL = (exp(2 m x) - 2 m x - 1) / (2 m^2), x = h / sigma + 1.166, m = MEAN_MARGIN."""
    m, arl = MEAN_MARGIN, 2.0 / false_alarm_rate
    x = brentq(lambda v: (np.exp(min(2 * m * v, 700.0)) - 2 * m * v - 1) / (2 * m * m) - arl, 1e-9, 150.0)
    return max(0.0, (x - SIEGMUND_SHIFT) * sigma)


def calibrate(d, plant=None) -> DetectorDesign:
    """Design nu and h of the detector of a design ``d`` from fault-free runs of its scenarios."""
    from ..reference import simulate  # the reference stage runs the calibration loops

    spec, ds = d.spec, d.spec.detector
    if not spec.scenarios:
        raise DesignError("compensation: gated needs at least one scenario to calibrate the detector on; "
                          "add one under 'scenarios'")
    noise = ds.noise_std if ds.noise_std is not None else max(sc.noise_std for sc in spec.scenarios)
    nu_model, noisy, refs = 0.0, [], []
    span = 0.0
    for sc in spec.scenarios:
        clean = dataclasses.replace(sc, fault=None, noise_std=0.0)
        tr0 = simulate(d, clean, ftc=False, plant=plant)
        span = max(span, float(np.ptp(tr0.y_true)))
        d0, armed = _baseline_residual(tr0.f_hat, tr0.y_ref, ds.forgetting, ds.settle)
        if armed.any():
            nu_model = max(nu_model, float(np.max(np.abs(d0[armed]))))
        for seed in range(1, ds.seeds + 1):
            tr = simulate(d, dataclasses.replace(clean, noise_std=noise, seed=1000 + seed), ftc=False, plant=plant)
            dn, _ = _baseline_residual(tr.f_hat, tr.y_ref, ds.forgetting, ds.settle)
            noisy.append((dn - d0)[armed])
            refs.append((tr.f_hat, tr.y_ref))
    pooled = np.concatenate(noisy) if noisy else np.zeros(1)
    sigma_d = max(float(np.std(pooled)), 1e-9 * max(span, 1.0))
    h = siegmund_threshold(sigma_d, ds.false_alarm_rate)
    det = DetectorDesign(ds.forgetting, nu_model + MEAN_MARGIN * sigma_d, h, ds.settle, ds.rearm, noise, sigma_d,
                         nu_model, ds.false_alarm_rate, len(refs), 0)
    for _ in range(60):  # replay: raise nu until no calibration run alarms
        alarms = sum(int(run_detector(r, y, det)[0].any()) for r, y in refs)
        if alarms == 0:
            return det
        det = dataclasses.replace(det, nu=det.nu * 1.1 + sigma_d)
    raise DesignError("the fault detector could not be calibrated without false alarms on fault-free runs; "
                      "raise detector.settle or detector.forgetting, or lower the noise")
