"""Building the polynomials of an encoding from a module's coefficient arrays, exactly
(:class:`~certify.encode.exact.ExactPoly`: float64 weights are dyadic rationals, so sums
and products of them are computed without rounding)."""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from certify.encode.exact import ExactPoly
from certify.poly.polynomial import Polynomial

__all__ = ["affine_map", "compose", "univariate"]

Signal = Polynomial | ExactPoly


def _exact_array(a: np.ndarray) -> list:
    return [[Fraction(float(x)) for x in row] for row in np.atleast_2d(a).tolist()]


def affine_map(weight: np.ndarray, bias: np.ndarray | None,
               inputs: Sequence[Signal]) -> list[ExactPoly]:
    """``W @ inputs + b`` (eq. (nnconstab), v = W x + b), composed exactly: a chain of
    affine maps stays one exact affine expression, whose coefficients need not be float64
    numbers (the consumer decides, see :class:`~certify.encode.context.EncodingContext`)."""
    weight = np.asarray(weight, dtype=np.float64)
    bias = np.zeros(weight.shape[0]) if bias is None else np.asarray(bias, dtype=np.float64)
    ins = [ExactPoly.of(s) for s in inputs]
    names = [s.variable_name() for s in ins]
    w, b = _exact_array(weight), [Fraction(float(x)) for x in bias.tolist()]
    if all(names) and len(set(names)) == len(names):  # distinct variables: no arithmetic
        return [ExactPoly({((n, 1),): c for n, c in zip(names, row, strict=True)} | {(): bi})
                for row, bi in zip(w, b, strict=True)]
    out = []
    for row, bi in zip(w, b, strict=True):
        terms: dict = {(): bi}
        for c, s in zip(row, ins, strict=True):
            if c:
                for k, v in s.terms.items():
                    terms[k] = terms.get(k, Fraction(0)) + c * v
        out.append(ExactPoly(terms))
    return out


def compose(exponents: np.ndarray, coeffs: np.ndarray,
            inputs: Sequence[Signal]) -> ExactPoly:
    """``Σ_β c_β s^β`` for the input polynomials ``s`` (monomials ``exponents`` over
    ``len(inputs)`` arguments, in the shared order), exactly."""
    ins = [ExactPoly.of(s) for s in inputs]
    exps = np.asarray(exponents, dtype=np.int64).reshape(-1, len(ins))
    powers: dict[tuple[int, int], ExactPoly] = {}

    def power(j: int, e: int) -> ExactPoly:
        if (j, e) not in powers:
            powers[(j, e)] = ins[j] if e == 1 else power(j, e - 1) * ins[j]
        return powers[(j, e)]

    total: dict = {}
    for row, c in zip(exps.tolist(), np.asarray(coeffs, np.float64).reshape(-1).tolist(),
                      strict=True):
        if not c:
            continue
        term = ExactPoly({(): Fraction(c)})
        for j, e in enumerate(row):
            if e:
                term = term * power(j, e)
        for k, v in term.terms.items():
            total[k] = total.get(k, Fraction(0)) + v
    return ExactPoly(total)


def univariate(coeffs: np.ndarray, v: Signal) -> ExactPoly:
    """``Σ_k c_k v^k`` for ascending coefficients ``c``, exactly."""
    exps = np.arange(len(coeffs), dtype=np.int64).reshape(-1, 1)
    return compose(exps, np.asarray(coeffs, dtype=np.float64), [v])
