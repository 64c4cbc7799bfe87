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
