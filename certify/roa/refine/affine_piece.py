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
from certify.bounds.rules.piece import Face, Row, clamp
from certify.bounds.rules.table import describe, rule_for
from certify.errors import InvalidParameterError, UnsupportedModuleError

__all__ = ["AffinePiece", "affine_piece", "piece_or_reason"]


@dataclass(frozen=True)
class AffinePiece:
    """u = K z + c on {z : w·z + b ≥ 0 for every face (w, b, label)} (exact rationals)."""

    K: tuple[Row, ...]
    c: Row
    faces: tuple[Face, ...]


def affine_piece(model: nn.Module, plant: Any) -> AffinePiece | str:
    """The controller's affine piece at z* = 0 (module docstring), or why there is none (a
    unit at its kink at z*, an output count that is not the plant's). A module without a
    rule in the operator table's ``"piece"`` mode (by exact type: a subclass is never taken
    for its parent) or refused by its check raises, as on every path."""
    n = len(plant.states)
    A: list[Row] = [tuple(Fraction(int(i == j)) for j in range(n)) for i in range(n)]
    a: Row = tuple(Fraction(0) for _ in range(n))
    faces: list[Face] = []
    for pos, m in flatten(model):
        got = rule_for(pos, m, "piece")(m, A, a, faces, describe(pos, m))
        if isinstance(got, str):
            return got
        A, a = got
    if len(A) != len(plant.inputs):
        return f"the controller has {len(A)} outputs for the plant's {len(plant.inputs)} inputs"
    for j, (lo, hi) in enumerate(plant.input_saturation or ()):
        got = clamp(A[j:j + 1], a[j:j + 1], Fraction(lo), Fraction(hi),
                    f"input {plant.inputs[j]!r} (saturation)", faces)
        if isinstance(got, str):
            return got
        A[j], a = got[0][0], a[:j] + got[1] + a[j + 1:]
    return AffinePiece(tuple(A), a, tuple(faces))


def piece_or_reason(model: nn.Module, plant: Any) -> AffinePiece | str:
    """:func:`affine_piece`, with a module the table refuses as the reason."""
    try:
        return affine_piece(model, plant)
    except (UnsupportedModuleError, InvalidParameterError) as err:
        return str(err)
