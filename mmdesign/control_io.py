"""python-control in and out: a spec from discrete ``control.StateSpace`` partial models, and the
partial models and controller closed loops back as ``control.StateSpace`` (docs/api.md).

python-control is the optional extra ``mmdesign[control]``; it is imported when one of these
functions is called, so ``import mmdesign`` works without it.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np


def _control():
    try:
        import control
    except ImportError:
        raise ImportError("python-control is not installed; install the extra: pip install 'mmdesign[control]'") \
            from None
    return control


def _check_system(ct, sys: Any, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, dt) of ``systems[i]``: a discrete StateSpace without feedthrough. A single-input
    single-output system gives B and C as vectors (the paper's form), a MIMO one (issue 19) as matrices."""
    where = f"systems[{i}]"
    if not isinstance(sys, ct.StateSpace):
        hint = " (convert a TransferFunction with control.ss())" if isinstance(sys, ct.TransferFunction) else ""
        raise TypeError(f"{where}: is {type(sys).__name__}, expected a discrete control.StateSpace{hint}")
    dt = sys.dt
    if dt is None or dt is False or dt == 0:
        raise ValueError(f"{where}: is continuous-time (dt = {dt}), expected a discrete system; discretise it first, "
                         "e.g. control.c2d(sys, T)")
    if dt is True:
        raise ValueError(f"{where}: is discrete with an unspecified sampling time (dt = True), expected dt = T in "
                         "seconds")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    if A.shape[0] == 0:
        raise ValueError(f"{where}: has no states, expected at least one")
    if np.any(D != 0.0):
        raise ValueError(f"{where}: has feedthrough D = {D[D != 0.0][0]:g}, expected D = 0 (the partial models of "
                         "eq. (1) have y_i = C_i x_i)")
    if sys.ninputs == 1 and sys.noutputs == 1:
        return A, B.ravel(), C.ravel(), float(dt)
    return A, B, C, float(dt)


def partial_models_of(systems: Sequence[Any]) -> tuple[list[dict[str, list]], float]:
    """The ``partial_models`` entries of ``systems`` and their common dt (see :func:`mmdesign.from_control`)."""
    ct = _control()
    if isinstance(systems, ct.StateSpace) or not isinstance(systems, Sequence) or len(systems) == 0:
        raise TypeError("systems: expected a non-empty list of discrete control.StateSpace, one per partial model")
    models, dts = [], []
    for i, sys in enumerate(systems):
        A, B, C, dt = _check_system(ct, sys, i)
        if dts and dt != dts[0]:
            raise ValueError(f"systems[{i}]: has dt = {dt!r}, but systems[0] has dt = {dts[0]!r}; expected every "
                             "partial model sampled at the same T")
        if i and (sys.ninputs, sys.noutputs) != (systems[0].ninputs, systems[0].noutputs):
            raise ValueError(f"systems[{i}]: has {sys.ninputs} input(s) and {sys.noutputs} output(s), but systems[0] "
                             f"has {systems[0].ninputs} and {systems[0].noutputs}; expected every partial model with "
                             "the same inputs u and outputs y")
        dts.append(dt)
        models.append({"A": A.tolist(), "B": B.tolist(), "C": C.tolist()})
    return models, dts[0]


def state_space(A: np.ndarray, B: np.ndarray, C: np.ndarray, T: float, inputs: list[str], outputs: list[str],
                states: list[str], name: str):
    """``control.StateSpace(A, B, C, 0, dt=T)``: B and C as vectors for one input and one output, else as
    matrices (n x m, p x n)."""
    ct = _control()
    B = np.reshape(B, (-1, 1)) if np.ndim(B) == 1 else np.asarray(B, dtype=float)
    C = np.reshape(C, (1, -1)) if np.ndim(C) == 1 else np.asarray(C, dtype=float)
    return ct.ss(np.asarray(A, dtype=float), B, C, np.zeros((C.shape[0], B.shape[1])), T,
                 inputs=inputs, outputs=outputs, states=states, name=name)


def closed_loop_matrices(Aa: np.ndarray, Ba: np.ndarray, C: np.ndarray, K: np.ndarray, T: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Controller i on its own partial model, eqs. (4)-(6), without saturation.

    State w(k) = [x_i(k); e(k)] with e(k) = e(k-1) + T (y_c(k) - y_i(k)) and u(k) = -K w(k):
    w(k+1) = (A_ai - B_ai K) w(k) + [0; T] y_c(k+1), y_i(k) = [C_i, 0] w(k). The input is the
    reference of the next sample (the integrator of eq. (4) takes y_c(k+1) with y_i(k+1)). A MIMO
    controller (issue 19): e holds the p_t integrators of the tracked outputs, the input is their y_c
    ([0; T I]) and the output every y_i = [C_i, 0] w.
    """
    if np.ndim(Ba) == 2 or np.ndim(C) == 2:  # MIMO (issue 19): p_t integrators, input the tracked y_c
        Cm = np.atleast_2d(C)
        n = Cm.shape[1]
        pt = Aa.shape[0] - n
        Bw = np.zeros((n + pt, pt))
        Bw[n:, :] = T * np.eye(pt)
        return Aa - np.atleast_2d(Ba) @ np.atleast_2d(K), Bw, np.hstack([Cm, np.zeros((Cm.shape[0], pt))])
    n = Aa.shape[0] - 1
    A = Aa - np.outer(Ba, K)  # the matrix whose eigenvalues design.json records
    B = np.zeros(n + 1)
    B[n] = T
    return A, B, np.concatenate([C, [0.0]])
