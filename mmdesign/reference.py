"""Stage 4: certified design -> the Python reference closed loop (CasADi functions).

:func:`controller_step` is the symbolic controller that the generated C must
reproduce sample by sample, in the same named blocks and the same order as
``<name>_step`` in templates/controller.c.j2. One call is one sample k
(docs/method.md, "timing"):

1. estimate: x-hat(k) = z(k) - E-bar y(k) .................................. eq. (14)
2. detector and regulated output: y~(k) = y(k) - F f-hat(k) (always),
   y(k) (off), y(k) - F (f-hat(k) - b_s) while a fault is detected (gated) ..... eqs. (47)-(49)
3. integral errors e_i(k) = e_i(k-1) + T (y_c(k) - y~(k)), one per controller .... eqs. (4), (48)
4. laws: u_i(k) = -k_xi x-hat_i(k) - k_ei e_i(k) for every controller i ....... eqs. (6), (46)
5. supervisor: the rule of ``supervisor.criterion`` picks active(k) from J(k-1)
   (argmin, with hysteresis and dwell) or blends the laws; u(k) = sat(u_active(k)),
   the increment of step 3 skipped when the applied law without it is already beyond a
   limit and the increment pushes it further (conditional integration); with
   ``transfer: bumpless`` every integrator is then back-calculated so that its law
   gives the applied u(k) (Hanus conditioning), with ``none`` they stay one shared e
6. per-model signals: mu(nu_k) = mu(u(k)), c_i = C_i x-hat_i(k), w = A-bar x-hat(k) + B-bar u(k)
7. criteria J_i(k) of the rule: 1 - mu_i(u(k)), or (50) of the prediction error
   y~(k) - C_i x-hat_i(k), or (50) of the fictitious tracking error (51)
8. observer update, factored eq. (25): z(k+1) = P(k+1) w + K-bar (y(k) - C-bar(k) x-hat(k)),
   P(k+1) = I + E-bar C-bar(k+1) of rank one

Guard (issue 21, docs/firmware.md "Sensor loss and state integrity"): a y(k) that is NaN or beyond
+-input_limit is replaced by the prediction C-bar(k) x-hat(k), x-hat(k) = [z(k); the last f-hat]
(no innovation, detector held); an invalid y_c(k) by the last valid one; controller.max_hold lost
samples in a row give u_safe and a latched SENSOR_LOST; a non-finite state gives u_safe and a
latched STATE_INVALID (finite but huge values would overflow inside the observer).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import casadi as ca
import numpy as np

from . import progress
from .codes import (MODES, STATUS_ESTIMATE_INVALID, STATUS_INPUT_INVALID, STATUS_INTEGRATOR_HELD, STATUS_SATURATED,
                    STATUS_SENSOR_LOST, STATUS_STATE_INVALID)
from .design import Design
from .design.lq import law_offset
from .detector import STATE_SIZE, step_detector
from .model import activation_function, activations, initial_plant_state, plant_functions
from .spec import Scenario
from .switching import uses_cost



def mode_code(mode: bool | str) -> int:
    """Compensation mode as the code of the step's ``ftc`` input: True/'always' 1, False/'off' 0,
    'gated' 2."""
    if isinstance(mode, str):
        return MODES[mode]
    return 1 if mode else 0


def modes(d: Design) -> tuple[str, ...]:
    """The compensation modes a design supports: gated only with a calibrated detector."""
    return ("always", "off", "gated") if d.detector is not None else ("always", "off")


GUARD_SIZE = 5


@dataclass(frozen=True)
class StateLayout:
    """Where each piece of the controller state sits in the flat state vector."""

    n: int
    Nm: int
    nh: int = 0  # oscillator states of observer.harmonics, after f in z

    @property
    def z(self) -> slice:
        """z = [x_cf; f; w]: N1 = n + 1 + nh entries."""
        return slice(0, self.n + 1 + self.nh)

    @property
    def e(self) -> slice:
        """The integral errors e_i(k-1) of the controllers (all equal with ``transfer: none``)."""
        return slice(self.z.stop, self.z.stop + self.Nm)

    @property
    def u_prev(self) -> int:
        return self.z.stop + self.Nm

    @property
    def f_hat(self) -> int:
        return self.u_prev + 1

    @property
    def active(self) -> int:
        return self.u_prev + 2

    @property
    def since(self) -> int:
        return self.u_prev + 3

    @property
    def S(self) -> slice:
        return slice(self.u_prev + 4, self.u_prev + 4 + self.Nm)

    @property
    def J(self) -> slice:
        return slice(self.u_prev + 4 + self.Nm, self.u_prev + 4 + 2 * self.Nm)

    @property
    def det(self) -> int:
        """Detector: its STATE_SIZE entries from here (mmdesign.detector)."""
        return self.u_prev + 4 + 2 * self.Nm

    @property
    def guard(self) -> int:
        """Guard block (issue 21): invalid samples of y in a row, sensor lost, state invalid, samples
        left until the estimate counts as re-converged, the last valid reference (GUARD_SIZE
        entries from here)."""
        return self.det + STATE_SIZE

    @property
    def size(self) -> int:
        return self.guard + GUARD_SIZE


def layout(d: Design) -> StateLayout:
    """The state layout of a design (with its harmonic oscillators, if any)."""
    return StateLayout(d.mm.n, d.mm.Nm, d.mm.nh)


def initial_state(d: Design) -> np.ndarray:
    """State at k = 0: z(0) = 0, e_i(-1) = 0, u(-1) = u_initial, controller 0 applied and free to
    switch (its dwell counter full), J(-1) = 0, or 1 - mu(u(-1)) for the activation rules."""
    lay = layout(d)
    s = np.zeros(lay.size)
    s[lay.u_prev] = d.spec.controller.u_initial
    s[lay.since] = d.spec.supervisor.dwell
    if not uses_cost(d.spec.supervisor.criterion):
        mu0 = activations(ca.DM(d.spec.controller.u_initial), d.mm.centers, d.mm.sigma)
        s[lay.J] = 1.0 - np.array(mu0, dtype=float).ravel()
    return s


def recovery_samples(d: Design) -> int:
    """Samples after the sensor comes back during which the estimate counts as not re-converged:
    the certified bound of the observer error, which contracts by sqrt(1 - 2 alpha) per sample
    (eq. (23)), falls 100-fold in this many samples."""
    rate = float(np.sqrt(1.0 - 2.0 * d.observer.alpha))
    return max(1, int(np.ceil(np.log(100.0) / -np.log(rate))))


def reset_state(d: Design, y_meas: float, u_applied: float) -> np.ndarray:
    """The state of a bumpless re-initialisation at the measured y and the applied u (the C's
    ``<name>_reset``): every partial model at its equilibrium under u, x_i = (I - A_i)^-1 (B_i u + a_i)
    (0 where A_i has an eigenvalue 1; a_i = 0 but for a model at an operating point); f-hat =
    (y - sum_i mu_i(u) (C_i x_i + c0_i)) / F; the controller of the largest activation applied, the
    integrators set so that the laws give u (``transfer: none``: the applied law's); criteria
    (1 - mu(u) for the activation rules), detector and guard cleared, the detector's baseline at f-hat.
    u is taken within [u_min, u_max]; a y that is not a valid reading or a u that is not finite leaves the
    state invalid (STATE_INVALID latched, as the C: u then u_min)."""
    mm, models = d.mm, d.spec.partial_models
    ctrl = d.spec.controller
    lay = layout(d)
    s = initial_state(d)
    valid = bool(abs(y_meas) <= ctrl.input_limit and np.isfinite(u_applied))
    u_applied = float(np.clip(u_applied, ctrl.u_min, ctrl.u_max)) if np.isfinite(u_applied) else \
        (ctrl.u_max if u_applied > 0 else ctrl.u_min) if np.isinf(u_applied) else ctrl.u_min
    mu = np.array(activation_function(mm)(u_applied), dtype=float).ravel()
    x = np.concatenate([equilibrium_gain(m) * u_applied + (equilibrium_offset(m) if m.affine else 0.0)
                        for m in models])
    c0 = [m.c0 if m.affine else 0.0 for m in models]
    y_model = sum(mu[i] * (float(m.C @ x[blk]) + c0[i]) for i, (m, blk) in enumerate(zip(models, mm.blocks)))
    y_off = sum(mu[i] * c0[i] for i in range(mm.Nm))
    f0 = (y_meas - y_model) / mm.F
    s[lay.z] = np.concatenate([x, [f0 + float(d.observer.Ebar[mm.n]) * (y_meas - y_off)], np.zeros(mm.nh)])
    a = int(np.argmax(mu))
    e = [-(u_applied - (law_offset(g, m) if m.affine else 0.0) + float(g.k_x @ x[blk])) / g.k_e
         for g, blk, m in zip(d.bank, mm.blocks, models)]  # law i gives u
    s[lay.e] = e if d.spec.supervisor.transfer == "bumpless" else e[a]  # none: one shared e, the applied law's
    s[lay.u_prev], s[lay.f_hat], s[lay.active] = u_applied, f0, a
    if not uses_cost(d.spec.supervisor.criterion):
        s[lay.J] = 1.0 - mu
    det = lay.det
    s[det:det + 3] = f0  # b, b_s, b_f
    s[det + 8] = y_meas  # the previous reference: unknown, taken as y
    s[lay.guard + 4] = y_meas  # the last valid reference, likewise
    if not valid:
        s[lay.guard + 2] = 1.0  # STATE_INVALID until a valid reset
    return s


def equilibrium_offset(m) -> np.ndarray:
    """(I - A_i)^-1 a_i, the equilibrium states that the affine term of a model at an operating point
    adds; 0 when I - A_i is singular."""
    M = np.eye(m.n) - m.A
    if abs(np.linalg.det(M)) < 1e-12:
        return np.zeros(m.n)
    return np.linalg.solve(M, m.a)


def equilibrium_gain(m) -> np.ndarray:
    """(I - A_i)^-1 B_i, the states of partial model i per unit of a constant u; 0 when I - A_i is
    singular (an integrating model has no equilibrium)."""
    M = np.eye(m.n) - m.A
    if abs(np.linalg.det(M)) < 1e-12:
        return np.zeros(m.n)
    return np.linalg.solve(M, m.B)


def controller_step(d: Design) -> ca.Function:
    """The controller of one sample k as a CasADi SX function (see the module docstring).

    ``step(s, y_meas, y_ref, ftc) -> (s_next, u, f_hat, active, status, xhat, u_i, J, detected)``;
    ``ftc`` is the compensation mode code (:data:`MODES`): 1 the paper's always-on compensation,
    0 the nominal bank (--no-ftc), 2 compensation gated by the fault detector.
    """
    return _controller(d, manual=False)


def controller_track(d: Design) -> ca.Function:
    """One sample of manual mode, the C's ``<name>_track`` (docs/firmware.md, "Manual mode"):
    ``track(s, y_meas, u_applied, ftc) -> (s_next, u, f_hat, active, status, xhat, u_i, J, detected)``.

    The blocks of :func:`controller_step` run with u(k) = u_applied (the u the operator or an outer
    loop applied) instead of the supervisor's: the observer predicts with it, the supervisor keeps
    its rule, and every integrator is back-calculated so that its law gives u_applied one sample
    ahead: law i with e_i(k) + T (y_c - y~(k)) gives u_applied, y_c the last valid reference (the
    reference of manual mode, which the detector and the criteria see too). So the first automatic
    sample after it gives u_applied but for the change of x-hat and y~ in one sample. A u_applied
    that is NaN or infinite is taken as u(k-1) (INPUT_INVALID). The outputs are those of the step,
    u the applied one."""
    return _controller(d, manual=True)


def _controller(d: Design, manual: bool) -> ca.Function:
    mm, ctrl = d.mm, d.spec.controller
    n, Nm, T, F = mm.n, mm.Nm, mm.T, mm.F
    lay = layout(d)
    s = ca.SX.sym("s", lay.size)
    y_in, ftc = ca.SX.sym("y_meas"), ca.SX.sym("ftc")
    second = ca.SX.sym("u_applied" if manual else "y_ref")
    z, u_prev, J_prev = s[lay.z], s[lay.u_prev], s[lay.J]
    e_prev = [s[lay.e][i] for i in range(Nm)]

    # 0. guard (issue 21): a y(k) that is NaN or beyond +-input_limit is a lost sample, the observer's
    # prediction C-bar(k) x-hat(k) stands in for it; an invalid y_c(k) is the last valid one
    g = s[lay.guard:lay.guard + GUARD_SIZE]
    y_ok = ca.fabs(y_in) <= ctrl.input_limit  # false for NaN
    if manual:
        second_ok = ca.fabs(second) < ca.inf  # u_applied finite, taken within the declared input range
        u_applied = ca.if_else(second_ok, ca.fmin(ca.fmax(second, ctrl.u_min), ctrl.u_max), u_prev)
        yc = g[4]  # the detector sees the last valid reference
    else:
        second_ok = ca.fabs(second) <= ctrl.input_limit
        yc = ca.if_else(second_ok, second, g[4])
    hold = ca.if_else(y_ok, 0.0, ca.fmin(g[0] + 1.0, float(ctrl.max_hold)))
    lost = ca.logic_or(g[1] > 0.5, hold >= ctrl.max_hold)  # SENSOR_LOST: u_safe, integrators held
    mu_prev = activations(u_prev, mm.centers, mm.sigma)

    # 1. x-hat(k) = z(k) - E-bar y(k), eq. (14): only the fault entry of E-bar is nonzero. Models at
    #    operating points: y(k) less the known output offsets sum_i mu_i(u(k-1)) c0_i. A lost sample
    #    keeps the last f-hat and takes y(k) = C-bar(k) x-hat(k) (with the offsets), eq. (10)
    y_est = z[n] - float(d.observer.Ebar[n]) * (y_in - _output_offset(d, mu_prev))
    xhat = ca.vertcat(z[:n], ca.if_else(y_ok, y_est, s[lay.f_hat]), z[n + 1:])  # z[n + 1:]: the oscillators
    f_hat = xhat[n]
    c_pred = _blocks(d, xhat, u_prev)[0]
    y_pred = F * f_hat
    for i in range(Nm):
        y_pred = y_pred + mu_prev[i] * c_pred[i]
    y = ca.if_else(y_ok, y_in, y_pred)

    # 2. detector and regulated output, eqs. (47)-(49): y(k) - F f-hat(k) with compensation (ftc = 1),
    #    y(k) without (0), y(k) - F (f-hat(k) - b_s) while the detector reports a fault (2, gated); the
    #    detector waits for a measurement
    q = s[lay.det:lay.det + STATE_SIZE]
    det_next, detected, comp = step_detector(d.detector, q, f_hat, y, yc)
    det_next = ca.if_else(y_ok, det_next, q)
    detected = ca.if_else(y_ok, detected, q[5])
    comp = ca.if_else(y_ok, comp, q[9])
    correction = ca.if_else(ftc == 2, comp, ca.if_else(ftc == 1, f_hat, 0.0))
    y_tilde = y - F * correction

    # 3. integral errors, eqs. (4), (48)
    delta_e = T * (yc - y_tilde)
    e_new = [e + delta_e for e in e_prev]

    # 4. local laws, eq. (46)
    u_i = _laws(d, xhat, e_new)

    # 5. supervisor: the candidate has the smallest J_i(k-1); then anti-windup by conditional
    #    integration, u(k) = sat(u_active(k)) (52), and the transfer of the integrators (manual mode:
    #    u(k) = u_applied, every integrator back-calculated to it)
    sel = _supervisor(d, J_prev, s[lay.active], s[lay.since], mu_prev, u_i)
    if manual:
        windup, saturated = ca.SX(0), ca.SX(0)
        u_law, u = u_i, u_applied
        # every law i gives u with e_i(k) + T (y_c - y~(k)), the next sample's increment at the last
        # reference: the first automatic sample gives u_applied
        e_next = [(ei + (ul - u) / gi.k_e) - delta_e for ei, ul, gi in zip(e_new, u_law, d.bank)]
        if d.spec.supervisor.transfer == "none":  # one shared e: the applied law's
            e_next = [_pick(e_next, sel.active)] * Nm
    else:
        u_held = sel.u + sel.k_e * delta_e  # the applied law with e(k) = e(k-1)
        windup = ca.logic_or(ca.logic_and(u_held > ctrl.u_max, sel.u > u_held),
                             ca.logic_and(u_held < ctrl.u_min, sel.u < u_held))
        e_int = [ca.if_else(windup, ep, en) for ep, en in zip(e_prev, e_new)]
        u_law = [ca.if_else(windup, ui + gi.k_e * delta_e, ui) for ui, gi in zip(u_i, d.bank)]
        u_unsat = ca.if_else(windup, u_held, sel.u)
        u = ca.if_else(lost, ctrl.safe_input, ca.fmin(ca.fmax(u_unsat, ctrl.u_min), ctrl.u_max))
        saturated = ca.logic_or(u_unsat > ctrl.u_max, u_unsat < ctrl.u_min)
        e_next = [ca.if_else(lost, ep, en) for ep, en in zip(e_prev, _transfer(d, e_int, u_law, u))]

    # 6. per-model signals of sample k
    mu_now = activations(u, mm.centers, mm.sigma)
    c, w, cw = _blocks(d, xhat, u)

    # 7. criteria
    S_next, J_next = _criteria(d, s[lay.S], mu_now, c, u, u_law, y_tilde, yc)

    # 8. observer update, eqs. (14), (25) factored: z(k+1) = P(k+1) w + K-bar (y(k) - C-bar(k) x-hat(k));
    #    no innovation for a lost sample (y is the prediction)
    z_next = _observer_update(d, xhat, w, c, cw, mu_prev, mu_now, y)

    # guard block: ESTIMATE_INVALID while predicting and for recovery_samples() after
    recover = ca.if_else(y_ok, ca.fmax(g[3] - 1.0, 0.0), float(recovery_samples(d)))
    s_next = ca.vertcat(z_next, *e_next, u, f_hat, sel.active, sel.since, S_next, J_next, det_next,
                        hold, lost, 0.0, recover, yc if not manual else g[4])
    # the integrator is held by conditional integration, or (bumpless) back-calculated to the limit
    held_e = ca.logic_or(windup, saturated) if d.spec.supervisor.transfer == "bumpless" else windup
    status = (saturated * STATUS_SATURATED + held_e * STATUS_INTEGRATOR_HELD + lost * STATUS_SENSOR_LOST
              + ca.logic_not(ca.logic_and(y_ok, second_ok)) * STATUS_INPUT_INVALID
              + ca.logic_or(ca.logic_not(y_ok), recover > 0.0) * STATUS_ESTIMATE_INVALID)

    # a state that is not finite (or was not, since the last _reset): u_safe, STATE_INVALID, latched; a
    # sample whose estimates overflowed (a finite but huge corrupted value) is STATE_INVALID at once.
    # No estimate of a corrupted state is output (0); the last applied controller's index, if in range.
    start_ok = g[2] < 0.5
    for i in range(lay.size):
        start_ok = ca.logic_and(start_ok, ca.fabs(s[i]) < ca.inf)
    end_ok = ca.SX(1)  # the estimates output: x-hat (f-hat with it), u_i, J
    for v in [xhat[i] for i in range(mm.N1)] + list(u_law) + [J_next[i] for i in range(Nm)]:
        end_ok = ca.logic_and(end_ok, ca.fabs(v) < ca.inf)
    flagged = lambda v: ca.vertcat(v[:lay.guard + 2], 1.0, v[lay.guard + 3:])  # noqa: E731
    state_ok = ca.logic_and(start_ok, end_ok)
    ok = lambda a, b: ca.if_else(state_ok, a, b)  # noqa: E731
    a_prev = s[lay.active]
    a_out = ca.if_else(ca.logic_and(a_prev >= 0, a_prev < Nm), a_prev, 0.0)
    outs = [ca.if_else(start_ok, ca.if_else(end_ok, s_next, flagged(s_next)), flagged(s)), ok(u, ctrl.safe_input),
            ok(f_hat, 0.0), ok(sel.active, a_out), ok(status, STATUS_STATE_INVALID), ok(xhat, ca.SX.zeros(mm.N1)),
            ok(ca.vertcat(*u_law), ca.SX.zeros(Nm)), ok(J_next, ca.SX.zeros(Nm)), ok(detected, s[lay.det + 5])]
    name = "controller_track" if manual else "controller_step"
    return ca.Function(name, [s, y_in, second, ftc], outs,
                       ["s", "y_meas", "u_applied" if manual else "y_ref", "ftc"],
                       ["s_next", "u", "f_hat", "active", "status", "xhat", "u_i", "J", "detected"])


def _pick(values: list, index: ca.SX) -> ca.SX:
    """values[index] for a symbolic index."""
    out = values[0]
    for i in range(1, len(values)):
        out = ca.if_else(index == i, values[i], out)
    return out


def _laws(d: Design, xhat: ca.SX, e: list) -> list:
    """u_i(k) = -k_xi x-hat_i(k) - k_ei e_i(k) of every controller, eq. (46); a model at an operating point
    acts on deviations, u_i = u0_i - k_xi (x-hat_i - x0_i) - k_ei e_i, with u0_i + k_xi x0_i as one constant."""
    out = []
    for g, blk, ei, m in zip(d.bank, d.mm.blocks, e, d.spec.partial_models):
        ui = -ca.dot(ca.DM(g.k_x), xhat[blk]) - g.k_e * ei
        out.append(ui + law_offset(g, m) if m.affine else ui)
    return out


def _output_offset(d: Design, mu: ca.SX) -> ca.SX | float:
    """sum_i mu_i c0_i, the known output offset of the multimodel (0 in the paper's form)."""
    models = d.spec.partial_models
    if not any(m.affine for m in models):
        return 0.0
    return sum((mu[i] * m.c0 for i, m in enumerate(models) if m.affine), ca.SX(0))


@dataclass(frozen=True)
class _Selection:
    active: ca.SX  # the applied controller's index (the dominant one when blending)
    since: ca.SX  # samples it has been applied, saturated at the dwell time
    u: ca.SX  # the applied law before saturation
    k_e: ca.SX  # its integral gain (the blend of the k_ei when blending)


def _supervisor(d: Design, J_prev: ca.SX, a_prev: ca.SX, since: ca.SX, mu_prev: ca.SX, u_i: list) -> _Selection:
    """Step 5: the candidate is the argmin of J(k-1), the first one on ties. A switching rule applies it
    if its J is below (1 - hysteresis) times the current one's and the current one has dwelt long
    enough; ``blend`` applies sum_i mu_i(u(k-1)) u_i(k) and reports the candidate (argmax mu)."""
    sup, Nm = d.spec.supervisor, d.mm.Nm
    best, cand = J_prev[0], ca.SX(0)
    for i in range(1, Nm):
        c = J_prev[i] < best
        best = ca.if_else(c, J_prev[i], best)
        cand = ca.if_else(c, i, cand)
    if sup.criterion == "blend":
        u_sel = sum((mu_prev[i] * u_i[i] for i in range(1, Nm)), mu_prev[0] * u_i[0])
        ke_sel = sum((mu_prev[i] * d.bank[i].k_e for i in range(1, Nm)), mu_prev[0] * d.bank[0].k_e)
        return _Selection(cand, since, u_sel, ke_sel)
    a_prev = ca.if_else(ca.logic_and(a_prev >= 0, a_prev < Nm), a_prev, 0)  # a corrupted index: controller 0
    J_active = J_prev[0]
    for i in range(1, Nm):
        J_active = ca.if_else(a_prev == i, J_prev[i], J_active)
    switch = ca.logic_and(ca.logic_and(cand != a_prev, best < (1.0 - sup.hysteresis) * J_active),
                          since >= sup.dwell)
    idx = ca.if_else(switch, cand, a_prev)
    since_next = ca.if_else(switch, 1.0, ca.fmin(since + 1.0, float(sup.dwell)))
    u_sel, ke_sel = u_i[0], ca.SX(d.bank[0].k_e)
    for i in range(1, Nm):
        u_sel = ca.if_else(idx == i, u_i[i], u_sel)
        ke_sel = ca.if_else(idx == i, d.bank[i].k_e, ke_sel)
    return _Selection(idx, since_next, u_sel, ke_sel)


def _transfer(d: Design, e_int: list, u_law: list, u: ca.SX) -> list:
    """End of step 5, e_i(k). ``bumpless``: back-calculated, e_i(k) = e_i + (u_i(k) - u(k)) / k_ei, so
    that law i with e_i(k) gives the applied u(k) (for the applied law, unsaturated, this is its own
    integration). ``none``: the shared integrator of the applied law, as integrated."""
    if d.spec.supervisor.transfer == "none":
        return e_int
    return [ei + (ul - u) / g.k_e for ei, ul, g in zip(e_int, u_law, d.bank)]


def _blocks(d: Design, xhat: ca.SX, u: ca.SX) -> tuple[list, list, list]:
    """Step 6, per partial model i: c_i = C_i x-hat_i(k), w_i = A_i x-hat_i(k) + B_i u(k) (A-bar is block
    diagonal, eq. (12)) and cw_i = C_i w_i; the fault entry of w is f-hat(k), eq. (11). With
    observer.harmonics, w_i also gets B_h,i d-hat(k), d-hat = sum_h w-hat_h,1(k), and w ends with the
    rotated oscillators R_h w-hat_h(k) (docs/method.md, "Harmonic disturbances")."""
    mm = d.mm
    c, w, cw = [], [], []
    d_hat = sum((xhat[b.start] for b in mm.harmonic_blocks), ca.SX(0)) if mm.nh else None
    for m, blk in zip(d.spec.partial_models, mm.blocks):
        xi = xhat[blk]
        wi = ca.mtimes(ca.DM(m.A), xi) + ca.DM(m.B).reshape((-1, 1)) * u
        if d_hat is not None:
            wi = wi + ca.DM(mm.harmonic_input[blk]).reshape((-1, 1)) * d_hat
        ci = ca.dot(ca.DM(m.C).reshape((-1, 1)), xi)
        if m.affine:  # a model at an operating point: its affine terms are known inputs, a_i of the
            wi = wi + ca.DM(m.a).reshape((-1, 1))  # state and c0_i of the output (not in C-bar(k+1) w)
            ci = ci + m.c0
        c.append(ci)
        cw.append(ca.dot(ca.DM(m.C).reshape((-1, 1)), wi))
        w.append(wi)
    w.append(xhat[mm.n])
    for b in mm.harmonic_blocks:
        w.append(ca.mtimes(ca.DM(mm.Abar[b, b]), xhat[b]))
    return c, w, cw


def _criteria(d: Design, S_prev: ca.SX, mu_now: ca.SX, c: list, u: ca.SX, u_law: list, y_tilde: ca.SX,
              yc: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Step 7, J_i(k) of the rule in use. activation and blend: 1 - mu_i(u(k)). prediction: eq. (50) of
    e_pi = y~(k) - C_i x-hat_i(k). fictitious_reference: eq. (50) of e_pi = y~(k) - y-hat_ci(k), with
    y-hat_ci of eq. (51) the reference for which law i gives the applied u; with back-calculated
    integrators this is the increments form (docs/method.md, "Supervisor")."""
    sup, Nm, T = d.spec.supervisor, d.mm.Nm, d.mm.T
    if not uses_cost(sup.criterion):
        return S_prev, ca.vertcat(*[1.0 - mu_now[i] for i in range(Nm)])
    if sup.criterion == "prediction":
        e_p = [y_tilde - ci for ci in c]
    else:
        e_p = [(u - ul) / (g.k_e * T) + y_tilde - yc for ul, g in zip(u_law, d.bank)]
    decay = float(np.exp(-sup.delta))
    S_next = [decay * S_prev[i] + e_p[i] * e_p[i] for i in range(Nm)]
    J_next = [sup.zeta * e_p[i] * e_p[i] + sup.beta * S_next[i] for i in range(Nm)]  # eq. (50)
    return ca.vertcat(*S_next), ca.vertcat(*J_next)


def _observer_update(d: Design, xhat: ca.SX, w: list, c: list, cw: list, mu_prev: ca.SX, mu_now: ca.SX,
                     y: ca.SX) -> ca.SX:
    """Step 8, eqs. (14), (25) in the equivalent form z(k+1) = P(k+1) w + K-bar (y(k) - C-bar(k) x-hat(k)),
    P(k+1) = I + E-bar C-bar(k+1): C-bar(k) from mu(u(k-1)), C-bar(k+1) from mu(u(k)), eqs. (10), (17),
    (28); only the fault entry of E-bar is nonzero, so P(k+1) changes that entry alone."""
    mm, n, Nm = d.mm, d.mm.n, d.mm.Nm
    y_now, y_next = mm.F * xhat[n], mm.F * w[Nm]  # w[Nm]: the fault entry (then the oscillators)
    for i in range(mm.Nm):
        y_now = y_now + mu_prev[i] * c[i]
        y_next = y_next + mu_now[i] * cw[i]
    w_all = ca.vertcat(*w[:Nm], w[Nm] + float(d.observer.Ebar[n]) * y_next, *w[Nm + 1:])
    innovation = y - y_now
    Kbar = d.observer.Kbar
    return ca.vertcat(*[w_all[i] + float(Kbar[i]) * innovation if Kbar[i] != 0.0 else w_all[i]
                        for i in range(mm.N1)])


def _predict(d: Design, xhat: ca.SX, u: ca.SX) -> ca.SX:
    """z(k+1) without a measurement: eq. (25) with no innovation, P(k+1) (A-bar x-hat(k) + B-bar u(k)),
    P(k+1) = I + E-bar C-bar(k+1) from mu(u(k)); x-hat(k) carries the last f-hat."""
    mm = d.mm
    E = ca.DM(d.observer.Ebar)
    mu = activations(u, mm.centers, mm.sigma)
    C_next = sum((mu[i] * ca.DM(mm.Cbar[i]).T for i in range(mm.Nm)), ca.SX.zeros(1, mm.N1))
    P = ca.DM.eye(mm.N1) + ca.mtimes(E, C_next)  # eq. (17)
    return ca.mtimes(P, ca.mtimes(ca.DM(mm.Abar), xhat) + ca.DM(mm.Bbar) * u)


class Plant(Protocol):
    """A plant for the closed loop: output y_true(x(k), u(k-1)) and update x(k+1) = f(x(k), u(k))."""

    n_states: int

    def initial_state(self, scenario: Scenario) -> np.ndarray: ...
    def output(self) -> ca.Function: ...
    def update(self) -> ca.Function: ...


@dataclass(frozen=True)
class MultimodelPlant:
    """The design's own multimodel (7) as the plant."""

    d: Design

    @property
    def n_states(self) -> int:
        return self.d.mm.n

    def initial_state(self, scenario: Scenario) -> np.ndarray:
        return initial_plant_state(self.d.spec.partial_models, scenario.x0)

    def output(self) -> ca.Function:
        return plant_functions(self.d.mm)[0]

    def update(self) -> ca.Function:
        return plant_functions(self.d.mm)[1]


@dataclass
class Trajectory:
    """One closed-loop run, one row per sample k."""

    y_ref: np.ndarray
    y_meas: np.ndarray
    y_true: np.ndarray
    u: np.ndarray
    f: np.ndarray
    f_hat: np.ndarray
    active: np.ndarray
    status: np.ndarray
    xhat: np.ndarray  # (steps, N1): estimated states, fault (column n) and oscillators
    x: np.ndarray  # (steps, n_plant): plant states
    J: np.ndarray  # (steps, Nm)
    u_i: np.ndarray  # (steps, Nm)
    meta: dict = field(default_factory=dict)
    detected: np.ndarray | None = None  # 1 where the fault detector reports a fault

    @property
    def steps(self) -> int:
        return len(self.u)

    def columns(self) -> dict[str, np.ndarray]:
        cols = {"k": np.arange(self.steps), "y_ref": self.y_ref, "y_meas": self.y_meas, "y_true": self.y_true,
                "u": self.u, "f": self.f, "f_hat": self.f_hat, "active": self.active, "status": self.status}
        if self.detected is not None:
            cols["detected"] = self.detected
        cols.update({f"xhat_{j}": self.xhat[:, j] for j in range(self.xhat.shape[1])})
        cols.update({f"x_{j}": self.x[:, j] for j in range(self.x.shape[1])})
        cols.update({f"J_{i}": self.J[:, i] for i in range(self.J.shape[1])})
        cols.update({f"u_{i}": self.u_i[:, i] for i in range(self.u_i.shape[1])})
        return cols

    def write_csv(self, path: Path) -> None:
        cols = self.columns()
        ints = {"k", "active", "status", "detected"}
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in range(self.steps):
                w.writerow([int(v[r]) if name in ints else repr(float(v[r])) for name, v in cols.items()])


def scenario_signals(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_ref, f, noise) sequences of a scenario, k = 0..steps-1."""
    return scenario.reference_signal(), scenario.fault_signal(), scenario.noise_signal()


def closed_loop_step(d: Design, plant: Plant) -> ca.Function:
    """One sample of plant + controller: ``(w, y_ref, f, noise, ftc) -> (w_next, row)``.

    w = [plant x, plant u(k-1), controller state]; row = the recorded signals of sample k.
    """
    ctrl = controller_step(d)
    nx, ns = plant.n_states, layout(d).size
    w = ca.SX.sym("w", nx + 1 + ns)
    y_ref, f, noise, ftc, dist = (ca.SX.sym(v) for v in ("y_ref", "f", "noise", "ftc", "d"))
    x, u_prev, s = w[:nx], w[nx], w[nx + 1:]
    y_true = plant.output()(x, u_prev)
    y_meas = y_true + d.mm.F * f + noise  # eq. (7): additive sensor fault
    s_next, u, f_hat, active, status, xhat, u_i, J, detected = ctrl(s, y_meas, y_ref, ftc)
    x_next = plant.update()(x, u + dist)  # d(k): the scenario's unmeasured input disturbance
    row = ca.vertcat(y_ref, y_meas, y_true, u, f, f_hat, active, status, detected, xhat, x, J, u_i)
    return ca.Function("closed_loop_step", [w, y_ref, f, noise, ftc, dist], [ca.vertcat(x_next, u, s_next), row])


def _trajectory(rows: np.ndarray, n1: int, nx: int, Nm: int, meta: dict) -> Trajectory:
    c = iter(range(rows.shape[0]))
    take = lambda k: rows[[next(c) for _ in range(k)], :].T  # noqa: E731
    y_ref, y_meas, y_true, u, f, f_hat, active, status, detected = (take(1)[:, 0] for _ in range(9))
    xhat, x, J, u_i = take(n1), take(nx), take(Nm), take(Nm)
    return Trajectory(y_ref, y_meas, y_true, u, f, f_hat, active.astype(int), status.astype(int),
                      xhat, x, J, u_i, meta, detected=detected.astype(int))


def simulate(d: Design, scenario: Scenario, ftc: bool | str = True, plant: Plant | None = None,
             noise: np.ndarray | None = None) -> Trajectory:
    """Python reference run of a scenario: the closed-loop step mapped over all samples (mapaccum).

    The samples are run in chunks of at most 2048 by one mapaccum Function (and one more for the
    remainder), the closed-loop state carried from chunk to chunk. ``noise`` replaces the scenario's
    measurement noise (NaN there is a lost sample: y_meas = NaN). Building a single mapaccum over
    the whole run costs time superlinear in its length (about 7 s for 10^5 samples); the chunks
    evaluate the same SX step on the same doubles in the same order, so the result is identical.
    """
    chunk = 2048
    plant = plant or MultimodelPlant(d)
    y_ref, f, sc_noise = scenario_signals(scenario)
    noise = sc_noise if noise is None else np.asarray(noise, dtype=float)
    dist = scenario.disturbance_signal()
    step = closed_loop_step(d, plant)
    w = np.concatenate([plant.initial_state(scenario), [d.spec.controller.u_initial], initial_state(d)])
    ftc_value = float(mode_code(ftc))
    sims: dict[int, ca.Function] = {}
    parts = []
    for k0 in progress.iterate(range(0, scenario.steps, chunk), f"simulate {scenario.name}", unit="chunk"):
        k1 = min(k0 + chunk, scenario.steps)
        if k1 - k0 not in sims:
            sims[k1 - k0] = step.mapaccum("closed_loop", k1 - k0)
        ws, rows = sims[k1 - k0](w, y_ref[None, k0:k1], f[None, k0:k1], noise[None, k0:k1], ftc_value,
                                 dist[None, k0:k1])
        parts.append(rows.full())
        w = ws[:, -1]
    return _trajectory(np.hstack(parts), d.mm.N1, plant.n_states, d.mm.Nm,
                       {"backend": "python", "scenario": scenario.name, "ftc": ftc})


class StepController(Protocol):
    """A controller driven one sample at a time (the C library through ctypes)."""

    def reset(self, ftc: bool | str) -> None: ...
    def step(self, y_meas: float, y_ref: float) -> tuple[float, float, int, int, np.ndarray, np.ndarray, np.ndarray,
                                                         int]: ...


def simulate_with(controller: StepController, d: Design, scenario: Scenario, ftc: bool | str = True,
                  plant: Plant | None = None, backend: str = "c", noise: np.ndarray | None = None) -> Trajectory:
    """Closed loop with an external controller against the same plant and signals as :func:`simulate`."""
    plant = plant or MultimodelPlant(d)
    y_ref, f, sc_noise = scenario_signals(scenario)
    noise = sc_noise if noise is None else np.asarray(noise, dtype=float)
    dist = scenario.disturbance_signal()
    out_f, upd_f = plant.output(), plant.update()
    x = plant.initial_state(scenario)
    u_prev = d.spec.controller.u_initial
    controller.reset(ftc)
    rows = []
    for k in progress.iterate(range(scenario.steps), f"simulate {scenario.name} ({backend})", unit="sample"):
        y_true = float(out_f(x, u_prev))
        y_meas = y_true + d.mm.F * f[k] + noise[k]
        u, f_hat, active, status, xhat, u_i, J, detected = controller.step(y_meas, y_ref[k])
        rows.append(np.concatenate([[y_ref[k], y_meas, y_true, u, f[k], f_hat, active, status, detected], xhat, x,
                                    J, u_i]))
        x = np.array(upd_f(x, u + dist[k])).ravel()
        u_prev = u
    return _trajectory(np.array(rows).T, d.mm.N1, plant.n_states, d.mm.Nm,
                       {"backend": backend, "scenario": scenario.name, "ftc": ftc})
