"""Sound Taylor enclosures of sin, cos and exp (the plant's non-polynomial terms, paper
section "Non-linear Inverted Pendulum"): φ(x) = T(x) + r with T the Taylor polynomial of
degree k about the equilibrium and Lagrange's remainder r = φ⁽ᵏ⁺¹⁾(ξ)(x − x*)ᵏ⁺¹/(k+1)!
bounded on a box of x by |r| ≤ R and the sector a ≤ r/(x − x*) ≤ b, both computed in
interval arithmetic and rounded outward; the same for a rational term's reciprocal 1/q,
q ranging over an interval off 0 (:func:`expression_range`; docs/certify.md, "Rational
plant terms"); and the rigorous range of an affine expression over a box ∩ polytope (an LP
bound made exact by duality, :func:`lp_bound`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from certify.errors import EmptySetError, InvalidParameterError
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import round_down, round_up

__all__ = ["Enclosure", "affine_box", "box_max", "enclose", "exact_bracket", "expression_range",
           "lp_bound", "split_range",
           "round_down_float", "round_up_float"]


def _sympy():
    import sympy

    return sympy


def round_down_float(x: float) -> float:
    return math.nextafter(x, -math.inf)


def round_up_float(x: float) -> float:
    return math.nextafter(x, math.inf)


_MAX = float(np.finfo(np.float64).max)


def _widen(lo: float, hi: float, rel: float = 1e-13) -> tuple[float, float]:
    """``[lo, hi]`` widened outward; a NaN end (inf − inf, inf·0) is ±inf, a lower end that
    overflowed to +inf (or an upper one to −inf) the float range's end."""
    lo = -math.inf if math.isnan(lo) else min(lo, _MAX)
    hi = math.inf if math.isnan(hi) else max(hi, -_MAX)
    s = max(abs(lo), abs(hi), 1e-300)
    return round_down_float(lo - rel * s), round_up_float(hi + rel * s)


def _pow(x: float, k: int) -> float:
    """``x**k`` (k ≥ 0) in floats, ±inf where it overflows (Python raises)."""
    try:
        return x**k
    except OverflowError:
        return -math.inf if x < 0 and k % 2 else math.inf


def _exp(x: float) -> float:
    """``e^x`` in floats, inf where it overflows (Python raises)."""
    try:
        return math.exp(x)
    except OverflowError:
        return math.inf


def exact_bracket(c: Any) -> tuple[Fraction, Fraction]:
    """Rationals ``lo ≤ c ≤ hi`` around a real sympy number of any size: ``c`` itself if
    rational, else its 40-digit value widened by 10⁻³⁰ relative and 2⁻¹⁰⁷⁴ absolute."""
    sp = _sympy()
    c = sp.sympify(c)
    if c.is_Rational:
        q = Fraction(int(c.p), int(c.q))
        return q, q
    v = sp.Rational(sp.N(c, 40))
    q = Fraction(int(v.p), int(v.q))
    m = abs(q) / 10**30 + Fraction(1, 2**1074)
    return q - m, q + m


def _sin_range(lo: float, hi: float) -> tuple[float, float]:
    """An enclosure of sin on [lo, hi] (endpoints widened against rounding)."""
    lo, hi = _widen(lo, hi)
    if hi - lo >= 2 * math.pi:
        return -1.0, 1.0
    vals = [math.sin(lo), math.sin(hi)]
    k0 = math.floor((lo - math.pi / 2) / (2 * math.pi)) - 1
    top = any(lo <= math.pi / 2 + 2 * math.pi * k <= hi for k in range(k0, k0 + 4))
    bottom = any(lo <= -math.pi / 2 + 2 * math.pi * k <= hi for k in range(k0, k0 + 4))
    a, b = min(vals), max(vals)
    a, b = _widen(a, b, 1e-15)
    return (-1.0 if bottom else max(a - 1e-15, -1.0)), (1.0 if top else min(b + 1e-15, 1.0))


def _derivative_range(fname: str, order: int, lo: float, hi: float) -> tuple[float, float]:
    """An enclosure of the ``order``-th derivative of sin/cos/exp, or of the reciprocal
    1/y (``(−1)^order order!/y^(order+1)``, [lo, hi] off 0), on [lo, hi]."""
    if fname == "reciprocal":
        ends = [(-1) ** order * math.factorial(order) / _pow(y, order + 1) for y in (lo, hi)]
        return _widen(min(ends), max(ends), 1e-14)
    if fname == "exp":
        return _widen(_exp(lo), _exp(hi), 1e-14)
    shift = (order + (1 if fname == "cos" else 0)) * math.pi / 2
    return _sin_range(lo + shift, hi + shift)


def _imul(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    p = [a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]]
    return _widen(min(p), max(p), 1e-15)


def _ipow(a: tuple[float, float], k: int) -> tuple[float, float]:
    lo, hi = a
    if k == 0:
        return 1.0, 1.0
    cands = [_pow(lo, k), _pow(hi, k)]
    if k % 2 == 0 and lo <= 0 <= hi:
        cands.append(0.0)
    return _widen(min(cands), max(cands), 1e-15)


@dataclass(frozen=True)
class Enclosure:
    """``r = φ(x) − T(x)`` on ``x ∈ box``: ``a ≤ r/(x − center) ≤ b`` and ``|r| ≤ bound``;
    ``state`` names the argument x (a state, or an affine expression of states);
    ``center`` is the nearest float of ``exact_center``, the Taylor point itself."""

    term: str
    state: str
    remainder: str
    taylor: Any
    center: float
    box: tuple[float, float]
    sector: tuple[float, float]
    bound: float
    argument: Any = None
    exact_center: Any = None


def enclose(fname: str, arg: Any, center: Any, box: tuple[float, float], degree: int,
             name: str) -> Enclosure:
    """The enclosure of fname(arg) for ``arg`` (a state or an affine expression of states)
    ranging over ``box`` around ``center`` = arg at the equilibrium; ``fname="reciprocal"``:
    1/arg, for ``arg`` a polynomial whose range ``box`` excludes 0 (any ``center`` ≠ 0 in
    it: Lagrange's ξ lies between the centre and the argument)."""
    sp = _sympy()
    s = sp.Dummy("s")
    fn = (lambda t: 1 / t) if fname == "reciprocal" else getattr(sp, fname)
    taylor = sp.series(fn(s), s, center, degree + 1).removeO()
    center = sp.sympify(center)
    c = float(sp.N(center, 30))
    # the exact centre lies in [c_lo, c_hi] (a centre such as 3/160 is not a float)
    c_lo, c_hi = (c, c) if center.is_Rational and sp.Rational(c) == center else \
        (round_down_float(c), round_up_float(c))
    lo, hi = box
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise EmptySetError(
            f"the enclosure of {fname}({arg}) needs a bounded box, got [{lo}, {hi}]")
    d = _widen(lo - c_hi, hi - c_lo, 1e-15)
    fact = math.factorial(degree + 1)
    parts = []  # ξ lies between x* and x: bound each side of x* on its own; on the side
    # x ≤ x*, ξ ∈ [lo, x*], on the side x ≥ x*, ξ ∈ [x*, hi] (the hull with x*, also when
    # the box does not contain x*)
    for xs, xi in (((lo, min(c_hi, hi)), (lo, c_hi)), ((max(c_lo, lo), hi), (c_lo, hi))):
        if xs[0] <= xs[1]:
            deriv = _derivative_range(fname, degree + 1, *xi)
            parts.append(_imul(deriv, _ipow(_widen(xs[0] - c_hi, xs[1] - c_lo, 1e-15),
                                            degree)))
    a, b = _widen(min(p[0] for p in parts) / fact, max(p[1] for p in parts) / fact, 1e-14)
    bound = round_up_float(max(abs(a), abs(b)) * max(abs(d[0]), abs(d[1])) * (1 + 1e-14))
    term = f"1/({arg})" if fname == "reciprocal" else f"{fname}({arg})"
    if not all(math.isfinite(t) for t in (a, b, bound)):
        raise InvalidParameterError(
            f"the Taylor remainder of {term} (degree {degree}) on [{lo:.6g}, {hi:.6g}] has "
            f"the sector [{a:.3g}, {b:.3g}] and bound {bound:.3g}, past the float64 range; "
            "shrink the box or rescale the plant")
    return Enclosure(term, str(arg), name, sp.expand(taylor.subs(s, arg)), c,
                     box, (a, b), bound, arg, center)


def expression_range(e: Any, boxes: Mapping[str, tuple[float, float]]) -> tuple[float, float]:
    """An interval containing the values of the sympy expression ``e`` (+, ×, integer
    powers, sin, cos, exp of symbols and numbers) for symbols in ``boxes``, rounded
    outward; a negative power of an interval containing 0 gives (−inf, inf)."""
    sp = _sympy()
    if e.is_Number or e.is_NumberSymbol:
        lo, hi = exact_bracket(e)
        return round_down(lo), round_up(hi)  # outward, ±inf past the float range
    if isinstance(e, sp.Symbol):
        if e.name not in boxes:
            raise EmptySetError(f"the range of a plant term needs a bounded box of {e.name}")
        return tuple(float(t) for t in boxes[e.name])  # type: ignore[return-value]
    parts = [expression_range(a, boxes) for a in e.args]
    if isinstance(e, sp.Add):
        return _sum([p[0] for p in parts], False), _sum([p[1] for p in parts], True)
    if isinstance(e, sp.Mul):
        out = parts[0]
        for p in parts[1:]:
            out = _imul(out, p)
        return out
    if isinstance(e, sp.Pow) and e.exp.is_Integer:
        k = int(e.exp)
        base = parts[0]
        if k >= 0:
            return _ipow(base, k)
        if base[0] <= 0 <= base[1]:
            return -math.inf, math.inf
        inv = _widen(*sorted((1 / base[0], 1 / base[1])), 1e-15)
        return _ipow(inv, -k)
    if isinstance(e, (sp.sin, sp.cos)):
        shift = 0.0 if isinstance(e, sp.sin) else math.pi / 2
        return _sin_range(parts[0][0] + shift, parts[0][1] + shift)
    if isinstance(e, sp.exp):
        return _widen(_exp(parts[0][0]), _exp(parts[0][1]), 1e-14)
    raise EmptySetError(f"no interval range for the plant term {e}")


def _sum(ends: list[float], up: bool) -> float:
    """The exact sum of float ends rounded outward (up for upper ends); ±inf where an end
    is infinite (the unknown direction where both signs occur)."""
    if all(math.isfinite(x) for x in ends):
        return (round_up if up else round_down)(sum((Fraction(x) for x in ends), Fraction(0)))
    signs = {x > 0 for x in ends if math.isinf(x)}
    return (math.inf if up else -math.inf) if len(signs) > 1 else math.copysign(
        math.inf, 1.0 if signs == {True} else -1.0)


def split_range(e: Any, boxes: Mapping[str, tuple[float, float]],
                pieces: int = 4096) -> tuple[float, float]:
    """:func:`expression_range` of ``e``, as the hull over sub-boxes: a piece whose range
    contains 0 is bisected along its widest symbol of ``e`` (up to ``pieces`` pieces), so a
    q that stays off 0 but whose interval range on the whole box does not (such as
    (x − 1)² + 1 written expanded) gets a range off 0 when the bisection shows it."""
    names = sorted(v.name for v in e.free_symbols)
    todo = [dict(boxes)]
    done: list[tuple[float, float]] = []
    while todo:
        box = todo.pop()
        lo, hi = expression_range(e, box)
        width = {v: box[v][1] - box[v][0] for v in names}
        if (lo > 0 or hi < 0) or not names or len(todo) + len(done) >= pieces or \
                max(width.values()) <= 0:
            done.append((lo, hi))
            continue
        v = max(names, key=width.__getitem__)
        a, b = box[v]
        mid = a + (b - a) / 2
        todo += [{**box, v: (a, mid)}, {**box, v: (mid, b)}]
    return min(p[0] for p in done), max(p[1] for p in done)


def affine_box(arg: Any, boxes: dict[str, tuple[float, float]],
                polytope: Sequence[Polynomial] = ()) -> tuple[float, float]:
    """The range of an affine expression of states over their boxes, rounded outward;
    with ``polytope`` (affine g(z) ≥ 0), over the boxes ∩ polytope (:func:`lp_bound`)."""
    sp = _sympy()
    poly = sp.Poly(arg, *sorted(arg.free_symbols, key=lambda t: t.name))
    lin: dict[str, Fraction] = {}
    c0 = Fraction(0)
    lo = hi = Fraction(0)  # the range of the terms with an irrational coefficient (π·x)
    irrational = False
    for monom, c in poly.terms():
        z = ((Fraction(1),) if sum(monom) == 0 else
             tuple(Fraction(t) for t in boxes[poly.gens[monom.index(1)].name]))
        if not c.is_Rational:
            irrational = True
            ends = [a * t for a in exact_bracket(c) for t in z]
            lo, hi = lo + min(ends), hi + max(ends)
        elif sum(monom) == 0:
            c0 += Fraction(int(c.p), int(c.q))
        else:
            lin[poly.gens[monom.index(1)].name] = Fraction(int(c.p), int(c.q))
    lo += c0 - box_max({v: -c for v, c in lin.items()}, boxes)
    hi += c0 + box_max(lin, boxes)
    rows = [g for g in polytope if g.n_terms and g.degree <= 1]
    if rows and not irrational:  # the polytope's LP for rational coefficients only
        hi = min(hi, c0 + lp_bound(lin, boxes, rows))
        lo = max(lo, c0 - lp_bound({v: -c for v, c in lin.items()}, boxes, rows))
    return round_down(lo), round_up(hi)  # outward, ±inf past the float range


def box_max(lin: Mapping[str, Fraction], boxes: dict[str, tuple[float, float]]) -> Fraction:
    """max of Σ c_v z_v over the boxes, exactly."""
    out = Fraction(0)
    for v, c in lin.items():
        if c:
            a, b = (Fraction(t) for t in boxes[v])
            out += max(c * a, c * b)
    return out


def lp_bound(lin: Mapping[str, Fraction], boxes: dict[str, tuple[float, float]],
              rows: Sequence[Polynomial]) -> Fraction:
    """An upper bound of Σ c_v z_v over boxes ∩ {g_k(z) ≥ 0} (g_k affine), from LP duality:
    with g_k = b_k − a_k·z and any multipliers y ≥ 0 (the LP's duals, clipped at 0),
    c·z = Σ y_k a_k·z + (c − Σ y_k a_k)·z ≤ Σ y_k b_k + max_box (c − Σ y_k a_k)·z for every
    z in the set. Evaluated in exact rationals from the float64 data, so the bound is
    rigorous whatever the LP solver returned (y = 0 gives the box bound)."""
    from scipy.optimize import linprog

    names = sorted(set(lin) | {v for g in rows for v in g.vars if v in boxes})
    idx = {v: i for i, v in enumerate(names)}
    a = np.zeros((len(rows), len(names)))
    b = np.zeros(len(rows))
    for k, g in enumerate(rows):
        for row, c in zip(g.exponents, g.coeffs, strict=True):
            if row.sum() == 0:
                b[k] += c
            else:
                v = g.vars[int(np.flatnonzero(row)[0])]
                if v not in idx:
                    return box_max(lin, boxes)  # a constraint over an unboxed variable
                a[k, idx[v]] = -c  # g = b − a·z
    cvec = np.array([float(lin.get(v, 0)) for v in names])
    res = linprog(-cvec, A_ub=a, b_ub=b, bounds=[boxes[v] for v in names], method="highs")
    if res.status != 0 or res.ineqlin is None:
        return box_max(lin, boxes)
    y = [Fraction(max(float(-m), 0.0)) for m in res.ineqlin.marginals]
    rest = {v: lin.get(v, Fraction(0)) - sum((y[k] * Fraction(a[k, i]) for k in range(len(rows))),
                                              Fraction(0))
            for v, i in idx.items()}
    bound = sum((y[k] * Fraction(b[k]) for k in range(len(rows))), Fraction(0)) + \
        box_max(rest, boxes)
    return min(bound, box_max(lin, boxes))
