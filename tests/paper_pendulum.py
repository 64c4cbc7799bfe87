"""The paper's pendulum written out in numpy, outside the library, for tests that check a
certificate against the true loop (not a test module): θ̈ = (m g l sin θ − μ ω + sat(u))/(m l²)
with m = 0.15, l = 0.5, μ = 0.5, g = 10, |u| ≤ 1 (``certify.loops.plants.pendulum``)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

M, L, MU, G, U_MAX, DT = 0.15, 0.5, 0.5, 10.0, 1.0, 0.2


def _acc(theta: np.ndarray, omega: np.ndarray, u: np.ndarray) -> np.ndarray:
    return (M * G * L * np.sin(theta) - MU * omega + u) / (M * L**2)


def ode(net: nn.Module) -> Callable[[float, np.ndarray], list[float]]:
    """The continuous loop's right-hand side, for ``scipy.integrate.solve_ivp``."""
    def rhs(t: float, z: np.ndarray) -> list[float]:
        with torch.no_grad():
            u = float(np.clip(net(torch.tensor(np.asarray(z)[None]))[0, 0].item(), -U_MAX,
                              U_MAX))
        return [z[1], float(_acc(z[0], z[1], u))]
    return rhs


def euler(net: nn.Module, z: np.ndarray, steps: int, bound: tuple[float, float]
          ) -> tuple[np.ndarray, bool]:
    """``steps`` of the Euler map (Δt = 0.2) from the rows of ``z``: the end states and
    whether every state stayed in |θ| ≤ bound[0], |ω| ≤ bound[1]."""
    stayed = True
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -U_MAX, U_MAX)
        z = np.stack([z[:, 0] + DT * z[:, 1], z[:, 1] + DT * _acc(z[:, 0], z[:, 1], u)], 1)
        stayed &= bool(np.all(np.abs(z) <= bound))
    return z, stayed
