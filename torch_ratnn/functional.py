"""Functional forms of the paper's activations (section "Rational Neural Networks").

All functions act elementwise on tensors of any shape, on any device, and are
differentiable (also twice, in forward mode, and under ``torch.func.vmap``, ``jacrev``,
``jacfwd``, ``jvp`` and ``hessian``) and compile with
``torch.compile(fullgraph=True)``. They run fused autograd kernels
(:mod:`torch_ratnn._autograd`); under ``torch.export``, ONNX export and
``torch.jit.trace`` they run the same formulas as plain tensor operations, which the
exporters understand. ``torch.jit.script`` (TorchScript, deprecated upstream) is not
supported: it cannot compile an autograd Function. float16/bfloat16 inputs are computed
in float32 and returned in their own dtype.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_ratnn import _autograd as _k

__all__ = ["rtanh", "rsig", "irelu", "pade", "rational"]


def _exporting() -> bool:
    return torch.compiler.is_exporting() or torch.onnx.is_in_onnx_export() or torch.jit.is_tracing()


def _kernel(name: str) -> type[torch.autograd.Function]:
    """The fused kernel ``name``: with forward mode (``jvp``) in eager mode, without it
    under ``torch.compile``, whose Dynamo cannot trace a custom ``jvp``."""
    eager, compiled = _k.KERNELS[name]
    return compiled if torch.compiler.is_compiling() else eager


def rtanh(x: Tensor) -> Tensor:
    """``Rtanh(x) = 4x / (x² + 4)``, the paper's rational approximation of tanh.

    Equal to tanh to second order at 0; it peaks at ``Rtanh(2) = 1`` and decays to 0
    for ``|x| → ∞``. Semi-algebraic form: ``φ(x² + 4) − 4x = 0``
    (eq. rtanheq).
    """
    return _k.rtanh_plain(x) if _exporting() else _kernel("rtanh").apply(x)


def rsig(x: Tensor) -> Tensor:
    """``Rsig(x) = (x + 4)² / (2(x² + 16))``, the paper's rational sigmoid.

    ``Rsig(x) = (1 + Rtanh(x/2)) / 2``: it peaks at ``Rsig(4) = 1`` and tends to 1/2 for
    ``|x| → ∞``. Semi-algebraic form: ``2(x² + 16)φ − (x + 4)² = 0``.
    """
    return _k.rsig_plain(x) if _exporting() else _kernel("rsig").apply(x)


def irelu(x: Tensor) -> Tensor:
    """``IReLU(x) = sqrt(x² + 1) + x − 1``, the paper's irrational approximation of ReLU.

    Evaluated as ``x + x² / (1 + sqrt(x² + 1))``, which equals it without cancellation
    near 0. It tends to ``2x − 1`` for large x and to −1 for very negative x.
    """
    return _k.irelu_plain(x) if _exporting() else _kernel("irelu").apply(x)


def _check_coefficients(name: str, x: Tensor, **coefficients: Tensor) -> None:
    for label, c in coefficients.items():
        if c.dim() not in (1, 2) or c.shape[-1] == 0:
            raise ValueError(
                f"{name}: {label} coefficients must have shape (K,) or (channels, K) with "
                f"K >= 1, got {tuple(c.shape)}"
            )
        if c.dim() == 2 and (x.dim() == 0 or x.shape[-1] != c.shape[0]):
            raise ValueError(
                f"{name}: per-channel {label} coefficients for {c.shape[0]} channels need "
                f"an input whose last dimension is {c.shape[0]}, got shape {tuple(x.shape)}"
            )


def pade(x: Tensor, numerator: Tensor, denominator: Tensor) -> Tensor:
    """Padé activation unit ``P(x) / (1 + |Q(x)|)`` (Molina et al.; the paper's form).

    ``P(x) = Σ_{i=0}^m a_i x^i`` and ``Q(x) = Σ_{j=0}^n b_j x^j`` (``b_0`` included, as in
    the paper). ``numerator`` and ``denominator`` hold ascending coefficients, shape
    ``(m+1,)`` shared by all elements or ``(C, m+1)`` per channel, the channel being the
    last dimension of ``x``. The denominator is at least 1 everywhere. At ``Q(x) = 0``
    the backward uses ``d|Q|/dQ = 1``.
    """
    _check_coefficients("pade", x, numerator=numerator, denominator=denominator)
    if _exporting():
        return _k.ratio_plain(x, numerator, denominator, True, None)
    return _kernel("ratio").apply(x, numerator, denominator, True, None)


def rational(
    x: Tensor,
    numerator: Tensor,
    denominator: Tensor,
    *,
    denominator_floor: float | None = None,
) -> Tensor:
    """Rational function ``P(x) / Q(x)`` with raw ascending coefficients (Boullé et al.).

    This is eq. (simplerationalAF) of the paper; coefficient shapes as in :func:`pade`.
    Nothing keeps ``Q`` away from zero here. ``denominator_floor``, for denominators known
    to satisfy ``Q ≥ floor`` (e.g. ε + a sum of squares), evaluates ``max(Q, floor)`` so
    that floating-point rounding cannot break that bound; points where the floor is
    active get no gradient through ``Q``.
    """
    _check_coefficients("rational", x, numerator=numerator, denominator=denominator)
    if _exporting():
        return _k.ratio_plain(x, numerator, denominator, False, denominator_floor)
    return _kernel("ratio").apply(x, numerator, denominator, False, denominator_floor)
