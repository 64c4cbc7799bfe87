"""Published neural-network controllers for head-to-head comparisons.

The weights live in ``certify/data/<name>/`` with their MIT licences and sources
(``certify/data/README.md``). Each loader rebuilds the controller as an
``nn.Sequential`` in float64 that :func:`certify.export` understands.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

__all__ = ["CONTROLLERS", "load_controller"]

CONTROLLERS = ("yin2021-pendulum", "nfl-veripy-double-integrator")
_DATA = Path(__file__).parent / "data"


def _csv(name: str, file: str) -> torch.Tensor:
    arr = np.loadtxt(_DATA / name / file, delimiter=",", dtype=np.float64, ndmin=2)
    return torch.from_numpy(arr)


def _linear(weight: torch.Tensor, bias: torch.Tensor | None) -> nn.Linear:
    layer = nn.Linear(weight.shape[1], weight.shape[0], bias=bias is not None, dtype=torch.float64)
    with torch.no_grad():
        layer.weight.copy_(weight)
        if bias is not None:
            layer.bias.copy_(bias.reshape(-1))
    return layer


def load_controller(name: str) -> nn.Sequential:
    """The controller ``name`` (one of :data:`CONTROLLERS`) as an ``nn.Sequential``.

    - ``"yin2021-pendulum"``: u = sat₀.₇(W3 tanh(W2 tanh(W1 x))), no biases (Yin et al. 2022).
    - ``"nfl-veripy-double-integrator"``: u = clip(W3 relu(W2 relu(W1 x + b1) + b2) + b3, −1, 1)
      (Everett et al. 2021).
    """
    if name == "yin2021-pendulum":
        w = [_csv(name, f"W{i}.csv") for i in (1, 2, 3)]
        return nn.Sequential(
            _linear(w[0], None), nn.Tanh(), _linear(w[1], None), nn.Tanh(),
            _linear(w[2], None), nn.Hardtanh(-0.7, 0.7),
        )
    if name == "nfl-veripy-double-integrator":
        w = [_csv(name, f"W{i}.csv") for i in (1, 2, 3)]
        b = [_csv(name, f"b{i}.csv") for i in (1, 2, 3)]
        return nn.Sequential(
            _linear(w[0], b[0]), nn.ReLU(), _linear(w[1], b[1]), nn.ReLU(),
            _linear(w[2], b[2]), nn.Hardtanh(-1.0, 1.0),
        )
    raise KeyError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")
