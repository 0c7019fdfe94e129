"""The observers of ``observer.kind: pimo | filtered``: proportional-integral multiobservers on the same
decoupled multimodel as the UIMO, with the sensor fault as an integrated state (the last row of A-bar,
eq. (12), is f(k+1) = f(k)):

    x-bar-hat(k+1) = A-bar x-bar-hat(k) + B-bar u(k) + L (y(k) - C-bar(mu(u(k-1))) x-bar-hat(k)).

The first n entries of L are the proportional injection into the states, the last one the integral
injection into the fault estimate, as in the PI observers the paper compares with (section 5). This is
eq. (25) with E-bar = 0 (x-bar-hat = z, P(k+1) = I) and K-bar = L, so the reference, the C and the
verification are the UIMO's, and the vertex error matrices of the certificate, N_ij = A-bar - L C-bar_j,
are the PIMO's. Without E-bar the fault is not taken from y(k) at once: f-hat(k) is the prediction from
y(0..k-1), which lags a time-varying fault but filters measurement noise.

* ``pimo``: a common X > 0 and W = X L with, for every vertex j (the decay-rate form of (23)),
  [[(1 - 2 alpha) X, (X A-bar - W C-bar_j)'], [X A-bar - W C-bar_j, X]] > 0;
  the margin t of the blocks is maximised, I <= X <= kappa I, as in the ``lmi`` synthesis.
* ``filtered``: the same decay rate, and the smallest H2 bound for white measurement noise v in
  y = ... + v: e(k+1) = (A-bar - L C-bar_j) e(k) - L v(k), z = e_f (the fault-estimate error). With
  X A_j = X A-bar - W C-bar_j and e_f' = [0 ... 0 1], for every vertex j
  [[X, X A_j, 0], [A_j' X, (1 - 2 alpha) X, e_f], [0, e_f', 1]] > 0   (A_j' X A_j + e_f e_f' < (1 - 2 alpha) X),
  and [[gamma^2, W'], [W, X]] >= 0 (L' X L <= gamma^2), minimising gamma^2: the observability Gramian of
  every blend of the vertices is below X, so RMS(f-hat - f) <= gamma RMS(v). :func:`noise_gain_bound`
  checks every block in numpy. The L2 (H-infinity) gain is no criterion here: a constant noise is a
  sensor fault, so the gain from v to e_f is 1 at zero frequency for every stable observer.

One gain L for all partial models (not one per model): it is the K-bar slot of eq. (25), so nothing in
the generated step changes; docs/method.md ("Observer kinds") records the choice.
"""
from __future__ import annotations

import numpy as np

from ..model import Multimodel
from .uimo import KAPPA, MIN_MARGIN, ObserverGains, SolverFailure, largest_margin, solve_with_clarabel

PI_KINDS = ("pimo", "filtered")  # observer kinds of this module: E-bar = 0



def _gains(mm: Multimodel, alpha: float, X: np.ndarray, W: np.ndarray, kind: str, margin: float) -> ObserverGains:
    X = 0.5 * (X + X.T)
    zero = np.zeros(mm.N1)
    return ObserverGains(alpha, X, zero.copy(), W, np.linalg.solve(X, W), zero, kind, margin, "CLARABEL")


def solve_pimo(mm: Multimodel, alpha: float) -> ObserverGains | None:
    """The PIMO's LMIs at one alpha; None when no positive margin exists."""
    import cvxpy as cp

    N1 = mm.N1  # n + 1, and the oscillator states of observer.harmonics
    X = cp.Variable((N1, N1), symmetric=True)
    W = cp.Variable((N1, 1))
    t = cp.Variable()
    eye = np.eye(N1)
    cons = [X >> eye, X << KAPPA * eye]
    for Cj in mm.Cbar:
        M = X @ mm.Abar - W @ Cj.reshape(1, -1)
        Z = cp.bmat([[(1 - 2 * alpha) * X, M.T], [M, X]])
        cons.append(0.5 * (Z + Z.T) >> t * np.eye(2 * N1))
    margin = largest_margin(cons, t, X, alpha)
    return None if margin is None else _gains(mm, alpha, X.value, W.value[:, 0], "pimo", margin)


def solve_filtered(mm: Multimodel, alpha: float, variation: float | None = None) -> ObserverGains | None:
    """The filtered observer at one alpha: the smallest H2 bound from the fault's variation (std
    ``variation`` per sample, relative to the noise's; default the spec's ``observer.fault_variation``)
    and the noise to f-hat - f; None when infeasible."""
    import cvxpy as cp

    if variation is None:
        variation = mm.spec.observer.fault_variation
    N1 = mm.N1
    X = cp.Variable((N1, N1), symmetric=True)
    W = cp.Variable((N1, 1))
    gamma = cp.Variable((1, 1))
    eye = np.eye(N1)
    ez = fault_row(mm)  # z = e_f, the fault-estimate error
    # X >= I, X <= KAPPA I fix the scale as in the pimo LMIs. With observer.harmonics they are left out: the
    # H2 blocks fix the scale themselves (X > A_j' X A_j + e_f e_f'), and with them Clarabel stops on a
    # numerical error at every decay rate above 3.5e-4 on the numerical example (docs/method.md,
    # "Harmonic disturbances"); without harmonics they stay, so existing designs do not move
    scale = [X >> eye, X << KAPPA * eye] if not mm.nh else []
    cons = [*scale, cp.bmat([[gamma, W.T], [W, X]]) >> 0]
    # objective: L' X L (the noise) + variation^2 X_ff (the fault's random walk enters at e_f)
    # + B-bar_d' X B-bar_d (a process disturbance, observer.disturbance_input)
    for Cj in mm.Cbar:
        XA = X @ mm.Abar - W @ Cj.reshape(1, -1)
        B = cp.bmat([[X, XA, np.zeros((N1, 1))], [XA.T, (1 - 2 * alpha) * X, ez.T], [np.zeros((1, N1)), ez, np.eye(1)]])
        cons.append(0.5 * (B + B.T) >> MIN_MARGIN * np.eye(2 * N1 + 1))
    cost = gamma[0, 0] + variation * variation * X[mm.n, mm.n]
    Bd = disturbance_column(mm)
    if Bd is not None:  # a process disturbance w, e(k+1) = ... + B-bar_d w: + B-bar_d' X B-bar_d
        cost = cost + cp.trace(X @ np.outer(Bd, Bd))
    prob = cp.Problem(cp.Minimize(cost), cons)
    solve_with_clarabel(prob, alpha)
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        return None
    if X.value is None or gamma.value is None or not np.isfinite(gamma.value[0, 0]):
        raise SolverFailure(f"Clarabel returned no solution at alpha = {alpha:g} (status {prob.status})")
    g = _gains(mm, alpha, X.value, W.value[:, 0], "filtered", 0.0)
    margin = min(float(np.linalg.eigvalsh(B)[0] / np.linalg.eigvalsh(B)[-1]) for B in h2_blocks(mm, g))
    if margin <= 0:
        return None
    return ObserverGains(g.alpha, g.X, g.S, g.W, g.Kbar, g.Ebar, g.synthesis, margin, g.solver)


def fault_row(mm: Multimodel) -> np.ndarray:
    """e_f' (1 x N1): picks f out of x-bar = [x_cf; f; w] (entry n, with or without harmonics)."""
    ez = np.zeros((1, mm.N1))
    ez[0, mm.n] = 1.0
    return ez


def disturbance_column(mm: Multimodel) -> np.ndarray | None:
    """B-bar_d = [B_d,1; ...; B_d,Nm; 0; 0 (the oscillators)] of ``observer.disturbance_input``, or None."""
    bd = mm.spec.observer.disturbance_input
    return None if bd is None else np.concatenate([*[np.asarray(b, dtype=float) for b in bd],
                                                   np.zeros(mm.N1 - mm.n)])


def h2_blocks(mm: Multimodel, g: ObserverGains) -> list[np.ndarray]:
    """The decay-and-H2 blocks of every vertex (module docstring), in numpy, symmetric."""
    N1 = mm.N1
    ez = fault_row(mm)
    out = []
    for Cj in mm.Cbar:
        XA = g.X @ (mm.Abar - np.outer(g.Kbar, Cj))
        B = np.block([[g.X, XA, np.zeros((N1, 1))], [XA.T, (1 - 2 * g.alpha) * g.X, ez.T],
                      [np.zeros((1, N1)), ez, np.eye(1)]])
        out.append(0.5 * (B + B.T))
    return out


def noise_gain_bound(mm: Multimodel, g: ObserverGains) -> float | None:
    """sqrt(L' X L) when every block of :func:`h2_blocks` is positive definite in numpy: a certified
    bound on RMS(f-hat - f) / RMS(v) for white measurement noise v, at every blend of the vertices.
    None when a block fails (the solve is not trusted)."""
    if not all(np.linalg.eigvalsh(B)[0] > 0 for B in h2_blocks(mm, g)):
        return None
    return float(np.sqrt(g.Kbar @ g.X @ g.Kbar))
