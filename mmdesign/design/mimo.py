"""Stage 3 for a MIMO spec (issue 19): LQ-integral bank with p_t integrators and the UIMO with matrix F.

* **Bank** (eqs. (4)-(6)): per partial model, K_i = [K_xi, K_ei] (m x (n_i + p_t)) of the augmented pair
  with one integrator per tracked output. The integrators need m >= p_t (at z = 1 the pair is
  stabilisable only if [[A_i - I, B_i], [C_t, 0]] has full row rank); fewer inputs are refused.
* **E-bar** (eqs. (30)-(33)) in general form: C-bar_i T-bar = T F for every i; the rank condition (31)
  asks rank(T F) = rank(T-bar) = q; then every solution of (30) is
  E-bar = -T-bar (T F)^+ - Phi [I - (T F)(T F)^+] with (33)'s pseudo-inverse. The synthesis keeps
  Phi free (S = X E_0 + Psi Pi, Psi = X Phi a variable), so (24) holds exactly and, with more
  outputs than faults, the fault-free output combinations Pi y help the observer.
* **Conditions** checked before any solve, each refused with its name: (31); for Nm >= 2 every partial
  model stable (at a vertex the other models' errors decay at their open-loop rate); for Nm = 1 the
  pair (A, Pi C) detectable (no unstable mode hidden from the fault-free outputs).
* **LMIs** (23)-(24) in X, Psi, W, certified afterwards in numpy (:func:`.certificate.certify`); badly
  scaled states are designed in balanced coordinates, as in SISO (:mod:`.scaling`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from ..errors import DesignError
from ..model_mimo import MimoMultimodel, build_mimo_multimodel
from ..spec import Spec
from .certificate import Certificate, certify
from .scaling import balanced_observer
from .uimo import KAPPA, ObserverGains, SolverFailure, bound_explanation, largest_feasible, largest_margin

RANK_TOL = 1e-9  # relative tolerance of the rank tests


@dataclass(frozen=True)
class MimoLqGain:
    """K_i = [K_xi, K_ei] (m x (n_i + p_t)) with its closed-loop poles eig(A_ai - B_ai K_i)."""

    K: np.ndarray
    poles: np.ndarray
    n: int

    @property
    def k_x(self) -> np.ndarray:
        return self.K[:, :self.n]

    @property
    def k_e(self) -> np.ndarray:
        return self.K[:, self.n:]

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))


@dataclass(frozen=True)
class MimoDesign:
    """A certified MIMO design: the counterpart of :class:`mmdesign.design.Design`; ``detector`` holds one
    calibrated detector per fault with compensation: gated (mmdesign.calibrate_mimo)."""

    spec: Spec
    mm: MimoMultimodel
    bank: tuple[MimoLqGain, ...]
    observer: ObserverGains
    certificate: Certificate
    alpha_requested: float | None
    synthesis_reason: str = ""
    detector: tuple | None = None  # tuple of mmdesign.detector.DetectorDesign, one per fault


def require_inputs(spec: Spec) -> None:
    """m >= p_t: p_t integrators need at least as many inputs."""
    m, pt = spec.inputs, len(spec.tracked)
    if m < pt:
        keep = ", ".join(str(j) for j in spec.tracked[:m])
        raise DesignError(
            f"the LQ-integral bank needs at least as many inputs as tracked outputs, and this plant has m = {m} "
            f"input(s) for {pt} tracked output(s) {list(spec.tracked)}: no gain can drive {pt} integrators "
            f"with {m} input(s). Set controller.tracked to at most {m} output(s), e.g. [{keep}] (the others "
            "stay measured for the observer), or add inputs")


def dlqr_mimo(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQ gain K = (R + B'PB)^-1 B'PA, P from the discrete Riccati equation (m x n)."""
    with np.errstate(invalid="ignore"):  # scipy's balancing casts huge factors to int, unused (design/scaling.py)
        P = solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def design_bank_mimo(mm: MimoMultimodel) -> tuple[MimoLqGain, ...]:
    """LQ gain of every augmented pair; each closed loop stable, each K_ei of full row rank p_t (every
    tracked output has integral action)."""
    spec = mm.spec
    require_inputs(spec)
    R = np.atleast_2d(np.asarray(spec.controller.R, dtype=float))  # a number only with one input
    gains = []
    for i, (A, B, Q, m) in enumerate(zip(mm.Aa, mm.Ba, spec.controller.Q, spec.partial_models)):
        try:
            K = dlqr_mimo(A, B, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(
                f"LQ design of controller {i} failed ({exc}); give the states and the integral states of "
                f"partial model {i} positive weights in controller.Q") from None
        poles = np.linalg.eigvals(A - B @ K)
        g = MimoLqGain(K, poles, m.n)
        if not np.all(np.isfinite(K)) or g.spectral_radius >= 1.0:
            raise DesignError(f"LQ controller {i} is not stabilising (spectral radius {g.spectral_radius:.6g} >= 1); "
                              "change controller.Q or controller.R")
        sv = np.linalg.svd(g.k_e, compute_uv=False)
        if sv[-1] <= 1e-12 * max(1.0, float(np.abs(K).max())):
            raise DesignError(f"LQ controller {i} has no integral action on some tracked output (K_e{i} has rank "
                              f"{int(np.sum(sv > 1e-12 * sv[0]))} < {len(spec.tracked)}); raise the integral weights")
        gains.append(g)
    return tuple(gains)


def ebar_general(mm: MimoMultimodel) -> tuple[np.ndarray, np.ndarray]:
    """(E_0, Pi) of eqs. (32)-(33): every solution of (30) is E-bar = E_0 + Phi Pi, with
    E_0 = -T-bar (C-bar_i T-bar)^+ and Pi = I - (C-bar_i T-bar)(C-bar_i T-bar)^+ (the same for every i,
    since C-bar_i T-bar = T F). Refuses a violation of the rank condition (31)."""
    CT = mm.Cbar[0] @ mm.Tbar
    for i, c in enumerate(mm.Cbar):
        if np.max(np.abs(c @ mm.Tbar - CT)) > 1e-15 * max(1.0, float(np.abs(CT).max())):
            raise DesignError(f"C-bar_{i} T-bar differs from C-bar_0 T-bar: the fault enters the partial models "
                              "differently, which the rank condition (31) of one E-bar does not cover")
    scale = max(float(np.abs(CT).max()), 1e-300)
    r_ct = int(np.linalg.matrix_rank(CT / scale, tol=RANK_TOL))
    r_t = int(np.linalg.matrix_rank(mm.Tbar / mm.T, tol=RANK_TOL))
    if r_ct != r_t:
        raise DesignError(f"the rank condition (31) fails: rank(C-bar_i T-bar) = rank(T F) = {r_ct} < rank(T-bar) = "
                          f"{r_t}; the {mm.q} fault directions (columns of fault.F) must be independent in the "
                          f"{mm.p} outputs: change fault.F")
    pinv = np.linalg.solve(CT.T @ CT, CT.T)  # eq. (33)
    E0 = -mm.Tbar @ pinv  # eq. (32) with Phi = 0
    Pi = np.eye(mm.p) - CT @ pinv
    Pi[np.abs(Pi) < 1e-15] = 0.0
    return E0, Pi


def check_observability(mm: MimoMultimodel, Pi: np.ndarray) -> None:
    """The observability conditions of the UIMO with q faults, refused by name when they fail.

    Error dynamics of model m at vertex (i, j) with m outside {i, j}: its states reach neither the output
    nor the correction, so eig(A_m) are eigenvalues of N_ij: for Nm >= 2 every A_m must be stable. For
    Nm = 1 the modes of A on or outside the unit circle must be observable from the fault-free output
    combinations Pi y (PBH: rank [z I - A; Pi C] = n): the faults take the other directions of y."""
    models = mm.spec.partial_models
    if mm.Nm >= 2:
        for i, m in enumerate(models):
            rho = float(np.max(np.abs(np.linalg.eigvals(m.A))))
            if rho >= 1.0:
                raise DesignError(
                    f"the observability condition fails: {m.label(i)} has a pole of modulus {rho:.6g} >= 1, and with "
                    f"Nm = {mm.Nm} partial models its states are unobserved at every vertex (i, j) without it, so "
                    "its error decays at its open-loop rate; every partial model must be stable")
        return
    m = models[0]
    PC = Pi @ m.Cm
    for z in np.linalg.eigvals(m.A):
        if abs(z) < 1.0 - 1e-9:
            continue
        M = np.vstack([z * np.eye(m.n) - m.A, PC])
        scale = np.abs(M).max(axis=1, keepdims=True)
        M = M / np.where(scale > 0, scale, 1.0)
        if np.linalg.matrix_rank(M, tol=RANK_TOL) < m.n:
            raise DesignError(
                f"the observability condition fails: the mode z = {complex(z):.4g} of the partial model is not "
                "observable from the fault-free outputs (the pair (A, Pi C) is not detectable, Pi = I - (T F)(T F)^+): "
                "the q sensor faults take every output direction that sees it. Measure another output or use "
                "fewer fault columns in fault.F")


def solve_lmi_mimo(mm: MimoMultimodel, alpha: float, E0: np.ndarray | None = None,
                   Pi: np.ndarray | None = None) -> ObserverGains | None:
    """(23)-(24) with S = X E_0 + Psi Pi (so (24) holds for every Psi), in X, Psi and W; None when no
    positive margin exists at ``alpha``."""
    import cvxpy as cp

    if E0 is None or Pi is None:
        E0, Pi = ebar_general(mm)
    N = mm.n + mm.q
    X = cp.Variable((N, N), symmetric=True)
    W = cp.Variable((N, mm.p))
    t = cp.Variable()
    free = bool(np.any(Pi))
    Psi = cp.Variable((N, mm.p)) if free else None
    S = X @ E0 + (Psi @ Pi if free else 0)
    eye = np.eye(N)
    cons = [X >> eye, X << KAPPA * eye]
    for Ci in mm.Cbar:
        for Cj in mm.Cbar:
            M = X @ mm.Abar + S @ (Ci @ mm.Abar) - W @ Cj  # M_ij of (23)
            Z = cp.bmat([[(1 - 2 * alpha) * X, M.T], [M, X]])
            cons.append(0.5 * (Z + Z.T) >> t * np.eye(2 * N))
    margin = largest_margin(cons, t, X, alpha)
    if margin is None:
        return None
    Xv = 0.5 * (X.value + X.value.T)
    Sv = Xv @ E0 + (Psi.value @ Pi if free else 0.0)
    E = np.linalg.solve(Xv, Sv)  # E-bar = X^-1 S, eq. (25)
    Wv = W.value
    return ObserverGains(alpha, Xv, Sv, Wv, np.linalg.solve(Xv, Wv), E, "lmi", margin, "CLARABEL")


def design_observer_mimo(mm: MimoMultimodel) -> ObserverGains:
    """Theorem 1 at the spec's decay rate, or the largest certified one for 'max' (bisection)."""
    obs = mm.spec.observer
    E0, Pi = ebar_general(mm)
    check_observability(mm, Pi)

    def solve(mm_: MimoMultimodel, a: float) -> ObserverGains | None:
        return solve_lmi_mimo(mm_, a, E0, Pi)

    failure: SolverFailure | None = None
    if obs.decay_rate is not None:
        try:
            g = solve(mm, obs.decay_rate)
        except SolverFailure as exc:  # a numerical failure, not a proof of infeasibility: bisect
            g, failure = None, exc
        if g is not None:
            return g
    best = largest_feasible(mm, solve)
    note = f" (the solver failed: {failure})" if failure is not None else ""
    if best is None:
        raise DesignError(f"the LMIs (23)-(24) are infeasible for every decay rate{note}: {bound_explanation(mm)}; "
                          "scale the states to similar magnitudes")
    if obs.decay_rate is None:
        return best
    raise DesignError(f"the LMIs (23)-(24) are not certified at observer.decay_rate = {obs.decay_rate:g}{note}; the "
                      f"largest certified decay rate is {best.alpha:.6g}, because {bound_explanation(mm)}. Set "
                      f"observer.decay_rate below {best.alpha:.6g} or to 'max'")


def refuse_unsupported(spec: Spec) -> str:
    """What the MIMO design does not do yet (issue 19), refused before any solve; returns why lmi runs."""
    obs = spec.observer
    if obs.kind != "uimo":
        raise DesignError(f"observer.kind: {obs.kind} is not implemented for MIMO specs yet (issue 19); "
                          "use kind: uimo")
    if obs.synthesis not in ("auto", "lmi"):
        raise DesignError(f"observer.synthesis: {obs.synthesis} is not implemented for MIMO specs yet (issue 19); "
                          "use synthesis: lmi or auto")
    return "MIMO spec: the full LMIs (23)-(24) (the only MIMO synthesis so far)" if obs.synthesis == "auto" \
        else "observer.synthesis: lmi"


def synthesize_mimo(spec: Spec) -> MimoDesign:
    """Controller bank, observer gains and their numpy certificate of a MIMO spec."""
    reason = refuse_unsupported(spec)
    mm = build_mimo_multimodel(spec)
    bank = design_bank_mimo(mm)
    # badly scaled states: the observer in balanced coordinates, as in SISO (mmdesign.design.scaling)
    gains, note = balanced_observer(
        spec, lambda s: design_observer_mimo(mm if s is spec else build_mimo_multimodel(s)), mm.Abar.shape[0])
    reason += note
    cert = certify(mm, gains)
    return MimoDesign(spec, mm, bank, gains, cert, spec.observer.decay_rate, synthesis_reason=reason)
