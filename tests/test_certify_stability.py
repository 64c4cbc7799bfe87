"""certify(model, plant) (issue 8, item 2): known-stable loops are certified, known-unstable
ones are refused with a reason (never certified), bad input raises specific errors."""

from __future__ import annotations

import numpy as np
import paper_pendulum
import pytest
import sympy
import torch
from torch import nn

import certify
from certify import Plant, plants
from certify.errors import DimensionError, EmptySetError, InvalidParameterError, NotPolynomialError
from torch_ratnn import Rtanh

x, u = sympy.symbols("x u")

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def linear(weights, bias=False) -> nn.Linear:
    w = torch.tensor(weights, dtype=torch.float64)
    m = nn.Linear(w.shape[1], w.shape[0], bias=bias, dtype=torch.float64)
    with torch.no_grad():
        m.weight.copy_(w)
    return m


def discrete_scalar() -> Plant:
    """x⁺ = 1.2 x + 0.1 u: unstable without control; 6/5 and 1/10 are not float64."""
    return Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                 time="discrete", region={"x": (-2.0, 2.0)})


def test_linear_controller_discrete_roa():
    c = certify.certify(nn.Sequential(linear([[-5.0]])), discrete_scalar(), task="roa",
                        options=SINGLE)
    assert c.certified, c.reason
    assert c.solutions["lyapunov"].validated and c.gamma >= 1.0
    assert c.volume == pytest.approx(4.0, rel=0.02)  # the whole box [−2, 2]
    assert len(c.check(500)) == 0
    assert "rounding" in c.details["coefficients"]


def test_small_rtanh_network_discrete():
    net = nn.Sequential(linear([[1.0]]), Rtanh(), linear([[-5.0]]))
    c = certify.certify(net, discrete_scalar(), task="roa", region={"x": (-1.0, 1.0)},
                        options=SINGLE)
    assert c.certified, c.reason
    assert len(c.check(500)) == 0
    exact = certify.certify(net, discrete_scalar(), region={"x": (-1.0, 1.0)},
                            options=certify.CertifyOptions(multiplier_degree=4))
    assert exact.certified, exact.reason and exact.details["program_degree"] == 4


def test_continuous_linear_and_refusals():
    plant = Plant((x,), (u,), [x + u], region={"x": (-2.0, 2.0)})
    good = certify.certify(nn.Sequential(linear([[-3.0]])), plant)
    assert good.certified, good.reason
    wrong_sign = certify.certify(nn.Sequential(linear([[3.0]])), plant, task="roa", options=SINGLE)
    assert not wrong_sign.certified and wrong_sign.reason and wrong_sign.gamma is None
    weak = Plant((x,), (u,), [x + u], region={"x": (-2.0, 2.0)}, input_saturation=(-0.5, 0.5))
    refused = certify.certify(nn.Sequential(linear([[-3.0]])), weak, task="roa", options=SINGLE)
    assert refused.details["saturated"] and not refused.certified and refused.reason


def test_unstable_discrete_loop_is_refused():
    c = certify.certify(nn.Sequential(linear([[0.5]])), discrete_scalar(), task="roa",
                        options=SINGLE)
    assert not c.certified and "no validated Lyapunov function" in c.reason
    with pytest.raises(ValueError, match="no certified level set"):
        c.contains([[0.0]])


def test_paper_1d_system_with_rational_controller():
    net = nn.Sequential(linear([[0.25]]), Rtanh(), linear([[-20.0]]))
    c = certify.certify(net, plants.one_dimensional(), task="roa", region={"z": (-8.0, 8.0)},
                        options=SINGLE)
    assert c.certified, c.reason
    assert c.details["saturated"] and c.volume == pytest.approx(16.0, rel=0.05)
    assert len(c.check(300, steps=400, dt=0.05)) == 0


def test_paper_3d_system_with_rational_controller():
    net = nn.Sequential(linear(np.eye(3).tolist()), Rtanh(), linear([[1.0, 0.0, -2.0]]))
    c = certify.certify(net, plants.three_dimensional(), task="roa", options=SINGLE)
    assert c.certified, c.reason
    assert not c.details["saturated"]  # |u| ≤ 3 on the unit ball: saturation inactive
    assert c.gamma > 0 and c.volume > 0
    assert len(c.check(200, steps=300, dt=0.05)) == 0


def test_discrete_pendulum_enclosure_with_saturated_linear_controller():
    net = nn.Sequential(linear([[-1.70411188, -0.78955656]]))  # LQR gain of the Euler model
    p = plants.yin_pendulum()
    c = certify.certify(net, p, task="roa", region={"theta": (-0.35, 0.35),
                                                    "omega": (-0.7, 0.7)}, options=SINGLE)
    assert c.certified, c.reason
    assert c.details["saturated"] and not c.model.exact
    assert 0.1 < c.area <= 0.35 * 0.7 * 4
    assert len(c.check(1000)) == 0
    assert c.contains([[0.0, 0.0]])[0] and not c.contains([[0.34, 0.69]])[0]
    np.testing.assert_allclose(c.lyapunov(np.zeros((1, 2))), 0.0, atol=1e-12)


def test_bad_input():
    plant = discrete_scalar()
    with pytest.raises(DimensionError, match="2 inputs"):
        certify.certify(nn.Sequential(linear([[1.0, 1.0]])), plant)
    with pytest.raises(DimensionError, match="2 outputs"):
        certify.certify(nn.Sequential(linear([[1.0], [1.0]])), plant)
    with pytest.raises(InvalidParameterError, match="float32"):
        certify.certify(nn.Sequential(nn.Linear(1, 1, bias=False)), plant)
    with pytest.raises(EmptySetError, match="empty"):
        certify.certify(nn.Sequential(linear([[-5.0]])), plant, region={"x": (1.0, -1.0)})
    free = Plant((x,), (u,), [x + u])
    with pytest.raises(EmptySetError, match="bounded region"):
        certify.certify(nn.Sequential(linear([[-5.0]])), free)
    odd = Plant((x,), (u,), [sympy.tanh(x) + u], region={"x": (-1.0, 1.0)})
    with pytest.raises(NotPolynomialError, match="tanh"):
        certify.certify(nn.Sequential(linear([[-5.0]])), odd)
    with pytest.raises(ValueError, match="task"):
        certify.certify(nn.Sequential(linear([[-5.0]])), plant, task="reach")


def test_continuous_pendulum_with_sin_certifies_by_taylor_enclosure():
    """ω̇ = (m g l sin θ − μ ω + sat(u))/(m l²), a controller reading θ (issue: the recast
    into sin/cos states had a curve of equilibria, so no program was feasible): sin θ is
    enclosed, the ROA certifies, and solve_ivp from the certified set converges."""
    from scipy.integrate import solve_ivp

    plant = plants.pendulum(time="continuous")
    net = nn.Sequential(nn.Linear(2, 4, bias=False, dtype=torch.float64), nn.Tanh(),
                        nn.Linear(4, 1, bias=False, dtype=torch.float64))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]))
        net[2].weight.copy_(torch.tensor([[-3.0, -0.6, 0.0, 0.0]]))
    c = certify.certify(net, plant, task="roa", region={"theta": (-0.5, 0.5),
                                                        "omega": (-1.0, 1.0)}, options=SINGLE)
    assert c.certified, c.reason
    assert c.model.enclosures and not c.model.recast

    for z in c.sample(10, seed=2):
        sol = solve_ivp(paper_pendulum.ode(net), (0, 20), z, rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3
