"""Controller bank: one LQ gain per augmented partial model, eqs. (4)-(6)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from ..errors import DesignError
from ..model import Multimodel


@dataclass(frozen=True)
class LqGain:
    """K_i = [k_xi, k_ei] of eq. (6) with its closed-loop poles eig(A_ai - B_ai K_i)."""

    K: np.ndarray  # row of length n_i + 1
    poles: np.ndarray

    @property
    def k_x(self) -> np.ndarray:
        return self.K[:-1]

    @property
    def k_e(self) -> float:
        return float(self.K[-1])

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    """Discrete LQ gain K = (R + B'PB)^-1 B'PA, P from the discrete Riccati equation."""
    Bc = B.reshape(-1, 1)
    with np.errstate(invalid="ignore"):  # scipy's balancing casts huge factors to int, unused (design/scaling.py)
        P = solve_discrete_are(A, Bc, Q, np.array([[R]]))
    return np.linalg.solve(np.array([[R]]) + Bc.T @ P @ Bc, Bc.T @ P @ A)[0]


def design_bank(mm: Multimodel) -> tuple[LqGain, ...]:
    """LQ gain of every augmented pair (A_ai, B_ai); each closed loop must be stable."""
    ctrl = mm.spec.controller
    gains = []
    for i, (A, B, Q) in enumerate(zip(mm.Aa, mm.Ba, ctrl.Q)):
        try:
            K = dlqr(A, B, Q, ctrl.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(
                f"LQ design of controller {i} failed ({exc}); give the states and the integral state of "
                f"partial model {i} positive weights in controller.Q") from None
        poles = np.linalg.eigvals(A - np.outer(B, K))
        gain = LqGain(K, poles)
        if not np.all(np.isfinite(K)) or gain.spectral_radius >= 1.0:
            raise DesignError(
                f"LQ controller {i} is not stabilising (spectral radius {gain.spectral_radius:.6g} >= 1); "
                "change controller.Q or controller.R")
        if abs(gain.k_e) < 1e-12 * max(1.0, float(np.abs(K).max())):
            raise DesignError(f"LQ controller {i} has no integral action (k_e = 0); raise the integral weight")
        gains.append(gain)
    return tuple(gains)


def law_offset(g: LqGain, m) -> float:
    """u0_i + k_xi x0_i: the feed-forward of law i on deviations from its model's operating point,
    u_i = u0_i - k_xi (x-hat_i - x0_i) - k_ei e_i (docs/method.md, "Operating points")."""
    op = m.operating_point
    return float(op.u + g.k_x @ op.x)
