"""Exact centring and rounding for the loop programs: a plant or constraint polynomial
shifted to the equilibrium, products of constraints, each expanded in exact rationals and
rounded to float64 together with bounds on the rounding (charged to the certificate's
margin, :mod:`certify.roa.margin`), and the small polynomial queries the programs share."""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np

from certify.errors import InvalidParameterError
from certify.poly.polynomial import Polynomial

__all__ = ["Refused", "affine_range", "constant_term", "exact_product", "exact_rounded",
           "low_degree", "shift_exact", "shift_with_error", "used_vars"]


class Refused(Exception):
    """The loop cannot be certified for a stated reason (not a bad input)."""


def used_vars(p: Polynomial) -> tuple[str, ...]:
    if not p.n_terms:
        return ()
    return tuple(v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u)


def low_degree(p: Any) -> int:
    return int(p.exponents.sum(axis=1).min()) if p.n_terms else 10**6


def constant_term(p: Polynomial) -> float:
    return p.coefficient([0] * len(p.vars)) if p.vars else float(p.coeffs.sum())


def shift_with_error(p: Polynomial, center: dict[str, float]) -> tuple[Polynomial, Polynomial]:
    """p(x + x*) computed in exact rationals and rounded to float64, with a polynomial whose
    coefficients bound the rounding error |exact − float| from above (zero when exact)."""
    idx = [i for i, v in enumerate(p.vars) if center.get(v, 0.0) != 0.0]
    if not idx or not p.n_terms:
        return p, Polynomial.zero(p.vars)
    acc: dict[tuple[int, ...], Fraction] = {}
    shifts = [Fraction(center[p.vars[i]]) for i in idx]
    for row, c in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=True):
        terms = {tuple(row): Fraction(c)}
        for k, i in enumerate(idx):
            e = row[i]
            if not e:
                continue
            new: dict[tuple[int, ...], Fraction] = {}
            for mono, val in terms.items():
                for j in range(e + 1):
                    m = list(mono)
                    m[i] = j
                    key = tuple(m)
                    new[key] = new.get(key, Fraction(0)) + val * math.comb(e, j) * \
                        shifts[k] ** (e - j)
            terms = new
        for mono, val in terms.items():
            acc[mono] = acc.get(mono, Fraction(0)) + val
    return exact_rounded(p.vars, acc)


def exact_rounded(vars_: tuple[str, ...], acc: dict[tuple[int, ...], Fraction]
             ) -> tuple[Polynomial, Polynomial]:
    """Exact terms (exponent row → rational) as the nearest float64 polynomial and a
    polynomial of upper bounds on each coefficient's rounding error; a coefficient past the
    float64 range raises :class:`InvalidParameterError` naming its monomial."""
    rows, coeffs, errs = [], [], []
    for key, val in acc.items():
        if val == 0:
            continue
        try:
            f = float(val)
        except OverflowError:
            mono = "·".join(f"{v}^{e}" for v, e in zip(vars_, key, strict=True) if e)
            size = math.log10(abs(val.numerator)) - math.log10(val.denominator)
            raise InvalidParameterError(
                f"the exact coefficient ≈ {'-' if val < 0 else ''}10^{size:.0f} of "
                f"{mono or 'the constant term'} is past the float64 range, so the polynomial "
                "has no float64 rounding; rescale the plant or its equilibrium") from None
        rows.append(key)
        coeffs.append(f)
        errs.append(math.nextafter(float(abs(val - Fraction(f))), math.inf)
                    if Fraction(f) != val else 0.0)
    if not rows:
        return Polynomial.zero(vars_), Polynomial.zero(vars_)
    exps = np.array(rows, dtype=np.int64)
    return (Polynomial.from_terms(vars_, exps, coeffs),
            Polynomial.from_terms(vars_, exps, errs))


def shift_exact(p: Polynomial, center: dict[str, float]) -> Polynomial:
    """:func:`shift_with_error` that must be exact; raises :class:`Refused` otherwise."""
    q, e = shift_with_error(p, center)
    if e.n_terms and np.any(e.coeffs != 0):
        raise Refused(
            "centring the plant at its equilibrium is not exact in float64 (an equilibrium "
            "value makes a shifted coefficient of the dynamics inexact)")
    return q


def exact_product(p: Polynomial, q: Polynomial) -> tuple[Polynomial, Polynomial]:
    """p·q expanded in exact rationals, rounded as :func:`exact_rounded`."""
    vars_ = tuple(dict.fromkeys(p.vars + q.vars))
    p, q = p.with_vars(vars_), q.with_vars(vars_)
    acc: dict[tuple[int, ...], Fraction] = {}
    for r1, c1 in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=True):
        for r2, c2 in zip(q.exponents.tolist(), q.coeffs.tolist(), strict=True):
            key = tuple(x + y for x, y in zip(r1, r2, strict=True))
            acc[key] = acc.get(key, Fraction(0)) + Fraction(c1) * Fraction(c2)
    return exact_rounded(vars_, acc)


def affine_range(p: Polynomial, boxes: dict[str, tuple[float, float]]) -> tuple[float, float]:
    """Outward interval of an affine polynomial over boxes."""
    lo = hi = 0.0
    for row, c in zip(p.exponents, p.coeffs, strict=True):
        if row.sum() == 0:
            lo, hi = lo + c, hi + c
            continue
        v = p.vars[int(np.flatnonzero(row)[0])]
        a, b = boxes.get(v, (-math.inf, math.inf))
        lo += min(c * a, c * b)
        hi += max(c * a, c * b)
    s = 1e-12 * (abs(lo) + abs(hi)) + 1e-300
    return lo - s, hi + s
