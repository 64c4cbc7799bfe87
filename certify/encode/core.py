"""``export(model, input_set)``: a network as a semi-algebraic set (paper, eq. (Sset)) whose
points are the network's input–hidden–output tuples (eq. (nnconstab)), with interval
bounds on every neuron."""

from __future__ import annotations

from typing import Any

import numpy as np
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.bounds.linear import linear_bounds
from certify.bounds.model import describe, flatten, in_features, input_box
from certify.encode.context import EncodingContext, NeedsBinding, SetBuilder, variable_name
from certify.encode.exact import ExactPoly
from certify.encode.registry import encoder_for
from certify.encode.trace import as_chain
from certify.errors import DimensionError, InvalidParameterError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["export"]

_LINEAR_MODES = ("substitute", "equality")
_BOUNDS_MODES = ("interval", "linear")


def _as_set(input_set: Any) -> SemialgebraicSet:
    if isinstance(input_set, SemialgebraicSet):
        return input_set
    return SemialgebraicSet.box(input_set)


def export(
    model: nn.Module,
    input_set: SemialgebraicSet | Any,
    *,
    linear: str = "substitute",
    bounds: bool | str = True,
    name_prefix: str = "layer",
) -> SemialgebraicSet:
    """The semi-algebraic set of ``model``'s forward passes over ``input_set``.

    ``model`` is an ``nn.Sequential`` (nested ones are flattened) of modules with a
    registered encoding (see :func:`certify.register_encoding`). ``input_set`` is a
    :class:`SemialgebraicSet` over the inputs (its ``input_vars``, else its variables, in
    order; each needs a finite box, which starts the interval bound propagation; its
    constraints are kept) or a box shortcut: a sequence of ``(lo, hi)`` pairs (inputs
    ``x0, x1, …``) or a mapping name → ``(lo, hi)``.

    Variables are named after their place: ``{name_prefix}{k}.neuron{i}.post`` is the
    output of neuron ``i`` of the ``k``-th flattened module, ``….pre`` its pre-activation
    (with ``linear="equality"``), ``….aux…`` auxiliaries, ``….hidden{m}.…`` the inner layers
    of a refined rational controller. With ``linear="substitute"`` a linear map is carried
    into the next encoding as an affine expression; with ``"equality"`` each non-affine
    module binds its affine inputs to ``.pre`` variables by equalities. Affine modules
    (``nn.Linear``, eval ``nn.BatchNorm1d``, ``nn.Identity``) compose, so a BatchNorm is
    folded into the adjacent linear map. Outputs that are not already variables get
    ``….post`` variables of the last module; ``output_vars`` lists them. With
    ``bounds=True`` or ``"interval"`` every new variable gets its interval box from interval
    bound propagation (:func:`certify.bounds.interval.interval_bounds`), with ``"linear"`` from the
    tighter CROWN-style linear bounds (:func:`certify.bounds.linear.linear_bounds`); with
    ``False`` no boxes are added (interval bounds still feed the relaxations).

    The set is exact (its fibre over an input is the forward pass) for every built-in
    encoding except ``nn.Tanh`` and ``nn.Sigmoid``, whose graphs are over-approximated
    (:mod:`certify.encode.relaxations`). Raises :class:`UnsupportedModuleError`,
    :class:`InvalidParameterError` (NaN/inf parameters), :class:`DimensionError` (input
    count), :class:`EmptySetError` (unbounded input box), each naming the offending piece.
    """
    if linear not in _LINEAR_MODES:
        raise ValueError(f"linear must be one of {_LINEAR_MODES}, got {linear!r}")
    if isinstance(bounds, str) and bounds not in _BOUNDS_MODES:
        raise ValueError(f"bounds must be True, False or one of {_BOUNDS_MODES}, got {bounds!r}")
    add_boxes = isinstance(bounds, str) or bool(bounds)
    model = as_chain(model)
    base = _as_set(input_set)
    _check_set(base)
    names, lo, hi = input_box(base)
    modules = flatten(model)
    need = in_features(modules[0][1]) if modules else None
    if need is not None and need != len(names):
        raise DimensionError(
            f"the input set has {len(names)} input variables ({', '.join(names)}) but "
            f"{describe(*modules[0])} expects {need} input features")
    for position, module in modules:
        encoder_for(position, module)  # unsupported modules fail before any work
    records = (linear_bounds if bounds == "linear" else interval_bounds)(model, base)

    builder = SetBuilder()
    builder.bounds.update(zip(names, zip(lo.tolist(), hi.tolist(), strict=True), strict=True))
    signals: list = [Polynomial.variable(n) for n in names]
    for rec, (position, module) in zip(records, modules, strict=True):
        signals = _encode(builder, rec, position, module, signals,
                          f"{name_prefix}{rec.index}", linear, add_boxes)
        if len(signals) != rec.post[0].size:
            raise DimensionError(
                f"the encoding of {describe(position, module)} returned {len(signals)} outputs, "
                f"its interval bounds have {rec.post[0].size}")

    outputs = _bind_outputs(builder, signals, records, names, name_prefix, add_boxes)
    network = SemialgebraicSet(
        names + tuple(builder.variables), builder.equalities, builder.inequalities,
        builder.boxes, input_vars=names, output_vars=outputs,
        layers={"input": names, **builder.layers},
        equality_labels=builder.equality_labels, inequality_labels=builder.inequality_labels)
    return base.intersect(network)


def _check_set(base: SemialgebraicSet) -> None:
    """Every constraint of the input set has finite coefficients."""
    for kind, polys, labels in (("equality", base.equalities, base.equality_labels),
                                ("inequality", base.inequalities, base.inequality_labels)):
        for j, (p, label) in enumerate(zip(polys, labels, strict=True)):
            if not np.isfinite(p.coeffs).all():
                raise InvalidParameterError(
                    f"{kind} {j}{f' ({label})' if label else ''} of the input set has NaN or "
                    "infinite coefficients")


def _encode(builder: SetBuilder, rec: Any, position: str, module: nn.Module, signals: list,
            name: str, linear: str, add_boxes: bool) -> list:
    """One module's encoding; with ``linear="substitute"``, a module whose constraints are
    not float64-representable with substituted inputs is encoded again with its inputs
    bound to ``.pre`` variables (:class:`~certify.encode.context.NeedsBinding`)."""
    encoder = encoder_for(position, module)
    snap = builder.snapshot()
    try:
        out = list(encoder(module, EncodingContext(builder, rec, signals, name, linear,
                                                   add_boxes)))
        if linear == "equality" or all(
                not isinstance(s, ExactPoly) or s.is_float() for s in out):
            return out
    except NeedsBinding:
        pass
    builder.restore(snap)
    return list(encoder(module, EncodingContext(builder, rec, signals, name, "equality",
                                                add_boxes)))


def _bind_outputs(builder: SetBuilder, signals: list[Polynomial], records: list,
                  inputs: tuple[str, ...], prefix: str, bounds: bool) -> list[str]:
    """Names of the network's outputs; signals that are not fresh, distinct variables are
    bound to ``{prefix}{last}.neuron{i}.post`` by an equality."""
    if not records:
        return [variable_name(s) for s in signals]
    last = records[-1]
    ctx = EncodingContext(builder, last, signals, f"{prefix}{last.index}", "equality", bounds)
    out: list[str] = []
    lo, hi = last.post
    for i, s in enumerate(signals):
        name = variable_name(s)
        if name is None or name in inputs or name in out:
            v = ctx.variable(f"neuron{i}.post", (lo[i], hi[i]))
            ctx.equality(v - ExactPoly.of(s), f"neuron{i}: output")
            name = variable_name(v)
        out.append(name)
    return out
