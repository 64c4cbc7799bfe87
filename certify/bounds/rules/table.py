"""The one table of operator rules (docs/soundness.md): per module type, every mode the
library bounds it in, registered together and looked up by every path alike — export's
interval bounds and encoding, refinement's batched enclosure, reach's linear relaxation,
the exact evaluation of the equilibrium check and the controller's affine piece.

Modes: ``"interval"`` (bounder, :data:`certify.bounds.model.Bounder`), ``"enclosure"``
(value-and-gradient enclosure, :mod:`certify.bounds.batched`), ``"relaxation"`` (the
activation's shape for CROWN-style lines, :mod:`certify.bounds.linear`), ``"exact"`` (the
module's value at rational inputs, as Fractions), ``"piece"`` (its step in the affine piece
at the equilibrium, :mod:`certify.bounds.rules.piece`) and ``"encoding"`` (filled by
:func:`certify.encode.register_encoding`). A rule's ``check`` refuses a configuration (a
Dropout in training mode, a BatchNorm without running statistics) in every mode.

Lookup is by exact type, so a subclass that changes ``forward`` is never bounded as its
parent silently.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from torch import nn

from certify.errors import InvalidParameterError, UnsupportedModuleError

__all__ = ["MODES", "Rule", "check_configuration", "describe", "known", "register_rule", "rule",
           "rule_for", "unsupported"]

MODES = ("interval", "enclosure", "relaxation", "exact", "piece", "encoding")

_WHAT = {"interval": "semi-algebraic encoding (no interval bounds)",
         "enclosure": "batched value-and-gradient enclosure (refinement, method='refine')",
         "relaxation": "linear relaxation",
         "exact": "exact evaluation (the equilibrium check)",
         "piece": "affine piece (it is not linear or piecewise linear)",
         "encoding": "semi-algebraic encoding"}


@dataclass
class Rule:
    """The rules of one module type; None where the mode has none."""

    interval: Callable[..., Any] | None = None
    enclosure: Callable[..., Any] | None = None
    relaxation: Callable[..., Any] | None = None
    exact: Callable[..., Any] | None = None
    piece: Callable[..., Any] | None = None
    encoding: Callable[..., Any] | None = None
    check: Callable[[nn.Module], None] | None = None
    """Raises :class:`UnsupportedModuleError`/:class:`InvalidParameterError` for a
    configuration no mode bounds soundly."""


_RULES: dict[type, Rule] = {}


def register_rule(module_type: type, **modes: Callable[..., Any]) -> Rule:
    """Set the given modes (and ``check``) of ``module_type``'s rule; the others are kept."""
    if not isinstance(module_type, type):
        raise TypeError(f"module_type must be a class, got {module_type!r}")
    names = {f.name for f in fields(Rule)}
    for k, fn in modes.items():
        if k not in names:
            raise TypeError(f"unknown rule mode {k!r}; modes are {MODES} and 'check'")
        if fn is not None and not callable(fn):
            raise TypeError(f"the {k} rule must be callable, got {fn!r}")
    r = _RULES.setdefault(module_type, Rule())
    for k, fn in modes.items():
        setattr(r, k, fn)
    return r


def rule(module_type: type) -> Rule | None:
    """The rule of exactly ``module_type``, or None."""
    return _RULES.get(module_type)


def known(mode: str) -> set[type]:
    """The module types with a rule in ``mode``."""
    return {t for t, r in _RULES.items() if getattr(r, mode) is not None}


def rule_for(position: str, module: nn.Module, mode: str) -> Callable[..., Any]:
    """``module``'s rule in ``mode`` after its configuration check; else
    :class:`UnsupportedModuleError` naming the module (``model[2] (nn.Dropout)``)."""
    r = _RULES.get(type(module))
    fn = None if r is None else getattr(r, mode)
    if fn is None:
        raise unsupported(position, module, mode)
    check_configuration(position, module)
    return fn


def check_configuration(position: str, module: nn.Module) -> None:
    """Run the ``check`` of ``module``'s rule, if it has one (a Dropout in training mode,
    odd Hardtanh limits), with the module named in the error."""
    r = _RULES.get(type(module))
    if r is None or r.check is None:
        return
    try:
        r.check(module)
    except (InvalidParameterError, UnsupportedModuleError) as err:
        raise type(err)(f"{describe(position, module)}: {err}") from None


def describe(position: str, module: nn.Module) -> str:
    """``"model[3] (nn.GELU)"``: a module's place and class, as error messages show it."""
    return f"{position} ({_type_name(type(module))})"


def unsupported(position: str, module: nn.Module, mode: str = "encoding"
                ) -> UnsupportedModuleError:
    """The error for a module without a rule in ``mode``, listing the types that have one."""
    have = ", ".join(sorted(_type_name(t) for t in known(mode)))
    hint = ("For a module of your own, register an encoding with "
            "certify.register_encoding(module_type, encoder, bounder)")
    if mode == "enclosure":
        hint = "Use certify.CertifyOptions(method='single') for the other modules"
    elif mode == "piece":
        hint = "Other modules have no local certificate on an affine piece (Lemma L's instead)"
    return UnsupportedModuleError(
        f"{describe(position, module)} has no {_WHAT[mode]}; supported are {have}. {hint}")


def _type_name(cls: type) -> str:
    return ("nn." if cls.__module__.startswith("torch.nn") else "") + cls.__qualname__
