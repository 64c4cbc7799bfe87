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

CONTROLLERS = ("yin2021-pendulum", "nfl-veripy-double-integrator", "paper-pendulum-tanh",
               "paper-pendulum-rtanh", "paper-pendulum-rtanh-swap")
_DATA = Path(__file__).parent.parent / "data"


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
    - ``"paper-pendulum-tanh"`` / ``"paper-pendulum-rtanh"``: the 5-layer × 5-neuron tanh
      controller of the paper's pendulum and its Rtanh twin, trained the same way by
      ``examples/train_pendulum.py``; ``"paper-pendulum-rtanh-swap"``: the tanh weights with
      tanh replaced by Rtanh. No biases; the plant saturates u at ±1
      (``certify.loops.plants.pendulum()``).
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
    if name.startswith("paper-pendulum-"):
        return _paper_pendulum(name.removeprefix("paper-pendulum-"))
    raise KeyError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")


def _paper_pendulum(kind: str) -> nn.Sequential:
    from torch_ratnn import Rtanh

    if kind not in ("tanh", "rtanh", "rtanh-swap"):
        raise KeyError(f"unknown controller 'paper-pendulum-{kind}'; available: "
                       f"{', '.join(CONTROLLERS)}")
    act = nn.Tanh if kind == "tanh" else Rtanh
    mods: list[nn.Module] = []
    for i in range(5):
        mods += [nn.Linear(2 if i == 0 else 5, 5, bias=False, dtype=torch.float64), act()]
    mods.append(nn.Linear(5, 1, bias=False, dtype=torch.float64))
    net = nn.Sequential(*mods)
    file = "tanh.pt" if kind != "rtanh" else "rtanh.pt"
    net.load_state_dict(torch.load(_DATA / "paper-pendulum" / file, weights_only=True))
    return net.eval()
