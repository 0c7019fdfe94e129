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
from .record import Record
from .settings import IdentificationSpec

MIN_ACTIVATION_SHARE = 0.02  # each partial model carries at least this share of the training activation
INITIAL_POLE_RADIUS = 0.999  # initial guesses are pulled inside this radius (and inside max_pole)


# --------------------------------------------------------------------------- model structure


def _sections(order: int) -> list[int]:
    """Orders of the parallel sections of a partial model: second-order ones, then a first-order one."""
    return [2] * (order // 2) + [1] * (order % 2)


def _n_params(order: int) -> int:
    return 2 * order


def _matrices(theta: Any, order: int, lib: Any = np) -> tuple[Any, Any, Any]:
    """(A, B, C) of a partial model from its 2*order parameters (numpy or CasADi)."""
    secs = _sections(order)
    A = lib.zeros((order, order)) if lib is np else ca.SX.zeros(order, order) if isinstance(theta, ca.SX) \
        else ca.MX.zeros(order, order)
    B = [None] * order
    C = np.zeros(order)
    j = p = 0
    for s in secs:
        if s == 2:
            c1, c0, b1, b2 = theta[p], theta[p + 1], theta[p + 2], theta[p + 3]
            A[j, j], A[j, j + 1], A[j + 1, j] = -c1, 1.0, -c0
            B[j], B[j + 1] = b1, b2
            C[j] = 1.0
        else:
            a, b = theta[p], theta[p + 1]
            A[j, j] = a
            B[j] = b
            C[j] = 1.0
        j += s
        p += 2 * s
    B = np.array([float(b) for b in B]) if lib is np else ca.vertcat(*B)
    return A, B, C


def _stability_constraints(theta: Any, order: int, r: float) -> list[Any]:
    """Linear g(theta) >= 0 that put every pole of the partial model inside |z| <= r.

    z^2 + c1 z + c0 has both roots in |z| <= r iff |c0| <= r^2 and |c1| <= r + c0 / r
    (the Schur-Cohn conditions of the polynomial scaled by r); z - a iff |a| <= r.
    """
    g = []
    p = 0
    for s in _sections(order):
        if s == 2:
            c1, c0 = theta[p], theta[p + 1]
            g += [r * r - c0, r * r + c0, r + c0 / r - c1, r + c0 / r + c1]
        else:
            a = theta[p]
            g += [r - a, r + a]
        p += 2 * s
    return g


def _theta_from_tf(num: np.ndarray, den: np.ndarray, order: int, r: float) -> np.ndarray:
    """Parameters of the parallel sections from a transfer function num(z)/den(z) (den monic, degree order).

    Poles outside radius r are pulled onto 0.999 r (the numerators are then matched to the
    original DC gain); conjugate pairs form sections first, then real poles pair by size.
    """
    den = np.asarray(den, dtype=float) / den[0]
    num = np.asarray(num, dtype=float)
    num = np.concatenate([np.zeros(order - len(num) + 1), num])[1:] if len(num) <= order + 1 else num[-order:]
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


def _arx_initial(u: np.ndarray, y: np.ndarray, u_prev0: float, order: int, weights: np.ndarray,
                 r: float) -> np.ndarray:
    """Weighted least squares ARX fit y(k) = -sum a_j y(k-j) + sum b_j u(k-j), as parallel sections."""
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


def _theta_from_model(A: np.ndarray, B: np.ndarray, C: np.ndarray, r: float) -> np.ndarray:
    from scipy.signal import ss2tf

    num, den = ss2tf(A, B.reshape(-1, 1), C.reshape(1, -1), np.zeros((1, 1)))
    return _theta_from_tf(num[0], den, A.shape[0], r)


# --------------------------------------------------------------------------- fit


@dataclass(frozen=True)
class FittedModel:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    point: tuple[float, float] | None = None  # (u0, y0) with identification.offsets
    x0: np.ndarray | None = None  # the operating point's state; zero state = rest at the record's u(0)

    @property
    def offsets(self) -> tuple[np.ndarray, float]:
        """(a, c0) of x(k+1) = A x + B u + a, y = C x + c0: the affine terms of :class:`PartialModel` at
        the operating point (u0, x0, y0)."""
        op = None if self.point is None else OperatingPoint(
            self.point[0], np.zeros(len(self.A)) if self.x0 is None else self.x0, self.point[1])
        m = PartialModel(self.A, self.B, self.C, operating_point=op)
        return m.a, m.c0

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.B)))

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


@dataclass
class Identified:
    """The identified multimodel and the figures of the fit."""

    models: tuple[FittedModel, ...]
    centers: tuple[float, ...]
    sigma: float
    n_train: int
    y_model: np.ndarray  # the multimodel's output over the whole record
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


def fit(record: Record, orders: Sequence[int], centers: Sequence[float], sigma: float,
        settings: IdentificationSpec, initial: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        ) -> Identified:
    """Output-error fit of the multimodel to ``record`` (see the module docstring).

    The first (1 - validation_fraction) of the record trains, the rest validates: the
    multimodel is simulated over the whole record and judged on the validation part.
    Inputs and outputs are scaled by their largest magnitudes inside the NLP.
    """
    u, y = record.u, record.y
    N = record.steps
    n_train = int(round((1.0 - settings.validation_fraction) * N))
    if n_train < 10 or N - n_train < 10:
        raise ModelRefused(f"the record of {N} samples is too short to split into training and validation "
                           "(at least 10 samples each)")
    us = max(float(np.max(np.abs(u))), 1e-300)
    ys = max(float(np.max(np.abs(y))), 1e-300)
    un, yn = u / us, y / ys
    Nm = len(orders)
    r = settings.max_pole
    r0 = min(r, INITIAL_POLE_RADIUS)
    cn, sn = np.array(centers, dtype=float) / us, float(sigma) / us

    # initial guess, per partial model
    mu_train = activation_values(np.concatenate([[un[0]], un[:n_train - 1]]), cn, sn)
    theta0 = []
    for i, n in enumerate(orders):
        if initial is not None:
            A, B, C = initial[i]
            theta0.append(_theta_from_model(A, B * us / ys, C, r0))
        else:
            theta0.append(_arx_initial(un[:n_train], yn[:n_train], un[0], n, mu_train[:, i], r0))
    sizes = [_n_params(n) for n in orders]

    t0 = time.perf_counter()
    th = ca.MX.sym("theta", sum(sizes))
    act = ca.MX.sym("act", Nm + 1) if settings.fit_centers else None
    # the step of the whole multimodel, symbolic in the parameters
    ths = ca.SX.sym("th", sum(sizes))
    acs = ca.SX.sym("ac", Nm + 1)
    n_tot = sum(orders)
    xs = ca.SX.sym("x", n_tot)
    up, uk = ca.SX.sym("up"), ca.SX.sym("uk")
    parts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    mats = [_matrices(ths[parts[i]:parts[i + 1]], n, ca) for i, n in enumerate(orders)]
    # identification.offsets: model i at the operating point (u0 = its center, y0 = d_i; in deviation states), i.e.
    # x_i(k+1) = A_i x_i + B_i (u - c_i), y_i = C_i x_i + d_i, with the d_i fitted too
    ds = ca.SX.sym("d", Nm if settings.offsets else 0)
    offs = [(-B * acs[i], ds[i]) for i, (_, B, _) in enumerate(mats)] if settings.offsets else None
    x_next, y_hat = multimodel_step(mats, xs, up, uk, acs[:Nm], acs[Nm], offs)  # eqs. (1), (3), the model's own
    u0s = ca.SX.sym("u0")
    if settings.offsets:  # at rest at u(0): x_i(0) = (I - A_i)^-1 B_i (u(0) - c_i)
        x_init = [ca.solve(ca.SX.eye(n) - A, B * (u0s - acs[i])) for i, (n, (A, B, _)) in enumerate(zip(orders, mats))]
    else:  # (I - A_i)^-1 B_i u(0), the expression of the offset-free fit as it always was
        x_init = [ca.solve(ca.SX.eye(n) - A, B) * u0s for n, (A, B, _) in zip(orders, mats)]
    step = ca.Function("oe_step", [xs, ca.vertcat(up, uk), ths, acs, ds], [x_next, y_hat])
    x0f = ca.Function("oe_x0", [ths, acs, u0s], [ca.vertcat(*x_init)])
    sim = step.mapaccum("oe_sim", n_train, [0], [0])
    act_value = act if act is not None else ca.DM(np.concatenate([cn, [sn]]))
    dv = ca.MX.sym("dv", Nm) if settings.offsets else ca.DM.zeros(0)
    uu = np.vstack([np.concatenate([[un[0]], un[:n_train - 1]]), un[:n_train]])
    _, yhat = sim(x0f(th, act_value, un[0]), ca.DM(uu), th, act_value, dv)
    res = yhat.T - ca.DM(yn[:n_train])
    cost = ca.sumsqr(res) / n_train
    g = []
    for i, n in enumerate(orders):
        g += _stability_constraints(th[parts[i]:parts[i + 1]], n, r)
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
        gains = [float(C @ np.linalg.solve(np.eye(n) - A, B)) for n, (A, B, C) in
                 zip(orders, (_matrices(theta0[i], n) for i, n in enumerate(orders)))]
        x = ca.vertcat(x, dv)
        x_init0 = np.concatenate([x_init0, [gi * ci for gi, ci in zip(gains, cn)]])
        lbx = np.concatenate([lbx, -np.inf * np.ones(Nm)])
        ubx = np.concatenate([ubx, np.inf * np.ones(Nm)])
    nlp = {"x": x, "f": cost, "g": ca.vertcat(*g)}
    # Gauss-Newton Hessian 2 J^T J / N of the least-squares cost (the constraints are linear)
    jac = ca.jacobian(res, x)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", len(g))
    hess = ca.Function("oe_gauss_newton", [x, ca.MX.sym("p", 0), lam_f, lam_g],
                       [ca.triu(lam_f * (2.0 / n_train) * ca.mtimes(jac.T, jac))],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.max_iter": settings.max_iter,
            "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-6, "hess_lag": hess}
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
    d_fit = xopt[len(xopt) - Nm:] * ys if settings.offsets else None
    models = []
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
    ident = Identified(tuple(models), tuple(float(c) for c in centers), float(sigma), n_train, y_model, record,
                       int(stats.get("iter_count", -1)), str(stats.get("return_status", "?")), build_time,
                       solve_time, float(sol["f"]) * ys * ys, tuple(float(s) for s in shares))
    ident.figures = figures(ident)
    return ident


def figures(ident: Identified) -> dict[str, float]:
    y, yh, v = ident.record.y, ident.y_model, ident.validation
    t = slice(0, ident.n_train)
    err = y[v] - yh[v]
    k_peak = int(np.argmax(np.abs(err)))
    return {
        "nrmse_validation": nrmse(y[v], yh[v]),
        "nrmse_training": nrmse(y[t], yh[t]),
        "rmse_validation": float(np.sqrt(np.mean(err ** 2))),
        "peak_error": float(np.abs(err[k_peak])),
        "peak_k": float(ident.n_train + k_peak),
        "u_train_min": float(np.min(ident.record.u[t])),
        "u_train_max": float(np.max(ident.record.u[t])),
        "u_val_min": float(np.min(ident.record.u[v])),
        "u_val_max": float(np.max(ident.record.u[v])),
    }


def coverage_problems(ident: Identified) -> list[str]:
    """Why the training data does not cover the activation centers (empty: it does)."""
    f = ident.figures
    out = []
    for i, c in enumerate(ident.centers):
        if not f["u_train_min"] <= c <= f["u_train_max"]:
            out.append(f"center {i} = {c:g} lies outside the training input range "
                       f"[{f['u_train_min']:g}, {f['u_train_max']:g}]")
        elif ident.shares[i] < MIN_ACTIVATION_SHARE:
            out.append(f"partial model {i} (center {c:g}) carries {ident.shares[i]:.3f} of the training activation, "
                       f"below {MIN_ACTIVATION_SHARE:g}")
    return out
