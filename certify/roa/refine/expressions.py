"""Exact polynomials and plant expressions evaluated on batches of cells (docs/certify.md,
"Refinement").

- :class:`ExactPolynomial`: V with rational coefficients (exponent tuple → Fraction), the
  form a refinement certificate stores; its coefficients enter float arithmetic as outward-
  rounded intervals.
- :func:`compile_expression`: a sympy expression of the plant (states, inputs, parameters;
  +, ×, integer powers, sin, cos, exp, exact rational constants) as a picklable tape, and
  :func:`run_tape` its :class:`~certify.bounds.batched.Enclosure` on cells. Parameters are
  intervals, so an uncertain plant is covered on its whole parameter box.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from certify.bounds.batched import Enclosure
from certify.errors import NotPolynomialError
from certify.poly.rounding import round_down, round_up

__all__ = ["ExactPolynomial", "compile_expression", "run_tape", "vanishing_denominator"]

Monomial = tuple[int, ...]


@dataclass(frozen=True)
class ExactPolynomial:
    """Σ c_α x^α over ``vars`` with exact rational ``terms`` {α: c_α}."""

    vars: tuple[str, ...]
    terms: tuple[tuple[Monomial, Fraction], ...]

    @classmethod
    def from_dict(cls, vars: Sequence[str], terms: Mapping[Monomial, Fraction]
                  ) -> ExactPolynomial:
        kept = tuple(sorted((tuple(a), Fraction(c)) for a, c in terms.items() if c != 0))
        return cls(tuple(vars), kept)

    @classmethod
    def rounded(cls, vars: Sequence[str], terms: Mapping[Monomial, float], bits: int = 24
                ) -> ExactPolynomial:
        """Float coefficients rounded to ``bits`` significant bits (dyadic rationals, so
        their float64 values are exact)."""
        out = {}
        for a, c in terms.items():
            c = float(c)
            if c == 0.0 or not math.isfinite(c):
                continue
            m, e = math.frexp(c)
            out[a] = Fraction(round(m * 2 ** bits)) * Fraction(2) ** (e - bits)
        return cls.from_dict(vars, out)

    @property
    def degree(self) -> int:
        return max((sum(a) for a, _ in self.terms), default=0)

    def as_dict(self) -> dict[Monomial, Fraction]:
        return dict(self.terms)

    def derivative(self, i: int) -> ExactPolynomial:
        out: dict[Monomial, Fraction] = {}
        for a, c in self.terms:
            if a[i]:
                b = a[:i] + (a[i] - 1,) + a[i + 1:]
                out[b] = out.get(b, Fraction(0)) + c * a[i]
        return ExactPolynomial.from_dict(self.vars, out)

    def increment(self) -> ExactPolynomial:
        """W(x, h) = V(x + h) − V(x) over ``vars + h-vars`` (exact binomial expansion; the
        pure-x terms cancel)."""
        n = len(self.vars)
        out: dict[Monomial, Fraction] = {}
        for a, c in self.terms:
            for split in np.ndindex(*(k + 1 for k in a)):
                if not any(split):
                    continue
                coef = c
                for k, j in zip(a, split, strict=True):
                    coef *= math.comb(k, j)
                key = tuple(k - j for k, j in zip(a, split, strict=True)) + tuple(split)
                out[key] = out.get(key, Fraction(0)) + coef
        return ExactPolynomial.from_dict(self.vars + tuple(f"h{i}" for i in range(n)), out)

    def lie(self) -> ExactPolynomial:
        """W(x, h) = Σᵢ ∂ᵢV(x)·hᵢ (the derivative along a vector field h)."""
        n = len(self.vars)
        out: dict[Monomial, Fraction] = {}
        for i in range(n):
            for a, c in self.derivative(i).terms:
                key = a + tuple(int(j == i) for j in range(n))
                out[key] = out.get(key, Fraction(0)) + c
        return ExactPolynomial.from_dict(self.vars + tuple(f"h{i}" for i in range(n)), out)

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """Float values at points ``x`` (N, len(vars)) (not rigorous: for fitting and plots)."""
        x = np.atleast_2d(np.asarray(x, np.float64))
        out = np.zeros(len(x))
        for a, c in self.terms:
            out += float(c) * np.prod(x ** np.asarray(a), axis=1)
        return out

    def enclose(self, xs: Sequence[Enclosure]) -> Enclosure:
        """The enclosure of the polynomial with the variables' enclosures ``xs``."""
        powers: dict[tuple[int, int], Enclosure] = {}
        total = None
        for a, c in self.terms:
            term = xs[0].constant_like(round_down(c), round_up(c))
            for i, k in enumerate(a):
                if k:
                    if (i, k) not in powers:
                        powers[(i, k)] = xs[i].power(k)
                    term = term * powers[(i, k)]
            total = term if total is None else total + term
        return total if total is not None else xs[0].constant_like(0.0, 0.0)

    def to_json(self) -> dict[str, Any]:
        return {"vars": list(self.vars),
                "terms": [[list(a), f"{c.numerator}/{c.denominator}"] for a, c in self.terms]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ExactPolynomial:
        return cls.from_dict(d["vars"], {tuple(a): Fraction(c) for a, c in d["terms"]})


# ---------------------------------------------------------------- plant expressions


def compile_expression(expr: Any, names: Sequence[str],
                       intervals: Mapping[str, tuple[float, float]]) -> tuple:
    """A picklable tape of ``expr``: nested tuples ("var", i), ("const", lo, hi),
    ("add", ...), ("mul", ...), ("pow", e, k), ("reciprocal" | "sin" | "cos" | "exp", e)
    (q⁻ᵏ is (1/q)ᵏ; a cell where q's enclosure reaches 0 gets no bound, and
    :func:`vanishing_denominator` refuses a q that vanishes on the region). ``names``: the
    symbols that are enclosure inputs (states then inputs); ``intervals``: the others
    (parameters) as intervals. Raises :class:`NotPolynomialError` naming an unsupported
    term."""
    import sympy as sp

    index = {n: i for i, n in enumerate(names)}

    def walk(e: Any) -> tuple:
        if isinstance(e, sp.Symbol):
            if e.name in index:
                return ("var", index[e.name])
            if e.name in intervals:
                lo, hi = intervals[e.name]
                return ("const", float(lo), float(hi))
            raise NotPolynomialError(f"the symbol {e.name!r} is neither a state, an input nor "
                                     "a parameter")
        if e.is_Rational:
            q = Fraction(int(e.p), int(e.q))
            return ("const", round_down(q), round_up(q))
        if e.is_Number:
            v = float(e)
            return ("const", float(np.nextafter(v, -np.inf)), float(np.nextafter(v, np.inf)))
        if isinstance(e, sp.Add):
            return ("add",) + tuple(walk(a) for a in e.args)
        if isinstance(e, sp.Mul):
            return ("mul",) + tuple(walk(a) for a in e.args)
        if isinstance(e, sp.Pow) and e.exp.is_Integer and int(e.exp) >= 1:
            return ("pow", walk(e.base), int(e.exp))
        if isinstance(e, sp.Pow) and e.exp.is_Integer and int(e.exp) <= -1:
            return ("pow", ("reciprocal", walk(e.base)), -int(e.exp))
        if isinstance(e, (sp.sin, sp.cos, sp.exp)):
            return (type(e).__name__, walk(e.args[0]))
        raise NotPolynomialError(
            f"the plant term {e} is not supported by per-cell enclosures (use +, ×, "
            "integer powers, sin, cos, exp)")

    return walk(sp.sympify(expr))


def vanishing_denominator(dynamics: Sequence[Any], states: Sequence[str],
                          box: Mapping[str, tuple[float, float]], others: Mapping[str, Any],
                          points: int = 20_000) -> str | None:
    """Where a denominator q of the plant (a base with a negative power) vanishes or changes
    sign on a grid of the box (other symbols at their interval's ends), or None."""
    import itertools

    import sympy as sp

    qs = {p.base for e in dynamics for p in sp.sympify(e).atoms(sp.Pow)
          if p.exp.is_Integer and int(p.exp) < 0}
    k = max(3, int(points ** (1 / max(1, len(states)))))
    axes = [np.linspace(box[s][0], box[s][1], k) for s in states]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(states))
    for q in sorted(qs, key=str):
        names = sorted(str(v) for v in q.free_symbols if str(v) not in states)
        f = sp.lambdify([sp.Symbol(s) for s in states] + [sp.Symbol(v) for v in names], q,
                        "numpy")
        ends = [tuple(float(x) for x in others.get(v, (0.0, 0.0))) for v in names]
        for corner in itertools.product(*ends) if ends else [()]:
            vals = np.broadcast_to(np.asarray(f(*grid.T, *corner), float), (len(grid),))
            bad = (vals == 0) | ~np.isfinite(vals) | (np.sign(vals) != np.sign(vals[0]))
            if bad.any():
                z = dict(zip(states, grid[int(np.flatnonzero(bad)[0])].round(6).tolist(),
                             strict=True))
                return f"the plant's denominator {q} vanishes on the region near {z}"
    return None


def run_tape(tape: tuple, xs: Sequence[Enclosure]) -> Enclosure:
    """The enclosure of a :func:`compile_expression` tape given its inputs' enclosures."""
    op = tape[0]
    if op == "var":
        return xs[tape[1]]
    if op == "const":
        return xs[0].constant_like(tape[1], tape[2])
    if op == "add" or op == "mul":
        parts = [run_tape(t, xs) for t in tape[1:]]
        out = parts[0]
        for p in parts[1:]:
            out = out + p if op == "add" else out * p
        return out
    if op == "pow":
        return run_tape(tape[1], xs).power(tape[2])
    return getattr(run_tape(tape[1], xs), op)()
