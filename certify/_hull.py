"""Convex hulls of exponent sets, for Newton polytopes (paper, Theorem 1 and its basis 𝔹).

Exponent sets are often low-dimensional (homogeneous polynomials lie on a hyperplane), so the
points are first reduced to their affine hull; qhull then works in that dimension. Above
``EXACT_DIM`` dimensions qhull is too slow and :func:`in_hull` returns a *superset* test
(coordinate and total-degree bounds), which keeps every basis it is used for sound.
"""

from __future__ import annotations

import numpy as np

EXACT_DIM = 6
_TOL = 1e-9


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


def in_hull(query: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``query`` inside ``conv(points)`` (exact up to ``EXACT_DIM``
    affine dimensions, a superset test above)."""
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
    if r <= 1 or r > EXACT_DIM:
        if r == 1:
            y, yq = (points - origin) @ basis.T, rel @ basis.T
            keep &= (yq[:, 0] >= y.min() - 1e-7) & (yq[:, 0] <= y.max() + 1e-7)
        return keep
    y = (points - origin) @ basis.T
    eq = ConvexHull(y).equations  # a·y + b <= 0 inside
    yq = rel @ basis.T
    keep &= (yq @ eq[:, :-1].T + eq[:, -1] <= 1e-7).all(axis=1)
    return keep
