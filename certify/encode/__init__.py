"""Export of networks to semi-algebraic sets (docs/export.md).

:func:`export` (``certify.export(model, input_set)``) returns a
:class:`~certify.sets.semialgebraic.SemialgebraicSet`; :func:`register_encoding`
(``certify.register_encoding``) adds an encoding for a module type of your own.
"""

from __future__ import annotations

from certify.encode import encodings  # noqa: F401  (registers the built-in encodings)
from certify.encode.context import EncodingContext
from certify.encode.core import export
from certify.encode.registry import Encoder, encoder_for, register_encoding
from certify.encode.relaxations import sigmoid_relaxation, tanh_relaxation

__all__ = [
    "export",
    "register_encoding",
    "encoder_for",
    "Encoder",
    "EncodingContext",
    "tanh_relaxation",
    "sigmoid_relaxation",
]

