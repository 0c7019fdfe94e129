"""Observer-design coordinates for partial models whose states are badly scaled (SISO and MIMO).

The LMIs (23)-(24) bound X-bar between I and 1e6 I, and Clarabel's tolerances are absolute: a model
written in SI units (a flow in m^3/s beside a level in m, read in cm) needs an X-bar whose entries span
more than that, and the synthesis reports "infeasible for every decay rate" where the same model in
other units certifies at the bound. Found by a new user's `mmdesign linearize` of a tank (docs/method.md,
"Scaled observer coordinates").

The remedy is a similarity, exact in floating point: x_i = D_i x'_i with D_i diagonal powers of two from
``scipy.linalg.matrix_balance`` of [[A_i, 0], [C_i, 0]] (the output rows included, so that the states
are balanced against the measured outputs; C_i is p x n_i for a MIMO spec), scaled as a whole so that
max |C_i D_i| is a power of two near 1: the states in the output's units, as the faults are (their
scale is 1). A factor beyond 2^26 (about sqrt(1 / eps) of a double) either way is clipped there: such a
state barely couples (measured on random specs: factors up to 2.5e27, which also overflowed the integer
cast inside ``matrix_balance``), and a larger factor only moves rounding around. The observer is
designed on the scaled multimodel (with ``decay_rate: max``, once more in coordinates refined from its
own X-bar', :func:`refined_scaling`, keeping the faster), and its gains are mapped back:
x-bar = D-bar x-bar', D-bar = blkdiag(D_1, ..., D_Nm, 1, ...) (the fault and oscillator states
unscaled), K-bar = D-bar K-bar', E-bar = D-bar E-bar', X-bar = D-bar^-1 X-bar' D-bar^-1,
S-bar = D-bar^-1 S-bar', W-bar = D-bar^-1 W-bar'. The error dynamics N_ij = D-bar N'_ij D-bar^-1 have the
same eigenvalues, and V = e' X' e is the same Lyapunov function; :func:`.certificate.certify` checks
Theorem 1 in the scaled coordinates the gains record (``ObserverGains.scaling``). Models whose balancing
factors all lie within SCALE_LIMIT of 1 are designed as written (every shipped spec, SISO and MIMO:
their designs are unchanged, operation for operation). :func:`balanced_observer` is the one piece both
designs (SISO ``mmdesign.design``, MIMO ``mmdesign.design.mimo``) call.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.linalg import matrix_balance

from ..errors import DesignError
from ..spec import Spec

SCALE_LIMIT = 16.0  # balancing factors within [1/16, 16]: the model is designed as written
SCALE_CLIP = 26  # log2 of the largest factor used (2^26 ~ sqrt(1 / eps)): beyond, a state barely couples


def balancing_factors(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """D_i of one partial model (powers of two): ``matrix_balance`` of [[A_i, 0], [C_i, 0]] (C_i p x n_i),
    the states to the outputs' size, every factor clipped to [2^-SCALE_CLIP, 2^SCALE_CLIP]."""
    n, p = A.shape[0], C.shape[0]
    M = np.zeros((n + p, n + p))
    M[:n, :n] = A
    M[n:, :n] = C
    # scipy casts the factors to int on the way (its permutation, unused with permute=False): a factor
    # beyond 2^63 warns "invalid value encountered in cast" there; it is clipped below
    with np.errstate(invalid="ignore"):
        _, (s, _perm) = matrix_balance(M, permute=False, separate=True)
    di = s[:n] / s[n]
    # and the whole model's states to the output's size: max |C_i D_i| a power of two near 1 (measured
    # on a tank in SI units: alpha 0.0149 against the bound 0.0151, 0.0103 without this step)
    seen = float(np.max(np.abs(C * di)))
    if seen > 0.0:  # a model that sees no output keeps the balancing's own size
        di = di / 2.0 ** np.round(np.log2(seen))
    return 2.0 ** np.clip(np.log2(di), -SCALE_CLIP, SCALE_CLIP)


def state_scaling(spec: Spec) -> np.ndarray | None:
    """The diagonal of D = blkdiag(D_1, ..., D_Nm) (powers of two), or None when every factor is within
    SCALE_LIMIT of 1."""
    d = np.concatenate([balancing_factors(m.A, m.Cm) for m in spec.partial_models])
    return d if float(np.max(np.abs(np.log2(d)))) > np.log2(SCALE_LIMIT) else None


def scaled_spec(spec: Spec, d: np.ndarray) -> Spec:
    """The same spec in the coordinates x'_i = D_i^-1 x_i: A' = D^-1 A D, B' = D^-1 B, C' = C D, and the
    operating points, initial states and disturbance inputs moved with them."""
    models, k = [], 0
    for m in spec.partial_models:
        di = d[k:k + m.n]
        k += m.n
        op = m.operating_point
        models.append(dataclasses.replace(
            m, A=m.A * di[None, :] / di[:, None], B=(m.B.T / di).T, C=m.C * di,
            operating_point=None if op is None else dataclasses.replace(op, x=op.x / di),
            initial_state=None if m.initial_state is None else m.initial_state / di))
    obs = spec.observer
    if obs.disturbance_input is not None:
        bd, k = [], 0
        for m, b in zip(spec.partial_models, obs.disturbance_input):
            bd.append((np.asarray(b).T / d[k:k + m.n]).T)
            k += m.n
        obs = dataclasses.replace(obs, disturbance_input=tuple(bd))
    return dataclasses.replace(spec, partial_models=tuple(models), observer=obs)


def refined_scaling(d: np.ndarray, X_scaled: np.ndarray) -> np.ndarray:
    """D refined by the solution itself: the states' diagonal of X-bar' equilibrated (Jacobi scaling,
    powers of two, geometric mean kept). The balancing only sees A_i and C_i; the Lyapunov matrix shows
    the scale the LMIs need (measured on tests/data/two_tanks.yaml in other units: alpha 0.0410 balanced,
    0.0535 refined, the well-scaled model's 0.0535)."""
    e = np.diag(X_scaled)[:d.size] ** -0.5
    e = e / np.exp(np.mean(np.log(e)))
    return d * 2.0 ** np.round(np.log2(e))


def balanced_observer(spec: Spec, design_in: Callable[[Spec], object], size: int) -> tuple[object, str]:
    """The observer of ``spec`` by ``design_in`` (a spec -> ObserverGains), in balanced coordinates when
    its states are badly scaled (:func:`state_scaling`), with the gains mapped back to the spec's
    coordinates (``size``: the order of A-bar); and what the synthesis reason adds (empty as written)."""
    d = state_scaling(spec)
    if d is None:
        return design_in(spec), ""
    gains = design_in(scaled_spec(spec, d))
    if spec.observer.decay_rate is None:  # 'max': once more in coordinates refined from X-bar', the faster
        d2 = refined_scaling(d, gains.X)
        if not (d2 == d).all():
            try:
                better = design_in(scaled_spec(spec, d2))
            except DesignError:
                better = None
            if better is not None and better.alpha > gains.alpha:
                gains, d = better, d2
    return unscaled_gains(gains, bar_scaling(d, size)), (
        f"; designed in balanced state coordinates x = D x' (D from {float(d.min()):.3g} to "
        f"{float(d.max()):.3g}: the states are badly scaled, mmdesign/design/scaling.py)")


def bar_scaling(d: np.ndarray, size: int) -> np.ndarray:
    """The diagonal of D-bar: D for the partial models' states, 1 for the fault and oscillator states."""
    return np.concatenate([d, np.ones(size - d.size)])


def _rows(v: np.ndarray, arr: np.ndarray) -> np.ndarray:
    return v.reshape((-1,) + (1,) * (arr.ndim - 1))


def unscaled_gains(g, dbar: np.ndarray):
    """Gains designed in the scaled coordinates, in the spec's own (they carry ``scaling = D-bar``)."""
    return dataclasses.replace(
        g, X=g.X / np.outer(dbar, dbar), S=g.S / _rows(dbar, g.S), W=g.W / _rows(dbar, g.W),
        Kbar=g.Kbar * _rows(dbar, g.Kbar), Ebar=g.Ebar * _rows(dbar, g.Ebar), scaling=dbar)


def scaled_for_check(g, N: list[list[np.ndarray]]):
    """X', the vertex matrices N'_ij and a row scaling of the (24) residual in the scaled coordinates
    of ``g`` (identity when it has none): what :func:`.certificate.certify` checks."""
    if g.scaling is None:
        return g.X, N, None
    d = g.scaling
    Ns = [[Nij * d[None, :] / d[:, None] for Nij in row] for row in N]
    return g.X * np.outer(d, d), Ns, d
