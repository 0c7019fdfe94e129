"""Stage 4 for a MIMO spec (issue 19): the Python reference closed loop, in numpy.

One call of :func:`controller_step_mimo` is one sample k, in the blocks of ``reference.controller_step``
(docs/method.md, "Timing of one sample k"; "MIMO" for the matrix forms):

0. guard (docs/method.md, "The MIMO C", the SISO guard of issue 21 in vector form): a state that is not
   finite, or was not since the last reset, gives u_safe and STATE_INVALID, latched; a y(k) with any
   entry NaN, infinite or beyond +-input_limit is a lost sample (the observer's prediction
   C-bar(k) x-hat(k) + c(k) stands in for all of y(k), x-hat(k) = [z_x(k); f-hat(k-1)], no innovation,
   the detectors wait); max_hold of them in a row latch SENSOR_LOST and u_safe; an invalid y_c,j is the
   last valid one
1. x-hat(k) = z(k) - E-bar (y(k) - c(k)), eq. (14); f-hat(k) = its last q entries
2. y~(k) = y(k) - F f-hat(k) (compensation always), y(k) (off), or y(k) - F c(k) (gated: c_j(k) =
   f-hat_j(k) - b_s,j while fault j's detector reports it, else 0; mmdesign.detector_mimo; with
   ``detector.confirm`` > 0 only once the isolation gate has isolated fault j, detector_mimo.isolate)
3. e_i(k) = e_i(k-1) + T (y_c(k) - y~_t(k)) on the p_t tracked outputs, eq. (4)
4. u_i(k) = -K_xi x-hat_i(k) - K_ei e_i(k) (+ u0_i + K_xi x0_i at an operating point), eq. (46)
5. supervisor (argmin J(k-1), hysteresis, dwell; or the blend), conditional integration when the
   applied law is beyond a limit on some input and the increment pushes it further there (with m > p_t
   not while p_t inputs are free: :func:`spare_inputs`), u(k) =
   sat(u_active(k)) input by input (52), and with ``bumpless`` every integrator back-calculated,
   e_i(k) = e_i + K_ei^+ (u_i(k) - u(k)) (exact when m = p_t)
6. mu(u(k)), c_i = C_i x-hat_i(k) + c0_i, w = A-bar x-hat(k) + B-bar u(k) + a-bar
7. J_i(k): 1 - mu_i(u(k)), or (50) of the Euclidean norm ||e_pi(k)||^2 of the vector error
8. z(k+1) = P(k+1) w + K-bar (y(k) - C-bar(k) x-hat(k) - c(k)), P(k+1) = I + E-bar C-bar(k+1)

Manual mode (:func:`controller_track_mimo`, the C's ``<name>_track``): the same blocks with u(k) =
u_applied and every integrator back-calculated, e_i = e_i(k) + K_ei^+ (u_i(k) - u) - T (y_c - y~_t(k));
:func:`reset_state_mimo` is the C's ``<name>_reset``. Not yet for MIMO: the evidence arming of the detector.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .design.mimo import MimoDesign
from .detector import STATE_SIZE
from .detector_mimo import ISO_SIZE, deviations, isolate, step_detectors
from .codes import (STATUS_ESTIMATE_INVALID, STATUS_INPUT_INVALID, STATUS_INTEGRATOR_HELD, STATUS_SATURATED,
                    STATUS_SENSOR_LOST, STATUS_STATE_INVALID)
from .model_mimo import MimoPlant, activations_mimo, mimo_offsets
from .reference import recovery_samples
from .spec import Scenario
from .switching import uses_cost


@dataclass
class MimoState:
    """The controller state carried from sample k to k+1."""

    z: np.ndarray  # n + q
    e: np.ndarray  # Nm x p_t integral errors e_i(k-1)
    u_prev: np.ndarray  # m
    f_hat: np.ndarray  # q
    active: int
    since: int
    S: np.ndarray  # Nm discounted sums of (50)
    J: np.ndarray  # Nm criteria J_i(k-1)
    det: np.ndarray  # STATE_SIZE x q: every fault's detector (mmdesign.detector)
    ref_prev: np.ndarray | None = None  # y_c(k-1), None at k = 0
    changes: float = 0.0  # reference changes so far (the detectors' settle restarts at each)
    iso: np.ndarray | None = None  # ISO_SIZE x q: the isolation gate (detector.confirm > 0)
    hold: int = 0  # guard: invalid samples of y in a row, saturated at max_hold
    lost: bool = False  # SENSOR_LOST, latched until a reset
    invalid: bool = False  # STATE_INVALID, latched until a valid reset
    recover: int = 0  # samples left until the estimate counts as re-converged
    ref_valid: np.ndarray | None = None  # p_t: the last valid y_c (zeros at k = 0)
    corr_prev: np.ndarray | None = None  # q: the correction of block 2 at k-1 (a lost sample keeps it)
    detected_prev: int = 0  # the mask output at k-1 (a lost sample keeps it)


@dataclass(frozen=True)
class MimoOutput:
    """What one sample returns: the applied u(k), f-hat(k), the active controller and the rest."""

    u: np.ndarray
    f_hat: np.ndarray
    active: int
    xhat: np.ndarray
    u_i: np.ndarray  # Nm x m local laws (before saturation)
    J: np.ndarray
    saturated: bool
    held: bool
    detected: int = 0  # bit j: fault j's detector reports a fault (isolation)
    correction: np.ndarray | None = None  # q: what block 2 subtracted, y~ = y - F correction
    status: int = 0  # the C's <NAME>_STATUS_* bits


def _ctrl_u(d: MimoDesign, key: str) -> np.ndarray:
    return np.broadcast_to(np.asarray(getattr(d.spec.controller, key), dtype=float), (d.mm.m,)).astype(float)


def equilibrium_state(d: MimoDesign, u: np.ndarray) -> np.ndarray:
    """x_i = (I - A_i)^-1 (B_i u + a_i) of every partial model (0 where I - A_i is singular)."""
    a, _ = mimo_offsets(d.spec)
    out = []
    for m, ai in zip(d.spec.partial_models, a):
        M = np.eye(m.n) - m.A
        out.append(np.linalg.solve(M, m.Bm @ u + ai) if abs(np.linalg.det(M)) > 1e-12 else np.zeros(m.n))
    return np.concatenate(out)


def equilibrium_offsets(d: MimoDesign) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per partial model (G_i, o_i) = ((I - A_i)^-1 B_i, (I - A_i)^-1 a_i), n_i x m and n_i (zeros where
    I - A_i is singular): the equilibrium x_i = G_i u + o_i under a constant u that a reset takes."""
    a, _ = mimo_offsets(d.spec)
    G, o = [], []
    for m, ai in zip(d.spec.partial_models, a):
        M = np.eye(m.n) - m.A
        regular = abs(np.linalg.det(M)) > 1e-12
        G.append(np.linalg.solve(M, m.Bm) if regular else np.zeros((m.n, m.inputs)))
        o.append(np.linalg.solve(M, ai) if regular else np.zeros(m.n))
    return G, o


def initial_state_mimo(d: MimoDesign) -> MimoState:
    """The state at k = 0. Decided for MIMO (docs/method.md, "MIMO"): the observer starts at the
    multimodel's equilibrium under u(-1) = u_initial with f-hat = 0, z(0) = x-bar_eq + E-bar (y_eq - c),
    so that a plant at rest there is estimated exactly from k = 0 (the SISO z(0) = 0 attributes the
    whole first output to the fault); e_i(-1) = 0, controller 0 applied, J(-1) as in SISO."""
    mm, sup = d.mm, d.spec.supervisor
    u0 = _ctrl_u(d, "u_initial")
    x_eq = equilibrium_state(d, u0)
    xbar = np.concatenate([x_eq, np.zeros(mm.q)])
    mu = activations_mimo(u0, mm.centers, mm.sigma)
    _, c0 = mimo_offsets(d.spec)
    y_eq = sum(mu[i] * (mm.Ccf[i] @ x_eq + c0[i]) for i in range(mm.Nm))
    c = sum(mu[i] * c0[i] for i in range(mm.Nm))
    z = xbar + d.observer.Ebar @ (y_eq - c)
    J = np.zeros(mm.Nm) if uses_cost(sup.criterion) else 1.0 - mu
    return MimoState(z, np.zeros((mm.Nm, len(mm.tracked))), u0, np.zeros(mm.q), 0, sup.dwell, np.zeros(mm.Nm), J,
                     np.zeros((STATE_SIZE, mm.q)), iso=np.zeros((ISO_SIZE, mm.q)), ref_valid=np.zeros(len(mm.tracked)),
                     corr_prev=np.zeros(mm.q))


def reset_state_mimo(d: MimoDesign, y_meas: np.ndarray, u_applied: np.ndarray) -> MimoState:
    """A bumpless re-initialisation at the measured y (p) and the applied u (m), the C's ``<name>_reset``
    (the SISO ``reference.reset_state`` in vector form): every partial model at its equilibrium under u,
    f-hat = F^+ (y - sum_i mu_i(u) (C_i x_i + c0_i)) (least squares; exact for p = q), z = x-hat + E-bar (y - c),
    the controller of the largest activation applied, the integrators set so that every law gives u,
    e_i = K_ei^+ (u0_i + K_xi x0_i - K_xi x_i - u) (``transfer: none``: the applied law's for all), the
    criteria and detectors cleared, the baselines at f-hat, the previous and the last valid reference
    taken as y. Each u_l is taken within [u_min,l, u_max,l] (+-inf: the limit, NaN: u_min,l); a y entry
    that is not a valid reading or a u entry that is not finite leaves STATE_INVALID latched."""
    mm, spec = d.mm, d.spec
    y = np.asarray(y_meas, dtype=float)
    ua = np.asarray(u_applied, dtype=float)
    u_min, u_max = _ctrl_u(d, "u_min"), _ctrl_u(d, "u_max")
    valid = bool(np.all(np.abs(y) <= spec.controller.input_limit) and np.all(np.isfinite(ua)))
    u = np.where(np.isnan(ua), u_min, np.clip(ua, u_min, u_max))
    s = initial_state_mimo(d)
    mu = activations_mimo(u, mm.centers, mm.sigma)
    _, c0 = mimo_offsets(spec)
    G, o = equilibrium_offsets(d)
    x = np.concatenate([Gi @ u + oi for Gi, oi in zip(G, o)])
    y_model = sum(mu[i] * (mm.Ccf[i] @ x + c0[i]) for i in range(mm.Nm))
    c = sum(mu[i] * c0[i] for i in range(mm.Nm))
    f0 = np.linalg.pinv(mm.F) @ (y - y_model)
    z = np.concatenate([x, f0]) + d.observer.Ebar @ (y - c)
    a = int(np.argmax(mu))
    e = np.array([_pinv(g.k_e) @ (_law_offset(m, g) - g.k_x @ x[blk] - u)
                  for g, blk, m in zip(d.bank, mm.blocks, spec.partial_models)])
    if spec.supervisor.transfer != "bumpless":
        e = np.tile(e[a], (mm.Nm, 1))
    J = s.J if uses_cost(spec.supervisor.criterion) else 1.0 - mu
    det = s.det.copy()
    det[0:3, :] = f0  # b, b_s, b_f at f-hat
    yt = y[list(mm.tracked)]
    return dataclasses.replace(s, z=z, e=e, u_prev=u, f_hat=f0, active=a, J=J, det=det, ref_prev=yt.copy(),
                               ref_valid=yt.copy(), invalid=not valid)


def _law_offset(m, g) -> np.ndarray | float:
    """u0_i + K_xi x0_i of a model at an operating point (0 otherwise): the constant of its law (46)."""
    if not m.affine:
        return 0.0
    return np.asarray(m.operating_point.u, dtype=float) + g.k_x @ m.operating_point.x


def _state_finite(s: MimoState) -> bool:
    parts = [s.z, s.e, s.u_prev, s.f_hat, s.S, s.J, s.det, [s.changes]]
    parts += [a for a in (s.ref_prev, s.iso, s.ref_valid, s.corr_prev) if a is not None]
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=float)))) for a in parts)


def _invalid_output(d: MimoDesign, s: MimoState) -> tuple[MimoState, MimoOutput]:
    """A corrupted state (STATE_INVALID, latched until a valid reset): u_safe, no estimate output (0),
    the last applied controller's index if in range; the state left as found."""
    mm = d.mm
    u_safe = np.broadcast_to(np.asarray(d.spec.controller.safe_input, dtype=float), (mm.m,)).astype(float)
    active = s.active if 0 <= s.active < mm.Nm else 0
    out = MimoOutput(u_safe, np.zeros(mm.q), active, np.zeros(mm.n + mm.q), np.zeros((mm.Nm, mm.m)), np.zeros(mm.Nm),
                     False, False, s.detected_prev, np.zeros(mm.q), STATUS_STATE_INVALID)
    return dataclasses.replace(s, invalid=True), out


def controller_track_mimo(d: MimoDesign, s: MimoState, y: np.ndarray, u_applied: np.ndarray, ftc: str = "always"
                          ) -> tuple[MimoState, MimoOutput]:
    """One sample of manual mode, the C's ``<name>_track`` (module docstring): u(k) = u_applied, each entry
    within its limits (a NaN or infinite one: u_l(k-1), INPUT_INVALID); the supervisor keeps its rule,
    the detectors see the last valid reference, and the first automatic sample after it gives u_applied
    but for the change of x-hat and y~ in one sample."""
    return _sample(d, s, y, u_applied, ftc, manual=True)


def spare_inputs(m: int, p_t: int, criterion: str, u_sel: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> bool:
    """m > p_t inputs, a switched law (not the blend), and at least p_t of its inputs inside their limits:
    the free inputs can still bring the p_t tracked outputs to their references, so neither the
    conditional integration nor the back-calculation of the applied law may act on the saturated ones
    (they would hold a steady offset: docs/method.md, "MIMO anti-windup"). Always False when m = p_t,
    whose loop is as before."""
    if m <= p_t or criterion == "blend":
        return False
    return int(np.count_nonzero((u_sel > u_max) | (u_sel < u_min))) <= m - p_t


def _pinv(M: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(M)


def controller_step_mimo(d: MimoDesign, s: MimoState, y: np.ndarray, y_ref: np.ndarray, ftc: str = "always"
                         ) -> tuple[MimoState, MimoOutput]:
    """One sample k of the MIMO controller (module docstring); ``ftc`` 'always', 'off' or 'gated';
    ``y_ref`` the references of the tracked outputs (p_t)."""
    return _sample(d, s, y, y_ref, ftc, manual=False)


def _sample(d: MimoDesign, s: MimoState, y_in: np.ndarray, second: np.ndarray, ftc: str, manual: bool
            ) -> tuple[MimoState, MimoOutput]:
    """Blocks 0-8 of one sample: ``second`` is y_c(k) (automatic) or the applied u (manual)."""
    mm, ctrl, sup = d.mm, d.spec.controller, d.spec.supervisor
    n, T, Nm = mm.n, mm.T, mm.Nm
    a_off, c0 = mimo_offsets(d.spec)
    u_min, u_max = _ctrl_u(d, "u_min"), _ctrl_u(d, "u_max")

    # 0. guard: a corrupted state; invalid readings and references
    if s.invalid or not _state_finite(s):
        return _invalid_output(d, s)
    y_in = np.asarray(y_in, dtype=float)
    second = np.asarray(second, dtype=float)
    y_ok = bool(np.all(np.abs(y_in) <= ctrl.input_limit))  # False for NaN
    ref_valid = s.ref_valid if s.ref_valid is not None else np.zeros(len(mm.tracked))
    u_man = s.u_prev
    if manual:
        fin = np.abs(second) < np.inf
        u_man = np.where(fin, np.clip(second, u_min, u_max), s.u_prev)
        second_ok = bool(np.all(fin))
        y_ref = ref_valid  # the detectors and the integrators see the last valid reference
    else:
        fin = np.abs(second) <= ctrl.input_limit
        y_ref = np.where(fin, second, ref_valid)
        ref_valid = y_ref
        second_ok = bool(np.all(fin))
    hold = 0 if y_ok else min(s.hold + 1, ctrl.max_hold)
    lost = s.lost or hold >= ctrl.max_hold
    mu_prev = activations_mimo(s.u_prev, mm.centers, mm.sigma)
    c_prev = sum(mu_prev[i] * c0[i] for i in range(Nm))

    # 1. x-hat(k) = z(k) - E-bar (y(k) - c(k)), eq. (14); a lost sample: [z_x(k); f-hat(k-1)] and the
    #    prediction as y(k)
    if y_ok:
        xhat = s.z - d.observer.Ebar @ (y_in - c_prev)
        y = y_in
    else:
        xhat = np.concatenate([s.z[:n], s.f_hat])
        c_lost = [mm.Ccf[i][:, :n] @ xhat[:n] + c0[i] for i in range(Nm)]
        y = mm.F @ xhat[n:] + sum(mu_prev[i] * c_lost[i] for i in range(Nm))
    f_hat = xhat[n:]

    # 2. detectors and regulated output, eqs. (47)-(49); a lost sample: the detectors wait
    changes, ref_prev = s.changes, s.ref_prev
    det_next, detected, iso_next = s.det, np.zeros(mm.q, dtype=int), s.iso
    ds = d.spec.detector
    if ftc == "gated" and not y_ok:
        comp = s.corr_prev if s.corr_prev is not None else np.zeros(mm.q)
        detected = np.array([(s.detected_prev >> j) & 1 for j in range(mm.q)], dtype=int)
    elif ftc == "gated":
        changed = ref_prev is not None and float(np.max(np.abs(y_ref - ref_prev))) > ds.reference_tolerance
        changes = s.changes + (1.0 if changed else 0.0)
        ref_prev = y_ref.copy()
        det_next, detected, comp = step_detectors(d.detector, s.det, f_hat, y, changes)
        if ds.confirm > 0:  # the isolation gate: a sensor fault alone keeps its bit and its correction
            iso_next, detected, kept = isolate(s.iso, detected, deviations(s.det, f_hat, detected, comp), ds.confirm,
                                               ds.confirm_drift, ds.confirm_spread)
            comp = np.where(kept == 1, comp, 0.0)
    else:
        comp = f_hat if ftc == "always" else np.zeros(mm.q)
        if y_ok:  # the reference seen (a reference change restarts the detectors' settle in gated mode)
            changed = ref_prev is not None and float(np.max(np.abs(y_ref - ref_prev))) > ds.reference_tolerance
            changes = s.changes + (1.0 if changed else 0.0)
            ref_prev = y_ref.copy()
    y_tilde = y - mm.F @ comp
    yt = y_tilde[list(mm.tracked)]

    # 3. integral errors, eq. (4), one per tracked output
    delta_e = T * (y_ref - yt)
    e_new = s.e + delta_e[None, :]

    # 4. local laws, eq. (46)
    u_i = np.empty((Nm, mm.m))
    for i, (g, blk, m) in enumerate(zip(d.bank, mm.blocks, d.spec.partial_models)):
        u_i[i] = -g.k_x @ xhat[blk] - g.k_e @ e_new[i]
        if m.affine:
            u_i[i] += np.asarray(m.operating_point.u, dtype=float) + g.k_x @ m.operating_point.x

    # 5. supervisor, anti-windup, saturation (52), transfer
    best = int(np.argmin(s.J))
    if sup.criterion == "blend":
        active, since = best, s.since
        u_sel = mu_prev @ u_i
        ke_sel = sum(mu_prev[i] * d.bank[i].k_e for i in range(Nm))
    else:
        switch = best != s.active and s.J[best] < (1.0 - sup.hysteresis) * s.J[s.active] and s.since >= sup.dwell
        active = best if switch else s.active
        since = 1 if switch else min(s.since + 1, sup.dwell)
        u_sel, ke_sel = u_i[active], d.bank[active].k_e
    if manual:  # u(k) = u_applied; every law gives it one sample ahead at the last valid reference
        windup = saturated = False
        u_law, u = u_i, u_man
        e_next = np.array([e_new[i] + _pinv(g.k_e) @ (u_i[i] - u) - delta_e for i, g in enumerate(d.bank)])
        if sup.transfer != "bumpless":  # transfer none: the applied law's for every integrator
            e_next = np.tile(e_next[active], (Nm, 1))
    else:
        u_held = u_sel + ke_sel @ delta_e  # the applied law with e(k) = e(k-1)
        windup = bool(np.any(((u_held > u_max) & (u_sel > u_held)) | ((u_held < u_min) & (u_sel < u_held))))
        # m > p_t: while at least p_t inputs are inside their limits they can still track, so the
        # increment is kept and the applied law is not back-calculated onto its saturated inputs
        free = spare_inputs(mm.m, len(mm.tracked), sup.criterion, u_sel, u_min, u_max)
        windup = windup and not free
        e_int = s.e.copy() if windup else e_new
        u_law = u_i + np.array([g.k_e @ delta_e for g in d.bank]) if windup else u_i
        u_unsat = u_held if windup else u_sel
        u_safe = np.broadcast_to(np.asarray(ctrl.safe_input, dtype=float), (mm.m,)).astype(float)
        u = u_safe if lost else np.clip(u_unsat, u_min, u_max)
        saturated = bool(np.any((u_unsat > u_max) | (u_unsat < u_min)))
        if lost:  # a lost sensor holds the integrators until a reset
            e_next = s.e.copy()
        elif sup.transfer == "bumpless":
            e_next = np.array([e_int[i] + _pinv(g.k_e) @ (u_law[i] - u) for i, g in enumerate(d.bank)])
            if free:
                e_next[active] = e_int[active]
        else:
            e_next = e_int

    # 6. per-model signals of sample k
    mu_now = activations_mimo(u, mm.centers, mm.sigma)
    c = [mm.Ccf[i][:, :n] @ xhat[:n] + c0[i] for i in range(Nm)]
    w = mm.Abar @ xhat + mm.Bbar @ u + np.concatenate([np.concatenate(a_off), np.zeros(mm.q)])

    # 7. criteria J_i(k): Euclidean norm of the vector errors
    S_next, J_next = s.S, 1.0 - mu_now
    if uses_cost(sup.criterion):
        if sup.criterion == "prediction":
            e_p = [y_tilde - ci for ci in c]
        else:
            e_p = [_pinv(g.k_e) @ (u - ul) / T + yt - y_ref for ul, g in zip(u_law, d.bank)]
        sq = np.array([float(ep @ ep) for ep in e_p])
        S_next = np.exp(-sup.delta) * s.S + sq
        J_next = sup.zeta * sq + sup.beta * S_next  # eq. (50)

    # 8. observer update, eq. (25) factored
    C_next = sum(mu_now[i] * mm.Cbar[i] for i in range(Nm))
    y_now = mm.F @ f_hat + sum(mu_prev[i] * c[i] for i in range(Nm))
    z_next = w + d.observer.Ebar @ (C_next @ w) + d.observer.Kbar @ (y - y_now)

    recover = max(s.recover - 1, 0) if y_ok else recovery_samples(d)  # type: ignore[arg-type]
    mask = int(sum(int(v) << j for j, v in enumerate(detected)))
    s_next = MimoState(z_next, e_next, u, f_hat.copy(), active, since, S_next, J_next, det_next, ref_prev, changes,
                       iso_next, hold, lost, False, recover, np.array(ref_valid, dtype=float), comp.copy(), mask)
    held = windup or (sup.transfer == "bumpless" and saturated)
    status = (STATUS_SATURATED * saturated + STATUS_INTEGRATOR_HELD * held + STATUS_SENSOR_LOST * lost
              + STATUS_INPUT_INVALID * (not (y_ok and second_ok)) + STATUS_ESTIMATE_INVALID * (not y_ok or recover > 0))
    out = MimoOutput(u, f_hat.copy(), active, xhat, u_i, J_next, saturated, windup, mask, comp.copy(), int(status))
    # 9. estimates that overflowed in this sample: STATE_INVALID now, no infinite estimate output
    if not all(bool(np.all(np.isfinite(a))) for a in (xhat, u_i, J_next)):
        return _invalid_output(d, s_next)
    return s_next, out


@dataclass
class MimoTrajectory:
    """One MIMO closed-loop run, one row per sample k (vectors as 2-D arrays)."""

    y_ref: np.ndarray  # steps x p_t
    y_meas: np.ndarray  # steps x p
    y_true: np.ndarray  # steps x p
    u: np.ndarray  # steps x m
    f: np.ndarray  # steps x q
    f_hat: np.ndarray  # steps x q
    active: np.ndarray  # steps
    xhat: np.ndarray  # steps x (n + q)
    x: np.ndarray  # steps x n
    meta: dict = field(default_factory=dict)
    detected: np.ndarray | None = None  # steps: the bit mask of the faults detected (gated runs)
    correction: np.ndarray | None = None  # steps x q: the fault correction subtracted from y (block 2)

    @property
    def steps(self) -> int:
        return len(self.active)

    def columns(self) -> dict[str, np.ndarray]:
        """CSV columns: k, y_ref_j, y_meas_j, y_true_j, u_j, f_j, f_hat_j, active, xhat_j, x_j."""
        cols: dict[str, np.ndarray] = {"k": np.arange(self.steps)}
        for name in ("y_ref", "y_meas", "y_true", "u", "f", "f_hat"):
            a = getattr(self, name)
            cols.update({f"{name}_{j}": a[:, j] for j in range(a.shape[1])})
        cols["active"] = self.active
        if self.detected is not None:
            cols["detected"] = self.detected
        cols.update({f"xhat_{j}": self.xhat[:, j] for j in range(self.xhat.shape[1])})
        cols.update({f"x_{j}": self.x[:, j] for j in range(self.x.shape[1])})
        return cols


def _as_columns(a: np.ndarray, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, 1) * np.ones((1, width)) if a.ndim == 1 else a


def simulate_mimo(d: MimoDesign, scenario: Scenario, ftc: str = "always", plant: MimoPlant | None = None
                  ) -> MimoTrajectory:
    """The reference closed loop of a scenario against the multimodel itself, or ``plant`` (anything with
    ``initial_state(scenario)``, ``output(x, u_prev)`` and ``update(x, u)``, as :class:`MimoPlant`)."""
    if ftc == "gated" and d.detector is None:
        raise ValueError("compensation 'gated' needs a calibrated detector (a spec with compensation: gated)")
    mm = d.mm
    plant = plant or MimoPlant(mm)
    steps = scenario.steps
    y_ref = _as_columns(scenario.reference_signal(), len(mm.tracked))
    f = _as_columns(scenario.fault_signal(), mm.q)
    dist = _as_columns(scenario.disturbance_signal(), mm.m)
    noise = _as_columns(scenario.noise_signal(mm.p), mm.p)
    x = plant.initial_state(scenario)
    s = initial_state_mimo(d)
    rows: dict[str, list] = {k: [] for k in ("y_meas", "y_true", "u", "f_hat", "active", "xhat", "x", "detected",
                                             "correction")}
    for k in range(steps):
        y_true = plant.output(x, s.u_prev)
        y_meas = y_true + mm.F @ f[k] + noise[k]
        rows["x"].append(x)
        s, out = controller_step_mimo(d, s, y_meas, y_ref[k], ftc)
        x = plant.update(x, out.u + dist[k])
        for key, v in (("y_meas", y_meas), ("y_true", y_true), ("u", out.u), ("f_hat", out.f_hat),
                       ("active", out.active), ("xhat", out.xhat), ("detected", out.detected),
                       ("correction", out.correction)):
            rows[key].append(v)
    return MimoTrajectory(y_ref, np.array(rows["y_meas"]), np.array(rows["y_true"]), np.array(rows["u"]), f,
                          np.array(rows["f_hat"]), np.array(rows["active"], dtype=int), np.array(rows["xhat"]),
                          np.array(rows["x"]), {"backend": "python", "scenario": scenario.name, "ftc": ftc},
                          np.array(rows["detected"], dtype=int) if ftc == "gated" else None,
                          np.array(rows["correction"]))
