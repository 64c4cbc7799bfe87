"""Argument checks whose errors name the module, what it expected and what it got."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def check_features(x: Tensor, expected: int, owner: str, what: str = "features") -> None:
    """Raise ValueError unless ``x`` has shape ``(..., expected)``."""
    if x.dim() == 0 or x.shape[-1] != expected:
        raise ValueError(
            f"{owner}: expected input of shape (..., {expected}) ({expected} {what} in the "
            f"last dimension), got shape {tuple(x.shape)}"
        )


def as_float64(value, owner: str, name: str, shape: tuple[int, ...]) -> Tensor:
    """``value`` (tensor or array-like) as a float64 CPU tensor of ``shape``, finite."""
    if torch.is_tensor(value):
        t = value.detach().to(device="cpu", dtype=torch.float64)
    else:
        t = torch.from_numpy(np.array(value, dtype=np.float64))
    if tuple(t.shape) != tuple(shape):
        raise ValueError(f"{owner}: {name} must have shape {tuple(shape)}, got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{owner}: {name} contains NaN or inf")
    return t
