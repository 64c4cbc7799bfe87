"""The published loops' true maps written out in numpy, independent of the library: the
judges of the tests that check claims on them."""

from __future__ import annotations

import numpy as np


def cartpole_step(z: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The earlier method's cart-pole (Yang et al. 2024, ``baselines/nlc_discrete``), one
    explicit Euler step of Δt = 0.05 from states ``z`` (N, 4) under forces ``F`` (N,)."""
    g, mc, mp, ln, dt = 9.8, 1.0, 0.1, 1.0, 0.05
    x, xd, th, thd = z.T
    den = mc + mp * np.sin(th) ** 2
    xdd = (F + mp * np.sin(th) * (ln * thd**2 - g * np.cos(th))) / den
    thdd = (-F * np.cos(th) - mp * ln * thd**2 * np.cos(th) * np.sin(th)
            + (mc + mp) * g * np.sin(th)) / (ln * den)
    return np.stack([x + dt * xd, xd + dt * xdd, th + dt * thd, thd + dt * thdd], 1)
