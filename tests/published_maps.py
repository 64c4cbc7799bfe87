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


def pvtol_step(z: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Yang et al.'s planar quadrotor (ICML 2024, ``PvtolDynamics``), one explicit Euler step
    of Δt = 0.05 from states ``z`` (N, 6) = (x, y, θ, ẋ, ẏ, θ̇) under thrusts ``T`` (N, 2)."""
    m, inertia, g, arm, dt = 4.0, 0.0475, 9.8, 0.25, 0.05
    x, y, th, xd, yd, thd = z.T
    c, s = np.cos(th), np.sin(th)
    return np.stack([x + dt * (xd * c - yd * s), y + dt * (xd * s + yd * c), th + dt * thd,
                     xd + dt * (yd * thd - g * s),
                     yd + dt * (-xd * thd - g * c + (T[:, 0] + T[:, 1]) / m),
                     thd + dt * (T[:, 0] - T[:, 1]) * arm / inertia], 1)
