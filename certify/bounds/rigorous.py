"""Rigorous ranges of univariate polynomials and rational functions on an interval.

Every float computation whose result enters a certificate is exact or rounded outward
(docs/export.md, "Semantics and rigour"). The ranges here (used by
:mod:`certify.bounds.interval` for the activations' bounds) come from branch and bound on
exact mean-value enclosures, built on the primitives of :mod:`certify.poly.rounding`,
which this module re-exports for its callers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from fractions import Fraction

import numpy as np
from numpy.polynomial import polynomial as npoly

from certify.poly.rounding import (
    add_q,
    exact,
    is_float,
    mul_q,
    round_down,
    round_up,
    sqrt_enclosure,
)

__all__ = [
    "exact",
    "is_float",
    "poly",
    "round_down",
    "round_up",
    "sqrt_enclosure",
    "peval",
    "add_q",
    "mul_q",
    "UnivariateRange",
    "rational_range",
    "pade_range",
    "abs_poly_range",
    "clamped_ratio_range",
    "polynomial_range",
]

Poly = list[Fraction]
_INF = math.inf


# --------------------------------------------------------------------------- polynomials


def poly(coeffs: Sequence[float | Fraction]) -> Poly:
    """Ascending coefficients as exact rationals, trailing zeros dropped."""
    c = [exact(float(x) if isinstance(x, np.floating) else x) for x in coeffs]
    while len(c) > 1 and c[-1] == 0:
        c.pop()
    return c or [Fraction(0)]


def peval(c: Poly, x: Fraction) -> Fraction:
    """``Σ c_k x^k`` exactly (Horner)."""
    out = Fraction(0)
    for ck in reversed(c):
        out = add_q(mul_q(out, x), ck)
    return out


def _der(c: Poly) -> Poly:
    return [k * c[k] for k in range(1, len(c))] or [Fraction(0)]


def _mul(a: Poly, b: Poly) -> Poly:
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        if x:
            for j, y in enumerate(b):
                out[i + j] += x * y
    return out


def _sub(a: Poly, b: Poly) -> Poly:
    n = max(len(a), len(b))
    return [(a[k] if k < len(a) else 0) - (b[k] if k < len(b) else 0) for k in range(n)]


def _shift(c: Poly, m: Fraction) -> Poly:
    """Coefficients of ``t ↦ p(m + t)`` (exact Taylor shift)."""
    d = list(c)
    n = len(d)
    for i in range(n - 1):
        for k in range(n - 2, i - 1, -1):
            d[k] = add_q(d[k], mul_q(m, d[k + 1]))
    return d


# Float intervals with outward rounding: each operation's result is stepped one ulp
# outward (round-to-nearest errs by at most half an ulp), so every interval encloses the
# exact result of the exact operation on its operands.

Interval = tuple[float, float]


def _dn(x: float) -> float:
    return math.nextafter(x, -_INF)


def _up(x: float) -> float:
    return math.nextafter(x, _INF)


def _iv(q: Fraction) -> Interval:
    return round_down(q), round_up(q)


def _idiv(n: Interval, d: Interval) -> Interval:
    """Interval quotient, ``d`` of one strict sign."""
    q = [n[0] / d[0], n[0] / d[1], n[1] / d[0], n[1] / d[1]]
    if any(math.isnan(x) for x in q):  # inf/inf: no finite enclosure
        return -_INF, _INF
    return _dn(min(q)), _up(max(q))


def _isq(d: Interval) -> Interval:
    """Square of an interval of one strict sign."""
    a, b = abs(d[0]), abs(d[1])
    return _dn(min(a, b) ** 2), _up(max(a, b) ** 2)


def _coeff_iv(c: Poly) -> list[Interval]:
    """Each exact coefficient as the tightest float interval around it."""
    return [_iv(ck) for ck in c]


def _iadd(x: Interval, y: Interval) -> Interval:
    return _dn(x[0] + y[0]), _up(x[1] + y[1])


def _iscale(x: Interval, s: float) -> Interval:
    """``s·x`` for a float ``s`` (exact value), rounded outward."""
    p, q = x[0] * s, x[1] * s
    return (_dn(p), _up(q)) if s >= 0 else (_dn(q), _up(p))


def _ieval(c: list[Interval], x: float) -> Interval:
    """An enclosure of ``Σ c_k x^k`` at the float ``x`` (Horner, outward rounded)."""
    out = c[-1]
    for ck in reversed(c[:-1]):
        out = _iadd(_iscale(out, x), ck)
    return out


def _centre(a: Fraction, b: Fraction) -> tuple[float, float]:
    """A float centre ``m`` of ``[a, b]`` (float endpoints) and a radius ``r`` with
    ``[a, b] ⊆ [m − r, m + r]``."""
    fa, fb = float(a), float(b)
    m = fa + (fb - fa) / 2
    if Fraction(fa) != a or Fraction(fb) != b:  # not float endpoints: the exact centre
        m = float((a + b) / 2)
        return m, max(round_up(b - Fraction(m)), round_up(Fraction(m) - a), 0.0)
    return m, max(_up(fb - m), _up(m - fa), 0.0)


def _enclose(c: Poly, a: Fraction, b: Fraction, exact_shift: bool = False) -> Interval:
    """A rigorous enclosure of ``p`` on ``[a, b]``: :func:`_enclose_iv`, or with
    ``exact_shift`` the exact Taylor expansion at the centre summed outward-rounded (slower,
    but as tight as the piece is small: no rounding floor)."""
    if not exact_shift:
        return _enclose_iv(_coeff_iv(c), a, b)
    if len(c) == 1:
        return _iv(c[0])
    m, r = (a + b) / 2, round_up((b - a) / 2)
    d = _shift(c, m)
    lo, hi = _iv(d[0])
    down = up = 0.0  # magnitudes to subtract from lo / add to hi
    rk = 1.0
    for k in range(1, len(d)):
        rk = _up(rk * r)
        t = _up(round_up(abs(d[k])) * rk)
        if k % 2 == 1 or d[k] < 0:  # t^k ∈ [−r^k, r^k], or [0, r^k] for even k
            down = _up(down + t)
        if k % 2 == 1 or d[k] > 0:
            up = _up(up + t)
    return _dn(lo - down), _up(hi + up)


def _enclose_iv(c: list[Interval], a: Fraction, b: Fraction) -> Interval:
    """A rigorous enclosure of ``p`` (coefficients enclosed by the intervals ``c``) on
    ``[a, b]``: its Taylor expansion at a float centre ``m``, the shift (synthetic division)
    and the sum in float interval arithmetic, every operation rounded outward."""
    if len(c) == 1:
        return c[0]
    m, r = _centre(a, b)
    d = list(c)
    n = len(d)
    for i in range(n - 1):
        for k in range(n - 2, i - 1, -1):
            d[k] = _iadd(d[k], _iscale(d[k + 1], m))
    if not all(math.isfinite(x) for iv in d for x in iv):  # beyond the float range
        return -_INF, _INF
    lo, hi = d[0]
    down = up = 0.0  # magnitudes to subtract from lo / add to hi
    rk = 1.0
    for k in range(1, n):
        rk = _up(rk * r)
        dl, dh = d[k]
        if k % 2 == 1:  # t^k ∈ [−r^k, r^k]
            t = _up(max(-dl, dh) * rk)
            down, up = _up(down + t), _up(up + t)
        else:  # t^k ∈ [0, r^k]
            if dl < 0:
                down = _up(down + _up(-dl * rk))
            if dh > 0:
                up = _up(up + _up(dh * rk))
    out = _dn(lo - down), _up(hi + up)
    return (-_INF, _INF) if math.isnan(out[0]) or math.isnan(out[1]) else out


class _Ratio:
    """``N/D`` with ``D`` of one strict sign where it is enclosed (mean-value form), in
    float interval arithmetic with outward rounding."""

    def __init__(self, n: Poly, d: Poly, exact_shift: bool = False) -> None:
        self.n, self.d, self.x = n, d, exact_shift
        self.m = _sub(_mul(_der(n), d), _mul(n, _der(d)))  # (N'D − ND'), R' = m / D²
        self.n_iv, self.d_iv, self.m_iv = _coeff_iv(n), _coeff_iv(d), _coeff_iv(self.m)
        self.n_f = [float(x) for x in n]
        self.d_f = [float(x) for x in d]

    def exact(self, x: Fraction) -> Fraction:
        return peval(self.n, x) / peval(self.d, x)

    def value(self, x: Fraction) -> float:
        """N/D at ``x`` in plain float arithmetic (only steers the search)."""
        if self.x:
            return float(self.exact(x))
        f = float(x)
        num = den = 0.0
        for c in reversed(self.n_f):
            num = num * f + c
        for c in reversed(self.d_f):
            den = den * f + c
        return num / den if den else float(self.exact(x))

    def _at(self, x: float) -> Interval | None:
        if self.x:
            den = peval(self.d, Fraction(x))
            return None if den == 0 else _iv(peval(self.n, Fraction(x)) / den)
        den = _ieval(self.d_iv, x)
        if den[0] <= 0 <= den[1]:
            return None
        return _idiv(_ieval(self.n_iv, x), den)

    def _poly(self, c: Poly, c_iv: list[Interval], a: Fraction, b: Fraction) -> Interval:
        return _enclose(c, a, b, True) if self.x else _enclose_iv(c_iv, a, b)

    def enclose(self, a: Fraction, b: Fraction) -> Interval | None:
        den = self._poly(self.d, self.d_iv, a, b)
        if den[0] <= 0 <= den[1]:
            return None
        fa, fb = float(a), float(b)
        exact_ends = Fraction(fa) == a and Fraction(fb) == b
        slope = self._poly(self.m, self.m_iv, a, b)
        if exact_ends and (slope[0] >= 0 or slope[1] <= 0):
            # monotone: the endpoints are the extrema
            va, vb = self._at(fa), self._at(fb)
            if va is not None and vb is not None:
                return min(va[0], vb[0]), max(va[1], vb[1])
        s = _idiv(slope, _isq(den))
        m, r = _centre(a, b)
        spread = _up(max(abs(s[0]), abs(s[1])) * r)
        v = self._at(m)
        naive = _idiv(self._poly(self.n, self.n_iv, a, b), den)
        if v is None or math.isnan(spread) or math.isnan(v[0]) or math.isnan(v[1]):
            return naive
        return max(_dn(v[0] - spread), naive[0]), min(_up(v[1] + spread), naive[1])


class UnivariateRange:
    """The range of a univariate function on ``[lo, hi]`` by branch and bound.

    ``value(x)`` is (an approximation of) the value at a rational point, ``enclose(a, b)``
    a rigorous float enclosure on ``[a, b]`` (or ``None`` when none is known). The returned
    bounds are the extremes of the enclosures of a cover of ``[lo, hi]`` (so they are
    rigorous) and pieces are split until their enclosure is within ``rtol`` of a value
    found at an evaluated point (so they are tight)."""

    def __init__(self, value: Callable[[Fraction], float],
                 enclose: Callable[[Fraction, Fraction], Interval | None],
                 rtol: float = 1e-12, max_pieces: int = 4000) -> None:
        self.value, self.enclose = value, enclose
        self.rtol, self.max_pieces = rtol, max_pieces
        self.loose = False  # some piece's enclosure was kept short of the tolerance

    def bounds(self, lo: float, hi: float, candidates: Sequence[float] = ()) -> Interval:
        lo, hi = float(lo), float(hi)
        points = sorted({lo, hi, *(float(c) for c in candidates if lo < c < hi)})
        values = [self.value(Fraction(p)) for p in points]
        pieces = list(zip(points[:-1], points[1:], strict=True)) or [(lo, hi)]
        return self._extreme(pieces, min(values), -1), self._extreme(pieces, max(values), 1)

    def _extreme(self, cover: list[tuple[float, float]], best: float, sign: int) -> float:
        """The rigorous max (sign 1) or min (sign −1) over the pieces of ``cover``, split
        at the candidate points. Point values only steer the search; the result is the
        extreme of enclosures (and of point values, which cannot make it less sound)."""
        stack = list(cover)
        result = best
        pieces = 0
        while stack:
            a, b = stack.pop()
            e = self.enclose(Fraction(a), Fraction(b))
            edge = None if e is None else (e[1] if sign > 0 else e[0])
            tol = self.rtol * (abs(best) + 1)
            if edge is not None and sign * (edge - best) <= tol:
                result = edge if sign * (edge - result) > 0 else result
                continue
            m = a + (b - a) / 2
            pieces += 1
            if not (a < m < b) or pieces > self.max_pieces:
                if edge is None:
                    raise _NoEnclosure(sign)
                self.loose = True
                result = edge if sign * (edge - result) > 0 else result
                continue
            v = self.value(Fraction(m))
            if sign * (v - best) > 0:
                best = v
            stack += [(a, m), (m, b)]
        return result


class _NoEnclosure(Exception):
    """No enclosure on a piece that cannot be split: the bound is infinite."""


def _float_roots(c: Poly) -> list[float]:
    """Real parts of the roots of ``c`` (candidates only: any points would be sound)."""
    f = np.array([float(x) for x in c])
    f = np.trim_zeros(f, "b")
    if f.size <= 1 or not np.all(np.isfinite(f)):
        return []
    with np.errstate(all="ignore"):
        r = npoly.polyroots(f)
    return [float(x) for x in r.real[np.isfinite(r.real)]]


def _guard(run: Callable[[], Interval]) -> tuple[float, float]:
    try:
        return run()
    except (_NoEnclosure, OverflowError):  # no enclosure, or one beyond the float range
        return -_INF, _INF


def _tight(build: Callable[[bool], tuple[UnivariateRange, Callable[[], Interval]]]
           ) -> tuple[float, float]:
    """The range by float enclosures; where some piece stopped short of the tolerance (the
    rounding floor of float coefficients, e.g. near a pole or a clamp), again with exact
    Taylor shifts, and the intersection of the two rigorous ranges."""
    rng, run = build(False)
    out = _guard(run)
    if not rng.loose:
        return out
    rng, run = build(True)
    again = _guard(run)
    return max(out[0], again[0]), min(out[1], again[1])


def rational_range(p: Sequence, q: Sequence, lo: float, hi: float,
                   critical: Sequence[float] = ()) -> tuple[float, float]:
    """Rigorous float bounds of ``P/Q`` on ``[lo, hi]`` (±inf where ``Q`` may vanish);
    ``critical``: known critical points (else found numerically; either way only hints)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -_INF, _INF
    pp, qq = poly(p), poly(q)

    def build(x: bool):
        r = _Ratio(pp, qq, x)
        rng = UnivariateRange(r.value, r.enclose)
        return rng, lambda: rng.bounds(lo, hi, list(critical) or _float_roots(r.m))

    return _tight(build)


def pade_range(p: Sequence, q: Sequence, lo: float, hi: float) -> tuple[float, float]:
    """Rigorous float bounds of the Padé unit ``P/(1 + |Q|)`` on ``[lo, hi]``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -_INF, _INF
    pp, qq = poly(p), poly(q)
    one = [Fraction(1)]

    def value(x: Fraction) -> float:
        return float(peval(pp, x) / (1 + abs(peval(qq, x))))

    def build(x: bool):
        pos = _Ratio(pp, _sub(one, [-c for c in qq]), x)  # P/(1 + Q)
        neg = _Ratio(pp, _sub(one, qq), x)  # P/(1 − Q)

        def enclose(a: Fraction, b: Fraction) -> Interval | None:
            e = _enclose(qq, a, b, x)
            if e[0] > 0:
                return pos.enclose(a, b)
            if e[1] < 0:
                return neg.enclose(a, b)
            mag = max(abs(e[0]), abs(e[1]))
            return _idiv(_enclose(pp, a, b, x), (1.0, _up(1 + mag)))

        cands = _float_roots(pos.m) + _float_roots(neg.m) + _float_roots(qq)
        rng = UnivariateRange(value, enclose)
        return rng, lambda: rng.bounds(lo, hi, cands)

    return _tight(build)


def abs_poly_range(q: Sequence, lo: float, hi: float) -> tuple[float, float]:
    """Rigorous float bounds of ``|Q|`` on ``[lo, hi]``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return 0.0, _INF
    qq = poly(q)

    def build(x: bool):
        plain = _Ratio(qq, [Fraction(1)], x)

        def enclose(a: Fraction, b: Fraction) -> Interval | None:
            e = plain.enclose(a, b)
            if e[0] >= 0:
                return e
            if e[1] <= 0:
                return -e[1], -e[0]
            return 0.0, max(-e[0], e[1])

        cands = _float_roots(_der(qq)) + _float_roots(qq)
        rng = UnivariateRange(lambda z: float(abs(peval(qq, z))), enclose)
        return rng, lambda: rng.bounds(lo, hi, cands)

    low, high = _tight(build)
    return max(low, 0.0), high


def polynomial_range(c: Sequence, lo: float, hi: float) -> tuple[float, float]:
    """Rigorous float bounds of a univariate polynomial on ``[lo, hi]``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -_INF, _INF
    cc = poly(c)

    def build(x: bool):
        r = _Ratio(cc, [Fraction(1)], x)
        rng = UnivariateRange(r.value, r.enclose)
        return rng, lambda: rng.bounds(lo, hi, _float_roots(r.m))

    return _tight(build)


def clamped_ratio_range(p: Sequence, q: Sequence, eps: float, lo: float,
                        hi: float) -> tuple[float, float]:
    """Rigorous float bounds of ``P/max(Q, ε)`` (ε > 0) on ``[lo, hi]``: the rational
    activation as its kernel evaluates it."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -_INF, _INF
    pp, qq, e = poly(p), poly(q), exact(eps)

    def value(x: Fraction) -> float:
        return float(peval(pp, x) / max(peval(qq, x), e))

    def build(x: bool):
        above = _Ratio(pp, qq, x)
        below = _Ratio(pp, [e], x)

        def enclose(a: Fraction, b: Fraction) -> Interval | None:
            d = _enclose(qq, a, b, x)
            if d[0] >= eps:
                return above.enclose(a, b)
            if d[1] <= eps:
                return below.enclose(a, b)
            return _idiv(_enclose(pp, a, b, x), (float(eps), max(d[1], float(eps))))

        cands = _float_roots(above.m) + _float_roots(_sub(qq, [e]))
        rng = UnivariateRange(value, enclose)
        return rng, lambda: rng.bounds(lo, hi, cands)

    return _tight(build)
