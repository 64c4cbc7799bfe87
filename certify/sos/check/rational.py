"""Exact rational evaluation and outward rounding (docs/sos.md, "The rigour argument").

Every float64 number is a rational; ``Fraction(float)`` is exact. A row ``C · [1, y]`` of the
program evaluated this way is the exact value of the float64 data at the float64 decision
values; :func:`down` and :func:`up` (:mod:`certify.poly.rounding`) round such a value to a
float64 on the safe side."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from certify.poly.rounding import round_down as down
from certify.poly.rounding import round_up as up


def row_values(m: sp.spmatrix, y, rows=None) -> list[Fraction]:
    """``Σ_j C[t, j] · [1, y]_j`` exactly for each row ``t`` of ``m`` (all rows, or ``rows``);
    ``y`` holds floats or Fractions."""
    m = m if isinstance(m, sp.csr_matrix) else sp.csr_matrix(m)
    out = []
    cache: dict[int, Fraction] = {}

    def val(j: int) -> Fraction:
        if j == 0:
            return Fraction(1)
        v = cache.get(j)
        if v is None:
            x = y[j - 1]
            v = cache[j] = x if isinstance(x, Fraction) else Fraction(float(x))
        return v

    for t in (range(m.shape[0]) if rows is None else rows):
        lo, hi = m.indptr[t], m.indptr[t + 1]
        total = Fraction(0)
        for d, j in zip(m.data[lo:hi].tolist(), m.indices[lo:hi].tolist(), strict=True):
            total += Fraction(d) * val(j)
        out.append(total)
    return out


def certain_sign(m: sp.spmatrix, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float values ``v̂ = C · [1, y]`` and rounding bounds ``δ`` with ``|v − v̂| <= δ`` for
    the exact value ``v`` (``k`` terms: ``δ = 2 (k + 2) ε Σ |C| |[1, y]|``)."""
    m = sp.csr_matrix(m)
    yy = np.concatenate([[1.0], np.asarray(y, dtype=np.float64)])[: m.shape[1]]
    if len(yy) < m.shape[1]:
        yy = np.pad(yy, (0, m.shape[1] - len(yy)))
    v = m @ yy
    bound = abs(m) @ np.abs(yy)
    k = np.diff(m.indptr)
    return v, 2.0 * (k + 2.0) * float(np.finfo(np.float64).eps) * bound


def objective_value(prog, y) -> Fraction | None:
    """The objective at ``y`` (floats or Fractions), exactly."""
    if prog.objective is None or y is None:
        return None
    return row_values(prog.objective, y)[0]


def objective_bound(prog, y) -> float | None:
    """The objective at ``y`` rounded outward: down when maximising (a feasible value is a
    lower bound on the maximum), up when minimising."""
    v = objective_value(prog, y)
    if v is None:
        return None
    return down(v) if prog.sense == "max" else up(v)
