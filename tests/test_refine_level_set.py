"""The level-set form (:mod:`certify.roa.refine.s_procedure`) through ``certify.certify``:
reversed Van der Pol with the linearisation's quadratic V reaches Drake's 6.475, the claimed
states converge under scipy's solve_ivp, the certificate is saved, loaded and re-proved; the
ordinary (unstable) Van der Pol and loops outside the form are refused or sent to cells."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import sympy as sp
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.s_procedure import closed_loop, level_form

BOX = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}
LOCAL = certify.CertifyOptions(method="refine", refine=certify.RefineOptions(
    candidate="local", lyapunov_degree=2))


def _vdp(sign: float = 1.0) -> certify.Plant:
    """sign 1: reversed Van der Pol (stable origin, unstable limit cycle); −1: the ordinary."""
    x1, x2, u = sp.symbols("x1 x2 u")
    return certify.Plant((x1, x2), (u,), [sign * -x2, sign * (x1 + (x1**2 - 1) * x2) + 0 * u])


def _zero() -> nn.Linear:
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    return net


def _reversed_rhs(t, x):  # the true Van der Pol backwards in time, written out here
    return [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]]


def test_reversed_van_der_pol_reaches_drakes_area_and_converges(tmp_path):
    c = certify.certify(_zero(), _vdp(), task="roa", region=BOX, options=LOCAL)
    assert c.certified and c.details["method"] == "level set", c.reason
    q = {k: float(v) for k, v in c.proof.V.as_dict().items()}
    assert set(q) <= {(2, 0), (1, 1), (0, 2)}
    a, b, d = q[(2, 0)], q.get((1, 1), 0.0), q[(0, 2)]
    det = a * d - b * b / 4
    assert c.gamma * d / det < 9 and c.gamma * a / det < 9  # the ellipse is inside the box
    assert 6.47 <= np.pi * c.gamma / np.sqrt(det) <= 6.48  # Drake: 6.475
    assert abs(c.area - np.pi * c.gamma / np.sqrt(det)) < 1e-9
    assert c.solutions["level_set"].validated
    for z in c.sample(40, seed=2):
        sol = solve_ivp(_reversed_rhs, (0, 40), z, rtol=1e-9, atol=1e-11)
        assert np.abs(sol.y[:, -1]).max() < 1e-3
    assert c.verify(), c.details.get("verify")
    back = certify.load(c.save(tmp_path / "c.json"), plant=_vdp(), controller=_zero())
    assert back.certified and back.gamma == c.gamma, back.reason
    assert type(back.proof).__name__ == "LevelSetProof"


def test_a_larger_claimed_level_fails_verification():
    c = certify.certify(_zero(), _vdp(), task="roa", region=BOX, options=LOCAL)
    assert c.certified, c.reason
    c.proof.gamma = c.gamma = 2 * c.gamma  # beyond the limit cycle
    assert not c.verify()
    assert "re-proved" in c.details["verify"]


def test_the_unstable_van_der_pol_is_refused():
    """The ordinary Van der Pol has the same zeros of V̇ (it is the time reversal), so the
    program is feasible; only the sign of V̇ next to the origin tells them apart."""
    V = ExactPolynomial.from_dict(("x1", "x2"), {(2, 0): 1.5, (1, 1): -1.0, (0, 2): 1.0})
    assert isinstance(level_form(_zero(), _vdp(), V, BOX), tuple)
    assert level_form(_zero(), _vdp(-1.0), V, BOX) == \
        "V̇ is not negative next to the equilibrium"
    x1, x2 = certify.variables("x1 x2")
    opts = certify.CertifyOptions(method="refine", refine=certify.RefineOptions(
        candidate=1.5 * x1**2 - x1 * x2 + x2**2))
    c = certify.certify(_zero(), _vdp(-1.0), task="roa", region=BOX, options=opts)
    assert not c.certified and "no local certificate" in c.reason


def test_loops_outside_the_form_are_named():
    x1, x2, u = sp.symbols("x1 x2 u")
    tanh = nn.Sequential(nn.Linear(2, 1, bias=False, dtype=torch.float64), nn.Tanh())
    assert "Tanh" in closed_loop(tanh, _vdp())
    pend = certify.Plant((x1, x2), (u,), [x2, -sp.sin(x1) - x2 + u])
    assert "not a polynomial" in closed_loop(_zero(), pend)
    damped = certify.Plant((x1, x2), (u,), [x2, -x1 - 0.1 * x2 + u])
    assert closed_loop(_zero(), damped)[1].as_dict()[(0, 1)] == -Fraction(0.1)  # the float
    V = ExactPolynomial.from_dict(("x1", "x2"), {(4, 0): 1.0, (0, 2): 1.0})
    assert "quadratic" in level_form(_zero(), _vdp(), V, BOX)


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_a_linear_controller_enters_the_loop_exactly(k):
    """ẋ₁ = x₂, ẋ₂ = u − x₁³ with u = −k x₁ − k x₂: the closed loop's polynomials."""
    x1, x2, u = sp.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [x2, u - x1**3])
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[-k, -k]], dtype=torch.float64))
    f = closed_loop(net, plant)
    assert f[0].as_dict() == {(0, 1): 1}
    assert f[1].as_dict() == {(1, 0): -k, (0, 1): -k, (3, 0): -1}


def test_a_float_coefficient_is_the_rational_it_is():
    """9.8 in a plant is the float64 number 9.8 exactly, not sympy's nearby 49/5."""
    x1, x2, u = sp.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [x2, -9.8 * x1 - x2 + 0 * u])
    f = closed_loop(_zero(), plant)
    assert f[1].as_dict()[(1, 0)] == -Fraction(9.8) != Fraction(-49, 5)
