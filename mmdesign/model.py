"""Stage 2: validated spec -> the multimodel, numerically and as CasADi functions.

Holds the partial model of eq. (1) and the matrices of the paper's compact and augmented
forms, each built once:

* eq. (5):  augmented partial models (A_ai, B_ai) for the controller bank, and the PBH test
  that says whether each is stabilisable (used by the spec's validation);
* eq. (8)-(10): compact multimodel A_cf, B_cf and the vertices C~_cf_i;
* eq. (12)-(13), (28): fault-augmented A-bar, B-bar, T-bar and C-bar_i = [C~_cf_i, F_c];

and the symbolic CasADi functions of the activations (3) and of the multimodel step (1)/(7),
which the reference, the design and the identification's fit all use.
Plant convention used everywhere:
``x_i(k+1) = A_i x_i(k) + B_i u(k)``,
``y(k) = sum_i mu_i(u(k-1)) C_i x_i(k) + F f(k)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import casadi as ca
import numpy as np
from scipy.linalg import block_diag

if TYPE_CHECKING:  # the spec reads its partial models with this module: no import at run time
    from .spec import Spec


@dataclass(frozen=True)
class OperatingPoint:
    """(u0_i, x0_i, y0_i): the point about which partial model i is a linearisation (docs/method.md,
    "Operating points"). In the plant's absolute coordinates
    x_i(k+1) = x0_i + A_i (x_i(k) - x0_i) + B_i (u(k) - u0_i), y_i(k) = y0_i + C_i (x_i(k) - x0_i)."""

    u: float | np.ndarray  # a number with one input; shape (m,) with m > 1
    x: np.ndarray  # shape (n_i,)
    y: float | np.ndarray  # a number with one output; shape (p,) with p > 1


@dataclass(frozen=True)
class PartialModel:
    """One partial model (A_i, B_i, C_i) of eq. (1): x(k+1) = A x(k) + B u(k) + a, y_i = C x + c0, where
    the affine terms a and c0 come from its operating point (zero without one: the paper's form)."""

    A: np.ndarray
    B: np.ndarray  # one input: the column, shape (n_i,); m > 1 inputs: shape (n_i, m)
    C: np.ndarray  # one output: the row, shape (n_i,); p > 1 outputs: shape (p, n_i)
    name: str | None = None  # the optional label; messages and plots use it
    operating_point: OperatingPoint | None = None
    initial_state: np.ndarray | None = None  # x_i(0) of scenarios without x0, in the model's coordinates

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def inputs(self) -> int:
        """m, the number of inputs (columns of B_i)."""
        return 1 if self.B.ndim == 1 else int(self.B.shape[1])

    @property
    def outputs(self) -> int:
        """p, the number of measured outputs (rows of C_i)."""
        return 1 if self.C.ndim == 1 else int(self.C.shape[0])

    @property
    def Bm(self) -> np.ndarray:
        """B_i as an n_i x m matrix, whatever the number of inputs (the MIMO code's form)."""
        return self.B.reshape(self.n, -1) if self.B.ndim == 1 else self.B

    @property
    def Cm(self) -> np.ndarray:
        """C_i as a p x n_i matrix, whatever the number of outputs (the MIMO code's form)."""
        return self.C.reshape(1, -1) if self.C.ndim == 1 else self.C

    @property
    def a(self) -> np.ndarray:
        """The state's affine term x0 - A x0 - B u0 (zeros without an operating point)."""
        op = self.operating_point
        if op is None:
            return np.zeros(self.n)
        if self.B.ndim == 1:  # one input: the scalar form, operation for operation
            return op.x - self.A @ op.x - self.B * op.u
        return op.x - self.A @ op.x - self.B @ np.asarray(op.u, dtype=float)

    @property
    def c0(self) -> float | np.ndarray:
        """The output's affine term y0 - C x0 (0 without an operating point); shape (p,) with p > 1."""
        op = self.operating_point
        if self.C.ndim == 1:
            return 0.0 if op is None else float(op.y - self.C @ op.x)
        return np.zeros(self.outputs) if op is None else np.asarray(op.y, dtype=float) - self.C @ op.x

    @property
    def affine(self) -> bool:
        return self.operating_point is not None

    def label(self, i: int) -> str:
        """How messages name partial model i: ``partial model 2 'high'`` when it has a ``name:``."""
        return f"partial model {i}" + (f" '{self.name}'" if self.name else "")


def augmented_pair(m: PartialModel, T: float, tracked: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(A_ai, B_ai) of eq. (5): the partial model with the comparator integrator (4).

    One input and one output: B_ai is a vector (the paper's form). Otherwise, with the integrators
    e(k+1) = e(k) + T (y_c - C_t x(k+1)) of the ``tracked`` rows C_t of C_i (all rows by default),
    A_ai = [[A_i, 0], [-T C_t A_i, I]] and B_ai = [B_i; -T C_t B_i], of size n_i + p_t."""
    if m.B.ndim == 2 or m.C.ndim == 2:
        return augmented_pair_mimo(m, T, tracked)
    n = m.n
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = m.A
    A[n, :n] = -T * (m.C @ m.A)
    A[n, n] = 1.0
    B = np.concatenate([m.B, [-T * float(m.C @ m.B)]])
    return A, B


def augmented_pair_mimo(m: PartialModel, T: float, tracked: Sequence[int] | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(A_ai, B_ai) of eq. (5) with p_t integrators, one per tracked output (see :func:`augmented_pair`)."""
    n, Ct = m.n, m.Cm if tracked is None else m.Cm[list(tracked)]
    pt = Ct.shape[0]
    A = np.zeros((n + pt, n + pt))
    A[:n, :n] = m.A
    A[n:, :n] = -T * (Ct @ m.A)
    A[n:, n:] = np.eye(pt)
    B = np.vstack([m.Bm, -T * (Ct @ m.Bm)])
    return A, B


def augmented_modes(m: PartialModel, integrators: int = 1) -> list[complex]:
    """The modes of A_ai: A_ai is block triangular, so those of A_i and the integrators' z = 1."""
    return list(np.linalg.eigvals(m.A)) + [1.0] * integrators


def pbh_unreachable(A: np.ndarray, B: np.ndarray, z: complex) -> bool:
    """PBH test: whether the mode ``z`` of (A, B) is unreachable, rank [A - z I, B] < n.

    Each row of [A - z I, B] is scaled to unit size first (it keeps the rank and makes the test
    independent of T and of the units of the states and of y).
    """
    M = np.hstack([A - z * np.eye(len(A)), B[:, None] if B.ndim == 1 else B])
    scale = np.abs(M).max(axis=1, keepdims=True)
    M = M / np.where(scale > 0, scale, 1.0)
    return bool(np.linalg.matrix_rank(M, tol=1e-9) < len(A))


class StackedModels:
    """What every multimodel (SISO :class:`Multimodel`, MIMO ``model_mimo.MimoMultimodel``) derives from
    its stack of partial models: Nm blocks x_i inside x_cf of eq. (8), n = sum n_i."""

    blocks: tuple[slice, ...]
    Acf: np.ndarray

    @property
    def Nm(self) -> int:
        return len(self.blocks)

    @property
    def n(self) -> int:
        return int(self.Acf.shape[0])


@dataclass(frozen=True)
class Multimodel(StackedModels):
    """Numerical pieces of the multimodel and its CasADi functions."""

    spec: Spec
    T: float
    F: float
    centers: np.ndarray
    sigma: float
    blocks: tuple[slice, ...]  # where x_i sits inside x_cf
    Aa: tuple[np.ndarray, ...]  # eq. (5)
    Ba: tuple[np.ndarray, ...]
    Acf: np.ndarray  # eq. (8)
    Bcf: np.ndarray
    Ccf: tuple[np.ndarray, ...]  # C~_cf_i of eq. (10), rows of length n
    Abar: np.ndarray  # eq. (12)
    Bbar: np.ndarray
    Tbar: np.ndarray
    Cbar: tuple[np.ndarray, ...]  # C-bar_i of eq. (28), rows of length N1 = n + 1 + nh
    harmonic_blocks: tuple[slice, ...] = ()  # observer.harmonics: where each oscillator w_h sits in x-bar
    harmonic_input: np.ndarray | None = None  # B_h = [B_h,1; ...]: the direction of d(k) = sum_h w_h,1 into x

    @property
    def nh(self) -> int:
        """States of the harmonic oscillators (0 without observer.harmonics)."""
        return sum(b.stop - b.start for b in self.harmonic_blocks)

    @property
    def N1(self) -> int:
        """Size of x-bar = [x_cf; f; w]: n + 1 without harmonics, eq. (13); f sits at entry n."""
        return self.n + 1 + self.nh


def state_blocks(models: Sequence[PartialModel]) -> tuple[tuple[slice, ...], int]:
    """Where each x_i sits inside the stacked x_cf of eq. (8), and n = sum n_i."""
    offsets = np.concatenate([[0], np.cumsum([m.n for m in models])]).astype(int)
    return tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])), int(offsets[-1])


def build_multimodel(spec: Spec) -> Multimodel:
    """Assemble the compact and augmented matrices of eqs. (5), (8)-(13) and (28)."""
    models = spec.partial_models
    T, F = spec.sampling_time, spec.F
    blocks, n = state_blocks(models)
    pairs = [augmented_pair(m, T) for m in models]
    Acf = block_diag(*[m.A for m in models])
    Bcf = np.concatenate([m.B for m in models])
    Ccf = []
    for m, blk in zip(models, blocks):
        row = np.zeros(n)
        row[blk] = m.C
        Ccf.append(row)
    Abar = block_diag(Acf, np.eye(1))
    Bbar = np.concatenate([Bcf, [0.0]])
    Tbar = np.concatenate([np.zeros(n), [T]])
    Cbar = tuple(np.concatenate([c, [F]]) for c in Ccf)
    hblocks: tuple[slice, ...] = ()
    Bh = None
    periods = spec.observer.harmonics if spec.observer is not None else ()
    if periods:  # docs/method.md, "Harmonic disturbances": x-bar = [x_cf; f; w_1; ...; w_H]
        R = [oscillator(p) for p in periods]
        sizes_h = np.cumsum([0] + [len(r) for r in R]) + n + 1
        hblocks = tuple(slice(int(a), int(b)) for a, b in zip(sizes_h[:-1], sizes_h[1:]))
        Bd = spec.observer.disturbance_input
        Bh = np.concatenate([np.asarray(b, dtype=float) for b in Bd]) if Bd is not None else Bcf.copy()
        Abar = block_diag(Abar, *R)
        for blk in hblocks:  # x(k+1) = A_cf x + B_cf u + B_h d(k), d(k) = sum_h w_h,1(k)
            Abar[:n, blk.start] = Bh
        nh = int(sizes_h[-1]) - n - 1
        Bbar, Tbar = np.concatenate([Bbar, np.zeros(nh)]), np.concatenate([Tbar, np.zeros(nh)])
        Cbar = tuple(np.concatenate([c, np.zeros(nh)]) for c in Cbar)
    return Multimodel(spec, T, F, np.array(spec.activation.centers), spec.activation.sigma, blocks,
                      tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), Acf, Bcf, tuple(Ccf),
                      Abar, Bbar, Tbar, Cbar, hblocks, Bh)


def oscillator(period: float) -> np.ndarray:
    """R(theta), theta = 2 pi / period: w = [d; q] with d(k) = a sin(theta k + phi), q(k) = a cos(theta k + phi)
    gives w(k+1) = [[cos theta, sin theta], [-sin theta, cos theta]] w(k). Period 2 (theta = pi) is the
    one state d(k+1) = -d(k): its q is identically 0 and a second state of mode -1 could not be observed."""
    if period == 2.0:
        return -np.eye(1)
    th = 2.0 * np.pi / period
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, s], [-s, c]])


def activations(nu: ca.SX, centers, sigma) -> ca.SX:
    """Normalized Gaussian activations mu_i(nu), eq. (3), as an SX column.

    ``centers`` and ``sigma`` are numbers (the design) or SX symbols (identification, which fits
    them). The exponents are shifted by their maximum (the smallest squared distance), so the
    largest term is exp(0) = 1: the sum is >= 1 and never underflows or overflows, whatever nu. The
    shift cancels in the ratio, so this is eq. (3).
    """
    symbolic = isinstance(centers, (ca.SX, ca.MX))
    cs = [centers[i] for i in range(centers.numel())] if symbolic else [float(c) for c in centers]
    sigma2 = sigma * sigma if isinstance(sigma, (ca.SX, ca.MX)) else float(sigma) * float(sigma)
    return normalized_gaussians([((nu - c) * (nu - c)) / sigma2 for c in cs])


def normalized_gaussians(d: Sequence[Any]) -> ca.SX:
    """w_i / sum_j w_j with w_i = exp(-(d_i - min_j d_j)) as an SX column: eq. (3) from the scaled squared
    distances d_i (one input, or the sum over the m inputs of a MIMO spec's)."""
    dmin = d[0]
    for di in d[1:]:
        dmin = ca.fmin(dmin, di)
    w = [ca.exp(-(di - dmin)) for di in d]
    total = w[0]
    for wi in w[1:]:
        total = total + wi
    return ca.vertcat(*[wi / total for wi in w])


def activation_values(nu: np.ndarray, centers: Sequence[float], sigma: float) -> np.ndarray:
    """mu_i(nu) of eq. (3) for an array of nu: shape (len(nu), Nm), evaluated by :func:`activations`."""
    s = ca.SX.sym("nu")
    f = ca.Function("mu", [s], [activations(s, np.asarray(centers, dtype=float), sigma)])
    nu = np.asarray(nu, dtype=float).ravel()
    return np.array(f.map(len(nu))(nu[None, :]).full()).T if len(nu) else np.zeros((0, len(centers)))


def activation_function(mm: Multimodel) -> ca.Function:
    """CasADi function nu -> mu(nu) of eq. (3)."""
    nu = ca.SX.sym("nu")
    return ca.Function("mu", [nu], [activations(nu, mm.centers, mm.sigma)], ["nu"], ["mu"])


def multimodel_step(models: Sequence[tuple[Any, Any, Any]], x: ca.SX, u_prev: ca.SX, u: ca.SX,
                    centers: Any, sigma: Any, offsets: Sequence[tuple[Any, Any]] | None = None) -> tuple[ca.SX, ca.SX]:
    """One sample of the multimodel (1): (x(k+1), y(k)) as SX, for the stacked state x = [x_0; ...].

    ``x_i(k+1) = A_i x_i(k) + B_i u(k) + a_i``, ``y(k) = sum_i mu_i(u(k-1)) (C_i x_i(k) + c0_i)`` (eq. (3)
    for mu). ``models`` are (A_i, B_i, C_i): numbers (the spec's) or SX (the identification's parameters),
    with C_i numbers; ``centers`` and ``sigma`` as for :func:`activations`. ``offsets`` are the affine
    terms (a_i, c0_i) of models at operating points (:class:`PartialModel`); None: the paper's form.
    """
    mu = activations(u_prev, centers, sigma)
    y = 0
    x_next = []
    start = 0
    for i, (A, B, C) in enumerate(models):
        n = len(C)
        xi = x[start:start + n]
        yi = ca.dot(ca.DM(np.asarray(C, dtype=float)), xi)
        xi_next = (ca.mtimes(A if isinstance(A, ca.SX) else ca.DM(A), xi)
                   + (B if isinstance(B, ca.SX) else ca.DM(np.asarray(B, dtype=float))) * u)
        if offsets is not None:
            a, c0 = offsets[i]
            yi = yi + (c0 if isinstance(c0, ca.SX) else float(c0))
            xi_next = xi_next + (a if isinstance(a, ca.SX) else ca.DM(np.asarray(a, dtype=float)))
        y = y + mu[i] * yi
        x_next.append(xi_next)
        start += n
    return ca.vertcat(*x_next), y


def initial_plant_state(models: Sequence[PartialModel], x0: Sequence[np.ndarray] | None) -> np.ndarray:
    """The multimodel plant's x(0): a scenario's ``x0``, else each model's ``initial_state``, else zeros
    (all in the models' own coordinates, the absolute ones of a model at an operating point)."""
    if x0 is not None:
        return np.concatenate(x0)
    return np.concatenate([m.initial_state if m.initial_state is not None else np.zeros(m.n) for m in models])


def model_offsets(models: Sequence[PartialModel]) -> list[tuple[np.ndarray, float]] | None:
    """The affine terms (a_i, c0_i) of the partial models, or None when none has an operating point
    (then every expression is the paper's, operation for operation)."""
    if not any(m.affine for m in models):
        return None
    return [(m.a, m.c0) for m in models]


def plant_functions(mm: Multimodel) -> tuple[ca.Function, ca.Function]:
    """The multimodel as a plant, eq. (7) without the fault: (output, update) CasADi functions.

    ``output(x, u_prev) -> y_true = sum_i mu_i(u(k-1)) (C_i x_i(k) + c0_i)``;
    ``update(x, u) -> x_next = A_cf x + B_cf u + a``. The closed loop adds F f(k) and the noise.
    """
    x = ca.SX.sym("x", mm.n)
    u_prev, u = ca.SX.sym("u_prev"), ca.SX.sym("u")
    models = [(m.A, m.B, m.C) for m in mm.spec.partial_models]
    x_next, y_true = multimodel_step(models, x, u_prev, u, mm.centers, mm.sigma,
                                     model_offsets(mm.spec.partial_models))
    output = ca.Function("plant_output", [x, u_prev], [y_true], ["x", "u_prev"], ["y_true"])
    update = ca.Function("plant_update", [x, u], [x_next], ["x", "u"], ["x_next"])
    return output, update


def simulate_multimodel(models: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], centers: Sequence[float],
                        sigma: float, u: np.ndarray,
                        offsets: Sequence[tuple[np.ndarray, float]] | None = None) -> np.ndarray:
    """Output y(0..N-1) of the multimodel (1) for the input u(0..N-1), from rest at u(-1) = u(0):
    each x_i(0) is the steady state (I - A_i)^-1 (B_i u(0) + a_i); ``offsets`` as for :func:`multimodel_step`."""
    u = np.asarray(u, dtype=float).ravel()
    if not len(u):
        return np.zeros(0)
    n = sum(len(C) for _, _, C in models)
    x = ca.SX.sym("x", n)
    u_prev, uk = ca.SX.sym("u_prev"), ca.SX.sym("u")
    x_next, y = multimodel_step(models, x, u_prev, uk, np.asarray(centers, dtype=float), sigma, offsets)
    step = ca.Function("mm_step", [x, ca.vertcat(u_prev, uk)], [x_next, y])
    a = [o[0] for o in offsets] if offsets is not None else [np.zeros(len(A)) for A, _, _ in models]
    x0 = np.concatenate([np.linalg.solve(np.eye(len(A)) - A, B * u[0] + ai) for (A, B, _), ai in zip(models, a)])
    run = step.mapaccum("mm_run", len(u), [0], [0])
    _, ys = run(x0, np.vstack([np.concatenate([[u[0]], u[:-1]]), u]))
    return np.array(ys.full()).ravel()
