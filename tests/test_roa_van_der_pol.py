"""Reversed Van der Pol through ``certify.certify(task="roa")`` by refinement (the targets of
docs/certify.md): a quadratic V reaches Drake's level-set number 6.475, the plain call (degree
6) at least 12 of the true 13.72, checked by solve_ivp."""

from __future__ import annotations

import numpy as np
import sympy as sp
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify


def _rhs(t, x):
    return [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]]


def test_van_der_pol_quadratic_reaches_drakes_area():
    """By cells alone (``level_set=False``; the level-set form: tests/test_refine_level_set.py)."""
    x1, x2, u = sp.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    opts = certify.CertifyOptions(method="refine", refine=certify.RefineOptions(
        candidate="local", level_set=False, lyapunov_degree=2, grid=16, max_depth=24))
    c = certify.certify(net, plant, task="roa", region={"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)},
                        options=opts)
    assert c.certified, c.reason
    q = {k: float(v) for k, v in c.proof.V.as_dict().items()}
    assert set(q) <= {(2, 0), (1, 1), (0, 2)}
    a, b, d = q.get((2, 0), 0.0), q.get((1, 1), 0.0), q.get((0, 2), 0.0)
    # {V ≤ γ} is an ellipse inside the box (its half extents below 3): its exact area
    assert c.gamma * d / (a * d - b * b / 4) < 9 and c.gamma * a / (a * d - b * b / 4) < 9
    exact = np.pi * c.gamma / np.sqrt(a * d - b * b / 4)
    assert 6.47 <= exact <= 6.48  # Drake's RegionOfAttraction: 6.475; a fine grid: 6.478
    assert abs(c.area - exact) < 0.05  # the Monte Carlo estimate beside it
    for z in c.sample(40, seed=2):
        sol = solve_ivp(_rhs, (0, 40), z, rtol=1e-9, atol=1e-11)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_van_der_pol_plain_call_reaches_twelve_of_the_true_area():
    """The plain call (refinement: the local V, then a degree-6 V fitted to simulations)
    certifies at least 12 of the true 13.72; solve_ivp from the certified set converges."""
    x1, x2, u = sp.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    c = certify.certify(net, plant, task="roa", region={"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)})
    assert c.certified and c.details["method"] == "refinement", c.reason
    assert c.proof.V.degree == 6 and 12.0 <= c.area <= 13.72
    for z in c.sample(40, seed=5):
        sol = solve_ivp(_rhs, (0, 40), z, rtol=1e-9, atol=1e-11)
        assert np.abs(sol.y[:, -1]).max() < 1e-3
