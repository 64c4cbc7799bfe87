"""The compiled conic data rewritten as a standard primal SDP (for Schur-complement solvers):

``min c̃ᵀv + c̃₀  s.t.  Ã v = b̃,  v ∈ ℝ₊^{m} × S₊^{n₁} × … × S₊^{n_k}``.

:class:`~certify.sos.compile.Conic` reads ``min cᵀy s.t. A y + s = b, s ∈ K``. Every cone row
``r`` gets its own cone variable ``s_r``; a decision variable that appears in exactly one cone
row (a Gram entry in its PSD row, a variable in its bound row ``y_j >= 0``) is eliminated by
that row, ``y_j = (b_r − s_r − A_{r,rest} y_rest) / A_rj``, so the Gram matrices become the
PSD variables and coefficient matching becomes the equality rows (the paper's Theorem 1:
``⟨Q, A_α⟩ = p_α``). Free variables that are alone in an equality row (e.g. the coefficients
of ``V`` in ``V − ε‖x‖² SOS``) are eliminated by that row, repeatedly; the rest are split,
``y = u⁺ − u⁻`` with ``u± >= 0``. Nothing is approximated: the returned ``y`` is recovered
exactly from ``v`` by back substitution, in the program's variable order, and checked
independently afterwards (:mod:`certify.sos.check.core`).

PSD variables are full ``n × n`` matrices flattened by rows (each symmetric pair of entries
carries half of an off-diagonal coefficient), the layout of ``qics``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from certify.sos.compile import Conic
from certify.sos.gram import triangle

SQRT2 = float(np.sqrt(2.0))
PIVOT_TOL = 1e-6  # a singleton equality pivot must be this large relative to its row


@dataclass
class _Step:
    """One batch of eliminations: ``y[cols] = (rhs − X x − Y y) / d``."""

    cols: np.ndarray
    d: np.ndarray
    rhs: np.ndarray
    X: sp.csr_matrix
    Y: sp.csr_matrix


@dataclass
class StandardForm:
    """``min cᵀv + offset, A v = b``; ``v`` = [nonneg part (``n_nonneg`` entries: one slack per
    nonneg row of the conic, then ``u⁺``, ``u⁻``), then one flattened ``n × n`` matrix per PSD
    block]. ``free`` are the split decision variables."""

    A: sp.csr_matrix
    b: np.ndarray
    c: np.ndarray
    offset: float
    n_nonneg: int
    psd: list[int]
    free: np.ndarray
    n_slack: int
    n_y: int
    steps: list[_Step] = field(default_factory=list)
    inconsistent: float = 0.0  # largest |rhs| of an equality left with no variable

    @property
    def n_eq(self) -> int:
        return self.A.shape[0]

    def recover(self, v: np.ndarray, ray: bool = False) -> np.ndarray:
        """Decision values ``y`` (conic order) from a solution ``v``; ``ray=True``: the
        direction ``d`` of an improving ray ``v`` (homogeneous: right-hand sides zero)."""
        v = np.asarray(v, dtype=np.float64).ravel()
        f = len(self.free)
        x_nonneg = v[: self.n_slack]
        y = np.zeros(self.n_y)
        y[self.free] = v[self.n_slack: self.n_slack + f] - v[self.n_slack + f: self.n_nonneg]
        x = np.concatenate([x_nonneg, _svec(v[self.n_nonneg:], self.psd)])
        for s in reversed(self.steps):
            y[s.cols] = ((0.0 if ray else s.rhs) - s.X @ x - s.Y @ y) / s.d
        return y


def to_standard(conic: Conic) -> StandardForm:
    """Rewrite ``conic`` (Clarabel's triangle order) in standard primal form."""
    m, n = conic.A.shape
    n_cone = m - conic.n_zero
    Y = sp.csr_matrix(conic.A)
    X = sp.vstack([sp.csr_matrix((conic.n_zero, n_cone)), sp.eye(n_cone, format="csr")],
                  format="csr")
    rhs = conic.b.astype(np.float64).copy()
    c_y = conic.c.astype(np.float64).copy()
    c_x = np.zeros(n_cone)
    offset = 0.0
    steps: list[_Step] = []

    # 1. cone rows whose pivot variable appears in no other cone row
    cone = Y[conic.n_zero:].tocsc()
    count = np.diff(cone.indptr)
    coo = cone.tocoo()
    sole = count[coo.col] == 1
    if conic.n_nonneg:  # a nonneg row pivots only if it is a bound (one variable)
        per_row = np.diff(cone.tocsr().indptr)
        sole &= (coo.row >= conic.n_nonneg) | (per_row[coo.row] == 1)
    r, j, d = _best_per_row(coo.row[sole], coo.col[sole], coo.data[sole])
    Y, X, rhs, c_y, c_x, offset = _eliminate(
        Y, X, rhs, c_y, c_x, offset, conic.n_zero + r, j, d, steps)

    # 2. equality rows with a single free variable, repeatedly
    while Y.shape[0]:
        per_row = np.diff(Y.indptr)
        single = np.flatnonzero(per_row == 1)
        if not len(single):
            break
        cols = Y.indices[Y.indptr[single]]
        vals = Y.data[Y.indptr[single]]
        big = np.abs(vals) >= PIVOT_TOL * np.maximum(1.0, _row_absmax(X, single))
        single, cols, vals = single[big], cols[big], vals[big]
        if not len(single):
            break
        order = np.lexsort((-np.abs(vals), cols))  # per column, the largest pivot first
        first = np.r_[True, cols[order][1:] != cols[order][:-1]]
        pick = order[first]
        Y, X, rhs, c_y, c_x, offset = _eliminate(
            Y, X, rhs, c_y, c_x, offset, single[pick], cols[pick], vals[pick], steps)

    # empty rows: 0 = rhs
    alive = (np.diff(Y.indptr) > 0) | (np.diff(X.indptr) > 0)
    scale = max(1.0, float(np.abs(conic.b).max(initial=0.0)))
    inconsistent = float(np.abs(rhs[~alive]).max(initial=0.0)) / scale
    Y, X, rhs = Y[alive], X[alive], rhs[alive]

    used = np.flatnonzero((np.diff(Y.tocsc().indptr) > 0) | (c_y != 0))
    n_slack = conic.n_nonneg
    Yf = Y[:, used]
    expand = _expansion(conic.psd)
    A = sp.hstack([X[:, :n_slack], Yf, -Yf, X[:, n_slack:] @ expand], format="csr")
    c = np.concatenate([c_x[:n_slack], c_y[used], -c_y[used], expand.T @ c_x[n_slack:]])
    return StandardForm(A, rhs, c, offset, n_slack + 2 * len(used), list(conic.psd), used,
                        n_slack, n, steps, inconsistent)


def _best_per_row(r, j, d):
    """One pivot per row: its largest coefficient."""
    order = np.lexsort((-np.abs(d), r))
    first = np.r_[True, r[order][1:] != r[order][:-1]] if len(order) else order.astype(bool)
    pick = order[first]
    return r[pick], j[pick], d[pick]


def _eliminate(Y, X, rhs, c_y, c_x, offset, piv, cols, d, steps):
    """Eliminate ``y[cols]`` by the rows ``piv`` (each row holds no other pivot column)."""
    if not len(piv):
        return Y, X, rhs, c_y, c_x, offset
    n = Y.shape[1]
    keep = np.ones(Y.shape[0], dtype=bool)
    keep[piv] = False
    zero_cols = sp.diags(np.where(np.isin(np.arange(n), cols), 0.0, 1.0), format="csr")
    Yp = (Y[piv] @ zero_cols).tocsr()
    Xp = X[piv].tocsr()
    rp = rhs[piv]
    steps.append(_Step(cols, d, rp, Xp, Yp))
    sel = sp.csr_matrix((1.0 / d, (cols, np.arange(len(cols)))), shape=(n, len(cols)))
    Yr, Xr = Y[keep], X[keep]
    T = (Yr @ sel).tocsr()
    Y = (Yr @ zero_cols - T @ Yp).tocsr()
    X = (Xr - T @ Xp).tocsr()
    rhs = rhs[keep] - T @ rp
    t_c = sel.T @ c_y
    offset += float(t_c @ rp)
    c_x = c_x - Xp.T @ t_c
    c_y = np.where(np.isin(np.arange(n), cols), 0.0, c_y) - Yp.T @ t_c
    Y.eliminate_zeros()
    X.eliminate_zeros()
    return Y, X, rhs, c_y, c_x, offset


def _row_absmax(M: sp.csr_matrix, rows: np.ndarray) -> np.ndarray:
    sub = abs(M[rows])
    return sub.max(axis=1).toarray().ravel() if sub.shape[1] else np.zeros(len(rows))


def _expansion(sizes: list[int]) -> sp.csr_matrix:
    """``svec`` (Clarabel order, √2-scaled) → flattened full matrix: ``E`` with
    ``aᵀ svec(S) = (E_rowᵀ a)·vec(S)``; also ``svec(S) = E vec(S)``."""
    mats = []
    for k in sizes:
        i, j = triangle(k)
        t = np.arange(len(i))
        off = i != j
        w = np.where(off, 1.0 / SQRT2, 1.0)
        r = np.concatenate([t, t[off]])
        col = np.concatenate([i * k + j, (j * k + i)[off]])
        mats.append(sp.csr_matrix((np.concatenate([w, w[off]]), (r, col)),
                                  shape=(len(i), k * k)))
    return sp.block_diag(mats, format="csr") if mats else sp.csr_matrix((0, 0))


def _svec(v: np.ndarray, sizes: list[int]) -> np.ndarray:
    return _expansion(sizes) @ v if sizes else np.zeros(0)


def standard(conic: Conic):
    """The standard primal form of ``conic`` (:func:`to_standard`), kept on it while its
    data ``b`` and ``c`` are those it was computed from (a parametric re-solve writes new
    values into ``b``; :func:`certify.sos.compile.compiled`)."""
    hit = getattr(conic, "_standard", None)
    if hit is None or not (np.array_equal(hit[0], conic.b) and np.array_equal(hit[1], conic.c)):
        hit = conic.b.copy(), conic.c.copy(), to_standard(conic)
        conic._standard = hit
    return hit[2]
