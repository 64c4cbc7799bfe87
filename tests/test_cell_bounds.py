"""The per-cell bounds of refinement (certify/roa/refine/cell_bounds.py) against dense
sampling with maps written here in numpy: V's range and the decrease bound hold at every
sampled state of every cell, and the decrease bound is close to the sampled variation (the
composed form V(x + h) − V(x) beside the expanded W(x, h))."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import certify
from certify.benchmarks import load_controller
from certify.loops import plants
from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.expressions import ExactPolynomial

PI_BOX = {"theta": (-np.pi, np.pi), "omega": (-8.0, 8.0)}


def _v(states: tuple[str, ...], scale: np.ndarray, seed: int) -> ExactPolynomial:
    """A degree-6 polynomial with random coefficients in the scaled state (not a Lyapunov
    function: the bounds hold for any V)."""
    rng = np.random.default_rng(seed)
    terms = {}
    for d in range(2, 7):
        for i in range(d + 1):
            terms[(i, d - i)] = rng.normal() / (scale[0] ** i * scale[1] ** (d - i))
    terms[(2, 0)] = abs(terms[(2, 0)]) + 1 / scale[0] ** 2
    terms[(0, 2)] = abs(terms[(0, 2)]) + 1 / scale[1] ** 2
    return ExactPolynomial.rounded(states, terms)


def _pendulum_step(z: np.ndarray, net) -> np.ndarray:
    """The paper pendulum's Euler step (m 0.15, l 0.5, μ 0.5, g 10, |u| ≤ 1, Δt 0.2)."""
    with torch.no_grad():
        u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -1.0, 1.0)
    acc = (0.15 * 10 * 0.5 * np.sin(z[:, 0]) - 0.5 * z[:, 1] + u) / (0.15 * 0.25)
    return np.stack([z[:, 0] + 0.2 * z[:, 1], z[:, 1] + 0.2 * acc], 1)


def _cells(lo: np.ndarray, hi: np.ndarray, n: int, width: float, seed: int):
    rng = np.random.default_rng(seed)
    w = (hi - lo) * width
    a = rng.uniform(lo, hi - w, (n, 2))
    return a, a + w


def _inside(lo: np.ndarray, hi: np.ndarray, k: int, seed: int) -> np.ndarray:
    """(k + 4, cells, 2): k uniform states of each cell and its corners."""
    u = np.random.default_rng(seed).uniform(size=(k, 1, 2))
    corners = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], dtype=float)[:, None, :]
    return lo[None] + np.concatenate([u, corners]) * (hi - lo)[None]


@pytest.mark.parametrize("width", [0.002, 0.02, 0.1])
def test_discrete_bounds_hold_at_sampled_states_and_are_tight(width):
    net = load_controller("paper-pendulum-tanh")
    plant = plants.pendulum()
    lo, hi = np.array([-np.pi, -8.0]), np.array([np.pi, 8.0])
    V = _v(tuple(plant.states), np.array([4.0, 8.0]), seed=1)
    b = LoopBounds(net, plant, V, PI_BOX, None, 0.0, {})
    clo, chi = _cells(lo, hi, 300, width, seed=2)
    got = b((clo, chi))
    z = _inside(clo, chi, 60, seed=3)
    flat = z.reshape(-1, 2)
    v = V.evaluate(flat).reshape(z.shape[:2])
    dv = (V.evaluate(_pendulum_step(flat, net)) - V.evaluate(flat)).reshape(z.shape[:2])
    tol = 1e-9 * (1 + np.abs(v).max())
    assert np.all(v >= got.v_lo - tol) and np.all(v <= got.v_hi + tol)
    assert np.all(dv <= got.dv_hi + tol)
    # tight: the bound exceeds the sampled maximum by little against the sampled spread
    # (on a fitted V, whose W(x, h) cancels strongly, the expanded W alone gave about 50×)
    spread = dv.max(0) - dv.min(0)
    expanded = LoopBounds(net, plant, V, PI_BOX, None, 0.0, {})
    expanded.composed = False
    loose = expanded((clo, chi)).dv_hi
    assert np.all(got.dv_hi <= loose)
    if width == 0.002:
        assert np.median((got.dv_hi - dv.max(0)) / spread) < 3
        assert np.mean(got.dv_hi < loose) > 0.5


def test_continuous_bounds_hold_at_sampled_states():
    import sympy

    x1, x2, u = sympy.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
    zero = torch.nn.Linear(2, 1, bias=False, dtype=torch.float64)
    torch.nn.init.zeros_(zero.weight)
    box = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}
    lo, hi = np.array([-3.0, -3.0]), np.array([3.0, 3.0])
    V = _v(("x1", "x2"), np.array([4.0, 4.0]), seed=4)
    b = LoopBounds(zero, plant, V, box, None, 0.0, {})
    for width in (0.003, 0.05):
        clo, chi = _cells(lo, hi, 300, width, seed=5)
        got = b((clo, chi))
        z = _inside(clo, chi, 60, seed=6).reshape(-1, 2)
        f = np.stack([-z[:, 1], z[:, 0] + (z[:, 0] ** 2 - 1) * z[:, 1]], 1)
        eps = 1e-7
        lie = (V.evaluate(z + eps * f) - V.evaluate(z - eps * f)) / (2 * eps)
        lie = lie.reshape(-1, len(clo))
        assert np.all(lie <= got.dv_hi + 1e-5 * (1 + np.abs(lie).max()))
        expanded = LoopBounds(zero, plant, V, box, None, 0.0, {})
        expanded.composed = False
        assert np.all(got.dv_hi <= expanded((clo, chi)).dv_hi)
