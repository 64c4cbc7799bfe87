"""The model walking under every bound method: a network as its flattened modules
(:func:`flatten`) with their positions and descriptions, the parameters' checks, the
feature counts, the input box (:func:`input_box`), the per-module record
:class:`LayerBounds` and the registry of bounders (:func:`register_bounder`; the built-in
ones are in :mod:`certify.bounds.interval`, docs/export.md, "Interval bounds")."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from certify.bounds.rules.table import describe, register_rule, rule, unsupported
from certify.errors import (
    DimensionError,
    EmptySetError,
    InvalidParameterError,
)
from certify.poly.rounding import bracket
from torch_ratnn import RationalLayer, RefinedRationalController

if TYPE_CHECKING:
    from certify.sets.semialgebraic import SemialgebraicSet

__all__ = [
    "Bounder",
    "Box",
    "LayerBounds",
    "check_features",
    "check_finite",
    "describe",
    "flatten",
    "in_features",
    "input_box",
    "register_bounder",
    "registered_bounder",
    "unsupported",
    "widen",
]

Box = tuple[np.ndarray, np.ndarray]
"""A box ``(lo, hi)``: two float64 arrays of one shape, ``lo <= hi`` elementwise."""

Bounder = Callable[[nn.Module, np.ndarray, np.ndarray], Box | tuple[Box, dict[str, Box]]]
"""``bounder(module, lo, hi)`` → post box, or ``(post box, {aux name: box})``."""

_TINY = np.finfo(np.float64).tiny
_RTOL = 1e-12


@dataclass(frozen=True)
class LayerBounds:
    """Intervals of one module: ``pre`` (its inputs), ``post`` (its outputs), ``internal``
    (auxiliary quantities, e.g. IReLU's ``aux`` = √(v²+1), keyed by variable suffix)."""

    index: int
    position: str
    module: str
    pre: Box
    post: Box
    internal: dict[str, Box] = field(default_factory=dict)


# --------------------------------------------------------------------------- plumbing


def widen(lo: np.ndarray, hi: np.ndarray, scale: Any = None, rtol: float = _RTOL) -> Box:
    """Widen ``[lo, hi]`` outward by ``rtol·scale + tiny`` (``scale``: max(|lo|, |hi|))."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    s = np.maximum(np.abs(lo), np.abs(hi)) if scale is None else np.asarray(scale, np.float64)
    margin = rtol * s + _TINY
    # Overflow to inf and inf·0 leave NaN, and a lower end of +inf (upper −inf) is a value
    # that overflowed in round-to-nearest arithmetic (inf − r for a finite r): nothing is
    # known then, and the whole line is sound. (numpy's default would make ±inf into ±max
    # float, cutting off values past the float range.)
    return (np.nan_to_num(lo - margin, nan=-np.inf, posinf=-np.inf, neginf=-np.inf),
            np.nan_to_num(hi + margin, nan=np.inf, posinf=np.inf, neginf=np.inf))


def flatten(model: nn.Module, root: str = "model") -> list[tuple[str, nn.Module]]:
    """The modules of ``model`` in order, nested ``nn.Sequential`` flattened, with positions
    such as ``"model[1][0]"``. A module that is not an ``nn.Sequential`` is a list of one."""
    if type(model) is not nn.Sequential:
        return [(root, model)]
    out: list[tuple[str, nn.Module]] = []
    for i, child in enumerate(model):
        out.extend(flatten(child, f"{root}[{i}]"))
    return out


_MAX_WEIGHT = 1e150


def check_finite(position: str, module: nn.Module) -> None:
    """Raise :class:`InvalidParameterError` if a parameter or buffer is not float64 (the
    exported set is the network in exact arithmetic of float64 parameters; the rounding of
    float32/float16 arithmetic is not modelled), holds NaN or inf, or exceeds 1e150 in
    magnitude (products of two such weights leave the float64 range)."""
    named = list(module.named_parameters()) + list(module.named_buffers())
    for name, tensor in named:
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise InvalidParameterError(
                f"{describe(position, module)}: parameter {name!r} has {bad} NaN/inf "
                f"entr{'y' if bad == 1 else 'ies'}; a network with non-finite parameters "
                "has no semi-algebraic encoding"
            )
        if tensor.is_floating_point() and tensor.numel():
            big = float(tensor.detach().abs().max())
            if big > _MAX_WEIGHT:
                raise InvalidParameterError(
                    f"{describe(position, module)}: parameter {name!r} has an entry of magnitude "
                    f"{big:.3g} > {_MAX_WEIGHT:.0e}; products of such weights leave the float64 "
                    "range, so the network has no float64 encoding (rescale it)")
    for name, tensor in named:
        if tensor.is_floating_point() and tensor.dtype != torch.float64:
            raise InvalidParameterError(
                f"{describe(position, module)}: parameter {name!r} is {tensor.dtype}. export "
                "encodes the network in exact arithmetic of float64 parameters and does not "
                "model the rounding of lower precision (a float32 network's forward passes can "
                "lie outside the set by ~1e-7); convert first: model.double()")


def register_bounder(module_type: type, bounder: Bounder) -> None:
    """Make :func:`interval_bounds` propagate through ``module_type`` with ``bounder`` (its
    ``"interval"`` rule, :mod:`certify.bounds.rules`). Users normally call
    :func:`certify.register_encoding`, which calls this."""
    if not callable(bounder):
        raise TypeError(f"bounder must be callable, got {bounder!r}")
    register_rule(module_type, interval=bounder)


def input_box(spec: SemialgebraicSet | Mapping[str, Sequence[float]] | Any) -> tuple[
    tuple[str, ...], np.ndarray, np.ndarray
]:
    """Names and finite bounds of the inputs described by ``spec``.

    ``spec`` is a :class:`~certify.sets.semialgebraic.SemialgebraicSet` (its ``input_vars``, or
    all its variables, with their boxes), a mapping ``name → (lo, hi)``, or a sequence of
    ``(lo, hi)`` pairs (inputs named ``x0, x1, …``). Raises :class:`EmptySetError` naming
    the variable whose interval is empty, non-finite or NaN."""
    from certify.sets.semialgebraic import SemialgebraicSet

    if isinstance(spec, SemialgebraicSet):
        names = spec.input_vars or spec.variables
        pairs = [spec.boxes.get(n, (-np.inf, np.inf)) for n in names]
    elif isinstance(spec, Mapping):
        names, pairs = tuple(spec), list(spec.values())
    else:
        try:
            arr = np.asarray(spec, dtype=np.float64)
        except (TypeError, ValueError):
            raise DimensionError(
                f"an input box is a sequence of (lo, hi) pairs, got {spec!r}") from None
        if arr.ndim != 2 or arr.shape[1] != 2:
            flat = " (a flat list: pair the bounds, e.g. [(-1, 1), (-1, 1)])" if arr.ndim == 1 \
                else ""
            raise DimensionError(
                f"an input box is a sequence of (lo, hi) pairs, got an array of shape "
                f"{arr.shape}{flat}")
        names, pairs = tuple(f"x{i}" for i in range(arr.shape[0])), list(arr)
    for name, p in zip(names, pairs, strict=True):
        if isinstance(p, (str, bytes)) or not hasattr(p, "__len__") or len(p) != 2:
            raise DimensionError(
                f"input variable {name!r} has the bound {p!r}; a box gives each input one "
                "(lo, hi) pair")
    lo = np.array([bracket(p[0])[0] for p in pairs], dtype=np.float64)  # outward
    hi = np.array([bracket(p[1])[1] for p in pairs], dtype=np.float64)
    for name, a, b in zip(names, lo, hi, strict=True):
        if not (np.isfinite(a) and np.isfinite(b)):
            raise EmptySetError(
                f"input variable {name!r} has the interval [{a}, {b}]; interval bounds and "
                "export need a finite box on every input"
            )
        if a > b:
            raise EmptySetError(f"input variable {name!r} has the empty interval [{a}, {b}]")
    return tuple(names), lo, hi

def in_features(module: nn.Module) -> int | None:
    """The number of inputs ``module`` requires, or ``None`` if it takes any number."""
    if isinstance(module, nn.Linear):
        return module.in_features
    if isinstance(module, nn.BatchNorm1d):
        return module.num_features
    if isinstance(module, RationalLayer):
        return module.in_features
    if isinstance(module, RefinedRationalController):
        return module.layer_sizes[0]
    channels = getattr(module, "num_channels", None)
    return channels if isinstance(channels, int) else None


def check_features(position: str, module: nn.Module, n: int) -> None:
    """Raise :class:`DimensionError` unless ``module`` takes ``n`` input features."""
    need = in_features(module)
    if need is not None and need != n:
        raise DimensionError(
            f"{describe(position, module)} expects {need} input features but receives {n}"
        )



def registered_bounder(module_type: type) -> Bounder | None:
    """The bounder registered for exactly ``module_type``, or None."""
    r = rule(module_type)
    return None if r is None else r.interval
