"""Sound polynomial relaxations of tanh and sigmoid on an interval (they are not
semi-algebraic, so their graph is over-approximated; docs/export.md).

For a neuron φ = tanh(v) with v ∈ [l, u] three inequalities hold:

1. **band, lower**: φ − (α v + β_lo) ≥ 0,
2. **band, upper**: (α v + β_hi) − φ ≥ 0, where α is the chord slope
   (tanh u − tanh l)/(u − l) and β_lo, β_hi are the exact min and max of tanh v − α v on
   [l, u], attained at the endpoints or where tanh′ v = α, i.e. v = ±arccosh(1/√α). On the
   convex (u ≤ 0) or concave (l ≥ 0) part these are the chord and the parallel tangent.
3. **sector** (quadratic): (φ − a v)(b v − φ) ≥ 0, with a = r(max |v|), b = r(min |v|) for
   r(v) = tanh(v)/v, which is even and decreasing in |v| (r(0) = 1). Since
   (φ − a v)(b v − φ) = v²(r − a)(b − r), it holds exactly when a ≤ r(v) ≤ b.

Sigmoid uses σ(v) = ½ + ½ tanh(v/2): the same three constraints in w = v/2, ψ = 2φ − 1.
Every constant is widened outward by ``1e-12·scale`` against rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certify.bounds.model import widen

__all__ = ["SShapeRelaxation", "tanh_relaxation", "sigmoid_relaxation"]


@dataclass(frozen=True)
class SShapeRelaxation:
    """Per-neuron constants of ``slope·v + lower ≤ φ ≤ slope·v + upper`` and
    ``(φ − offset − a v)(b v − φ + offset) ≥ 0`` (arrays, one entry per neuron)."""

    slope: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    offset: float
    sector_lo: np.ndarray
    sector_hi: np.ndarray


def _ratio(m: np.ndarray) -> np.ndarray:
    """tanh(m)/m for m ≥ 0, 1 at 0."""
    safe = np.where(m > 0, m, 1.0)
    return np.where(m > 0, np.tanh(safe) / safe, 1.0)


def tanh_relaxation(lo: np.ndarray, hi: np.ndarray) -> SShapeRelaxation:
    """The band and sector constants of tanh on ``[lo, hi]`` (see the module docstring)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    with np.errstate(over="ignore"):  # a width past the float range is inf: slope 0
        width = hi - lo
    chord = (np.tanh(hi) - np.tanh(lo)) / np.where(width > 0, width, 1.0)
    slope = np.clip(np.where(width > 0, chord, 1.0 - np.tanh(lo) ** 2), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        touch = np.arccosh(1.0 / np.sqrt(np.maximum(slope, 1e-300)))
    points = np.stack([lo, hi, np.clip(touch, lo, hi), np.clip(-touch, lo, hi)])
    # an unbounded end (past the float range) has slope 0: the band is then −1 ≤ φ ≤ 1
    lin = np.where(slope > 0, slope * np.where(np.isfinite(points), points, 0.0), 0.0)
    g = np.tanh(points) - lin
    scale = 1.0 + np.abs(lin).max(axis=0)
    lower, upper = widen(g.min(axis=0), g.max(axis=0), scale)
    far = np.maximum(np.abs(lo), np.abs(hi))
    near = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    a, b = widen(_ratio(far), _ratio(near), 1.0)
    # r > 0 on ℝ, so a ≥ 0 holds too (exactly 0 for an unbounded v, where r(∞) = 0)
    return SShapeRelaxation(slope, lower, upper, 0.0, np.maximum(a, 0.0), b)


def sigmoid_relaxation(lo: np.ndarray, hi: np.ndarray) -> SShapeRelaxation:
    """The constants for σ(v) = ½ + ½ tanh(v/2), from :func:`tanh_relaxation` on
    ``[lo/2, hi/2]``: ψ = 2φ − 1 = tanh(w) with w = v/2."""
    t = tanh_relaxation(np.asarray(lo) / 2, np.asarray(hi) / 2)
    lower, upper = widen(0.5 + 0.5 * t.lower, 0.5 + 0.5 * t.upper, 1.0)
    a, b = widen(t.sector_lo / 4, t.sector_hi / 4, 1.0)
    return SShapeRelaxation(t.slope / 4, lower, upper, 0.5, np.maximum(a, 0.0), b)
