"""Exact and outward-rounded arithmetic on single numbers, the lowest layer of rigour.

Every float computation whose result enters a certificate is exact or rounded outward
(docs/export.md, "Semantics and rigour"). These primitives are shared by every layer
above: float64 numbers as exact :class:`fractions.Fraction` values (every float is a
dyadic rational), rounding of a rational down or up to a float, enclosures of square
roots, and fast sums and products of dyadic rationals.
"""

from __future__ import annotations

import math
import numbers
from fractions import Fraction
from typing import Any

import numpy as np

__all__ = ["exact", "is_float", "round_down", "round_up", "bracket", "sqrt_enclosure", "add_q",
           "mul_q"]

_INF = math.inf


def exact(x: float | int | Fraction) -> Fraction:
    """``x`` as an exact rational (floats are dyadic rationals, so this is exact)."""
    return x if isinstance(x, Fraction) else Fraction(x)


def is_float(q: Fraction) -> bool:
    """Whether ``q`` is exactly a finite float64."""
    d = q.denominator
    if d & (d - 1):  # not a power of two: not dyadic
        return False
    n = abs(q.numerator)
    if n and (n >> ((n & -n).bit_length() - 1)).bit_length() > 53:
        return False
    try:
        f = float(q)
    except OverflowError:
        return False
    return math.isfinite(f) and Fraction(f) == q


def round_down(q: Fraction | float) -> float:
    """The largest float64 ``≤ q`` (``-inf`` below the float range)."""
    if isinstance(q, float):
        return q
    try:
        f = float(q)
    except OverflowError:
        return -_INF if q < 0 else float(np.finfo(np.float64).max)
    if math.isinf(f):
        return f if f < 0 else float(np.finfo(np.float64).max)
    return f if Fraction(f) <= q else math.nextafter(f, -_INF)


def round_up(q: Fraction | float) -> float:
    """The smallest float64 ``≥ q`` (``inf`` above the float range)."""
    if isinstance(q, float):
        return q
    return -round_down(-q)


def bracket(x: Any) -> tuple[float, float]:
    """Floats ``lo ≤ x ≤ hi`` around a real number: ``(x, x)`` for a float64 (or a numpy
    float that is exactly one), the outward roundings of an exact rational (``int``,
    ``Fraction``, any ``numbers.Rational`` such as sympy's ``Rational``), ±inf past the
    float range; another real (a string, a sympy ``Float``) its nearest float widened by an
    ulp either way."""
    if isinstance(x, float):
        return x, x
    if isinstance(x, np.floating) and hasattr(x, "as_integer_ratio"):
        if not np.isfinite(x):
            return float(x), float(x)
        x = Fraction(*x.as_integer_ratio())
    if isinstance(x, numbers.Rational):
        q = Fraction(int(x.numerator), int(x.denominator))
        return round_down(q), round_up(q)
    f = float(x)
    if not math.isfinite(f):
        return f, f
    return math.nextafter(f, -_INF), math.nextafter(f, _INF)


_SMALL, _LARGE = Fraction(2) ** -900, Fraction(2) ** 900


def sqrt_enclosure(q: Fraction) -> tuple[Fraction, Fraction]:
    """Rationals ``lo ≤ √q ≤ hi`` (floats, checked by exact squaring), ``q ≥ 0``. Beyond
    the range 2⁻⁹⁰⁰ ≤ q ≤ 2⁹⁰⁰ (float overflow, or subnormals whose float root is far off) the
    integer square root r of n·d (q = n/d) brackets √q = √(nd)/d by r/d and (r + 1)/d,
    relatively tight since nd ≥ 2⁹⁰⁰; rounding gives ±inf or the float range's end."""
    q = Fraction(q)
    if q < 0:
        raise ValueError(f"sqrt_enclosure of the negative number {float(q):.6g}")
    if q and not _SMALL <= q <= _LARGE:
        r = math.isqrt(q.numerator * q.denominator)
        return Fraction(r, q.denominator), Fraction(r + 1, q.denominator)
    s = math.sqrt(float(q))
    lo, hi = s, s
    while lo > 0 and Fraction(lo) ** 2 > q:
        lo = math.nextafter(lo, 0.0)
    while Fraction(hi) ** 2 < q:
        hi = math.nextafter(hi, _INF)
    return Fraction(lo), Fraction(hi)


def _dyadic(n: int, d: int) -> Fraction:
    """``n/d`` for a power of two ``d``, reduced by shifts (no gcd)."""
    if not n:
        return Fraction(0)
    z = min((n & -n).bit_length(), d.bit_length()) - 1
    return Fraction(n >> z, d >> z, _normalize=False)


def mul_q(a: Fraction, b: Fraction) -> Fraction:
    """``a·b``, fast for dyadic rationals (powers of two as denominators)."""
    da, db = a.denominator, b.denominator
    if da & (da - 1) or db & (db - 1):
        return a * b
    return _dyadic(a.numerator * b.numerator, da * db)


def add_q(a: Fraction, b: Fraction) -> Fraction:
    """``a + b``, fast for dyadic rationals."""
    da, db = a.denominator, b.denominator
    if da & (da - 1) or db & (db - 1):
        return a + b
    if da >= db:
        return _dyadic(a.numerator + b.numerator * (da // db), da)
    return _dyadic(a.numerator * (db // da) + b.numerator, db)
