"""Reduced synthesis of the UIMO gains: Theorem 1 with a block-diagonal X-bar, W-bar free.

``lmi_reduced`` solves the LMIs (23)-(24) restricted to X-bar = blkdiag(X_1, ..., X_Nm, x_f)
(one block per partial model, one for the fault state) with W-bar free, and poses each of the
Nm^2 blocks of (23), of size 2(n+1), as small exact pieces (docs/method.md, "Design-time
reformulations", gives the proof):

* S-bar is eliminated: (24) fixes S = X E-bar with E-bar = -e_{n+1}/F, so
  X A-bar + S C-bar_i A-bar = X P_i A-bar, whose last column is zero;
* with N_ij = P_i A-bar - K C-bar_j and W = X K, the Schur complement
  Z_ij = (1 - 2a) X - N_ij' X N_ij of block (i, j) has an arrow pattern: the rows of a model
  m outside {i, j} couple only to model j and to the fault state. Z_ij > 0 if and only if
  there are symmetric Y_mj (on the indices of model j and the fault) with

    piece (m, j):  [[ (1-2a) X_m (+) 0 - 0 (+) Y_mj ,  (X_m R_mj)' ],
                    [ X_m R_mj                      ,  X_m         ]] > 0,
                   X_m R_mj = [X_m A_m, -W_m C_j, -W_m F]          (size 2 n_m + n_j + 1)

    final (i, j):  the block (23) restricted to the indices of models i, j and the fault,
                   with sum_{m not in {i, j}} Y_mj added to its (1-2a) X part
                                                                   (size 2 (n_i + n_j + 1))

  and Y_mj can be shared by every i (its best value depends on m and j only).

So the problem has Nm (Nm - 1) cones of size 2 n_m + n_j + 1 and Nm^2 of size at most
2 (n_i + n_j + 1), instead of Nm^2 cones of size 2 (n + 1). It is assembled directly in
Clarabel's standard form, without cvxpy (about 0.2 s at Nm = 16). The answer is certified afterwards on the full blocks of (23) like every
other synthesis (:func:`mmdesign.design.certificate.certify`).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..model import Multimodel
from .uimo import KAPPA, MIN_MARGIN, ObserverGains, ebar_from_rank_condition

SQRT2 = float(np.sqrt(2.0))


class _Vars:
    """Index bookkeeping of the decision vector: X_m, x_f, W_m, w_f, Y_mj and the margin t."""

    def __init__(self, sizes: list[int]) -> None:
        self.size = 0
        self.X = [self._sym(k) for k in sizes]
        self.xf = self._new(1)[0]
        self.W = [self._new(k) for k in sizes]
        self.wf = self._new(1)[0]
        self.Y: dict[tuple[int, int], np.ndarray] = {}
        self.t = -1

    def _new(self, k: int) -> np.ndarray:
        idx = np.arange(self.size, self.size + k)
        self.size += k
        return idx

    def _sym(self, k: int) -> np.ndarray:
        """A k x k table of variable indices of a symmetric matrix (upper triangle stored)."""
        tab = np.empty((k, k), dtype=int)
        idx = iter(self._new(k * (k + 1) // 2))
        for c in range(k):
            for r in range(c + 1):
                tab[r, c] = tab[c, r] = next(idx)
        return tab

    def add_Y(self, m: int, j: int, k: int) -> None:
        self.Y[(m, j)] = self._sym(k)

    def finish(self) -> None:
        self.t = self._new(1)[0]


class _Block:
    """An affine symmetric matrix sum_v coef * x_v + const, entry by entry (sparse terms)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.terms: dict[tuple[int, int], dict[int, float]] = {}
        self.const = np.zeros((size, size))

    def add(self, r: int, c: int, var: int, coef: float) -> None:
        """Add coef * x_var at (r, c) and, for r != c, at (c, r) (kept as the upper triangle)."""
        if coef == 0.0:
            return
        if r > c:
            r, c = c, r
        d = self.terms.setdefault((r, c), {})
        d[var] = d.get(var, 0.0) + coef

    def add_sym(self, r0: int, c0: int, tab: np.ndarray, scale: float) -> None:
        """Add scale * V at rows r0.., cols c0.. for a symmetric variable table (diagonal placement)."""
        k = tab.shape[0]
        for a in range(k):
            for b in range(a, k):
                self.add(r0 + a, c0 + b, int(tab[a, b]), scale)

    def add_matvar(self, r0: int, c0: int, tab: np.ndarray, M: np.ndarray, scale: float = 1.0) -> None:
        """Add scale * V M at rows r0.., cols c0.. (V symmetric variable, M constant), below the diagonal."""
        k = tab.shape[0]
        for a in range(k):
            for b in range(M.shape[1]):
                for p in range(k):
                    self.add(r0 + a, c0 + b, int(tab[a, p]), scale * float(M[p, b]))

    def add_colvar(self, r0: int, c0: int, idx: np.ndarray, row: np.ndarray, scale: float = 1.0) -> None:
        """Add scale * w row' at rows r0.., cols c0.. (w a variable vector, row a constant row)."""
        for a, v in enumerate(idx):
            for b, x in enumerate(row):
                self.add(r0 + a, c0 + b, int(v), scale * float(x))


def _triangle_rows(blk: _Block, t_index: int | None, row0: int):
    """Rows of Clarabel's PSDTriangleCone for ``blk - t I >= 0`` (``blk >= 0`` without t): A x + s = b.

    The cone vector is the scaled upper triangle by columns (off-diagonal entries times sqrt 2);
    s = b - A x, so A holds minus the coefficients and b the constant.
    """
    rows, cols, vals, b = [], [], [], []
    k = 0
    n = blk.size
    for c in range(n):
        for r in range(c + 1):
            scale = 1.0 if r == c else SQRT2
            for var, coef in blk.terms.get((r, c), {}).items():
                rows.append(row0 + k)
                cols.append(var)
                vals.append(-scale * coef)
            if r == c and t_index is not None:
                rows.append(row0 + k)
                cols.append(t_index)
                vals.append(1.0)  # - t on the diagonal
            b.append(scale * blk.const[r, c])
            k += 1
    return rows, cols, vals, b


def _pieces(mm: Multimodel, alpha: float) -> tuple[_Vars, list[_Block]]:
    """All cones of the reduced problem, as affine blocks in the decision vector."""
    models = mm.spec.partial_models
    Nm, F = mm.Nm, mm.F
    sizes = [m.n for m in models]
    v = _Vars(sizes)
    for j in range(Nm):
        for m in range(Nm):
            if m != j:
                v.add_Y(m, j, sizes[j] + 1)
    v.finish()
    a1 = 1.0 - 2.0 * alpha
    blocks: list[_Block] = []

    # piece (m, j), m != j: indices [model m | model j | fault | second copy of model m]
    for j in range(Nm):
        nj, Cj = sizes[j], models[j].C.reshape(1, -1)
        for m in range(Nm):
            if m == j:
                continue
            nm, Am = sizes[m], models[m].A
            blk = _Block(2 * nm + nj + 1)
            blk.add_sym(0, 0, v.X[m], a1)
            blk.add_sym(nm, nm, v.Y[(m, j)], -1.0)
            r0 = nm + nj + 1
            blk.add_matvar(r0, 0, v.X[m], Am)  # X_m A_m
            blk.add_colvar(r0, nm, v.W[m], Cj[0], -1.0)  # -W_m C_j
            blk.add_colvar(r0, nm + nj, v.W[m], np.array([F]), -1.0)  # -W_m F
            blk.add_sym(r0, r0, v.X[m], 1.0)
            blocks.append(blk)

    # final (i, j): H = [model i (if i != j) | model j | fault], then the same again for X_H
    for i in range(Nm):
        for j in range(Nm):
            Ci_A = (models[i].C @ models[i].A).reshape(1, -1)
            Cj = models[j].C
            parts = ([i] if i != j else []) + [j]
            off, pos = {}, 0
            for p in parts:
                off[p] = pos
                pos += sizes[p]
            fpos = pos
            h = pos + 1
            blk = _Block(2 * h)
            for p in parts:  # (1-2a) X_H and X_H
                blk.add_sym(off[p], off[p], v.X[p], a1)
                blk.add_sym(h + off[p], h + off[p], v.X[p], 1.0)
            blk.add(fpos, fpos, v.xf, a1)
            blk.add(h + fpos, h + fpos, v.xf, 1.0)
            for m in range(Nm):  # the shared slacks of the models outside {i, j}
                if m not in (i, j):
                    blk.add_sym(off[j], off[j], v.Y[(m, j)], 1.0)
            for p in parts:  # rows X_p R_pj = [X_p A_p (cols p)] - W_p [C_j (cols j), F (fault)]
                blk.add_matvar(h + off[p], off[p], v.X[p], models[p].A)
                blk.add_colvar(h + off[p], off[j], v.W[p], Cj, -1.0)
                blk.add_colvar(h + off[p], fpos, v.W[p], np.array([F]), -1.0)
            # fault row x_f r_f = -x_f C_i A_i / F (cols i) - w_f [C_j, F]
            fr = h + fpos
            for b, x in enumerate(Ci_A[0]):
                blk.add(fr, off[i] + b, v.xf, -float(x) / F)
            for b, x in enumerate(Cj):
                blk.add(fr, off[j] + b, v.wf, -float(x))
            blk.add(fr, fpos, v.wf, -F)
            blocks.append(blk)
    return v, blocks


def solve_lmi_reduced(mm: Multimodel, alpha: float) -> ObserverGains | None:
    """Theorem 1 with block-diagonal X-bar and free W-bar, by Clarabel on the reduced cones."""
    import clarabel

    v, blocks = _pieces(mm, alpha)
    nvar = v.size
    rows, cols, vals, b = [], [], [], []
    cones = []
    row = 0
    # I <= X_m <= KAPPA I and 1 <= x_f <= KAPPA, as PSD cones (the scale of the homogeneous LMIs)
    bounds: list[_Block] = []
    for tab in v.X:
        k = tab.shape[0]
        lo, hi = _Block(k), _Block(k)
        lo.add_sym(0, 0, tab, 1.0)
        lo.const -= np.eye(k)
        hi.add_sym(0, 0, tab, -1.0)
        hi.const += KAPPA * np.eye(k)
        bounds += [lo, hi]

    def add_psd(blk: _Block, margin: int | None) -> None:
        """Append the rows of one PSD cone (blk - margin I >= 0, or blk >= 0 without a margin)."""
        nonlocal row
        r, c, val, bb = _triangle_rows(blk, margin, row)
        rows.extend(r)
        cols.extend(c)
        vals.extend(val)
        b.extend(bb)
        cones.append(clarabel.PSDTriangleConeT(blk.size))
        row += len(bb)

    for blk in bounds:  # these carry no margin
        add_psd(blk, None)
    # 1 <= x_f <= KAPPA as two nonnegative rows
    rows += [row, row + 1]
    cols += [v.xf, v.xf]
    vals += [-1.0, 1.0]
    b += [-1.0, KAPPA]
    cones.append(clarabel.NonnegativeConeT(2))
    row += 2
    for blk in blocks:
        add_psd(blk, v.t)
    A = sp.csc_matrix((vals, (rows, cols)), shape=(row, nvar))
    q = np.zeros(nvar)
    q[v.t] = -1.0  # maximise t
    P = sp.csc_matrix((nvar, nvar))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(P, q, A, np.array(b), cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    x = np.array(sol.x)
    if "Solved" not in status or not np.all(np.isfinite(x)) or x[v.t] < MIN_MARGIN:
        return None
    X_blocks = [x[tab] for tab in v.X]
    from scipy.linalg import block_diag

    Xv = block_diag(*X_blocks, np.array([[x[v.xf]]]))
    Xv = 0.5 * (Xv + Xv.T)
    Wv = np.concatenate([x[w] for w in v.W] + [np.array([x[v.wf]])])
    E = ebar_from_rank_condition(mm)
    return ObserverGains(alpha, Xv, Xv @ E, Wv, np.linalg.solve(Xv, Wv), E, "lmi_reduced", float(x[v.t]),
                         "CLARABEL (reduced cones)")
