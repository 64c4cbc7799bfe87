"""Polynomials with exact rational coefficients, in which the encodings are built.

The constraints of an exported set are polynomials with float64 coefficients. Composing
the float64 weights of a network (folding ``W₂(W₁x + b₁) + b₂``, substituting an affine
pre-activation into ``(v² + 4)φ − 4v``) makes products and sums that are in general not
float64 numbers. The built-in encodings therefore compute in :class:`ExactPoly` (every
float is a dyadic rational, so nothing is rounded) and
:class:`~certify.encode.context.EncodingContext` decides what enters the set: the exact
polynomial where its coefficients are float64 numbers, else an exact re-encoding with
more variables, else an outward-rounded relaxation (docs/export.md, "Semantics and
rigour").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from fractions import Fraction
from numbers import Number, Rational
from typing import Any

import numpy as np

from certify.bounds.rigorous import add_q, is_float, mul_q, round_up
from certify.poly.polynomial import Polynomial

__all__ = ["ExactPoly"]

Monomial = tuple[tuple[str, int], ...]
"""``((name, exponent), …)`` sorted by name, exponents > 0; ``()`` is the constant."""


def _past_range(c: Fraction, k: Monomial) -> OverflowError:
    """The error for a coefficient ``c`` of ``x^k`` that has no float64 near it."""
    term = "·".join(v if e == 1 else f"{v}^{e}" for v, e in k) or "the constant term"
    size = math.log10(abs(c.numerator)) - math.log10(c.denominator)
    return OverflowError(f"the coefficient ≈ {'-' if c < 0 else ''}10^{size:.0f} of {term} is "
                         "past the float64 range")


def _nearest(c: Fraction, k: Monomial) -> float:
    """``c`` (of ``x^k``) rounded to nearest, or :func:`_past_range`."""
    try:
        return float(c)
    except OverflowError:
        raise _past_range(c, k) from None


def _up(c: Fraction, k: Monomial) -> Fraction:
    """``c`` (of ``x^k``) rounded up to a float64, or :func:`_past_range` where that is inf."""
    f = round_up(c)
    if f == math.inf:
        raise _past_range(c, k)
    return Fraction(f)


def _times(a: Monomial, b: Monomial) -> Monomial:
    if not a:
        return b
    if not b:
        return a
    out = dict(a)
    for v, e in b:
        out[v] = out.get(v, 0) + e
    return tuple(sorted(out.items()))


def _number(x: Any) -> Fraction | None:
    if isinstance(x, Fraction):
        return x
    if isinstance(x, (bool, complex)):
        return None
    if isinstance(x, (int, np.integer)):
        return Fraction(int(x))
    if isinstance(x, Rational):  # e.g. sympy's Rational: exactly, not via a float
        return Fraction(int(x.numerator), int(x.denominator))
    if isinstance(x, (float, np.floating)) or (isinstance(x, Number)):
        f = float(x)
        if not np.isfinite(f):
            raise ValueError(f"a non-finite number ({f}) cannot enter an exact polynomial")
        return Fraction(f)
    return None


class ExactPoly:
    """``Σ_β c_β x^β`` over named variables with :class:`~fractions.Fraction`
    coefficients; ``+``, ``−``, ``*`` and integer powers with numbers,
    :class:`~certify.poly.polynomial.Polynomial` and each other, all exact."""

    __slots__ = ("terms",)
    __array_ufunc__ = None  # numpy scalars defer to the reflected operators

    def __init__(self, terms: Mapping[Monomial, Fraction] | None = None) -> None:
        self.terms: dict[Monomial, Fraction] = {k: c for k, c in (terms or {}).items() if c}

    @classmethod
    def of(cls, x: Any) -> ExactPoly:
        """``x`` (number, Polynomial or ExactPoly) as an ExactPoly, exactly."""
        if isinstance(x, ExactPoly):
            return x
        if isinstance(x, Polynomial):
            terms: dict[Monomial, Fraction] = {}
            for row, c in zip(x.exponents.tolist(), x.coeffs.tolist(), strict=True):
                key = tuple(sorted((v, e) for v, e in zip(x.vars, row, strict=True) if e))
                terms[key] = terms.get(key, Fraction(0)) + Fraction(c)
            return cls(terms)
        c = _number(x)
        if c is None:
            raise TypeError(f"cannot make an exact polynomial of {type(x).__name__}")
        return cls({(): c})

    @classmethod
    def variable(cls, name: str) -> ExactPoly:
        return cls({((name, 1),): Fraction(1)})

    # ------------------------------------------------------------------ arithmetic

    def _other(self, x: Any) -> ExactPoly | None:
        if isinstance(x, (ExactPoly, Polynomial)):
            return ExactPoly.of(x)
        c = _number(x)
        return None if c is None else ExactPoly({(): c})

    def __add__(self, x: Any) -> ExactPoly:
        o = self._other(x)
        if o is None:
            return NotImplemented
        out = dict(self.terms)
        for k, c in o.terms.items():
            out[k] = add_q(out[k], c) if k in out else c
        return ExactPoly(out)

    __radd__ = __add__

    def __neg__(self) -> ExactPoly:
        return ExactPoly({k: -c for k, c in self.terms.items()})

    def __sub__(self, x: Any) -> ExactPoly:
        o = self._other(x)
        return NotImplemented if o is None else self + (-o)

    def __rsub__(self, x: Any) -> ExactPoly:
        o = self._other(x)
        return NotImplemented if o is None else o + (-self)

    def __mul__(self, x: Any) -> ExactPoly:
        o = self._other(x)
        if o is None:
            return NotImplemented
        out: dict[Monomial, Fraction] = {}
        for ka, ca in self.terms.items():
            for kb, cb in o.terms.items():
                k = _times(ka, kb)
                c = mul_q(ca, cb)
                out[k] = add_q(out[k], c) if k in out else c
        return ExactPoly(out)

    __rmul__ = __mul__

    def __pow__(self, k: int) -> ExactPoly:
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 0:
            raise TypeError(f"only non-negative integer powers, got {k!r}")
        out = ExactPoly({(): Fraction(1)})
        for _ in range(int(k)):
            out = out * self
        return out

    # ------------------------------------------------------------------ inspection

    @property
    def degree(self) -> int:
        return max((sum(e for _, e in k) for k in self.terms), default=0)

    @property
    def variables(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for k in self.terms:
            for v, _ in k:
                seen.setdefault(v)
        return tuple(seen)

    def variable_name(self) -> str | None:
        """The name if this is a bare variable (one term ``1·x``)."""
        if len(self.terms) == 1:
            ((k, c),) = self.terms.items()
            if c == 1 and len(k) == 1 and k[0][1] == 1:
                return k[0][0]
        return None

    def is_float(self) -> bool:
        """Whether every coefficient is a float64 number (the polynomial is representable)."""
        return all(is_float(c) for c in self.terms.values())

    def _polynomial(self, coeffs: Iterable[float]) -> Polynomial:
        names = self.variables
        index = {v: j for j, v in enumerate(names)}
        exps = np.zeros((len(self.terms), len(names)), dtype=np.int64)
        for i, k in enumerate(self.terms):
            for v, e in k:
                exps[i, index[v]] = e
        return Polynomial.from_terms(names, exps, list(coeffs))

    def polynomial(self) -> Polynomial:
        """The coefficients rounded to nearest (exact where :meth:`is_float`)."""
        return self._polynomial(float(c) for c in self.terms.values())

    def rounding_error(self, bounds: Mapping[str, tuple[float, float]],
                       keep_constant: bool = False) -> float | None:
        """A float ``≥ Σ_β |c_β − fl(c_β)| · max |x^β|`` over the box ``bounds``, which
        bounds ``|p − p.polynomial()|`` there (``None`` if a variable involved has no
        finite bound, an :class:`OverflowError` if a coefficient or the bound is past the
        float64 range); with ``keep_constant`` the constant term is left out. Each
        ``|c − fl(c)|`` is at most half an ulp of ``fl(c)``; the float sum of these
        non-negative terms is raised by ``4k`` units of rounding (k operations)."""
        total, ops = 0.0, 0
        for k, c in self.terms.items():
            if (keep_constant and not k) or is_float(c):
                continue
            term = math.ulp(abs(_nearest(c, k))) / 2
            for v, e in k:
                lo, hi = bounds.get(v, (-math.inf, math.inf))
                m = max(abs(lo), abs(hi))
                if not math.isfinite(m):
                    return None
                term *= m ** e
                ops += e + 1
            total += term
            ops += 1
        if not math.isfinite(total):
            raise OverflowError("the bound of its rounding error on the box is past the "
                                "float64 range")
        if not total:
            return 0.0
        return math.nextafter(total * (1 + 4 * (ops + 1) * 2.0**-53), math.inf) + 2.0**-1074

    def upper_polynomial(self, bounds: Mapping[str, tuple[float, float]]) -> Polynomial | None:
        """A float64 polynomial ``g̃ ≥ self`` on the box ``bounds`` that vanishes to second
        order wherever ``self`` does, up to its degree-1 rounding (``None`` without finite
        bounds where needed).

        A coefficient of degree ``≥ 2`` that is not a float64 number is rounded to nearest and
        its error ``δ·|x^β|`` charged to squares: ``|x^β| ≤ M·(x_a² + x_b²)/2`` with ``x_a x_b``
        dividing ``x^β`` and ``M = max_box |x^β / (x_a x_b)|``; even powers ``x_v^{2k}`` (and
        the charged squares) have their coefficients rounded up, which only raises ``g̃``.
        Degree-1 rounding errors raise the constant by their box bound. So the sector and
        rounded equality constraints of a network whose exact constraints vanish at an
        equilibrium keep no constant slack beyond that of their linear terms."""
        charge: dict[Monomial, Fraction] = {}
        linear: dict[Monomial, Fraction] = {}
        for k, c in self.terms.items():
            if not k or is_float(c) or _even_power(k):
                continue
            units = [v for v, e in k for _ in range(e)]
            if len(units) == 1:
                linear[k] = c
                continue
            rest = Fraction(1)
            for v in units[2:]:
                lo, hi = bounds.get(v, (-math.inf, math.inf))
                m = max(abs(lo), abs(hi))
                if not math.isfinite(m):
                    return None
                rest *= Fraction(m)
            share = abs(c - Fraction(_nearest(c, k))) * rest / 2
            for v in units[:2]:
                charge[((v, 2),)] = charge.get(((v, 2),), Fraction(0)) + share
        err = ExactPoly(linear).rounding_error(bounds)
        if err is None:
            return None
        out: dict[Monomial, Fraction] = {}
        for k, c in self.terms.items():
            if k and _even_power(k):
                out[k] = _up(c + charge.pop(k, Fraction(0)), k)
            elif k:
                out[k] = Fraction(_nearest(c, k))
        for k, q in charge.items():
            out[k] = _up(q, k)
        out[()] = _up(self.terms.get((), Fraction(0)) + Fraction(err), ())
        up = ExactPoly(out)
        return up._polynomial(float(c) for c in up.terms.values()) if up.terms else \
            Polynomial.constant(0.0)

    def __repr__(self) -> str:
        return f"ExactPoly({self.polynomial()!r})"


def _even_power(k: Monomial) -> bool:
    """``x_v^{2j}``: one variable, even exponent (non-negative everywhere)."""
    return len(k) == 1 and k[0][1] % 2 == 0
