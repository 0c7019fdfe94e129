"""Stage 2 for a MIMO spec (issue 19): the multimodel with m inputs, p outputs and q sensor faults.

The same equations as :mod:`mmdesign.model`, in matrix form (docs/method.md, "MIMO"):

* eq. (1), (7): x_i(k+1) = A_i x_i(k) + B_i u(k) + a_i, y(k) = sum_i mu_i(u(k-1)) (C_i x_i(k) + c0_i) + F f(k),
  with u in R^m, y in R^p, f in R^q, B_i n_i x m, C_i p x n_i, F p x q;
* eq. (3): Gaussian activations in R^m, mu_i(nu) = w_i / sum_j w_j with
  w_i = exp(-sum_l (nu_l - c_il)^2 / sigma_l^2), nu = u(k-1);
* eq. (5): the augmented pairs with one integrator per tracked output;
* eq. (8)-(13), (28): A_cf, B_cf (n x m), C~_cf_i (p x n), A-bar = blkdiag(A_cf, I_q),
  B-bar = [B_cf; 0], T-bar = [0; T I_q] (the fault as q integrated states driven by the unknown
  input u_c), C-bar_i = [C~_cf_i, F] (p x (n + q)).

A SISO spec keeps :mod:`mmdesign.model` (its generated C is the paper's form, byte for byte).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import casadi as ca
import numpy as np
from scipy.linalg import block_diag

from .model import StackedModels, augmented_pair, normalized_gaussians, state_blocks

if TYPE_CHECKING:
    from .spec import Spec


@dataclass(frozen=True)
class MimoMultimodel(StackedModels):
    """Numerical pieces of a MIMO multimodel (the counterpart of :class:`mmdesign.model.Multimodel`)."""

    spec: Spec
    T: float
    F: np.ndarray  # p x q
    centers: np.ndarray  # Nm x m
    sigma: np.ndarray  # m
    tracked: tuple[int, ...]  # the outputs with an integrator
    blocks: tuple[slice, ...]  # where x_i sits inside x_cf
    Aa: tuple[np.ndarray, ...]  # eq. (5), size n_i + p_t
    Ba: tuple[np.ndarray, ...]  # (n_i + p_t) x m
    Acf: np.ndarray  # eq. (8)
    Bcf: np.ndarray  # n x m
    Ccf: tuple[np.ndarray, ...]  # C~_cf_i of eq. (10), p x n
    Abar: np.ndarray  # eq. (12), (n + q) x (n + q)
    Bbar: np.ndarray  # (n + q) x m
    Tbar: np.ndarray  # (n + q) x q
    Cbar: tuple[np.ndarray, ...]  # C-bar_i of eq. (28), p x (n + q)

    @property
    def m(self) -> int:
        return int(self.Bcf.shape[1])

    @property
    def p(self) -> int:
        return int(self.F.shape[0])

    @property
    def q(self) -> int:
        return int(self.F.shape[1])


def build_mimo_multimodel(spec: Spec) -> MimoMultimodel:
    """Assemble the compact and augmented matrices of eqs. (5), (8)-(13) and (28) in matrix form."""
    models = spec.partial_models
    T, F = spec.sampling_time, spec.Fm
    blocks, n = state_blocks(models)
    q = F.shape[1]
    pairs = [augmented_pair(m, T, spec.tracked) for m in models]
    Acf = block_diag(*[m.A for m in models])
    Bcf = np.vstack([m.Bm for m in models])
    Ccf = []
    for m, blk in zip(models, blocks):
        C = np.zeros((spec.outputs, n))
        C[:, blk] = m.Cm
        Ccf.append(C)
    Abar = block_diag(Acf, np.eye(q))
    Bbar = np.vstack([Bcf, np.zeros((q, Bcf.shape[1]))])
    Tbar = np.vstack([np.zeros((n, q)), T * np.eye(q)])
    Cbar = tuple(np.hstack([c, F]) for c in Ccf)
    return MimoMultimodel(spec, T, F, spec.activation.center_matrix, spec.activation.sigma_vector, spec.tracked,
                          blocks, tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), Acf, Bcf, tuple(Ccf),
                          Abar, Bbar, Tbar, Cbar)


def activations_mimo(nu: np.ndarray, centers: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """mu_i(nu) of eq. (3) with nu in R^m: normalized Gaussians with one dispersion per input. The
    exponents are shifted by their largest value (the smallest scaled distance), which cancels in the
    ratio, so the largest term is 1 and the sum never underflows."""
    d = np.sum(((np.asarray(nu, dtype=float)[None, :] - centers) / sigma[None, :]) ** 2, axis=1)
    w = np.exp(-(d - d.min()))
    return w / w.sum()


def activations_mimo_sx(nu: ca.SX, centers: np.ndarray, sigma: np.ndarray) -> ca.SX:
    """:func:`activations_mimo` as a CasADi SX column, for a symbolic nu in R^m (identification's
    output-error NLP): the same eq. (3), the same shift of the exponents by their smallest value."""
    return normalized_gaussians([ca.sumsqr((nu - ca.DM(np.asarray(c, dtype=float)))
                                           / ca.DM(np.asarray(sigma, dtype=float)))
                                 for c in np.asarray(centers, dtype=float)])


def multimodel_step_mimo(models: Sequence[tuple[Any, Any, Any]], x: ca.SX, u_prev: ca.SX, u: ca.SX,
                         centers: np.ndarray, sigma: np.ndarray,
                         offsets: Sequence[tuple[Any, Any]] | None = None) -> tuple[ca.SX, ca.SX]:
    """One sample of the MIMO multimodel (1) as SX: (x(k+1), y(k)) for the stacked state x, with
    x_i(k+1) = A_i x_i(k) + B_i u(k) + a_i, y(k) = sum_i mu_i(u(k-1)) (C_i x_i(k) + c0_i), u in R^m,
    y in R^p. ``models`` are (A_i n_i x n_i, B_i n_i x m, C_i p x n_i), numbers or SX (identification's
    parameters); ``offsets`` the affine terms (a_i, c0_i), numbers or SX; None: the paper's form.
    The counterpart of :func:`mmdesign.model.multimodel_step`."""
    mu = activations_mimo_sx(u_prev, centers, sigma)
    y = 0
    x_next = []
    start = 0
    for i, (A, B, C) in enumerate(models):
        n = A.shape[0] if isinstance(A, (ca.SX, ca.DM)) else len(A)
        xi = x[start:start + n]
        yi = ca.mtimes(_sx(C), xi)
        xi_next = ca.mtimes(_sx(A), xi) + ca.mtimes(_sx(B), u)
        if offsets is not None:
            a, c0 = offsets[i]
            yi = yi + _sx(c0)
            xi_next = xi_next + _sx(a)
        y = y + mu[i] * yi
        x_next.append(xi_next)
        start += n
    return ca.vertcat(*x_next), y


def _sx(v: Any) -> Any:
    """A number, vector or matrix as CasADi (an SX as it is; a 1-D array as a column)."""
    if isinstance(v, (ca.SX, ca.MX, ca.DM)):
        return v
    a = np.asarray(v, dtype=float)
    return ca.DM(a.reshape(-1, 1) if a.ndim <= 1 else a)


def simulate_multimodel_mimo(models: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], centers: np.ndarray,
                             sigma: np.ndarray, u: np.ndarray,
                             offsets: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """Output y(0..N-1) (N x p) of the MIMO multimodel (1) for the input u (N x m), from rest at
    u(-1) = u(0): each x_i(0) = (I - A_i)^-1 (B_i u(0) + a_i). The counterpart of
    :func:`mmdesign.model.simulate_multimodel`."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    a = [o[0] for o in offsets] if offsets is not None else [np.zeros(len(A)) for A, _, _ in models]
    c0 = [o[1] for o in offsets] if offsets is not None else [0.0 for _ in models]
    x = [np.linalg.solve(np.eye(len(A)) - A, B @ u[0] + ai) for (A, B, _), ai in zip(models, a)]
    p = np.atleast_2d(models[0][2]).shape[0]
    y = np.zeros((len(u), p))
    for k in range(len(u)):
        mu = activations_mimo(u[k - 1] if k else u[0], centers, sigma)
        y[k] = sum(mu[i] * (np.atleast_2d(C) @ x[i] + c0[i]) for i, (_, _, C) in enumerate(models))
        x = [A @ xi + B @ u[k] + ai for (A, B, _), xi, ai in zip(models, x, a)]
    return y


def mimo_offsets(spec: Spec) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The affine terms (a_i, c0_i) of every partial model (zeros without an operating point)."""
    return [m.a for m in spec.partial_models], [np.atleast_1d(m.c0) * np.ones(spec.outputs)
                                                for m in spec.partial_models]


def initial_mimo_state(spec: Spec, x0) -> np.ndarray:
    """The plant's x(0): the scenario's ``x0``, else each model's ``initial_state``, else zeros."""
    if x0 is not None:
        return np.concatenate(x0)
    return np.concatenate([m.initial_state if m.initial_state is not None else np.zeros(m.n)
                           for m in spec.partial_models])


@dataclass(frozen=True)
class MimoPlant:
    """The multimodel (1), (3), (7) itself as the plant of a MIMO closed loop."""

    mm: MimoMultimodel

    def initial_state(self, scenario) -> np.ndarray:
        """x(0): the scenario's ``x0``, else each model's ``initial_state``, else zeros."""
        return initial_mimo_state(self.mm.spec, scenario.x0)

    def output(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """y_true(k) = sum_i mu_i(u(k-1)) (C_i x_i(k) + c0_i), without the fault and the noise."""
        mu = activations_mimo(u_prev, self.mm.centers, self.mm.sigma)
        _, c0 = mimo_offsets(self.mm.spec)
        return sum(mu[i] * (m.Cm @ x[blk] + c0[i])
                   for i, (m, blk) in enumerate(zip(self.mm.spec.partial_models, self.mm.blocks)))

    def update(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x(k+1) = A_cf x(k) + B_cf u(k) + a."""
        a, _ = mimo_offsets(self.mm.spec)
        return self.mm.Acf @ x + self.mm.Bcf @ u + np.concatenate(a)
