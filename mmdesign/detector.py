"""The fault detector of gated compensation, in one place: its parameters and its CasADi step.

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

With an adaptive threshold (``threshold: adaptive``, evidence arming only) the drift is not one
constant: the residual's own motion is followed like the measurement's, m_r(k) = m_r(k-1) +
lambda_m ((r(k) - s_r(k-1)) - m_r(k-1)), and at the sample detection arms (not engaged) the drift of
the armed stretch is set to nu + kappa |m_r|, frozen until the next arming: a residual that still
creeps when the measurement has settled (a plant far from the model) gets the larger drift its creep
needs, a flat one (the model's own plant) about nu (docs/method.md, "Adaptive threshold").

With a disturbance test (``disturbance_window`` W > 0, evidence arming only) a detection is
confirmed as a sensor fault over its first W samples: with the compensation engaged the loop is
closed around the model, so the input is held and the residual of an *input disturbance* (a heat
loss) is the plant's free response, e(n) = alpha + beta p^n (p the multimodel's slowest pole),
while a sensor fault's is a step or a ramp, e(n) = alpha + beta n (n samples from the onset,
e = r - b_f). At n = W - 1 both are fitted by least squares; when the free response explains the
window to the noise (RSS_d < disturbance_fit) and better than the ramp by a margin (RSS_f - RSS_d >
disturbance_margin), the detection is withdrawn: the compensation is released, nothing is reported,
and detection is disarmed as after a reference change, so that the baseline re-learns the new
operating point the integrator drives the loop to (docs/method.md, "Disturbance test").

:func:`detector_block` is that sample as CasADi expressions: the reference step
(``reference.controller_step``) calls it with the calibrated constants, and the calibration
(``mmdesign.calibrate``) replays the same expressions with the parameters as inputs
(:func:`replay`). The generated C (``templates/controller.c.j2``, the detector block) follows it
line by line.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

STATE_SIZE = 21  # b, b_s, b_f, g+, g-, engaged, re-arm count, settled samples since a reference change,
#                  previous reference, held compensation; the followers s_r, s_y and the settling lag m_y;
#                  the residual's smoothed lag m_r and the run's threshold increment nu_a (adaptive threshold);
#                  the disturbance test: samples of its window so far, p^n, and the sums of e, n e, p^n e, e^2
PARAMETERS = ("forgetting", "nu", "h", "settle", "rearm", "reference_tolerance", "arm_bound",
              "arm_forgetting", "creep_gain", "disturbance_window", "disturbance_pole", "disturbance_margin",
              "disturbance_fit")  # the order of :func:`replay`'s parameters
DISTURBANCE_KEYS = ("disturbance_window", "disturbance_pole", "disturbance_margin", "disturbance_fit")
ARMINGS = ("fixed", "evidence")
THRESHOLDS = ("fixed", "adaptive")
REFERENCE_RESOLUTION = 2.0 ** -20
"""A reference change must also exceed this fraction of |y_c| (8 float ulps): a step below the float
resolution of the reference (the 1e-17 rounding step at the end of a double ramp) is no change, in
double and float alike, so both builds arm on the same sample (docs/firmware.md, "Error analysis")."""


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
    reference_tolerance: float = 0.0  # output units: |y_c(k) - y_c(k-1)| beyond it is a reference change
    arming: str = "fixed"  # 'fixed': `settle` samples after a reference change; 'evidence': see below
    arm_bound: float = 0.0  # settled when |m_y| is at most this, output units ('evidence')
    arm_forgetting: float = 0.0  # lambda_m of the followers s_r, s_y and of the settling lag m_y ('evidence')
    calibration_plants: int = 1  # plants the calibration ran on (the spec's, and drawn ones)
    threshold: str = "fixed"  # 'fixed': the drift nu; 'adaptive': nu + creep_gain |m_r| set at each arming
    creep_gain: float = 0.0  # kappa of the adaptive threshold, dimensionless ('adaptive'; 0: nu alone)
    disturbance_window: int = 0  # W: samples from a detection's onset to the disturbance test (0: no test)
    disturbance_pole: float = 0.0  # p: the free response's pole, the multimodel's slowest
    disturbance_margin: float = 0.0  # RSS_f - RSS_d above this (output units squared): the free response fits better
    disturbance_fit: float = 0.0  # RSS_d below this (output units squared): the free response explains the window

    def as_dict(self) -> dict:
        """design.json's ``detector``: the disturbance test's keys only when it runs (window > 0), so that a
        design without it reads as before."""
        out = dataclasses.asdict(self)
        if not self.disturbance_window:
            for key in DISTURBANCE_KEYS:
                del out[key]
        return out

    def parameters(self) -> list[float]:
        return [float(getattr(self, name)) for name in PARAMETERS]


Value = ca.SX | float


def detector_block(q: ca.SX, r: ca.SX, y: ca.SX, yc: ca.SX, p: tuple[Value, ...], evidence: bool
                   ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """One sample of the detector: (next detector state, detected, r - b_s or 0, armed).

    ``q`` holds the :data:`STATE_SIZE` entries of the detector state; ``p`` the values of
    :data:`PARAMETERS`, constants in the controller step and symbols in the calibration's replay.
    ``evidence`` selects the arming: on evidence (the residual's and the measurement's settling),
    else after a fixed count. A reference change is |y_c(k) - y_c(k-1)| > ref_tol (no exact
    comparison of floats: with ref_tol = 0 it is any change above :data:`REFERENCE_RESOLUTION` |y_c|,
    and a dithered reference needs ref_tol above its dither)."""
    lam, nu0, h, settle, rearm, ref_tol, arm_bound, lam_m, kappa, win, pole, margin, fit = p
    (b, bs, bf, gp, gm, eng, cnt, since, y_prev, held, s_r, s_y, m_y, m_r, nu_a,
     t_w, p_n, s_e, s_ne, s_pe, s_ee) = (q[i] for i in range(STATE_SIZE))
    changed = ca.fabs(yc - y_prev) > ref_tol + REFERENCE_RESOLUTION * ca.fmax(ca.fabs(yc), ca.fabs(y_prev))
    if evidence:
        # settling of the measurement: the lag of a follower s_y (forgetting lambda_m) is about
        # slope / lambda_m; m_y smooths it (lambda_m again). Settled when |m_y| <= arm_bound. The
        # residual's follower s_r is the baseline while not armed (below).
        m_y_n = m_y + lam_m * ((y - s_y) - m_y)
        m_r_n = m_r + lam_m * ((r - s_r) - m_r)  # the residual's own motion, the same way (adaptive threshold)
        s_r_n = s_r + lam_m * (r - s_r)
        s_y_n = s_y + lam_m * (y - s_y)
        settled = ca.fabs(m_y_n) <= arm_bound
        # armed after `settle` consecutive settled samples, latched until the next reference change
        since_n = ca.if_else(changed, 0.0,
                             ca.if_else(since >= settle, settle, ca.if_else(settled, since + 1.0, 0.0)))
    else:
        m_y_n, m_r_n, s_r_n, s_y_n = m_y, m_r, s_r, s_y
        since_n = ca.if_else(changed, 0.0, ca.fmin(since + 1.0, settle))
    armed = since_n >= settle
    # adaptive threshold: at the sample detection arms (not engaged), the residual's creep is measured
    # by its smoothed lag m_r and the drift of the run is nu = nu_0 + kappa |m_r|, frozen until the
    # next arming (a later drift does not raise it); kappa = 0 is the fixed nu
    arming = ca.logic_and(ca.logic_and(armed, since < settle), eng < 0.5)
    nu_a_n = ca.if_else(arming, kappa * ca.fabs(m_r_n), nu_a)
    nu = nu0 + nu_a_n
    dk = r - b
    gp_n = ca.if_else(armed, ca.fmax(0.0, gp + dk - nu), 0.0)
    gm_n = ca.if_else(armed, ca.fmax(0.0, gm - dk - nu), 0.0)
    alarm = ca.logic_or(gp_n > h, gm_n > h)
    rest = ca.logic_and(gp_n == 0.0, gm_n == 0.0)
    b_rest = b + lam * (r - b)
    if evidence:  # not armed: the baseline is the residual's follower, so it starts settled when armed
        b_rest = ca.if_else(armed, b_rest, s_r_n)
    # not engaged: detect, or adapt the baseline while at rest
    adapt = ca.logic_and(ca.logic_not(alarm), rest)
    b_idle = ca.if_else(adapt, b_rest, b)
    bs_idle = ca.if_else(adapt, b_rest, bs)
    bf_idle = ca.if_else(alarm, bs, bf)
    c_idle = ca.if_else(alarm, r - bs, 0.0)
    # engaged: count samples back at the frozen baseline and end the detection after `rearm`;
    # while the operating point moves, hold the compensation and rebase the baseline under it
    cnt_eng = ca.if_else(ca.fabs(r - bf) < nu, cnt + 1.0, 0.0)
    over = cnt_eng >= rearm
    bf_eng = ca.if_else(over, bf, ca.if_else(armed, bf, r - held))
    c_eng = ca.if_else(over, 0.0, ca.if_else(armed, r - bf, held))
    engaged = eng > 0.5
    b_n = ca.if_else(engaged, ca.if_else(over, bf, b), b_idle)
    bs_n = ca.if_else(engaged, ca.if_else(over, bf, bs), bs_idle)
    bf_n = ca.if_else(engaged, bf_eng, bf_idle)
    gp_out = ca.if_else(engaged, 0.0, ca.if_else(alarm, 0.0, gp_n))
    gm_out = ca.if_else(engaged, 0.0, ca.if_else(alarm, 0.0, gm_n))
    eng_n = ca.if_else(engaged, ca.if_else(over, 0.0, 1.0), ca.if_else(alarm, 1.0, 0.0))
    cnt_n = ca.if_else(engaged, ca.if_else(over, 0.0, cnt_eng), 0.0)
    comp = ca.if_else(engaged, c_eng, c_idle)
    window = (t_w, p_n, s_e, s_ne, s_pe, s_ee)
    if evidence:  # the disturbance test over the first W samples of a detection
        start = ca.logic_and(ca.logic_not(engaged), ca.logic_and(alarm, win > 0.5))
        going = ca.logic_and(engaged, ca.logic_and(t_w > 0.5, ca.logic_and(armed, ca.logic_not(over))))
        e = ca.if_else(engaged, r - bf, r - bs)  # r - b_f, the deviation that the compensation removes
        t_next, window_n = disturbance_sums(window, e, pole, start, going)
        veto = ca.logic_and(going, ca.logic_and(t_next >= win, disturbance_verdict(window_n, win, pole, margin, fit)))
        window = tuple(ca.if_else(ca.logic_and(going, t_next < win), v, ca.if_else(start, v, 0.0))
                       for v in (t_next,) + window_n[1:])
        # withdrawn: not a sensor fault; released and disarmed, so the baseline re-learns the operating point
        eng_n = ca.if_else(veto, 0.0, eng_n)
        comp = ca.if_else(veto, 0.0, comp)
        cnt_n = ca.if_else(veto, 0.0, cnt_n)
        since_n = ca.if_else(veto, 0.0, since_n)
    q_next = ca.vertcat(b_n, bs_n, bf_n, gp_out, gm_out, eng_n, cnt_n, since_n, yc, comp, s_r_n, s_y_n, m_y_n,
                        m_r_n, nu_a_n, *window)
    return q_next, eng_n, comp, armed


def disturbance_sums(window: tuple[Value, ...], e: Value, pole: Value, start: Value, going: Value
                     ) -> tuple[Value, tuple[Value, ...]]:
    """The disturbance test's window after a sample with deviation ``e``: (its sample count, the window
    (count, p^n of the next sample, sums of e, n e, p^n e, e^2)). ``start``: the onset (n = 0);
    ``going``: a later sample of the window."""
    t_w, p_n, s_e, s_ne, s_pe, s_ee = window
    n = ca.if_else(start, 0.0, t_w)
    pn = ca.if_else(start, 1.0, p_n)
    keep = ca.if_else(start, 0.0, 1.0)
    t_next = n + 1.0
    return t_next, (t_next, pn * pole, keep * s_e + e, keep * s_ne + n * e, keep * s_pe + pn * e,
                    keep * s_ee + e * e)


def window_grams(win: Value, pole: Value) -> tuple[Value, ...]:
    """The regressors' sums over n = 0..W-1: (W, sum n, sum n^2, sum p^n, sum p^2n), closed form (W >= 3)."""
    w = ca.fmax(win, 3.0) if isinstance(win, ca.SX) else max(float(win), 3.0)
    return (w, w * (w - 1.0) / 2.0, (w - 1.0) * w * (2.0 * w - 1.0) / 6.0,
            (1.0 - pole ** w) / (1.0 - pole), (1.0 - pole ** (2.0 * w)) / (1.0 - pole * pole))


def disturbance_verdict(window: tuple[Value, ...], win: Value, pole: Value, margin: Value, fit: Value) -> Value:
    """True when the window's deviations are an input disturbance's free response rather than a sensor
    fault's step or ramp: the least-squares fits e = alpha + beta n (RSS_f) and e = alpha + beta p^n
    (RSS_d) through the 2 x 2 normal equations, RSS_f - RSS_d > margin and RSS_d < fit."""
    _, _, s_e, s_ne, s_pe, s_ee = window
    w, sn, snn, sp, spp = window_grams(win, pole)

    def explained(sx: Value, g12: Value, g22: Value) -> Value:  # s' G^-1 s, G = [[W, g12], [g12, g22]]
        return (g22 * s_e * s_e - (2.0 * g12) * s_e * sx + w * sx * sx) / (w * g22 - g12 * g12)

    rss_f = s_ee - explained(s_ne, sn, snn)
    rss_d = s_ee - explained(s_pe, sp, spp)
    return ca.logic_and(rss_f - rss_d > margin, rss_d < fit)


def step_detector(det: DetectorDesign | None, q: ca.SX, r: ca.SX, y: ca.SX, yc: ca.SX
                  ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The detector block of the controller step: (next state, detected, correction). Without a
    calibrated detector the state is carried unchanged and nothing is ever detected."""
    if det is None:
        return q, ca.SX(0), ca.SX(0)
    q_next, detected, comp, _ = detector_block(q, r, y, yc, tuple(det.parameters()), det.arming == "evidence")
    return q_next, detected, comp


def disturbance_constants(det: DetectorDesign) -> dict:
    """The disturbance test's constants as the generated C uses them (empty without a test): the window,
    the pole, the Gram sums and determinants of both fits, the two bounds."""
    if det.arming != "evidence" or det.disturbance_window <= 0:
        return {"disturbance": False}
    w, sn, snn, sp, spp = (float(v) for v in window_grams(float(det.disturbance_window), det.disturbance_pole))
    return {"disturbance": True, "dist_w": w, "dist_pole": det.disturbance_pole, "dist_sn2": 2.0 * sn,
            "dist_snn": snn, "dist_df": w * snn - sn * sn, "dist_sp2": 2.0 * sp, "dist_spp": spp,
            "dist_dd": w * spp - sp * sp, "dist_margin": det.disturbance_margin, "dist_fit": det.disturbance_fit}


@lru_cache(maxsize=16)
def _replay_function(steps: int, evidence: bool) -> ca.Function:
    q, r, y, yc = ca.SX.sym("q", STATE_SIZE), ca.SX.sym("r"), ca.SX.sym("y_meas"), ca.SX.sym("y_ref")
    p = ca.SX.sym("p", len(PARAMETERS))
    q_next, detected, comp, armed = detector_block(q, r, y, yc, tuple(p[i] for i in range(len(PARAMETERS))),
                                                   evidence)
    one = ca.Function("detector", [q, r, y, yc, p], [q_next, ca.vertcat(detected, comp, armed)])
    return one.mapaccum("detector_run", steps, [0], [0])


@dataclass(frozen=True)
class Replay:
    """The detector replayed over a record: one entry per sample k."""

    detected: np.ndarray  # 1 while a fault is detected
    correction: np.ndarray  # r - b_f while detected, else 0
    armed: np.ndarray  # bool
    state: np.ndarray  # (STATE_SIZE, steps): the detector state after sample k

    @property
    def baseline(self) -> np.ndarray:
        """b(k), the baseline after sample k."""
        return self.state[0]

    @property
    def settling(self) -> np.ndarray:
        """m_y(k), the smoothed lag of the measurement's settling test."""
        return self.state[12]

    @property
    def creep(self) -> np.ndarray:
        """m_r(k), the smoothed lag of the residual (the adaptive threshold's measure of its creep)."""
        return self.state[13]

    @property
    def window_count(self) -> np.ndarray:
        """Samples of the disturbance test's window so far (0: no test running) after sample k."""
        return self.state[15]

    @property
    def nu_added(self) -> np.ndarray:
        """nu_a(k): what the adaptive threshold adds to nu after sample k (0 with a fixed threshold)."""
        return self.state[14]


def replay(det: DetectorDesign, r: np.ndarray, y_meas: np.ndarray, y_ref: np.ndarray) -> Replay:
    """The detector of the controller step run over recorded r(k), y(k), y_ref(k) from its initial
    state. The same CasADi expressions as the step, so the same doubles in the same order."""
    r = np.asarray(r, dtype=float)
    if len(r) == 0:
        return Replay(np.zeros(0, dtype=int), np.zeros(0), np.zeros(0, dtype=bool), np.zeros((STATE_SIZE, 0)))
    run = _replay_function(len(r), det.arming == "evidence")
    row = lambda v: np.asarray(v, dtype=float)[None, :]  # noqa: E731
    states, rows = run(np.zeros(STATE_SIZE), r[None, :], row(y_meas), row(y_ref), det.parameters())
    rows = rows.full()
    return Replay(rows[0].astype(int), rows[1], rows[2].astype(bool), states.full())
