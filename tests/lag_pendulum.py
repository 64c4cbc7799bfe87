"""The continuous pendulum with an actuator lag under its LQR gain, written once for the
tests that use it: θ̇ = ω, ω̇ = (m g l sin θ − μ ω + a)/(m l²), ȧ = (sat(u) − a)/τ with
|u| ≤ 2 (m 0.15, l 0.5, μ 0.5, g 10, τ 0.1), and its right-hand side in numpy for solve_ivp."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import sympy as sp
import torch
from torch import nn

from certify.loops.plant import Plant

M, L, MU, G, TAU = 0.15, 0.5, 0.5, 10.0, 0.1


def lag_loop():
    """(net, plant, rhs): u = −Kx with K the LQR gain of the linearisation (Q = I, R = 1)."""
    th, om, a, u = sp.symbols("theta omega a u")
    acc = (sp.Rational(3, 4) * sp.sin(th) - sp.Rational(1, 2) * om + a) / sp.Rational(3, 80)
    plant = Plant((th, om, a), (u,), [om, sp.expand(acc), (u - a) * 10], time="continuous",
                  input_saturation=(-2.0, 2.0))
    c = 1 / (M * L**2)
    A = np.array([[0, 1, 0], [G / L, -MU * c, c], [0, 0, -1 / TAU]])
    B = np.array([[0], [0], [1 / TAU]])
    k = B.T @ scipy.linalg.solve_continuous_are(A, B, np.eye(3), np.eye(1))
    net = nn.Linear(3, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor(-k))

    def rhs(t, z):
        v = float(np.clip(-(k @ z)[0], -2.0, 2.0))
        return [z[1], (M * G * L * np.sin(z[0]) - MU * z[1] + z[2]) / (M * L**2),
                (v - z[2]) / TAU]

    return net, plant, rhs
