"""A-posteriori certificate of the observer: every LMI block and vertex error matrix, in numpy.

A solver's status is never trusted. Before the gains are used, this checks:

* X-bar = X-bar^T > 0;
* the equality constraints (24): X T-bar + S C-bar_i T-bar = 0;
* every block of (23) for i, j = 1..Nm is positive definite;
* every vertex error matrix N_ij = (I + E C-bar_i) A-bar - K C-bar_j (eqs. (22), (25), (42))
  satisfies N_ij' X N_ij < (1 - 2 alpha) X, hence spectral radius < sqrt(1 - 2 alpha) < 1.

The same checks certify a MIMO design (mmdesign.design.mimo), with matrix E-bar, S-bar, K-bar.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import DesignError
from ..model import Multimodel
from .pimo import PI_KINDS, noise_gain_bound
from .scaling import scaled_for_check
from .uimo import ObserverGains

REL_TOL = 1e-10  # a positive definite block must have lambda_min > REL_TOL * lambda_max


@dataclass(frozen=True)
class Certificate:
    """The figures checked; ``design.json`` stores them under ``certificate``."""

    alpha: float
    X_min_eig: float
    X_cond: float
    lmi_min_eig: float  # smallest eigenvalue over all blocks of (23)
    lmi_min_eig_relative: float  # the same, divided by the block's largest eigenvalue
    decrease_min_eig: float  # min over ij of lambda_min((1-2a) X - N_ij' X N_ij)
    max_spectral_radius: float  # max over ij of rho(N_ij)
    rate_bound: float  # sqrt(1 - 2 alpha)
    equality_residual: float  # max_i |X T + S C_i T| / (|X| T)
    pairs: int
    synthesis: str
    solver: str
    solver_margin: float
    noise_gain: float | None = None  # pimo, filtered: certified RMS(f-hat - f) / RMS(noise) (design/pimo.py)

    def as_dict(self) -> dict:
        d = asdict(self)
        if d["noise_gain"] is None:  # the UIMO's f-hat takes all the noise: no bound to state
            del d["noise_gain"]
        return d


def _gain_times(G: np.ndarray, C: np.ndarray) -> np.ndarray:
    """G C-bar: an outer product for one output (G a column, C-bar_i a row), a matrix product for p > 1."""
    return np.outer(G, C) if G.ndim == 1 else G @ C


def vertex_matrices(mm: Multimodel, g: ObserverGains) -> list[list[np.ndarray]]:
    """N_ij = (I + E C-bar_i) A-bar - K-bar C-bar_j: i weighs mu(nu_k), j weighs mu(nu_{k-1}). The same
    for a MIMO multimodel (mmdesign.model_mimo), whose E-bar and K-bar are (n + q) x p."""
    eye = np.eye(mm.Abar.shape[0])
    return [[(eye + _gain_times(g.Ebar, Ci)) @ mm.Abar - _gain_times(g.Kbar, Cj) for Cj in mm.Cbar]
            for Ci in mm.Cbar]


def certify(mm: Multimodel, g: ObserverGains) -> Certificate:
    """Check Theorem 1 for the gains ``g``; raise :class:`DesignError` if any check fails."""
    a = g.alpha
    if not np.all(np.isfinite(g.X)) or not np.all(np.isfinite(g.Kbar)):
        raise DesignError("the observer solution has non-finite entries; the LMI solve failed")
    # in the coordinates the gains were designed in (badly scaled states: mmdesign.design.scaling)
    X, vertices, row_scale = scaled_for_check(g, vertex_matrices(mm, g))
    if np.max(np.abs(X - X.T)) > 1e-12 * np.max(np.abs(X)):
        raise DesignError("X-bar is not symmetric")
    lam_X = np.linalg.eigvalsh(X)
    if lam_X[0] <= REL_TOL * lam_X[-1]:
        raise DesignError(f"X-bar is not positive definite (lambda_min = {lam_X[0]:.3g})")
    Tb = mm.Tbar
    unknown_input = g.synthesis not in PI_KINDS  # (24) is the UIMO's decoupling; E-bar = 0 otherwise
    d = 1.0 if row_scale is None else row_scale  # the rows of D-bar (mmdesign.design.scaling)
    if g.S.ndim == 2:  # MIMO: S-bar (n + q) x p, C-bar_i T-bar = T F (p x q); scaled: D-bar (X T + S C_i T)
        dc = d if row_scale is None else d[:, None]
        eq = max(float(np.max(np.abs(dc * (g.X @ Tb + g.S @ (Ci @ Tb))))) for Ci in mm.Cbar) / (lam_X[-1] * mm.T)
    else:  # scaled: X' T' + S' C'_i T' = D-bar (X T + S C_i T)
        eq = (max(float(np.max(np.abs(d * (g.X @ Tb + g.S * float(Ci @ Tb))))) for Ci in mm.Cbar)
              / (lam_X[-1] * mm.T) if unknown_input else 0.0)
    lmi_min, lmi_rel, dec_min, rho_max = np.inf, np.inf, np.inf, 0.0
    for row in vertices:
        for N in row:
            M = X @ N
            Z = np.block([[(1 - 2 * a) * X, M.T], [M, X]])
            lam = np.linalg.eigvalsh(0.5 * (Z + Z.T))
            lmi_min = min(lmi_min, float(lam[0]))
            lmi_rel = min(lmi_rel, float(lam[0] / lam[-1]))
            D = (1 - 2 * a) * X - N.T @ X @ N
            dec_min = min(dec_min, float(np.linalg.eigvalsh(0.5 * (D + D.T))[0]))
            rho_max = max(rho_max, float(np.max(np.abs(np.linalg.eigvals(N)))))
    noise = None if unknown_input else noise_gain_bound(mm, g)
    cert = Certificate(a, float(lam_X[0]), float(lam_X[-1] / lam_X[0]), lmi_min, lmi_rel, dec_min, rho_max,
                       float(np.sqrt(1 - 2 * a)), eq, mm.Nm ** 2, g.synthesis, g.solver, g.margin, noise)
    problems = []
    if g.synthesis == "filtered" and noise is None:
        problems.append("a block of the noise-gain LMIs is not positive definite")
    if eq > 1e-9:
        problems.append(f"equality constraints (24) violated by {eq:.3g}")
    if lmi_rel <= REL_TOL:
        problems.append(f"an LMI block of (23) is not positive definite (relative lambda_min {lmi_rel:.3g})")
    if dec_min <= 0:
        problems.append(f"the Lyapunov decrease fails (lambda_min {dec_min:.3g})")
    if rho_max >= cert.rate_bound:
        problems.append(f"a vertex error matrix has spectral radius {rho_max:.6g} >= sqrt(1-2 alpha)")
    if problems:
        raise DesignError("the observer certificate fails after the solve: " + "; ".join(problems)
                          + f". Lower observer.decay_rate (now {a:g}) or use 'max'")
    return cert
