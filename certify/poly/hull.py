"""Convex hulls of exponent sets, for Newton polytopes (paper, Theorem 1 and its basis 𝔹).

Exponent sets are often low-dimensional (homogeneous polynomials lie on a hyperplane), so the
points are first reduced to their affine hull; qhull then works in that dimension. Above
``EXACT_DIM`` dimensions qhull is too slow, and membership is decided by linear programs
(HiGHS, through ``scipy.optimize.linprog``): ``q ∈ conv(P)`` iff some ``λ ≥ 0``,
``Σλ = 1`` has ``Pᵀλ = q``. A candidate that is a point of ``P`` or the midpoint of two
(``2q = p + p'``, decided exactly on the integer exponents) is a member without an LP
(in Newton-polytope tests on dense supports, all or nearly all are). The rest are batched
into one block-separable LP that minimises the ``ℓ₁`` misfit of every candidate at once;
a candidate is dropped only when its misfit is clearly positive (or a solve fails: then
all are kept), so the test never drops a point of the hull and every basis it prunes
stays as complete as the Newton polytope argument allows.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

EXACT_DIM = 6
_TOL = 1e-9
_LP_TOL = 1e-6  # a misfit above this proves a candidate outside the hull
_LP_CHUNK = 200_000  # λ variables per batched LP


def _affine(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Origin, orthonormal basis (rows) and dimension of the affine hull of ``points``."""
    x = points.astype(np.float64)
    origin = x[0]
    d = x - origin
    if not d.any():
        return origin, np.zeros((0, x.shape[1])), 0
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    r = int((s > _TOL * max(1.0, s[0])).sum())
    return origin, vt[:r], r


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """Indices of the vertices of ``conv(points)``."""
    from scipy.spatial import ConvexHull

    if len(points) <= 1:
        return np.arange(len(points))
    origin, basis, r = _affine(points)
    if r == 0:
        return np.array([0])
    y = (points - origin) @ basis.T
    if r == 1:
        return np.unique([int(np.argmin(y[:, 0])), int(np.argmax(y[:, 0]))])
    return np.sort(ConvexHull(y).vertices)


_HULLS: dict = {}  # (query, points) bytes → mask: programs of one shape share supports
_HULLS_MAX = 512


def in_hull(query: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``query`` inside ``conv(points)`` (exact up to ``EXACT_DIM``
    affine dimensions, a superset test above); remembered by the exact content of both
    arrays (a copy is returned)."""
    key = (query.shape, query.dtype.str, query.tobytes(), points.shape, points.dtype.str,
           points.tobytes())
    hit = _HULLS.get(key)
    if hit is None:
        if len(_HULLS) >= _HULLS_MAX:
            _HULLS.clear()
        hit = _HULLS[key] = _in_hull(query, points)
    return hit.copy()


def _in_hull(query: np.ndarray, points: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    q = query.astype(np.float64)
    keep = (q >= points.min(axis=0) - _TOL).all(axis=1) & (q <= points.max(axis=0) + _TOL).all(
        axis=1)
    deg = points.sum(axis=1)
    qd = q.sum(axis=1)
    keep &= (qd >= deg.min() - _TOL) & (qd <= deg.max() + _TOL)
    origin, basis, r = _affine(points)
    rel = q - origin
    off = rel - (rel @ basis.T) @ basis
    keep &= np.abs(off).max(axis=1, initial=0.0) <= 1e-7
    if r <= 1:
        if r == 1:
            y, yq = (points - origin) @ basis.T, rel @ basis.T
            keep &= (yq[:, 0] >= y.min() - 1e-7) & (yq[:, 0] <= y.max() + 1e-7)
        return keep
    if r > EXACT_DIM:
        return keep & _lp_members(q, points.astype(np.float64), keep)
    y = (points - origin) @ basis.T
    eq = ConvexHull(y).equations  # a·y + b <= 0 inside
    yq = rel @ basis.T
    keep &= (yq @ eq[:, :-1].T + eq[:, -1] <= 1e-7).all(axis=1)
    return keep


def _midpoints(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``q`` that are midpoints of two rows of ``p`` (integer points:
    ``2q − p_i`` is a row of ``p`` for some ``i``)."""
    if not len(q) or not len(p):
        return np.zeros(len(q), dtype=bool)
    qi, pi = np.rint(q).astype(np.int64), np.rint(p).astype(np.int64)
    if not (np.array_equal(qi, q) and np.array_equal(pi, p)) or pi.min() < 0:
        return np.zeros(len(q), dtype=bool)
    base = int(pi.max()) + 1
    if base ** p.shape[1] >= 2**62:
        return np.zeros(len(q), dtype=bool)
    weights = base ** np.arange(p.shape[1], dtype=np.int64)
    keys = np.sort(pi @ weights)
    out = np.zeros(len(q), dtype=bool)
    for t in range(len(qi)):
        other = 2 * qi[t] - pi  # p_j = 2q − p_i, a point of p?
        ok = ((other >= 0) & (other < base)).all(axis=1)
        k = other[ok] @ weights
        pos = np.searchsorted(keys, k)
        out[t] = bool(np.any((pos < len(keys)) & (keys[np.minimum(pos, len(keys) - 1)] == k)))
    return out


def _lp_members(q: np.ndarray, p: np.ndarray, todo: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``q`` (those marked in ``todo``) not proved outside ``conv(p)``:
    points of ``p`` are members outright, the rest go to batched LPs."""
    from scipy.optimize import linprog

    out = todo.copy()
    pk = {row.tobytes() for row in p}
    rest = [i for i in np.flatnonzero(todo) if q[i].tobytes() not in pk]
    rest = [i for i, m in zip(rest, _midpoints(q[rest], p), strict=True) if not m]
    if not rest:
        return out
    n_p, dim = p.shape
    per = max(1, _LP_CHUNK // max(n_p, 1))
    for start in range(0, len(rest), per):
        idx = np.asarray(rest[start:start + per])
        k = len(idx)
        # variables per candidate: λ (n_p), s⁺ (dim), s⁻ (dim); rows: dim matching + 1 sum
        width = n_p + 2 * dim
        blk = sp.hstack([sp.csr_matrix(p.T), sp.identity(dim), -sp.identity(dim)])
        blk = sp.vstack([blk, sp.hstack([sp.csr_matrix(np.ones((1, n_p))),
                                         sp.csr_matrix((1, 2 * dim))])])
        a_eq = sp.block_diag([blk] * k, format="csc")
        b_eq = np.concatenate([np.concatenate([q[i], [1.0]]) for i in idx])
        c = np.tile(np.concatenate([np.zeros(n_p), np.ones(2 * dim)]), k)
        res = linprog(c, A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
        if res.status != 0 or res.x is None:
            continue  # undecided: keep them all
        misfit = (res.x.reshape(k, width)[:, n_p:]).sum(axis=1)
        out[idx[misfit > _LP_TOL]] = False
    return out
