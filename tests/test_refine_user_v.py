"""``RefineOptions(candidate=V)``: a user's Polynomial or torch-module V proved cell by cell
(docs/certify.md, "A user's V"), and the published pendulum (Yang et al., ICML 2024)
re-verified with the authors' own V and certified by the plain call, each checked by their
Euler map written out in numpy (bench/external.py's ``_their_map``, not the library's)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.benchmarks import load_published
from certify.errors import InvalidParameterError
from certify.loops.plant import Plant
from certify.poly.polynomial import variables
from certify.roa.refine import RefineOptions, refined_roa

sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))
from external import _converged  # noqa: E402

BOX = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}


def _zero() -> nn.Linear:
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    return net


def _vdp(time: str = "continuous") -> Plant:
    x1, x2, u = sp.symbols("x1 x2 u")
    p = Plant((x1, x2), (u,), [-x2, x1 - (1 - x1**2) * x2 + 0 * u])
    return p if time == "continuous" else p.euler(sp.Rational(1, 20))


def test_a_users_polynomial_v_is_proved_and_claimed():
    x1, x2 = variables("x1 x2")
    V = 1.5 * x1**2 - x1 * x2 + x2**2  # the reversed Van der Pol's Lyapunov equation's P
    opts = RefineOptions(candidate=V, level_set=False, grid=16, max_depth=14, max_cells=60_000)
    c = refined_roa(_zero(), _vdp(), BOX, opts)
    assert c.certified, c.reason
    assert c.details["round 0"]["candidate"] == "user" and len(
        [k for k in c.details if k.startswith("round")]) == 1
    assert c.area > 3.0 and c.verify(), c.details.get("verify")
    for z in c.sample(10, seed=1):
        sol = solve_ivp(lambda t, x: [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]], (0, 30), z,
                        rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def _relu_v(rows: list[list[float]]) -> nn.Sequential:
    """V(x) = Σₖ relu(wₖ·x), an nn.Sequential."""
    W = torch.tensor(rows, dtype=torch.float64)
    V = nn.Sequential(nn.Linear(2, len(rows), bias=False, dtype=torch.float64), nn.ReLU(),
                      nn.Linear(len(rows), 1, bias=False, dtype=torch.float64))
    with torch.no_grad():
        V[0].weight.copy_(W)
        V[2].weight.fill_(1.0)
    return V


def test_a_users_module_v_in_discrete_time_and_bad_candidates_are_named(tmp_path):
    """x⁺ = A x with A = [[0.4, −0.3], [0.3, 0.4]] (a contraction by ½ and a rotation):
    the hexagonal norm |x1| + |x2| + |x1 − x2| decreases, as a ReLU nn.Sequential V; a V
    that vanishes on a line (|x1 + x2|) proves no level (Theorem A's (a) fails)."""
    x1, x2, u = sp.symbols("x1 x2 u")
    a, b = sp.Rational(2, 5), sp.Rational(3, 10)
    plant = Plant((x1, x2), (u,), [a * x1 - b * x2 + 0 * u, b * x1 + a * x2], time="discrete")
    hexagon = _relu_v([[1, 0], [-1, 0], [0, 1], [0, -1], [1, -1], [-1, 1]])
    c = refined_roa(_zero(), plant, BOX, RefineOptions(candidate=hexagon, max_cells=60_000))
    assert c.certified and c.area > 30.0, c.reason
    assert c.verify(), c.details.get("verify")
    with pytest.raises(InvalidParameterError, match="cannot be saved"):
        c.save(tmp_path / "c.json")
    A = np.array([[0.4, -0.3], [0.3, 0.4]])
    z = c.sample(200, seed=2).T
    for _ in range(200):
        z = A @ z
        assert np.all(np.abs(z) <= 3.0)
    assert np.abs(z).max() < 1e-12
    line = _relu_v([[1, 1], [-1, -1]])
    bad = refined_roa(_zero(), plant, BOX, RefineOptions(candidate=line, max_cells=20_000))
    assert not bad.certified and "no level" in bad.reason
    V = hexagon
    with pytest.raises(InvalidParameterError, match="discrete-time"):
        refined_roa(_zero(), _vdp(), BOX, RefineOptions(candidate=V))
    with pytest.raises(InvalidParameterError, match="float64"):
        refined_roa(_zero(), _vdp("discrete"), BOX, RefineOptions(candidate=V.float()))
    with pytest.raises(InvalidParameterError, match="nn.Sequential"):
        refined_roa(_zero(), _vdp("discrete"), BOX, RefineOptions(candidate=nn.Tanh()))
    with pytest.raises(InvalidParameterError, match="Polynomial or a torch module"):
        refined_roa(_zero(), _vdp(), BOX, RefineOptions(candidate=3.0))
    y = variables("y")[0]
    with pytest.raises(InvalidParameterError, match="not the states"):
        refined_roa(_zero(), _vdp(), BOX, RefineOptions(candidate=y**2))
    with pytest.raises(InvalidParameterError, match="'auto'"):
        RefineOptions(candidate="theirs")


@pytest.mark.slow
def test_their_v_is_reverified_on_their_loop():
    """Their {V_nn ≤ 672} ∩ box is contained in the proved set: γ ≥ 672 (measured 708)."""
    pub = load_published("yang2024-pendulum")
    opts = RefineOptions(candidate=pub.lyapunov, max_depth=32, max_cells=1_500_000)
    c = refined_roa(pub.model, pub.plant, pub.box, opts)
    assert c.certified and c.gamma >= pub.level, c.reason
    assert "unique equilibrium" in c.reason
    z = c.sample(500, seed=4)
    assert _converged(z, pub.model).all()


@pytest.mark.slow
@pytest.mark.exhaustive  # `make soundness` (about 70 s), as the other published plain calls
def test_the_plain_call_certifies_more_than_their_set():
    pub = load_published("yang2024-pendulum")
    c = certify.certify(pub.model, pub.plant, task="roa", region=pub.box)
    assert c.certified and c.details["method"] == "refinement", c.reason
    z = np.random.default_rng(0).uniform(-12, 12, (100_000, 2))
    with torch.no_grad():
        theirs = 576 * np.mean(pub.lyapunov(torch.from_numpy(z)).numpy()[:, 0] <= pub.level)
    assert c.area >= theirs
    assert _converged(c.sample(500, seed=5), pub.model).all()
