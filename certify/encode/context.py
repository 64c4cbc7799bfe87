"""What an encoder sees of the export in progress: its inputs, its interval bounds, and
ways to add named variables and constraints (one :class:`EncodingContext` per module)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from certify.bounds import Box, LayerBounds
from certify.errors import DimensionError
from certify.poly import Polynomial

__all__ = ["EncodingContext", "SetBuilder", "variable_name"]


def variable_name(p: Polynomial) -> str | None:
    """The name of ``p`` if it is a bare variable (one term, coefficient 1, degree 1)."""
    if p.n_terms == 1 and p.degree == 1 and p.coeffs[0] == 1.0:
        return p.vars[int(np.flatnonzero(p.exponents[0])[0])]
    return None


@dataclass
class SetBuilder:
    """The variables, constraints, labels, boxes and layer groups collected so far."""

    variables: list[str] = field(default_factory=list)
    boxes: dict[str, tuple[float, float]] = field(default_factory=dict)
    equalities: list[Polynomial] = field(default_factory=list)
    equality_labels: list[str] = field(default_factory=list)
    inequalities: list[Polynomial] = field(default_factory=list)
    inequality_labels: list[str] = field(default_factory=list)
    layers: dict[str, list[str]] = field(default_factory=dict)
    _taken: set[str] = field(default_factory=set)

    def variable(self, name: str, group: str, box: tuple[float, float] | None) -> Polynomial:
        if name in self._taken:
            raise DimensionError(f"the variable {name!r} is created twice")
        self._taken.add(name)
        self.variables.append(name)
        self.layers.setdefault(group, []).append(name)
        if box is not None:
            self.boxes[name] = (float(box[0]), float(box[1]))
        return Polynomial.variable(name)


class EncodingContext:
    """The context of one module at flattened position ``index`` (``name`` is e.g.
    ``"layer3"``): ``inputs`` are its input features as polynomials in earlier variables
    (bare variables, or affine expressions of substituted linear maps), ``bounds`` its
    :class:`~certify.bounds.LayerBounds`."""

    def __init__(self, builder: SetBuilder, bounds: LayerBounds, inputs: Sequence[Polynomial],
                 name: str, linear: str, add_boxes: bool) -> None:
        self._builder = builder
        self._linear = linear
        self._add_boxes = add_boxes
        self._pre: list[Polynomial] | None = None
        self.bounds = bounds
        self.inputs = list(inputs)
        self.name = name
        self.index = bounds.index
        self.position = bounds.position

    def variable(self, tail: str, box: tuple[float, float] | None = None) -> Polynomial:
        """A new variable ``f"{name}.{tail}"`` with the box ``box`` (added unless export was
        called with ``bounds=False``)."""
        return self._builder.variable(
            f"{self.name}.{tail}", self.name, box if self._add_boxes else None)

    def neuron_variables(self, suffix: str, box: Box, group: str = "") -> list[Polynomial]:
        """One variable ``{name}.{group}neuron{i}.{suffix}`` per entry of the box ``box``."""
        lo, hi = box
        return [self.variable(f"{group}neuron{i}.{suffix}", (lo[i], hi[i]))
                for i in range(len(lo))]

    def equality(self, h: Polynomial, label: str) -> None:
        """Add ``h = 0``, labelled ``f"{name}.{label}"``."""
        self._builder.equalities.append(h)
        self._builder.equality_labels.append(f"{self.name}.{label}")

    def inequality(self, g: Polynomial, label: str) -> None:
        """Add ``g ≥ 0``, labelled ``f"{name}.{label}"``."""
        self._builder.inequalities.append(g)
        self._builder.inequality_labels.append(f"{self.name}.{label}")

    def pre(self) -> list[Polynomial]:
        """The inputs as the module's pre-activations: with ``linear="equality"`` every input
        that is not a bare variable becomes ``{name}.neuron{i}.pre`` with the equality
        ``pre − input = 0`` and its interval box; with ``"substitute"`` the inputs as they
        are."""
        if self._pre is None:
            if self._linear == "substitute":
                self._pre = list(self.inputs)
            else:
                lo, hi = self.bounds.pre
                self._pre = [s if variable_name(s) else self._bind(s, i, (lo[i], hi[i]))
                             for i, s in enumerate(self.inputs)]
        return self._pre

    def _bind(self, s: Polynomial, i: int, box: tuple[float, float]) -> Polynomial:
        v = self.variable(f"neuron{i}.pre", box)
        self.equality(v - s, f"neuron{i}: pre-activation")
        return v
