"""The output-error fit of an offset-free decoupled multimodel (the paper's Algorithm 1, step 1).

From an input/output record (a CSV file, or an excitation of the spec's ``plant:`` section
that this module records itself) fit the partial models (A_i, B_i, C_i), of the orders the
spec gives, by *output error*: the multimodel of eq. (1),

    x_i(k+1) = A_i x_i(k) + B_i u(k),   y_MM(k) = sum_i mu_i(u(k-1)) C_i x_i(k),

is simulated over the training part of the record and the squared difference between its
output and the measured one is minimised, as a CasADi NLP solved by IPOPT (single
shooting). Each partial model is a parallel sum of second-order sections (and one
first-order section for an odd order) in observable canonical form,

    A = [[-c1, 1], [-c0, 0]], B = [b1; b2], C = [1, 0]     (transfer (b1 z + b2)/(z^2 + c1 z + c0)),

so that "every pole inside the circle of radius r" is three *linear* inequalities per section
(|c0| <= r^2, |c1| <= r + c0/r) and |a| <= r for a first-order one: stability of every
partial model is a constraint of the NLP, not a hope. The centers and sigma of the
activations are kept from the spec, or fitted too (``fit_centers: true``).

A MIMO record (m inputs, p outputs, issue 19) takes the same code with B_i n_i x m and C_i p x n_i:
each section's row of output 0 is fixed to [1, 0] (or 1) and its B rows and its rows of outputs
1..p-1 are free, the activations are Gaussians in R^m (:mod:`mmdesign.model_mimo`), and the cost sums
the p scaled outputs; m = p = 1 is the SISO form, operation for operation (docs/method.md,
"Identification of a MIMO plant").

The method, its figures and when to prefer it to linearisation are in ``docs/identification.md``;
the ``identification:`` keys in ``docs/spec.md``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import casadi as ca
import numpy as np

from ..errors import ModelRefused
from ..model import OperatingPoint, PartialModel, activation_values, multimodel_step, simulate_multimodel
from ..model_mimo import activations_mimo, multimodel_step_mimo, simulate_multimodel_mimo
from .record import Record
from .settings import IdentificationSpec

MIN_ACTIVATION_SHARE = 0.02  # each partial model carries at least this share of the training activation
INITIAL_POLE_RADIUS = 0.999  # initial guesses are pulled inside this radius (and inside max_pole)


# --------------------------------------------------------------------------- model structure


def _sections(order: int) -> list[int]:
    """Orders of the parallel sections of a partial model: second-order ones, then a first-order one."""
    return [2] * (order // 2) + [1] * (order % 2)


def _n_params(order: int, m: int = 1, p: int = 1) -> int:
    """Parameters of a partial model of ``order`` with m inputs and p outputs: per section its
    denominator (s), its B rows (s m) and the C rows of outputs 1..p-1 (s (p - 1)); 2 order if SISO."""
    return order * (m + p)


def _matrices(theta: Any, order: int, lib: Any = np, m: int = 1, p: int = 1) -> tuple[Any, Any, Any]:
    """(A, B, C) of a partial model from its parameters (numpy or CasADi).

    Per section, in order: its denominator (c1, c0, or a), its B rows (s x m, row by row) and the
    entries of its states in the C rows of outputs 1..p-1; its entries in output 0's row are fixed
    to [1, 0] (or 1), which takes out the similarity transforms that keep the section's form
    (observable canonical form with respect to output 0). With m = p = 1 this is the SISO form
    (c1, c0, b1, b2 per section): B and C are then vectors, as in :class:`mmdesign.model.PartialModel`.
    """
    secs = _sections(order)
    A = lib.zeros((order, order)) if lib is np else ca.SX.zeros(order, order) if isinstance(theta, ca.SX) \
        else ca.MX.zeros(order, order)
    B: list[list[Any]] = [[None] * m for _ in range(order)]
    C = np.zeros(order)
    rows: list[list[Any]] = [[0.0] * order for _ in range(p - 1)]  # the C rows of outputs 1..p-1
    j = k = 0
    for s in secs:
        if s == 2:
            A[j, j], A[j, j + 1], A[j + 1, j] = -theta[k], 1.0, -theta[k + 1]
        else:
            A[j, j] = theta[k]
        k += s
        for r in range(s):
            for col in range(m):
                B[j + r][col] = theta[k]
                k += 1
        C[j] = 1.0
        for row in rows:
            for r in range(s):
                row[j + r] = theta[k]
                k += 1
        j += s
    if m == 1 and p == 1:  # the SISO vectors, as they always were
        Bv = np.array([float(b[0]) for b in B]) if lib is np else ca.vertcat(*[b[0] for b in B])
        return A, Bv, C
    if lib is np:
        Bm = np.array([[float(b) for b in row] for row in B])
        Cm = np.vstack([C] + [np.array([float(v) for v in row]) for row in rows])
        return A, Bm, Cm
    Bm = ca.vertcat(*[ca.horzcat(*row) for row in B])
    Cm = ca.vertcat(ca.DM(C.reshape(1, -1)), *[ca.horzcat(*row) for row in rows])
    return A, Bm, Cm


def _stability_constraints(theta: Any, order: int, r: float, m: int = 1, p: int = 1) -> list[Any]:
    """Linear g(theta) >= 0 that put every pole of the partial model inside |z| <= r.

    z^2 + c1 z + c0 has both roots in |z| <= r iff |c0| <= r^2 and |c1| <= r + c0 / r
    (the Schur-Cohn conditions of the polynomial scaled by r); z - a iff |a| <= r.
    """
    g = []
    k = 0
    for s in _sections(order):
        if s == 2:
            c1, c0 = theta[k], theta[k + 1]
            g += [r * r - c0, r * r + c0, r + c0 / r - c1, r + c0 / r + c1]
        else:
            a = theta[k]
            g += [r - a, r + a]
        k += s * (m + p)  # the section's parameters (_matrices)
    return g


def _theta_from_tf(num: np.ndarray, den: np.ndarray, order: int, r: float) -> np.ndarray:
    """Parameters of the parallel sections from a transfer function num(z)/den(z) (den monic, degree order).

    ``num`` is one numerator (SISO), or a p x m x len array of them, one per output and input (the
    common denominator of a MIMO model). Poles outside radius r are pulled onto 0.999 r (the
    numerators are then matched to the original DC gain); conjugate pairs form sections first, then
    real poles pair by size. For MIMO, each section's B is its numerators of output 0 and its C row of
    output j the least-squares fit of output j's numerators (:func:`_mimo_section`).
    """
    den = np.asarray(den, dtype=float) / den[0]
    num = np.asarray(num, dtype=float)
    mimo = num.ndim == 3
    if mimo:
        p_out, m_in = num.shape[:2]
        num = np.stack([_numerator(v, order) for v in num.reshape(p_out * m_in, -1)], axis=-1)
    else:
        num = _numerator(num, order)
    poles = np.roots(den) if order > 0 else np.array([])
    big = np.abs(poles) > r * 0.999
    if np.any(big):
        poles = np.where(big, poles / np.maximum(np.abs(poles), 1e-300) * r * 0.999, poles)
    complex_ = sorted([p for p in poles if p.imag > 1e-9], key=lambda p: -abs(p))
    real = sorted([p.real for p in poles if abs(p.imag) <= 1e-9], key=lambda p: -abs(p))
    factors: list[np.ndarray] = []
    for p in complex_:
        factors.append(np.array([1.0, -2 * p.real, abs(p) ** 2]))
    while len(factors) < order // 2:
        a, b = real.pop(0), real.pop(0)
        factors.append(np.array([1.0, -(a + b), a * b]))
    if order % 2:
        factors.append(np.array([1.0, -real.pop(0)]))
    # repeated poles make the parallel form singular: separate them slightly
    for i in range(len(factors)):
        for j in range(i):
            if len(factors[i]) == len(factors[j]) and np.allclose(factors[i], factors[j], atol=1e-6):
                factors[i] = factors[i] * 0.99 ** np.arange(len(factors[i]))
    full = np.array([1.0])
    for f in factors:
        full = np.polymul(full, f)
    target = num
    if abs(np.polyval(den, 1.0)) > 1e-12:  # keep the DC gain of the original
        target = num * (np.polyval(full, 1.0) / np.polyval(den, 1.0))
    # solve target = sum_k N_k prod_{j != k} D_j for the section numerators N_k (deg N_k < deg D_k)
    cols = []
    for k, f in enumerate(factors):
        rest = np.array([1.0])
        for j, g in enumerate(factors):
            if j != k:
                rest = np.polymul(rest, g)
        for d in range(len(f) - 1):  # N_k = z^d (d = deg D_k - 1 .. 0)
            poly = np.polymul(rest, np.concatenate([[1.0], np.zeros(len(f) - 2 - d)]))
            cols.append(np.concatenate([np.zeros(order - len(poly)), poly]))
    M = np.array(cols).T
    if mimo:
        coef = np.linalg.lstsq(M, target, rcond=None)[0]
        return np.concatenate([_mimo_section(f, coef[c:c + len(f) - 1], p_out, m_in)
                               for f, c in zip(factors, np.cumsum([0] + [len(f) - 1 for f in factors]))])
    coef = np.linalg.lstsq(M, np.concatenate([np.zeros(order - len(target)), target])[-order:], rcond=None)[0]
    theta = []
    c = 0
    for f in factors:
        if len(f) == 3:
            theta += [f[1], f[2], coef[c], coef[c + 1]]
            c += 2
        else:
            theta += [-f[1], coef[c]]
            c += 1
    return np.array(theta, dtype=float)


def _numerator(num: np.ndarray, order: int) -> np.ndarray:
    """A numerator as its ``order`` coefficients of z^(order-1) .. z^0 (a strictly proper transfer)."""
    return np.concatenate([np.zeros(order - len(num) + 1), num])[1:] if len(num) <= order + 1 else num[-order:]


def _mimo_section(f: np.ndarray, coef: np.ndarray, p: int, m: int) -> np.ndarray:
    """The parameters of one section of a MIMO model (the layout of :func:`_matrices`) from its
    numerators: ``coef`` s x (p m), row d the coefficient of z^(s-1-d), column j m + l output j, input l.

    In observable canonical form (A = [[-c1, 1], [-c0, 0]], D(z) = z^2 + c1 z + c0), output j's row
    [g1, g2] and the column b of input l give the numerator g adj(zI - A) b = alpha z + beta with
    [alpha; beta] = g1 b + g2 J b, J = [[0, 1], [-c0, c1]]; a first-order section gives g b. Output 0's
    row is fixed to [1, 0] (or 1), so B is output 0's numerators and each other row the least-squares g
    of its numerators (exact when the model has the section's McMillan degree).
    """
    N = coef.reshape(len(f) - 1, p, m)
    b = N[:, 0, :]
    if len(f) == 3:
        c1, c0 = f[1], f[2]
        Jb = np.array([[0.0, 1.0], [-c0, c1]]) @ b
        basis = np.column_stack([b.ravel(), Jb.ravel()])
        rows = [np.linalg.lstsq(basis, N[:, j, :].ravel(), rcond=None)[0] for j in range(1, p)]
        return np.concatenate([[c1, c0], b.ravel(), *rows]) if rows else np.concatenate([[c1, c0], b.ravel()])
    bb = float(b.ravel() @ b.ravel())
    rows = [np.array([float(b.ravel() @ N[:, j, :].ravel()) / bb if bb > 0 else 0.0]) for j in range(1, p)]
    return np.concatenate([[-f[1]], b.ravel(), *rows])


def _arx_initial(u: np.ndarray, y: np.ndarray, u_prev0: float, order: int, weights: np.ndarray,
                 r: float) -> np.ndarray:
    """Weighted least squares ARX fit y(k) = -sum a_j y(k-j) + sum b_j u(k-j), as parallel sections.

    For a MIMO record (u N x m, y N x p, ``u_prev0`` an m-vector) the ARX model has a common
    denominator: y_j(k) = -sum_l a_l y_j(k-l) + sum_l b_jl' u(k-l), the a shared by every output."""
    if u.ndim == 2:
        return _arx_initial_mimo(u, y, u_prev0, order, weights, r)
    up = np.concatenate([[u_prev0] * order, u])
    yp = np.concatenate([[y[0]] * order, y])
    rows, rhs, w = [], [], []
    for k in range(order, len(y) + order):
        rows.append(np.concatenate([-yp[k - order:k][::-1], up[k - order:k][::-1]]))
        rhs.append(yp[k])
        w.append(weights[k - order])
    X, Y, W = np.array(rows), np.array(rhs), np.sqrt(np.array(w))
    sol = np.linalg.lstsq(X * W[:, None], Y * W, rcond=None)[0]
    a, b = sol[:order], sol[order:]
    return _theta_from_tf(b, np.concatenate([[1.0], a]), order, r)


def _arx_initial_mimo(u: np.ndarray, y: np.ndarray, u_prev0: np.ndarray, order: int, weights: np.ndarray,
                      r: float) -> np.ndarray:
    N, m = u.shape
    p = y.shape[1]
    up = np.vstack([np.tile(u_prev0, (order, 1)), u])
    yp = np.vstack([np.tile(y[0], (order, 1)), y])
    n_b = m * order
    X = np.zeros((N * p, order + p * n_b))
    Y = np.zeros(N * p)
    W = np.zeros(N * p)
    for k in range(order, N + order):
        past_u = up[k - order:k][::-1].T.ravel()  # input l's u(k-1) .. u(k-order), input by input
        for j in range(p):
            row = (k - order) * p + j
            X[row, :order] = -yp[k - order:k, j][::-1]
            X[row, order + j * n_b:order + (j + 1) * n_b] = past_u
            Y[row] = yp[k, j]
            W[row] = weights[k - order]
    W = np.sqrt(W)
    sol = np.linalg.lstsq(X * W[:, None], Y * W, rcond=None)[0]
    a, b = sol[:order], sol[order:order + p * n_b].reshape(p, m, order)
    return _theta_from_tf(b, np.concatenate([[1.0], a]), order, r)


def _arx_rest_mimo(u: np.ndarray, y: np.ndarray, u_prev0: np.ndarray, order: int, weights: np.ndarray,
                   center: np.ndarray) -> np.ndarray:
    """The rest output at ``center`` of the weighted *affine* ARX model of :func:`_arx_initial_mimo`
    (a constant per output): the starting offsets d_i of a MIMO fit with identification.offsets, where the
    offset-free value G_i c_i of the SISO fit would start the outputs far from the data."""
    N, m = u.shape
    p = y.shape[1]
    up = np.vstack([np.tile(u_prev0, (order, 1)), u])
    yp = np.vstack([np.tile(y[0], (order, 1)), y])
    n_b = m * order
    width = order + p * n_b + p
    X = np.zeros((N * p, width))
    Y = np.zeros(N * p)
    W = np.zeros(N * p)
    for k in range(order, N + order):
        past_u = up[k - order:k][::-1].T.ravel()
        for j in range(p):
            row = (k - order) * p + j
            X[row, :order] = -yp[k - order:k, j][::-1]
            X[row, order + j * n_b:order + (j + 1) * n_b] = past_u
            X[row, order + p * n_b + j] = 1.0
            Y[row] = yp[k, j]
            W[row] = weights[k - order]
    W = np.sqrt(W)
    sol = np.linalg.lstsq(X * W[:, None], Y * W, rcond=None)[0]
    a = sol[:order]
    b = sol[order:order + p * n_b].reshape(p, m, order)
    kappa = sol[order + p * n_b:]
    return (b.sum(axis=2) @ center + kappa) / (1.0 + a.sum())


def _theta_from_model(A: np.ndarray, B: np.ndarray, C: np.ndarray, r: float) -> np.ndarray:
    """The parameters of a model (A, B, C) in the sections' form (a MIMO model: B n x m, C p x n)."""
    from scipy.signal import ss2tf

    if B.ndim == 2:
        C = np.atleast_2d(C)
        tfs = [ss2tf(A, B, C, np.zeros((C.shape[0], B.shape[1])), input=l) for l in range(B.shape[1])]
        num = np.stack([t[0] for t in tfs], axis=1)  # p x m x (n + 1)
        return _theta_from_tf(num, tfs[0][1], A.shape[0], r)
    num, den = ss2tf(A, B.reshape(-1, 1), C.reshape(1, -1), np.zeros((1, 1)))
    return _theta_from_tf(num[0], den, A.shape[0], r)


# --------------------------------------------------------------------------- fit


@dataclass(frozen=True)
class FittedModel:
    A: np.ndarray
    B: np.ndarray  # SISO: the column (n,); MIMO: n x m
    C: np.ndarray  # SISO: the row (n,); MIMO: p x n
    point: tuple[Any, Any] | None = None  # (u0, y0) with identification.offsets (MIMO: u0 m, y0 p values)
    x0: np.ndarray | None = None  # the operating point's state; zero state = rest at the record's u(0)

    @property
    def mimo(self) -> bool:
        return self.B.ndim == 2

    @property
    def offsets(self) -> tuple[np.ndarray, Any]:
        """(a, c0) of x(k+1) = A x + B u + a, y = C x + c0: the affine terms of :class:`PartialModel` at
        the operating point (u0, x0, y0)."""
        op = None if self.point is None else OperatingPoint(
            np.atleast_1d(self.point[0]) if self.mimo else self.point[0],
            np.zeros(len(self.A)) if self.x0 is None else self.x0, self.point[1])
        m = PartialModel(self.A, self.B, self.C, operating_point=op)
        return m.a, m.c0

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.B))
                    and (not self.mimo or np.all(np.isfinite(self.C))))

    @property
    def eigenvalues(self) -> np.ndarray:
        if not self.finite:
            return np.full(len(self.A), np.nan)
        ev = np.linalg.eigvals(self.A)
        return ev[np.argsort(-np.abs(ev), kind="stable")]

    @property
    def dc_gain(self) -> float:
        if not self.finite:
            return math.nan
        try:
            return float(self.C @ np.linalg.solve(np.eye(len(self.A)) - self.A, self.B))
        except np.linalg.LinAlgError:
            return math.inf

    @property
    def dc_gain_matrix(self) -> np.ndarray:
        """G = C (I - A)^-1 B, p x m (1 x 1 for a SISO model)."""
        if not self.finite:
            return np.full((np.atleast_2d(self.C).shape[0], self.B.reshape(len(self.A), -1).shape[1]), np.nan)
        try:
            return np.atleast_2d(self.C) @ np.linalg.solve(np.eye(len(self.A)) - self.A,
                                                           self.B.reshape(len(self.A), -1))
        except np.linalg.LinAlgError:
            return np.full((np.atleast_2d(self.C).shape[0], self.B.reshape(len(self.A), -1).shape[1]), np.inf)


@dataclass
class Identified:
    """The identified multimodel and the figures of the fit."""

    models: tuple[FittedModel, ...]
    centers: tuple[Any, ...]  # numbers; a MIMO record's: m-tuples
    sigma: Any  # a number; a MIMO record's: m numbers
    n_train: int
    y_model: np.ndarray  # the multimodel's output over the whole record (N x p for a MIMO record)
    record: Record
    iterations: int
    status: str
    build_time: float
    solve_time: float
    cost: float
    shares: tuple[float, ...]  # activation share of each partial model over the training data
    figures: dict[str, float] = field(default_factory=dict)

    @property
    def validation(self) -> slice:
        return slice(self.n_train, self.record.steps)


def nrmse(y: np.ndarray, y_hat: np.ndarray) -> float:
    """||y - y_hat|| / ||y - mean(y)|| (0 is a perfect fit, 1 is no better than the mean)."""
    spread = float(np.linalg.norm(y - np.mean(y)))
    return float(np.linalg.norm(y - y_hat)) / spread if spread > 0 else math.inf


MAX_OUTPUT_COORDINATES_CONDITION = 1e6  # C_i is used as the change of coordinates only below this condition number


def _output_coordinates(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A MIMO model with as many states as outputs (C square, well conditioned) in the coordinates
    x' = C x, where C' = I: its states are its outputs, as a linearised model's of a plant that
    measures its states (the three-tank's levels). The transfer matrix is unchanged; the canonical
    form of the fit gives every partial model its own basis, in which the observer's common Lyapunov
    matrix across the models (LMIs (23)-(24)) need not exist at the decay rate the outputs' basis
    allows. Otherwise the model is kept as fitted."""
    if C.shape[0] != C.shape[1] or not np.linalg.cond(C) < MAX_OUTPUT_COORDINATES_CONDITION:
        return A, B, C
    Ci = np.linalg.inv(C)
    return C @ A @ Ci, C @ B, np.eye(len(C))


def _rest_output(model: tuple[np.ndarray, np.ndarray, np.ndarray], offsets: tuple[np.ndarray, Any] | None,
                 u: np.ndarray) -> np.ndarray:
    """y at rest under the constant input u of x(k+1) = A x + B u + a, y = C x + c0."""
    A, B, C = model
    a, c0 = offsets if offsets is not None else (np.zeros(len(A)), 0.0)
    return np.atleast_2d(C) @ np.linalg.solve(np.eye(len(A)) - A, B @ u + a) + c0


def fit(record: Record, orders: Sequence[int], centers: Any, sigma: Any,
        settings: IdentificationSpec, initial: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
        spec_offsets: Sequence[tuple[np.ndarray, Any]] | None = None) -> Identified:
    """Output-error fit of the multimodel to ``record`` (see the module docstring).

    The first (1 - validation_fraction) of the record trains, the rest validates: the
    multimodel is simulated over the whole record and judged on the validation part.
    Inputs and outputs are scaled by their largest magnitudes inside the NLP (each input and
    output by its own for a MIMO record). A MIMO record (:attr:`Record.mimo`) takes the centers as
    Nm m-vectors and sigma as a number or m numbers; the sum of squares runs over every output. With
    identification.offsets its offsets start at the rest output of the initial models at their centers:
    ``spec_offsets`` are the affine terms (a_i, c0_i) of ``initial`` (the spec's operating points), or
    the ARX models' with a constant.
    """
    u, y = record.u, record.y
    N = record.steps
    mimo, m, p = record.mimo, record.m, record.p
    n_train = int(round((1.0 - settings.validation_fraction) * N))
    if n_train < 10 or N - n_train < 10:
        raise ModelRefused(f"the record of {N} samples is too short to split into training and validation "
                           "(at least 10 samples each)")
    if mimo and settings.fit_centers:
        raise ModelRefused("identification.fit_centers on a MIMO spec is not implemented yet (issue 19); keep the "
                           "spec's centers (fit_centers: false)")
    Nm = len(orders)
    r = settings.max_pole
    r0 = min(r, INITIAL_POLE_RADIUS)
    if mimo:  # per input and per output scales; centers Nm x m, sigma m
        us = np.maximum(np.max(np.abs(u), axis=0), 1e-300)
        ys = np.maximum(np.max(np.abs(y), axis=0), 1e-300)
        cmat = np.asarray(centers, dtype=float).reshape(Nm, m)
        svec = np.broadcast_to(np.asarray(sigma, dtype=float).ravel(), (m,)).copy()
        cn, sn = cmat / us[None, :], svec / us
        u_prev = np.vstack([u[:1], u[:-1]])
    else:
        us = max(float(np.max(np.abs(u))), 1e-300)
        ys = max(float(np.max(np.abs(y))), 1e-300)
        cn, sn = np.array(centers, dtype=float) / us, float(sigma) / us
    un, yn = u / us, y / ys

    # initial guess, per partial model
    if mimo:
        mu_train = np.array([activations_mimo(v, cn, sn) for v in np.vstack([un[:1], un[:n_train - 1]])])
    else:
        mu_train = activation_values(np.concatenate([[un[0]], un[:n_train - 1]]), cn, sn)
    theta0 = []
    for i, n in enumerate(orders):
        if initial is not None:
            A, B, C = initial[i]
            theta0.append(_theta_from_model(A, B * us[None, :], C / ys[:, None], r0) if mimo else
                          _theta_from_model(A, B * us / ys, C, r0))
        else:
            theta0.append(_arx_initial(un[:n_train], yn[:n_train], un[0], n, mu_train[:, i], r0))
    sizes = [_n_params(n, m, p) for n in orders]

    t0 = time.perf_counter()
    th = ca.MX.sym("theta", sum(sizes))
    act = ca.MX.sym("act", Nm + 1) if settings.fit_centers else None
    # the step of the whole multimodel, symbolic in the parameters
    ths = ca.SX.sym("th", sum(sizes))
    acs = ca.SX.sym("ac", 0 if mimo else Nm + 1)
    n_tot = sum(orders)
    xs = ca.SX.sym("x", n_tot)
    up, uk = (ca.SX.sym("up", m), ca.SX.sym("uk", m)) if mimo else (ca.SX.sym("up"), ca.SX.sym("uk"))
    parts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    mats = [_matrices(ths[parts[i]:parts[i + 1]], n, ca, m, p) for i, n in enumerate(orders)]
    # identification.offsets: model i at the operating point (u0 = its center, y0 = d_i; in deviation states), i.e.
    # x_i(k+1) = A_i x_i + B_i (u - c_i), y_i = C_i x_i + d_i, with the d_i (p values each) fitted too
    ds = ca.SX.sym("d", Nm * p if settings.offsets else 0)
    u0s = ca.SX.sym("u0", m) if mimo else ca.SX.sym("u0")
    if mimo:
        offs = [(-ca.mtimes(B, ca.DM(cn[i])), ds[i * p:(i + 1) * p]) for i, (_, B, _) in enumerate(mats)] \
            if settings.offsets else None
        x_next, y_hat = multimodel_step_mimo(mats, xs, up, uk, cn, sn, offs)  # eqs. (1), (3) in R^m
        x_init = [ca.solve(ca.SX.eye(n) - A, ca.mtimes(B, u0s - (ca.DM(cn[i]) if settings.offsets else 0)))
                  for i, (n, (A, B, _)) in enumerate(zip(orders, mats))]
    else:
        offs = [(-B * acs[i], ds[i]) for i, (_, B, _) in enumerate(mats)] if settings.offsets else None
        x_next, y_hat = multimodel_step(mats, xs, up, uk, acs[:Nm], acs[Nm], offs)  # eqs. (1), (3), the model's own
        if settings.offsets:  # at rest at u(0): x_i(0) = (I - A_i)^-1 B_i (u(0) - c_i)
            x_init = [ca.solve(ca.SX.eye(n) - A, B * (u0s - acs[i]))
                      for i, (n, (A, B, _)) in enumerate(zip(orders, mats))]
        else:  # (I - A_i)^-1 B_i u(0), the expression of the offset-free fit as it always was
            x_init = [ca.solve(ca.SX.eye(n) - A, B) * u0s for n, (A, B, _) in zip(orders, mats)]
    step = ca.Function("oe_step", [xs, ca.vertcat(up, uk), ths, acs, ds], [x_next, y_hat])
    x0f = ca.Function("oe_x0", [ths, acs, u0s], [ca.vertcat(*x_init)])
    sim = step.mapaccum("oe_sim", n_train, [0], [0])
    act_value = act if act is not None else ca.DM.zeros(0) if mimo else ca.DM(np.concatenate([cn, [sn]]))
    dv = ca.MX.sym("dv", Nm * p) if settings.offsets else ca.DM.zeros(0)
    if mimo:
        uu = np.vstack([np.vstack([un[:1], un[:n_train - 1]]).T, un[:n_train].T])
    else:
        uu = np.vstack([np.concatenate([[un[0]], un[:n_train - 1]]), un[:n_train]])
    _, yhat = sim(x0f(th, act_value, un[0]), ca.DM(uu), th, act_value, dv)
    res = yhat.T - ca.DM(yn[:n_train])
    cost = ca.sumsqr(res) / n_train
    g = []
    for i, n in enumerate(orders):
        g += _stability_constraints(th[parts[i]:parts[i + 1]], n, r, m, p)
    x = th
    x_init0 = np.concatenate(theta0)
    lbx = -np.inf * np.ones(len(x_init0))
    ubx = np.inf * np.ones(len(x_init0))
    if act is not None:
        lo, hi = float(np.min(un[:n_train])), float(np.max(un[:n_train]))
        # centers in the training range, at least range / (3 Nm) apart, and sigma in
        # [range / (4 Nm), range / Nm]: wider activations make the partial models cancel each
        # other (large opposite gains) instead of describing the plant locally
        span = hi - lo
        gap = span / (3.0 * Nm)
        for i in range(Nm - 1):
            g.append(act[i + 1] - act[i] - gap)
        x = ca.vertcat(th, act)
        s_lo, s_hi = span / (4.0 * Nm), span / Nm
        x_init0 = np.concatenate([x_init0, np.clip(cn, lo, hi), [np.clip(sn, s_lo, s_hi)]])
        lbx = np.concatenate([lbx, [lo] * Nm, [s_lo]])
        ubx = np.concatenate([ubx, [hi] * Nm, [s_hi]])
    if settings.offsets:  # d_i starts where the offset-free initial model is: d_i = G_i c_i
        models0 = [_matrices(theta0[i], n, np, m, p) for i, n in enumerate(orders)]
        if mimo and initial is not None:  # the spec's model i at rest at its center, scaled
            d0 = np.concatenate([_rest_output(initial[i], spec_offsets[i] if spec_offsets else None, cmat[i]) / ys
                                 for i in range(Nm)])
        elif mimo:
            d0 = np.concatenate([_arx_rest_mimo(un[:n_train], yn[:n_train], un[0], n, mu_train[:, i], cn[i])
                                 for i, n in enumerate(orders)])
        else:
            gains = [float(C @ np.linalg.solve(np.eye(n) - A, B)) for n, (A, B, C) in zip(orders, models0)]
            d0 = np.array([gi * ci for gi, ci in zip(gains, cn)])
        x = ca.vertcat(x, dv)
        x_init0 = np.concatenate([x_init0, d0])
        lbx = np.concatenate([lbx, -np.inf * np.ones(len(d0))])
        ubx = np.concatenate([ubx, np.inf * np.ones(len(d0))])
    nlp = {"x": x, "f": cost, "g": ca.vertcat(*g)}
    # Gauss-Newton Hessian 2 J^T J / N of the least-squares cost (the constraints are linear)
    jac = ca.jacobian(res, x)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", len(g))
    hess = ca.Function("oe_gauss_newton", [x, ca.MX.sym("p", 0), lam_f, lam_g],
                       [ca.triu(lam_f * (2.0 / n_train) * ca.mtimes(jac.T, jac))],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.max_iter": settings.max_iter,
            "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-6, "hess_lag": hess}
    if mimo:  # slow poles start close to the stability constraints: IPOPT's default push of the slacks by 0.01
        # would make that start infeasible, and its first step trade a cost increase of 1e6 for feasibility
        opts.update({"ipopt.slack_bound_push": 1e-9, "ipopt.slack_bound_frac": 1e-9, "ipopt.mu_init": 1e-6})
    solver = ca.nlpsol("oe_fit", "ipopt", nlp, opts)
    build_time = time.perf_counter() - t0
    t1 = time.perf_counter()
    sol = solver(x0=x_init0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=np.inf)
    solve_time = time.perf_counter() - t1
    stats = solver.stats()
    xopt = np.array(sol["x"].full()).ravel()
    theta = xopt[: parts[-1]]
    if settings.fit_centers:
        centers = tuple(float(c * us) for c in xopt[parts[-1]:parts[-1] + Nm])
        sigma = float(xopt[parts[-1] + Nm] * us)
    models = []
    if mimo:
        d_fit = xopt[len(xopt) - Nm * p:].reshape(Nm, p) * ys[None, :] if settings.offsets else None
        for i, n in enumerate(orders):
            A, B, C = _matrices(theta[parts[i]:parts[i + 1]], n, np, m, p)
            # the states scaled by ys_0, so that output 0's row keeps its ones: y = diag(ys) (C_n x_n + d_n)
            B, C = B / us[None, :] * ys[0], C * ys[:, None] / ys[0]
            A, B, C = _output_coordinates(np.array(A, dtype=float), B, C)
            point = x0 = None
            if d_fit is not None:  # as below: the zero state is the record's rest at u(0)
                point = (float(cmat[i, 0]) if m == 1 else tuple(float(c) for c in cmat[i]),
                         float(d_fit[i, 0]) if p == 1 else d_fit[i])  # numbers where the spec has one entry
                x0 = np.linalg.solve(np.eye(n) - A, B @ (cmat[i] - u[0]))
            models.append(FittedModel(np.array(A, dtype=float), B, C, point, x0))
        y_model = simulate_multimodel_mimo([(f.A, f.B, f.C) for f in models], cmat, svec, u,
                                           [f.offsets for f in models] if settings.offsets else None)
        shares = np.array([activations_mimo(v, cmat, svec) for v in u_prev[:n_train]]).mean(axis=0)
        centers_out: tuple[Any, ...] = tuple(tuple(float(c) for c in row) for row in cmat)
        sigma_out: Any = tuple(float(v) for v in svec)
    else:
        d_fit = xopt[len(xopt) - Nm:] * ys if settings.offsets else None
        for i, n in enumerate(orders):
            A, B, C = _matrices(theta[parts[i]:parts[i + 1]], n)
            A, B = np.array(A, dtype=float), np.array(B) * ys / us
            point = (float(centers[i]), float(d_fit[i])) if d_fit is not None else None
            # the fit's deviation states are at rest at u(0) where x_i = (I - A_i)^-1 B_i (u(0) - c_i); shifted by
            # that, the zero state is the record's rest, which is where the plant (and every scenario) starts:
            # x0_i = (I - A_i)^-1 B_i (c_i - u(0)), so a_i = -B_i u(0) and c0_i = d_i - C_i x0_i
            x0 = np.linalg.solve(np.eye(n) - A, B.ravel() * (centers[i] - u[0])) if d_fit is not None else None
            models.append(FittedModel(A, B, np.array(C), point, x0))
        y_model = simulate_multimodel([(m.A, m.B, m.C) for m in models], centers, sigma, u,
                                      [m.offsets for m in models] if settings.offsets else None)
        shares = activation_values(np.concatenate([[u[0]], u[:n_train - 1]]), centers, sigma).mean(axis=0)
        centers_out, sigma_out = tuple(float(c) for c in centers), float(sigma)
    ident = Identified(tuple(models), centers_out, sigma_out, n_train, y_model, record,
                       int(stats.get("iter_count", -1)), str(stats.get("return_status", "?")), build_time,
                       solve_time, float(sol["f"]) * (float(np.mean(ys * ys)) if mimo else ys * ys),
                       tuple(float(s) for s in shares))
    ident.figures = figures(ident)
    return ident


def figures(ident: Identified) -> dict[str, float]:
    """The fit's figures. A MIMO record's are per output j (``nrmse_validation_j``, ``rmse_validation_j``,
    ``peak_error_j``, ...) and per input l (``u_train_min_l``, ...), ``nrmse_validation`` and
    ``nrmse_training`` the worst output's."""
    rec, v, t = ident.record, ident.validation, slice(0, ident.n_train)
    if not rec.mimo:
        return {**_output_figures(rec.y, ident.y_model, ident.n_train),
                "u_train_min": float(np.min(rec.u[t])),
                "u_train_max": float(np.max(rec.u[t])),
                "u_val_min": float(np.min(rec.u[v])),
                "u_val_max": float(np.max(rec.u[v]))}
    out: dict[str, float] = {}
    for j in range(rec.p):
        out.update({f"{key}_{j}": value for key, value in
                    _output_figures(rec.y[:, j], ident.y_model[:, j], ident.n_train).items()})
    for l in range(rec.m):
        out[f"u_train_min_{l}"], out[f"u_train_max_{l}"] = float(np.min(rec.u[t, l])), float(np.max(rec.u[t, l]))
        out[f"u_val_min_{l}"], out[f"u_val_max_{l}"] = float(np.min(rec.u[v, l])), float(np.max(rec.u[v, l]))
    for key in ("nrmse_validation", "nrmse_training"):
        out[key] = max(out[f"{key}_{j}"] for j in range(rec.p))
    return out


def _output_figures(y: np.ndarray, yh: np.ndarray, n_train: int) -> dict[str, float]:
    """NRMSE (validation, training), validation RMSE and peak error of one output."""
    v, t = slice(n_train, len(y)), slice(0, n_train)
    err = y[v] - yh[v]
    k_peak = int(np.argmax(np.abs(err)))
    return {
        "nrmse_validation": nrmse(y[v], yh[v]),
        "nrmse_training": nrmse(y[t], yh[t]),
        "rmse_validation": float(np.sqrt(np.mean(err ** 2))),
        "peak_error": float(np.abs(err[k_peak])),
        "peak_k": float(n_train + k_peak),
    }


def coverage_problems(ident: Identified) -> list[str]:
    """Why the training data does not cover the activation centers (empty: it does). A MIMO center must
    lie inside the training range of every input."""
    f = ident.figures
    out = []
    mimo = ident.record.mimo
    for i, c in enumerate(ident.centers):
        if mimo:
            outside = [l for l, cl in enumerate(c) if not f[f"u_train_min_{l}"] <= cl <= f[f"u_train_max_{l}"]]
            if outside:
                l = outside[0]
                out.append(f"center {i} = [{', '.join(f'{v:g}' for v in c)}] lies outside the training range of "
                           f"input {l}, [{f[f'u_train_min_{l}']:g}, {f[f'u_train_max_{l}']:g}]")
                continue
        elif not f["u_train_min"] <= c <= f["u_train_max"]:
            out.append(f"center {i} = {c:g} lies outside the training input range "
                       f"[{f['u_train_min']:g}, {f['u_train_max']:g}]")
            continue
        if ident.shares[i] < MIN_ACTIVATION_SHARE:
            shown = f"[{', '.join(f'{v:g}' for v in c)}]" if mimo else f"{c:g}"
            out.append(f"partial model {i} (center {shown}) carries {ident.shares[i]:.3f} of the training activation, "
                       f"below {MIN_ACTIVATION_SHARE:g}")
    return out
