"""Exact evaluation of a network at a rational point (the ``"exact"`` rules of
:mod:`certify.bounds.rules`): every float64 weight read as the exact rational it is, every
operation done in :class:`~fractions.Fraction`, so that π(z*) = u* is decided exactly
(docs/soundness.md, "The equilibrium"). A module whose value at the point is irrational
(tanh away from 0) raises :class:`NotExact`, which the equilibrium check reports."""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
from torch import nn

from certify.bounds.model import check_finite, flatten
from certify.bounds.rules.table import rule_for
from certify.errors import InvalidParameterError

__all__ = ["NotExact", "pi_at"]

Values = list[Fraction]


class NotExact(InvalidParameterError):
    """A module's value at the point is not a rational number computable exactly."""


def pi_at(model: nn.Module, z: Sequence[Fraction | float | int], root: str = "model"
          ) -> Values:
    """The network's output at the rational point ``z``, exactly (module docstring). Raises
    :class:`~certify.errors.UnsupportedModuleError` for a module without an exact rule,
    :class:`NotExact` naming the module whose value is irrational there."""
    v = [Fraction(c) for c in z]
    for position, m in flatten(model, root):
        fn = rule_for(position, m, "exact")
        check_finite(position, m)
        try:
            v = fn(m, v)
        except NotExact as err:
            raise NotExact(f"{position}: {err}") from None
    return v


def _fractions(a: np.ndarray) -> list:
    return [Fraction(float(c)) for c in np.asarray(a, np.float64).ravel()]


def linear(m: nn.Linear, v: Values) -> Values:
    w = m.weight.detach().double().cpu().numpy()
    b = None if m.bias is None else _fractions(m.bias.detach().double().cpu().numpy())
    out = []
    for i in range(w.shape[0]):
        acc = sum((Fraction(float(c)) * x for c, x in zip(w[i], v, strict=True)), Fraction(0))
        out.append(acc + (b[i] if b is not None else 0))
    return out


def batchnorm(m: nn.BatchNorm1d, v: Values) -> Values:
    """x ↦ s ⊙ x + t with the float64 s, t every other rule uses (``batchnorm_affine``)."""
    from certify.bounds.interval import batchnorm_affine

    s, t = batchnorm_affine(m)
    return [Fraction(float(a)) * x + Fraction(float(b)) for a, b, x in zip(s, t, v, strict=True)]


def identity(m: nn.Module, v: Values) -> Values:
    return list(v)


def relu(m: nn.Module, v: Values) -> Values:
    return [max(x, Fraction(0)) for x in v]


def leaky_relu(m: nn.LeakyReLU, v: Values) -> Values:
    a = Fraction(float(m.negative_slope))
    return [x if x >= 0 else a * x for x in v]


def hardtanh(m: nn.Hardtanh, v: Values) -> Values:
    a, b = Fraction(float(m.min_val)), Fraction(float(m.max_val))
    return [min(max(x, a), b) for x in v]


def tanh(m: nn.Module, v: Values) -> Values:
    if any(x != 0 for x in v):
        raise NotExact(f"tanh({float(next(x for x in v if x != 0)):.6g}) is irrational")
    return [Fraction(0)] * len(v)


def sigmoid(m: nn.Module, v: Values) -> Values:
    if any(x != 0 for x in v):
        raise NotExact(f"σ({float(next(x for x in v if x != 0)):.6g}) is irrational")
    return [Fraction(1, 2)] * len(v)


def rtanh(m: nn.Module, v: Values) -> Values:
    return [4 * x / (x * x + 4) for x in v]


def rsig(m: nn.Module, v: Values) -> Values:
    return [(x + 4) ** 2 / (2 * (x * x + 16)) for x in v]


def _sqrt(q: Fraction) -> Fraction:
    n, d = math.isqrt(q.numerator), math.isqrt(q.denominator)
    if n * n != q.numerator or d * d != q.denominator:
        raise NotExact(f"√{float(q):.6g} is irrational")
    return Fraction(n, d)


def irelu(m: nn.Module, v: Values) -> Values:
    """√(v² + 1) + v − 1, exact where v² + 1 is a rational square (v = 0 among them)."""
    return [_sqrt(x * x + 1) + x - 1 for x in v]


def _array(t) -> np.ndarray:
    return t.detach().double().cpu().numpy()


def _poly(c: np.ndarray, exps: Sequence[Sequence[int]], v: Values) -> Fraction:
    """Σ_α c_α v^α exactly (a row of float64 coefficients over ``exps``)."""
    out = Fraction(0)
    for a, e in zip(c.tolist(), exps, strict=True):
        if a:
            term = Fraction(a)
            for x, k in zip(v, e, strict=True):
                if k:
                    term *= x**k
            out += term
    return out


def _rows(c: np.ndarray, n: int) -> np.ndarray:
    return np.broadcast_to(c, (n, c.shape[-1])) if c.ndim == 1 else c


def _denominator(q: Fraction, lower: float | None, what: str) -> Fraction:
    """q raised to its known lower bound ε (what the kernels evaluate), or q ≠ 0 checked."""
    if lower is not None:
        return max(q, Fraction(float(lower)))
    if q == 0:
        raise InvalidParameterError(f"the denominator {what} vanishes at the point")
    return q


def pade(m: nn.Module, v: Values) -> Values:
    """P(x)/(1 + |Q(x)|) per feature, from the coefficients the other rules bound."""
    p = _rows(_array(m.numerator_coefficients()), len(v))
    q = _rows(_array(m.denominator_coefficients()), len(v))
    return [_poly(p[i], [(k,) for k in range(p.shape[1])], [x])
            / (1 + abs(_poly(q[i], [(k,) for k in range(q.shape[1])], [x])))
            for i, x in enumerate(v)]


def rational_activation(m: nn.Module, v: Values) -> Values:
    """P(x)/max(Q(x), ε) per feature (the kernel's clamp)."""
    p = _rows(_array(m.numerator_coefficients()), len(v))
    q = _rows(_array(m.denominator_coefficients()), len(v))
    eps = m.denominator_lower_bound
    return [_poly(p[i], [(k,) for k in range(p.shape[1])], [x])
            / _denominator(_poly(q[i], [(k,) for k in range(q.shape[1])], [x]), eps, "Q")
            for i, x in enumerate(v)]


def rational_layer(m: nn.Module, v: Values) -> Values:
    """p_i(x)/q_i(x) of eq. (newrationalnn), q_i raised to ε where the layer has one."""
    from torch_ratnn.monomials import monomial_exponents

    p, q = _array(m.numerator_coefficients()), _array(m.denominator_coefficients())
    pe = monomial_exponents(len(v), m.num_degree)
    qe = monomial_exponents(len(v), m.den_degree)
    return [_poly(p[i], pe, v) / _denominator(_poly(q[i], qe, v), m.denominator_lower_bound,
                                               f"q_{i}") for i in range(p.shape[0])]


def refined_controller(m: nn.Module, z: Values) -> Values:
    """Eq. (modifitedrationalNNcont) layer by layer: x^{k+1}_i = Σ_j p_ij(y^k) y_j / q_i(z),
    y^{k+1} = x^{k+1} + 1, u = x^{ℓ+1} · Σ z_m²."""
    from torch_ratnn.monomials import monomial_exponents

    blocks = m.coefficients()
    qe = monomial_exponents(len(z), m.den_degree)
    y = list(z)
    for k, block in enumerate(blocks):
        w, q = _array(block["numerator"]), _array(block["denominator"])
        pe = monomial_exponents(len(y), m.num_degree)
        x = [sum((_poly(w[i, j], pe, y) * y[j] for j in range(len(y))), Fraction(0))
             / _denominator(_poly(q[i], qe, z), m.denominator_lower_bound, f"q_{i} of layer {k}")
             for i in range(w.shape[0])]
        y = [c + 1 for c in x]
    return [c * sum((s * s for s in z), Fraction(0)) for c in x]
