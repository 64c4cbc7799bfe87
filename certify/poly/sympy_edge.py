"""The sympy edge of :mod:`certify.poly.polynomial`: reading and printing polynomials. sympy is
imported here only, inside the functions (sympy is for the edges: input and printing).

This module never imports :mod:`certify.poly.polynomial` (which calls it): printing reads a
polynomial's arrays, and reading builds through the polynomial class it is handed."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from certify.errors import NotPolynomialError, UndeclaredVariableError

if TYPE_CHECKING:
    from certify.poly.polynomial import Polynomial


def to_sympy(p: Polynomial, symbols: Any = None) -> Any:
    """``p`` as a sympy expression in ``symbols`` (default: symbols named as ``p.vars``)."""
    import sympy

    if symbols is None:
        syms = [sympy.Symbol(v) for v in p.vars]
    elif isinstance(symbols, dict):
        syms = [symbols.get(v, sympy.Symbol(v)) for v in p.vars]
    else:
        syms = list(symbols)
    terms = []
    for row, c in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=False):
        coef = sympy.Integer(int(c)) if float(c).is_integer() else sympy.Float(c)
        terms.append(coef * sympy.Mul(*[s**e for s, e in zip(syms, row, strict=False) if e]))
    return sympy.Add(*terms)


def from_sympy(expr: Any, vars: tuple[str, ...] | None, Polynomial: type[Polynomial]) -> Polynomial:
    """``expr`` as a ``Polynomial`` (the class passed in) in ``vars``, or a clear error."""
    import sympy

    expr = sympy.sympify(expr)
    if vars is None:
        vars = tuple(str(s) for s in sorted(expr.free_symbols, key=sympy.default_sort_key))
    declared = set(vars)
    cache: dict[Any, Polynomial] = {}

    def walk(e: Any) -> Polynomial:
        if e in cache:
            return cache[e]
        if e.is_Symbol:
            if e.name not in declared:
                raise UndeclaredVariableError(
                    f"symbol {e.name!r} in {expr} is not among the declared variables {vars}")
            out = Polynomial.variable(e.name)
        elif e.is_number:
            val = complex(e.evalf())
            if val.imag != 0 or not np.isfinite(val.real):
                raise NotPolynomialError(f"sub-term {e} of {expr} is not a finite real number")
            out = Polynomial.constant(val.real)
        elif e.is_Add:
            out = Polynomial.zero()
            for a in e.args:
                out = out + walk(a)
        elif e.is_Mul:
            out = Polynomial.constant(1.0)
            for a in e.args:
                out = out * walk(a)
        elif e.is_Pow:
            base, ex = e.args
            if not (ex.is_Integer and int(ex) >= 0):
                raise NotPolynomialError(
                    f"sub-term {e} of {expr} is not polynomial (exponent {ex}); clear "
                    "denominators or introduce a new variable with an equality constraint")
            out = walk(base) ** int(ex)
        else:
            raise NotPolynomialError(
                f"sub-term {e} of {expr} is not polynomial; recast it (e.g. sin/cos as new "
                "variables with s² + c² = 1) or bound it by a polynomial enclosure")
        cache[e] = out
        return out

    return walk(expr).with_vars(vars)
