"""The ``"piece"`` mode of the operator table (:mod:`certify.bounds.rules.table`): each
module's step in the controller's affine piece at the equilibrium (docs/certify.md, "The
affine piece"). A rule maps the affine map z ↦ A z + a of the layers before it (exact
rationals; a = the pre-activations at z* = 0) to the map after it, appending the faces
w·z + b ≥ 0 that keep each of its units in the phase it has at z*, or returns why the
module has no affine piece there (a unit exactly at a kink)."""

from __future__ import annotations

from fractions import Fraction

from torch import nn

__all__ = ["Face", "Row", "affine", "clamp", "hardtanh", "identity", "leaky_relu", "linear",
           "relu"]

Row = tuple[Fraction, ...]
Face = tuple[Row, Fraction, str]
Step = tuple[list[Row], Row] | str


def _frac(values: list[float]) -> Row:
    return tuple(Fraction(float(v)) for v in values)


def affine(W: list[Row], b: Row, A: list[Row], a: Row) -> tuple[list[Row], Row]:
    """(W A, W a + b): the layer x ↦ W x + b after z ↦ A z + a."""
    cols = range(len(A[0]))
    WA = [tuple(sum((w[k] * A[k][j] for k in range(len(A)) if w[k]), Fraction(0))
                for j in cols) for w in W]
    Wa = tuple(sum((w[k] * a[k] for k in range(len(a)) if w[k]), Fraction(0)) + bi
               for w, bi in zip(W, b, strict=True))
    return WA, Wa


def clamp(A: list[Row], a: Row, lo: Fraction, hi: Fraction, where: str,
          faces: list[Face]) -> Step:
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


def linear(m: nn.Linear, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    W = [_frac(r) for r in m.weight.detach().tolist()]
    b = _frac(m.bias.detach().tolist()) if m.bias is not None else \
        tuple(Fraction(0) for _ in W)
    return affine(W, b, A, a)


def identity(m: nn.Module, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    return A, a


def _slope(slope: Fraction, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    """x ↦ x (x > 0), slope·x (x < 0), unit-wise, with the face of each unit's side."""
    for i, v in enumerate(a):
        if v == 0:
            return f"{where} unit {i} is at its kink at the equilibrium"
        side = 1 if v > 0 else -1
        faces.append((tuple(side * x for x in A[i]), side * v,
                      f"{where} unit {i} {'active' if v > 0 else 'inactive'}"))
    return ([w if v > 0 else tuple(slope * x for x in w) for w, v in zip(A, a, strict=True)],
            tuple(v if v > 0 else slope * v for v in a))


def relu(m: nn.ReLU, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    return _slope(Fraction(0), A, a, faces, where)


def leaky_relu(m: nn.LeakyReLU, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    return _slope(Fraction(float(m.negative_slope)), A, a, faces, where)


def hardtanh(m: nn.Hardtanh, A: list[Row], a: Row, faces: list[Face], where: str) -> Step:
    """nn.Hardtanh and nn.ReLU6 (min_val 0, max_val 6)."""
    return clamp(A, a, Fraction(float(m.min_val)), Fraction(float(m.max_val)), where, faces)
