"""The built-in rows of the operator table (:mod:`certify.bounds.rules.table`): one row per
module type with its interval bounder, batched enclosure, linear-relaxation shape, exact
evaluation and configuration check, registered together (the encodings are added by
:mod:`certify.encode.encodings`). A mode a type has no sound rule for is left empty, and
every path refuses the module there, naming it."""

from __future__ import annotations

from torch import nn

from certify.bounds import batched as enc
from certify.bounds.interval import BUILTIN_BOUNDERS
from certify.bounds.linear import SHAPES
from certify.bounds.rules import exact, piece
from certify.bounds.rules.table import register_rule
from certify.errors import InvalidParameterError, UnsupportedModuleError
from torch_ratnn import (
    IReLU,
    PadeActivation,
    RationalActivation,
    RationalLayer,
    RefinedRationalController,
    Rsig,
    Rtanh,
)

__all__ = ["CHECKS"]


def _dropout(m: nn.Dropout) -> None:
    if m.training and m.p > 0:
        raise UnsupportedModuleError(
            f"nn.Dropout(p={m.p}) is in training mode (call model.eval()): it zeroes inputs "
            "at random; only an eval-mode Dropout, the identity, is bounded")


def _batchnorm(m: nn.BatchNorm1d) -> None:
    if m.training or m.running_mean is None or m.running_var is None:
        reason = "is in training mode (call model.eval())" if m.training else (
            "has no running statistics (track_running_stats=False)")
        raise UnsupportedModuleError(
            f"nn.BatchNorm1d {reason}: only a BatchNorm1d that uses running statistics is an "
            "affine map with an encoding")


def _flatten(m: nn.Flatten) -> None:
    if m.start_dim not in (1, -1):
        raise UnsupportedModuleError(
            f"nn.Flatten(start_dim={m.start_dim}) reshapes more than a vector of features; "
            "export encodes networks on (batch, features) inputs, where Flatten(1) is the "
            "identity")


def _hardtanh(m: nn.Hardtanh) -> None:
    a, b = float(m.min_val), float(m.max_val)
    if not a < b:
        raise InvalidParameterError(f"Hardtanh limits must satisfy min_val < max_val, got {a}, {b}")


def _leaky_relu(m: nn.LeakyReLU) -> None:
    s = float(m.negative_slope)
    if s != s or s in (float("inf"), float("-inf")):
        raise InvalidParameterError(f"LeakyReLU negative_slope must be finite, got {s}")


CHECKS = {nn.Dropout: _dropout, nn.BatchNorm1d: _batchnorm, nn.Flatten: _flatten,
          nn.Hardtanh: _hardtanh, nn.ReLU6: _hardtanh, nn.LeakyReLU: _leaky_relu}
"""The configuration checks, by type: what no mode bounds soundly."""

_ENCLOSURES = {
    nn.Linear: enc.linear_rule, nn.BatchNorm1d: enc.batchnorm_rule,
    nn.Identity: enc.identity_rule, nn.Dropout: enc.identity_rule,
    nn.Flatten: enc.identity_rule, nn.Tanh: enc.tanh_rule, nn.Sigmoid: enc.sigmoid_rule,
    Rtanh: enc.rtanh_rule, nn.ReLU: enc.relu_rule, nn.LeakyReLU: enc.leaky_relu_rule,
    nn.Hardtanh: enc.hardtanh_rule, nn.ReLU6: enc.hardtanh_rule,
}

_EXACT = {
    nn.Linear: exact.linear, nn.BatchNorm1d: exact.batchnorm, nn.Identity: exact.identity,
    nn.Dropout: exact.identity, nn.Flatten: exact.identity, nn.ReLU: exact.relu,
    nn.LeakyReLU: exact.leaky_relu, nn.Hardtanh: exact.hardtanh, nn.ReLU6: exact.hardtanh,
    nn.Tanh: exact.tanh, nn.Sigmoid: exact.sigmoid, Rtanh: exact.rtanh, Rsig: exact.rsig,
    IReLU: exact.irelu, PadeActivation: exact.pade, RationalActivation: exact.rational_activation,
    RationalLayer: exact.rational_layer, RefinedRationalController: exact.refined_controller,
}


_PIECES = {
    nn.Linear: piece.linear, nn.Identity: piece.identity, nn.Dropout: piece.identity,
    nn.Flatten: piece.identity,
    nn.ReLU: piece.relu, nn.LeakyReLU: piece.leaky_relu, nn.Hardtanh: piece.hardtanh,
    nn.ReLU6: piece.hardtanh,
}


def _register() -> None:
    for t, bounder in BUILTIN_BOUNDERS.items():
        register_rule(t, interval=bounder, enclosure=_ENCLOSURES.get(t),
                      relaxation=SHAPES.get(t), exact=_EXACT.get(t), piece=_PIECES.get(t),
                      check=CHECKS.get(t))


_register()
