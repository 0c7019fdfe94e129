"""Stage 2: validated spec -> the multimodel, numerically and as CasADi functions.

Holds the matrices of the paper's compact and augmented forms, each built once:

* eq. (5):  augmented partial models (A_ai, B_ai) for the controller bank;
* eq. (8)-(10): compact multimodel A_cf, B_cf and the vertices C~_cf_i;
* eq. (12)-(13), (28): fault-augmented A-bar, B-bar, T-bar and C-bar_i = [C~_cf_i, F_c];

and the symbolic CasADi functions of the activations (3) and of the plant (7).
Plant convention used everywhere:
``x_i(k+1) = A_i x_i(k) + B_i u(k)``,
``y(k) = sum_i mu_i(u(k-1)) C_i x_i(k) + F f(k)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import block_diag

from .spec import Spec, augmented_pair


@dataclass(frozen=True)
class Multimodel:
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
    Cbar: tuple[np.ndarray, ...]  # C-bar_i of eq. (28), rows of length n+1

    @property
    def Nm(self) -> int:
        return len(self.blocks)

    @property
    def n(self) -> int:
        return int(self.Acf.shape[0])


def build_multimodel(spec: Spec) -> Multimodel:
    """Assemble the compact and augmented matrices of eqs. (5), (8)-(13) and (28)."""
    models = spec.partial_models
    T, F = spec.sampling_time, spec.F
    sizes = [m.n for m in models]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    n = int(offsets[-1])
    blocks = tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:]))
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
    return Multimodel(spec, T, F, np.array(spec.activation.centers), spec.activation.sigma, blocks,
                      tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), Acf, Bcf, tuple(Ccf),
                      Abar, Bbar, Tbar, Cbar)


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
    d = [((nu - c) * (nu - c)) / sigma2 for c in cs]
    dmin = d[0]
    for di in d[1:]:
        dmin = ca.fmin(dmin, di)
    w = [ca.exp(-(di - dmin)) for di in d]
    total = w[0]
    for wi in w[1:]:
        total = total + wi
    return ca.vertcat(*[wi / total for wi in w])


def activation_function(mm: Multimodel) -> ca.Function:
    """CasADi function nu -> mu(nu) of eq. (3)."""
    nu = ca.SX.sym("nu")
    return ca.Function("mu", [nu], [activations(nu, mm.centers, mm.sigma)], ["nu"], ["mu"])


def plant_functions(mm: Multimodel) -> tuple[ca.Function, ca.Function]:
    """The multimodel as a plant, eq. (7) without the fault: (output, update) CasADi functions.

    ``output(x, u_prev) -> y_true = sum_i mu_i(u(k-1)) C_i x_i(k)``;
    ``update(x, u) -> x_next = A_cf x + B_cf u``. The closed loop adds F f(k) and the noise.
    """
    x = ca.SX.sym("x", mm.n)
    u_prev, u = ca.SX.sym("u_prev"), ca.SX.sym("u")
    mu = activations(u_prev, mm.centers, mm.sigma)
    y_true = 0
    for i, c in enumerate(mm.Ccf):
        y_true = y_true + mu[i] * ca.dot(ca.DM(c), x)
    output = ca.Function("plant_output", [x, u_prev], [y_true], ["x", "u_prev"], ["y_true"])
    update = ca.Function("plant_update", [x, u], [ca.mtimes(ca.DM(mm.Acf), x) + ca.DM(mm.Bcf) * u],
                         ["x", "u"], ["x_next"])
    return output, update
