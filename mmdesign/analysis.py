"""Analysis of a design for review: local-loop margins and closed-loop step metrics.

Nothing here changes a design; the report (:mod:`mmdesign.report`) shows what it computes.

* :func:`loop_margins`: the local loop of controller i broken at the plant input,
  L_i(z) = K_i (zI - A_ai)^-1 B_ai on the augmented partial model (5) with the gain (6).
  Since 1 + L_i(z) = det(zI - A_ai + B_ai K_i) / det(zI - A_ai), its numerator and
  denominator are exact characteristic polynomials. Crossovers are the roots on the unit
  circle of |n|^2 - |d|^2 (gain) and Im(n conj(d)) (phase), with z = e^{jwT}.
* :func:`run_metrics`: settling, overshoot, RMS, switches and detection delay of one run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

UNIT_CIRCLE_TOL = 1e-6  # |abs(z) - 1| below which a root is a frequency
SETTLING_BAND = 0.02  # settled: |y - y_c| within 2% of the reference change


@dataclass(frozen=True)
class Margins:
    """Classical margins of one local loop (python-control's conventions, frequencies in rad/s).

    ``gain_margin``: of the negative real-axis crossings, the one closest to 0 dB (1/|L|);
    inf when L never crosses it. ``phase_margin``: degrees, the smallest in magnitude over the
    gain crossovers. ``stability_margin``: min over w of |1 + L(e^{jwT})|."""

    gain_margin: float
    phase_margin: float
    stability_margin: float
    phase_crossover: float  # rad/s, nan when there is none
    gain_crossover: float  # rad/s, nan when there is none

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if math.isfinite(self.gain_margin) else math.inf


def loop_polynomials(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of L(z) = K (zI - A)^-1 B, highest power first, num padded to den's length."""
    den = np.poly(A)
    num = np.poly(A - np.outer(B, K)) - den
    num[0] = 0.0  # both polynomials are monic: L is strictly proper
    return num, den


def _unit_circle_roots(p: np.ndarray) -> np.ndarray:
    """Angles w in [0, pi] of the roots of p on the unit circle."""
    p = np.trim_zeros(p, "f")
    if len(p) < 2:
        return np.empty(0)
    r = np.roots(p)
    r = r[np.abs(np.abs(r) - 1.0) < UNIT_CIRCLE_TOL]
    w = np.angle(r)
    return np.unique(np.round(w[w >= 0.0], 14))


def _evaluate(num: np.ndarray, den: np.ndarray, z: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(num, z) / np.polyval(den, z)


def loop_margins(A: np.ndarray, B: np.ndarray, K: np.ndarray, T: float) -> Margins:
    """Gain, phase and stability margins of the loop K (zI - A)^-1 B sampled every T."""
    num, den = loop_polynomials(np.asarray(A, float), np.asarray(B, float).ravel(), np.asarray(K, float).ravel())
    rnum, rden = num[::-1], den[::-1]  # z^N p(1/z): on |z| = 1 the conjugate of p(z), up to z^N
    w_gain = _unit_circle_roots(np.polysub(np.polymul(num, rnum), np.polymul(den, rden)))
    w_phase = _unit_circle_roots(np.polysub(np.polymul(num, rden), np.polymul(rnum, den)))
    w_phase = w_phase[w_phase > UNIT_CIRCLE_TOL]  # the integrator's pole at z = 1 is no crossing
    L_phase = _evaluate(num, den, np.exp(1j * w_phase))
    keep = np.isfinite(L_phase) & (L_phase.real <= 0.0)
    w_phase, L_phase = w_phase[keep], L_phase[keep].real
    with np.errstate(divide="ignore"):
        gm_all = 1.0 / np.abs(L_phase)
    if len(gm_all) and not np.all(np.isinf(gm_all)):
        g = int(np.argmin(np.abs(np.log(gm_all))))
        gm, w_gm = float(gm_all[g]), float(w_phase[g] / T)
    else:
        gm, w_gm = math.inf, math.nan
    L_gain = _evaluate(num, den, np.exp(1j * w_gain))
    pm_all = np.remainder(np.angle(L_gain, deg=True), 360.0) - 180.0
    if len(pm_all):
        p = int(np.argmin(np.abs(pm_all)))
        pm, w_pm = float(pm_all[p]), float(w_gain[p] / T)
    else:
        pm, w_pm = math.inf, math.nan
    return Margins(gm, pm, stability_margin(num, den), w_gm, w_pm)


def stability_margin(num: np.ndarray, den: np.ndarray) -> float:
    """min over w in (0, pi] of |1 + L(e^{jw})|: a grid, then a bounded 1-D refinement of its minimum."""
    w = np.linspace(1e-4, math.pi, 20001)
    dist = lambda x: float(np.abs(1.0 + _evaluate(num, den, np.exp(1j * np.asarray(x)))))  # noqa: E731
    values = np.abs(1.0 + _evaluate(num, den, np.exp(1j * w)))
    i = int(np.argmin(values))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    best = minimize_scalar(dist, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
    return min(float(values[i]), float(best.fun))


@dataclass(frozen=True)
class RunMetrics:
    """Figures of one closed-loop run (output units of the spec; times in samples)."""

    rms: float  # RMS of y_true - y_ref over the run
    overshoot: float  # worst overshoot beyond a stepped reference, % of the step (0 when none)
    settling: int | None  # worst samples to stay within 2% of a step; None when a step never settles
    switches: int  # changes of the applied controller
    detection_delay: int | None  # samples from the fault's start to the first detection
    f_hat_rms: float  # RMS of f - f_hat


def reference_steps(y_ref: np.ndarray) -> list[tuple[int, int, float, float]]:
    """The moves of y_c that end in a hold: (k_change, k_end, before, after) of every sample k_change
    after which y_c stays constant until ``k_end`` (exclusive, at least 2 samples). A step is a move of one
    sample; a ramp (y_c changing on consecutive samples) is one move from the value before it began to the
    value it holds, so overshoot and settling are in % of the whole move, not of its last increment (a ramp's
    last increment of 1e-17 made overshoots of 1e17 %). The first segment is no move."""
    out = []
    change = np.flatnonzero(np.diff(y_ref) != 0.0) + 1
    ends = list(change[1:]) + [len(y_ref)]
    start = 0
    for i, (k, end) in enumerate(zip(change, ends)):
        if i == 0 or change[i - 1] != k - 1:
            start = int(k)  # the first sample of this move
        if end - k >= 2:
            out.append((int(k), int(end), float(y_ref[start - 1]), float(y_ref[k])))
    return out


def run_metrics(y_ref: np.ndarray, y_true: np.ndarray, active: np.ndarray, f: np.ndarray, f_hat: np.ndarray,
                detected: np.ndarray | None) -> RunMetrics:
    """Settling, overshoot, RMS, switches and detection delay of one run."""
    err = y_true - y_ref
    overshoot, settling = 0.0, 0
    for k, end, before, after in reference_steps(y_ref):
        step = after - before
        seg = y_true[k:end]
        beyond = (seg - after) * math.copysign(1.0, step)
        overshoot = max(overshoot, 100.0 * max(0.0, float(beyond.max())) / abs(step))
        outside = np.flatnonzero(np.abs(seg - after) > SETTLING_BAND * abs(step))
        if settling is None:
            continue
        if len(outside) and outside[-1] == len(seg) - 1:
            settling = None  # still outside the band when the segment ends
        else:
            settling = max(settling, int(outside[-1]) + 1 if len(outside) else 0)
    delay = None
    on = np.flatnonzero(f != 0.0)
    if detected is not None and len(on):
        hits = np.flatnonzero(detected[on[0]:] != 0)
        delay = int(hits[0]) if len(hits) else None
    return RunMetrics(
        rms=float(np.sqrt(np.mean(err ** 2))),
        overshoot=overshoot,
        settling=settling,
        switches=int(np.count_nonzero(np.diff(active) != 0)),
        detection_delay=delay,
        f_hat_rms=float(np.sqrt(np.mean((f - f_hat) ** 2))),
    )
