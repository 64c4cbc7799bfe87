"""Faces of the region's box that the flow cannot cross outwards (continuous time;
docs/certify.md, "Closed faces"): the upper face {zᵢ = hᵢ} is *closed* when fᵢ ≤ 0 on all
of it, for every state of the face in the box and every input within the plant's
saturation (the lower face {zᵢ = lᵢ} when fᵢ ≥ 0) — proved by exact interval arithmetic
on fᵢ as a polynomial with rational coefficients. An actuator state ȧ = (u − a)/τ with
|u| ≤ 2 on a box |a| ≤ 2 has both faces closed.

Theorem A asks V > γ on the box's faces so that S = {z ∈ R : V(z) ≤ γ} cannot be left
through them; on a closed face it need not: at a point of S on closed faces, f points into
the box there (fᵢ ≤ 0 on the face) and into {V < γ} where V = γ (∇V·f ≤ −ε), so
z + t·f(z) stays in S for small t > 0, f lies in S's tangent cone, and S is forward
invariant by Nagumo's theorem (the closed loop is locally Lipschitz, its solutions unique).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp

__all__ = ["closed_faces", "on_open_face", "open_sides"]

Interval = tuple[Fraction, Fraction]


def _power(x: Interval, k: int) -> Interval:
    lo, hi = x
    a, b = lo**k, hi**k
    if k % 2 == 0 and lo < 0 < hi:
        return Fraction(0), max(a, b)
    return min(a, b), max(a, b)


def _upper(poly: sp.Poly, boxes: list[Interval]) -> Fraction:
    """An upper bound of the polynomial on the box (exact interval arithmetic)."""
    total = Fraction(0)
    for exps, c in poly.terms():
        lo = hi = Fraction(int(c.p), int(c.q))
        for x, k in zip(boxes, exps, strict=True):
            if k:
                p = _power(x, k)
                ends = [lo * p[0], lo * p[1], hi * p[0], hi * p[1]]
                lo, hi = min(ends), max(ends)
        total += hi
    return total


def _smooth(e: Any) -> bool:
    """Only sin, cos, exp, tanh and integer powers: locally Lipschitz (the network and the
    saturation are too), so the closed loop's solutions are unique."""
    if any(not isinstance(a, (sp.sin, sp.cos, sp.exp, sp.tanh)) for a in e.atoms(sp.Function)):
        return False
    return all(p.exp.is_integer for p in e.atoms(sp.Pow))


def closed_faces(plant: Any, region_box: dict[str, tuple[float, float]]
                 ) -> frozenset[tuple[str, int]]:
    """The closed faces (module docstring) as (state, side), side −1 the lower face and +1
    the upper; none in discrete time, for a plant with parameters or disturbances or with
    terms other than sin, cos, exp, tanh and integer powers, or for a component fᵢ that is
    not polynomial in the states and saturated inputs."""
    if plant.time != "continuous" or plant.parameters or plant.disturbances:
        return frozenset()
    if not all(_smooth(sp.sympify(f)) for f in plant.dynamics):
        return frozenset()  # Nagumo's argument needs unique solutions: a smooth plant
    states = tuple(plant.states)
    sat = {v: b for v, b in zip(plant.inputs, plant.input_saturation or (), strict=False)
           if all(math.isfinite(x) for x in b)}  # an unbounded input closes no face
    names = states + tuple(sat)
    gens = [sp.Symbol(v) for v in names]
    out = set()
    for s, f in zip(states, plant.dynamics, strict=True):
        e = sp.sympify(f)
        e = e.xreplace({c: sp.Rational(c) for c in e.atoms(sp.Float)})  # each float exactly
        if not {str(v) for v in e.free_symbols} <= set(names):
            continue
        try:
            poly = sp.Poly(sp.expand(e), *gens, domain="QQ")
        except (sp.PolynomialError, sp.polys.polyerrors.CoercionFailed):
            continue
        for side in (-1, 1):
            at = Fraction(region_box[s][0 if side < 0 else 1])
            boxes = [(at, at) if v == s else
                     tuple(Fraction(b) for b in (region_box[v] if v in region_box else sat[v]))
                     for v in names]
            if _upper(poly * side, boxes) <= 0:
                out.add((s, side))
    return frozenset(out)


def open_sides(plant: Any, region_box: dict[str, tuple[float, float]]
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per state, whether its lower and its upper face need V > γ (Theorem A): every face in
    continuous time but the closed ones (:func:`closed_faces`), none in discrete time (there
    F(z) ∈ R is asked instead)."""
    states = tuple(plant.states)
    if plant.time != "continuous":
        return np.zeros(len(states), dtype=bool), np.zeros(len(states), dtype=bool)
    closed = closed_faces(plant, region_box)
    return (np.array([(s, -1) not in closed for s in states]),
            np.array([(s, 1) not in closed for s in states]))


def on_open_face(lo_: np.ndarray, hi_: np.ndarray, region_lo: np.ndarray,
                 region_hi: np.ndarray, sides: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Rows of the cells [lo_, hi_] (points: lo_ = hi_) that touch a face of ``sides``."""
    return np.any(((lo_ <= region_lo) & sides[0]) | ((hi_ >= region_hi) & sides[1]), axis=1)

