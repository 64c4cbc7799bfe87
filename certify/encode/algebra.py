"""Building the polynomials of an encoding from a module's coefficient arrays."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from certify.encode.context import variable_name
from certify.poly import Polynomial

__all__ = ["affine_map", "compose", "univariate"]


def _merged_vars(polys: Sequence[Polynomial]) -> tuple[str, ...]:
    seen: dict[str, None] = {}
    for p in polys:
        for v, used in zip(p.vars, p.exponents.any(axis=0), strict=True):
            if used:
                seen.setdefault(v)
    return tuple(seen)


def affine_map(weight: np.ndarray, bias: np.ndarray | None,
               inputs: Sequence[Polynomial]) -> list[Polynomial]:
    """``W @ inputs + b`` as polynomials (eq. (nnconstab), v = W x + b). Affine inputs are
    composed as matrices, so a chain of linear maps stays one affine expression."""
    weight = np.asarray(weight, dtype=np.float64)
    bias = np.zeros(weight.shape[0]) if bias is None else np.asarray(bias, dtype=np.float64)
    if any(p.degree > 1 for p in inputs):
        return [sum((float(w) * p for w, p in zip(row, inputs, strict=True)),
                    Polynomial.constant(float(b))) for row, b in zip(weight, bias, strict=True)]
    names = _merged_vars(inputs)
    index = {v: k for k, v in enumerate(names)}
    lin = np.zeros((len(inputs), len(names)))
    const = np.zeros(len(inputs))
    for i, p in enumerate(inputs):
        for row, c in zip(p.exponents, p.coeffs, strict=True):
            nz = np.flatnonzero(row)
            if nz.size:
                lin[i, index[p.vars[nz[0]]]] += c
            else:
                const[i] += c
    out_lin, out_const = weight @ lin, weight @ const + bias
    exps = np.vstack([np.zeros((1, len(names)), np.int64), np.eye(len(names), dtype=np.int64)])
    return [Polynomial.from_terms(names, exps, np.concatenate([[c], row]))
            for row, c in zip(out_lin, out_const, strict=True)]


def compose(exponents: np.ndarray, coeffs: np.ndarray,
            inputs: Sequence[Polynomial]) -> Polynomial:
    """``Σ_β c_β s^β`` for the input polynomials ``s`` (monomials ``exponents`` over
    ``len(inputs)`` arguments, in the shared order)."""
    names = [variable_name(s) for s in inputs]
    if all(names) and len(set(names)) == len(names):
        return Polynomial.from_terms(names, exponents, coeffs)
    args = [f"arg{j}" for j in range(len(inputs))]
    return Polynomial.from_terms(args, exponents, coeffs).subs(dict(zip(args, inputs, strict=True)))


def univariate(coeffs: np.ndarray, v: Polynomial) -> Polynomial:
    """``Σ_k c_k v^k`` for ascending coefficients ``c``."""
    exps = np.arange(len(coeffs), dtype=np.int64).reshape(-1, 1)
    return compose(exps, np.asarray(coeffs, dtype=np.float64), [v])
