"""Which encoding and which interval bounder ``certify.export`` uses for a module type.

The built-in encodings register themselves here (:mod:`certify.encode.encodings`), and so
can a user's: ``register_encoding(MyModule, encoder, bounder)``, or as a decorator::

    @register_encoding(MyModule, bounder=my_bounds)
    def encode_my_module(module, ctx):
        ...

Lookup is by exact type, so a subclass that changes ``forward`` is never encoded as its
parent silently; register it explicitly (reusing the parent's functions if they apply).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from torch import nn

from certify.bounds.model import Bounder
from certify.bounds.rules.table import register_rule, rule, rule_for
from certify.poly.polynomial import Polynomial

if TYPE_CHECKING:
    from certify.encode.context import EncodingContext

__all__ = ["Encoder", "register_encoding", "encoder_for", "is_registered"]

Encoder = Callable[[nn.Module, "EncodingContext"], Sequence[Polynomial]]
"""``encoder(module, ctx)`` adds the module's variables and constraints through ``ctx`` and
returns the module's outputs, one polynomial per output feature."""

def register_encoding(
    module_type: type, encoder: Encoder | None = None, *, bounder: Bounder
) -> Callable[[Encoder], Encoder] | Encoder:
    """Register ``encoder`` and ``bounder`` (see :data:`Encoder`,
    :data:`certify.bounds.model.Bounder`) for modules of exactly ``module_type`` as its
    ``"encoding"`` and ``"interval"`` rules (:mod:`certify.bounds.rules`); replaces an
    earlier registration. Without ``encoder``, returns a decorator."""
    if not isinstance(module_type, type):
        raise TypeError(f"module_type must be a class, got {module_type!r}")
    if not callable(bounder):
        raise TypeError(f"bounder must be callable, got {bounder!r}")

    def add(fn: Encoder) -> Encoder:
        register_rule(module_type, interval=bounder, encoding=fn)
        return fn

    return add if encoder is None else add(encoder)


def encoder_for(position: str, module: nn.Module) -> Encoder:
    """The encoder registered for ``type(module)`` after its configuration check, else
    :class:`UnsupportedModuleError` naming the module, its position and
    :func:`register_encoding`."""
    return rule_for(position, module, "encoding")


def is_registered(module_type: type) -> bool:
    """Whether ``module_type`` (exactly) has an encoding."""
    r = rule(module_type)
    return r is not None and r.encoding is not None
