"""What an encoder sees of the export in progress: its inputs, its interval bounds, and
ways to add named variables and constraints (one :class:`EncodingContext` per module).

Constraints built in :class:`~certify.encode.exact.ExactPoly` enter the set as follows
(docs/export.md, "Semantics and rigour"): an equality whose exact coefficients are
float64 numbers as it is; otherwise, while the module's inputs are substituted affine
expressions, the module is encoded again with its inputs bound to ``.pre`` variables
(exact: the coefficients are then the module's own); an equality that is still not
representable becomes the two inequalities ``−e ≤ h̃ ≤ e`` (``h̃`` rounded to nearest,
``e`` a rigorous bound of the rounding error on the variables' boxes), an inequality
``g ≥ 0`` becomes ``g̃ ≥ 0`` with ``g̃ ≥ g`` on the boxes (constant rounded up). Where a
coefficient or that bound is past the float64 range the module is encoded with bound
inputs, and failing that :class:`InvalidParameterError` names the constraint and the term.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from certify.bounds.model import Box, LayerBounds
from certify.encode.exact import ExactPoly
from certify.errors import DimensionError, InvalidParameterError
from certify.poly.polynomial import Polynomial

__all__ = ["EncodingContext", "NeedsBinding", "SetBuilder", "variable_name"]


class NeedsBinding(Exception):
    """A constraint with substituted inputs is not representable in float64: encode the
    module again with its inputs bound to variables."""


def variable_name(p: Polynomial | ExactPoly) -> str | None:
    """The name of ``p`` if it is a bare variable (one term, coefficient 1, degree 1)."""
    if isinstance(p, ExactPoly):
        return p.variable_name()
    if p.n_terms == 1 and p.degree == 1 and p.coeffs[0] == 1.0:
        return p.vars[int(np.flatnonzero(p.exponents[0])[0])]
    return None


@dataclass
class SetBuilder:
    """The variables, constraints, labels, boxes and layer groups collected so far;
    ``bounds`` holds every variable's interval (also those not added as boxes)."""

    variables: list[str] = field(default_factory=list)
    boxes: dict[str, tuple[float, float]] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    equalities: list[Polynomial] = field(default_factory=list)
    equality_labels: list[str] = field(default_factory=list)
    inequalities: list[Polynomial] = field(default_factory=list)
    inequality_labels: list[str] = field(default_factory=list)
    layers: dict[str, list[str]] = field(default_factory=dict)
    _taken: set[str] = field(default_factory=set)

    def variable(self, name: str, group: str, box: tuple[float, float] | None,
                 add_box: bool = True) -> Polynomial:
        if name in self._taken:
            raise DimensionError(f"the variable {name!r} is created twice")
        self._taken.add(name)
        self.variables.append(name)
        self.layers.setdefault(group, []).append(name)
        if box is not None:
            self.bounds[name] = (float(box[0]), float(box[1]))
            if add_box:
                self.boxes[name] = (float(box[0]), float(box[1]))
        return Polynomial.variable(name)

    def snapshot(self) -> dict[str, Any]:
        return {k: (type(v)(v) if not isinstance(v, dict) else
                    {a: list(b) if isinstance(b, list) else b for a, b in v.items()})
                for k, v in vars(self).items()}

    def restore(self, snap: dict[str, Any]) -> None:
        for k, v in snap.items():
            setattr(self, k, v)


class EncodingContext:
    """The context of one module at flattened position ``index`` (``name`` is e.g.
    ``"layer3"``): ``inputs`` are its input features as polynomials in earlier variables
    (bare variables, or exact affine expressions of substituted linear maps), ``bounds``
    its :class:`~certify.bounds.model.LayerBounds`."""

    def __init__(self, builder: SetBuilder, bounds: LayerBounds,
                 inputs: Sequence[Polynomial | ExactPoly], name: str, linear: str,
                 add_boxes: bool) -> None:
        self._builder = builder
        self._linear = linear
        self._add_boxes = add_boxes
        self._bound: list[ExactPoly] | None = None
        self.bounds = bounds
        self.inputs = list(inputs)
        self.name = name
        self.index = bounds.index
        self.position = bounds.position

    def variable(self, tail: str, box: tuple[float, float] | None = None) -> Polynomial:
        """A new variable ``f"{name}.{tail}"`` with the box ``box`` (added unless export was
        called with ``bounds=False``)."""
        return self._builder.variable(f"{self.name}.{tail}", self.name, box, self._add_boxes)

    def neuron_variables(self, suffix: str, box: Box, group: str = "") -> list[Polynomial]:
        """One variable ``{name}.{group}neuron{i}.{suffix}`` per entry of the box ``box``."""
        lo, hi = box
        return [self.variable(f"{group}neuron{i}.{suffix}", (lo[i], hi[i]))
                for i in range(len(lo))]

    def equality(self, h: Polynomial | ExactPoly, label: str) -> None:
        """Add ``h = 0``, labelled ``f"{name}.{label}"`` (see the module docstring for an
        :class:`ExactPoly` whose coefficients are not float64 numbers)."""
        if isinstance(h, ExactPoly):
            if not h.is_float():
                self._not_representable(h, label)
                return
            h = h.polynomial()
        self._builder.equalities.append(h)
        self._builder.equality_labels.append(f"{self.name}.{label}")

    def inequality(self, g: Polynomial | ExactPoly, label: str) -> None:
        """Add ``g ≥ 0``, labelled ``f"{name}.{label}"`` (an :class:`ExactPoly` whose
        coefficients are not float64 numbers is rounded so that the set only grows)."""
        if isinstance(g, ExactPoly):
            if g.is_float():
                g = g.polynomial()
            else:
                try:
                    up = g.upper_polynomial(self._builder.bounds)
                except OverflowError as err:
                    if self._substituted():  # the module's own coefficients may fit
                        raise NeedsBinding(label) from None
                    raise InvalidParameterError(
                        f"{self.name}.{label}: {err}, so the exact constraint has no float64 "
                        "encoding; rescale the network or shrink the input set") from None
                if up is None:
                    raise self._unbounded(label)
                g = up
        self._builder.inequalities.append(g)
        self._builder.inequality_labels.append(f"{self.name}.{label}")

    def _substituted(self) -> bool:
        """Whether some input is a substituted affine expression (not a bare variable)."""
        return self._linear == "substitute" and any(variable_name(s) is None
                                                    for s in self.inputs)

    def _not_representable(self, h: ExactPoly, label: str) -> None:
        if self._substituted():
            raise NeedsBinding(label)
        self.inequality(h, f"{label} (≥ 0, float64 rounding of an equality)")
        self.inequality(-h, f"{label} (≤ 0, float64 rounding of an equality)")

    def _unbounded(self, label: str) -> InvalidParameterError:
        return InvalidParameterError(
            f"{self.name}.{label}: the exact constraint has coefficients that are not float64 "
            "numbers and a variable without a finite interval bound, so its rounding cannot be "
            "bounded; shrink the input set")

    def pre(self) -> list[ExactPoly]:
        """The inputs as the module's pre-activations: with ``linear="equality"`` every input
        that is not a bare variable becomes ``{name}.neuron{i}.pre`` with the equality
        ``pre − input = 0`` and its interval box; with ``"substitute"`` the inputs as they
        are (exact affine expressions)."""
        if self._linear == "substitute":
            return [ExactPoly.of(s) for s in self.inputs]
        return self.bound_inputs()

    def bound_inputs(self) -> list[ExactPoly]:
        """The inputs, each that is not a distinct bare variable bound to
        ``{name}.neuron{i}.pre`` (whatever ``linear`` is)."""
        if self._bound is None:
            lo, hi = self.bounds.pre
            out, seen = [], set()
            for i, s in enumerate(self.inputs):
                n = variable_name(s)
                if n is None or n in seen:
                    s = self._bind(s, i, (lo[i], hi[i]))
                    n = variable_name(s)
                seen.add(n)
                out.append(ExactPoly.variable(n))
            self._bound = out
        return self._bound

    def _bind(self, s: Polynomial | ExactPoly, i: int, box: tuple[float, float]) -> Polynomial:
        v = self.variable(f"neuron{i}.pre", box)
        self.equality(v - ExactPoly.of(s), f"neuron{i}: pre-activation")
        return v
