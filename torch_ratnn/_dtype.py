"""The dtype policy: float16/bfloat16 (and integer) inputs are computed in float32.

Results have the input's floating dtype (integers give float32). Rational functions
overflow half precision quickly (``x**5`` at ``|x| > 9.2``), so low-precision inputs,
also under ``torch.autocast``, never reach a polynomial evaluation.
"""

from __future__ import annotations

import contextlib

import torch
from torch import Tensor

_NATIVE = (torch.float32, torch.float64)


def compute(t: Tensor) -> Tensor:
    """``t`` in the dtype it is computed in: float32 unless it is float32 or float64.

    Complex input raises TypeError: the activations and layers are real functions, and
    casting would silently drop the imaginary part."""
    if t.dtype in _NATIVE:
        return t
    if t.is_complex():
        raise TypeError(
            f"torch_ratnn computes real functions; got a complex tensor ({t.dtype}). "
            "Pass the real part (x.real) or the real and imaginary parts separately")
    return t.float()


def result_dtype(t: Tensor) -> torch.dtype:
    """The dtype of a result computed from ``t``: its own if floating, else float32."""
    return t.dtype if t.is_floating_point() else torch.float32


def full_precision(t: Tensor) -> contextlib.AbstractContextManager:
    """A context in which autocast does not lower the precision of matmuls on ``t``'s device."""
    device = t.device.type
    if torch.amp.is_autocast_available(device) and torch.is_autocast_enabled(device):
        return torch.autocast(device, enabled=False)
    return contextlib.nullcontext()
