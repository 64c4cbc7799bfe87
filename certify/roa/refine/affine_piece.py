"""The controller's affine piece at the equilibrium (docs/certify.md, "The affine piece"):
a network of linear layers and piecewise-linear units (ReLU, LeakyReLU, Hardtanh), with
the plant's input saturation, is affine, u = K z + c, on the polytope of states where no
unit changes its phase from the one it has at the equilibrium z* = 0 — in exact rationals
of the float64 weights. Each unit contributes the face that keeps its pre-activation on
its side of the kink; a unit exactly at a kink at z* has no such neighbourhood, and the
piece is refused."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from torch import nn

from certify.bounds.model import flatten

__all__ = ["AffinePiece", "affine_piece"]

Row = tuple[Fraction, ...]


@dataclass(frozen=True)
class AffinePiece:
    """u = K z + c on {z : w·z + b ≥ 0 for every face (w, b, label)} (exact rationals)."""

    K: tuple[Row, ...]
    c: Row
    faces: tuple[tuple[Row, Fraction, str], ...]


def _affine(W: list[Row], b: Row, A: list[Row], a: Row) -> tuple[list[Row], Row]:
    """(W A, W a + b): the layer x ↦ W x + b after z ↦ A z + a."""
    cols = range(len(A[0]))
    WA = [tuple(sum((w[k] * A[k][j] for k in range(len(A)) if w[k]), Fraction(0))
                for j in cols) for w in W]
    Wa = tuple(sum((w[k] * a[k] for k in range(len(a)) if w[k]), Fraction(0)) + bi
               for w, bi in zip(W, b, strict=True))
    return WA, Wa


def _clamp(A: list[Row], a: Row, lo: Fraction, hi: Fraction, where: str,
           faces: list[tuple[Row, Fraction, str]]) -> tuple[list[Row], Row] | str:
    """A unit-wise clamp to [lo, hi] of z ↦ A z + a: the identity (faces a ≥ lo, a ≤ hi) where
    lo < a(0) < hi, the constant end where the unit is past it at z* (one face)."""
    rows, consts = list(A), list(a)
    zero = tuple(Fraction(0) for _ in A[0]) if A else ()
    for i, (w, v) in enumerate(zip(A, a, strict=True)):
        label = f"{where} unit {i}"
        if lo < v < hi:
            faces.append((w, v - lo, f"{label} above {float(lo):g}"))
            faces.append((tuple(-x for x in w), hi - v, f"{label} below {float(hi):g}"))
        elif v < lo or v > hi:
            end = lo if v < lo else hi
            sign = -1 if v < lo else 1
            faces.append((tuple(sign * x for x in w), sign * (v - end),
                          f"{label} past {float(end):g}"))
            rows[i], consts[i] = zero, end
        else:
            return f"{label} is at its kink {float(v):g} at the equilibrium"
    return rows, tuple(consts)


def _frac(values: Any) -> Row:
    return tuple(Fraction(float(v)) for v in values)


def affine_piece(model: nn.Module, plant: Any) -> AffinePiece | str:
    """The controller's affine piece at z* = 0 (module docstring), or why there is none: a
    module that is not linear or piecewise linear, or a unit at its kink at z*."""
    n = len(plant.states)
    A: list[Row] = [tuple(Fraction(int(i == j)) for j in range(n)) for i in range(n)]
    a: Row = tuple(Fraction(0) for _ in range(n))
    faces: list[tuple[Row, Fraction, str]] = []
    for pos, m in flatten(model):
        if isinstance(m, nn.Linear):
            W = [_frac(r) for r in m.weight.detach().tolist()]
            b = _frac(m.bias.detach().tolist()) if m.bias is not None else \
                tuple(Fraction(0) for _ in W)
            A, a = _affine(W, b, A, a)
        elif isinstance(m, (nn.ReLU, nn.LeakyReLU)):
            slope = Fraction(float(m.negative_slope)) if isinstance(m, nn.LeakyReLU) else \
                Fraction(0)
            for i, v in enumerate(a):
                if v == 0:
                    return f"{pos} ({type(m).__name__}) unit {i} is at its kink at the equilibrium"
                side = 1 if v > 0 else -1
                faces.append((tuple(side * x for x in A[i]), side * v,
                              f"{pos} ({type(m).__name__}) unit {i} "
                              f"{'active' if v > 0 else 'inactive'}"))
            A = [w if v > 0 else tuple(slope * x for x in w) for w, v in zip(A, a, strict=True)]
            a = tuple(v if v > 0 else slope * v for v in a)
        elif isinstance(m, nn.Hardtanh):
            got = _clamp(A, a, Fraction(float(m.min_val)), Fraction(float(m.max_val)),
                         f"{pos} (Hardtanh)", faces)
            if isinstance(got, str):
                return got
            A, a = got
        elif not isinstance(m, (nn.Identity, nn.Dropout)):
            return f"{pos} ({type(m).__name__}) is not linear or piecewise linear"
    if len(A) != len(plant.inputs):
        return f"the controller has {len(A)} outputs for the plant's {len(plant.inputs)} inputs"
    for j, (lo, hi) in enumerate(plant.input_saturation or ()):
        got = _clamp(A[j:j + 1], a[j:j + 1], Fraction(lo), Fraction(hi),
                     f"input {plant.inputs[j]!r} (saturation)", faces)
        if isinstance(got, str):
            return got
        A[j], a = got[0][0], a[:j] + got[1] + a[j + 1:]
    return AffinePiece(tuple(A), a, tuple(faces))
