"""The closed-loop claims (docs/sos.md, "From proof to claim"): a certificate never claims
a point its proof does not cover. Four loops whose SOS proofs were valid but whose claims
were larger — each judged against the exact solution of the ODE or
``scipy.integrate.solve_ivp``, never against the library's own ``check()``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify import CertifyOptions, Plant, Polynomial, SemialgebraicSet
from certify.errors import InvalidParameterError

x, y, u = sympy.symbols("x y u")
X, Y = Polynomial.variable("x"), Polynomial.variable("y")

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def zero_controller(n_states: int) -> nn.Sequential:
    m = nn.Linear(n_states, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        m.weight.zero_()
    return nn.Sequential(m)


def converges(rhs, z0, t_end: float = 40.0, tol: float = 1e-3) -> bool:
    """Whether solve_ivp's trajectory from ``z0`` ends within ``tol`` of the origin (a blow-up
    or a stalled integration counts as not converging)."""
    sol = solve_ivp(lambda t, z: rhs(z), (0.0, t_end), np.atleast_1d(z0), rtol=1e-9,
                    atol=1e-12, events=lambda t, z: np.abs(z).max() - 1e6)
    return sol.status == 0 and bool(np.abs(sol.y[:, -1]).max() < tol)


# ---------------------------------------------------------------- 1: region equalities


def test_region_equalities_are_not_forgotten():
    """ẋ = −x, ẏ = y with the region {y = 0} ∩ box: the decrease holds only on y = 0, yet
    {V ≤ γ} ∩ box was claimed; from (0, 0.3) the exact solution is y(t) = 0.3·eᵗ."""
    plant = Plant((x, y), (u,), [-x + 0 * u, y])
    region = SemialgebraicSet(("x", "y"), equalities=[Y], boxes={"x": (-1, 1), "y": (-1, 1)})
    c = certify.certify(zero_controller(2), plant, task="roa", region=region, options=SINGLE)
    assert abs(0.3 * math.exp(5.0)) > 1.0  # the exact solution leaves the box by t = 5
    assert not converges(lambda z: np.array([-z[0], z[1]]), [0.0, 0.3])
    assert not c.certified and "equalities" in c.reason
    assert c.gamma is None and c.area is None


def test_plant_equalities_are_not_forgotten():
    """The same with the manifold y = x² stated as a plant equality: ẋ = −x, ẏ = y is not
    attracted to it, and the point (0, 0.3) (off it) diverges."""
    plant = Plant((x, y), (u,), [-x + 0 * u, y], equalities=[y - x**2],
                  region={"x": (-1, 1), "y": (-1, 1)})
    c = certify.certify(zero_controller(2), plant, task="roa", options=SINGLE)
    assert not converges(lambda z: np.array([-z[0], z[1]]), [0.0, 0.3])
    assert not c.certified and "equalities" in c.reason


# ---------------------------------------------------------------- 2: a dropped inequality


def test_high_degree_region_inequality_is_kept_by_the_level_set():
    """ẋ = −x + x³ on [−3, 3] ∩ {0.5⁶ − x⁶ ≥ 0}, ``multiplier_degree=8``: the decrease uses
    the degree-6 inequality, so {V ≤ γ} must stay in |x| ≤ 0.5. The exact solution
    x(t) = x₀/√(x₀² + (1 − x₀²)e^{2t}) converges for |x₀| < 1 and blows up for |x₀| > 1
    (from −2.99 at t = ½ ln(x₀²/(x₀² − 1)) ≈ 0.06)."""
    plant = Plant((x,), (u,), [-x + x**3 + 0 * u])
    region = SemialgebraicSet(("x",), inequalities=[0.5**6 - X**6], boxes={"x": (-3, 3)})
    c = certify.certify(zero_controller(1), plant, task="roa", region=region,
                        options=CertifyOptions(method="single", multiplier_degree=8))
    assert c.certified, c.reason
    grid = np.linspace(-2.99, 2.99, 599)[:, None]
    level = grid[c.lyapunov(grid) <= c.gamma, 0]  # the level set itself, not only contains
    claimed = grid[c.contains(grid), 0]
    assert len(claimed) > 0 and np.abs(level).max() <= 0.5 and np.abs(claimed).max() <= 0.5
    assert 0.5 * math.log(2.99**2 / (2.99**2 - 1)) < 0.07  # the blow-up time from −2.99
    assert not converges(lambda z: -z + z**3, [-2.99])
    for x0 in claimed[:: max(1, len(claimed) // 15)]:
        exact = x0 / math.sqrt(x0 * x0 + (1 - x0 * x0) * math.exp(2 * 30.0))
        assert abs(exact) < 1e-6 and converges(lambda z: -z + z**3, [x0])
    assert c.volume < 1.03  # a Monte Carlo estimate of the measure of a subset of [−0.5, 0.5]


# ---------------------------------------------------------------- 3: the equilibrium


def test_region_that_excludes_the_equilibrium_is_refused():
    """ẋ = x − x³ on [−3, 3] ∩ {x² ≥ 2.25}: the origin is unstable (the exact solution
    x(t) = x₀eᵗ/√(1 − x₀² + x₀²e^{2t}) tends to ±1), yet "stability" was certified."""
    plant = Plant((x,), (u,), [x - x**3 + 0 * u])
    region = SemialgebraicSet(("x",), inequalities=[X * X - 2.25], boxes={"x": (-3, 3)})
    x0 = 1e-3
    exact = x0 * math.exp(20.0) / math.sqrt(1 - x0 * x0 + x0 * x0 * math.exp(40.0))
    assert abs(exact - 1.0) < 1e-6 and not converges(lambda z: z - z**3, [x0])
    for task in ("stability", "roa"):
        c = certify.certify(zero_controller(1), plant, task=task, region=region)
        assert not c.certified and "equilibrium" in c.reason and "strictly" in c.reason


def test_equilibrium_on_a_region_boundary_is_refused():
    """{x ≥ 0}: the origin lies on the boundary, so no neighbourhood of it is covered."""
    plant = Plant((x,), (u,), [-x + 0 * u])
    region = SemialgebraicSet(("x",), inequalities=[X], boxes={"x": (-1, 1)})
    c = certify.certify(zero_controller(1), plant, region=region)
    assert not c.certified and "strictly" in c.reason


# ---------------------------------------------------------------- 4: epsilon


@pytest.mark.parametrize("eps", [0.0, -0.0, -1e-3, -1.0, math.nan, math.inf, 1e-300])
def test_epsilon_that_makes_no_margin_is_refused(eps):
    """The centre ẋ = y, ẏ = −x (exact solution a rotation: |z(t)| = |z₀|, never 0) and the
    source ẋ = x/8, ẏ = y/8 (|z(t)| = |z₀|e^{t/8}) were certified with ε ≤ 0."""
    centre = Plant((x, y), (u,), [y + 0 * u, -x], region={"x": (-1, 1), "y": (-1, 1)})
    source = Plant((x, y), (u,), [x / 8 + 0 * u, y / 8], region={"x": (-1, 1), "y": (-1, 1)})
    t = np.linspace(0.0, 30.0, 7)
    assert np.allclose(np.hypot(0.5 * np.cos(t), -0.5 * np.sin(t)), 0.5)  # the exact centre
    assert not converges(lambda z: np.array([z[1], -z[0]]), [0.5, 0.0])
    assert not converges(lambda z: z / 8, [0.1, 0.1])
    for plant in (centre, source):
        with pytest.raises(InvalidParameterError, match="epsilon"):
            certify.certify(zero_controller(2), plant, task="roa",
                            options=CertifyOptions(method="single", epsilon=eps))
        with pytest.raises(InvalidParameterError, match="epsilon"), \
                pytest.warns(DeprecationWarning):
            certify.certify(zero_controller(2), plant, task="roa", epsilon=eps)


def test_centre_is_not_certified_with_a_positive_epsilon():
    centre = Plant((x, y), (u,), [y + 0 * u, -x], region={"x": (-1, 1), "y": (-1, 1)})
    c = certify.certify(zero_controller(2), centre, task="roa", options=SINGLE)
    assert not c.certified and c.gamma is None


# ---------------------------------------------------------------- the loop's equilibrium


def test_controller_output_off_the_equilibrium_input_says_so():
    """u = −3x + 0.1 on ẋ = x + u: the loop's equilibrium is x = 0.05, not the origin."""
    plant = Plant((x,), (u,), [x + u], region={"x": (-1, 1)})
    net = nn.Sequential(nn.Linear(1, 1, dtype=torch.float64))
    with torch.no_grad():
        net[0].weight.fill_(-3.0)
        net[0].bias.fill_(0.1)
    assert not converges(lambda z: z - 3 * z + 0.1, [0.5])  # it settles at 0.05, not 0
    c = certify.certify(net, plant, task="roa", options=SINGLE)
    assert not c.certified
    assert "output at the equilibrium" in c.reason and "bias" in c.reason
    with torch.no_grad():
        net[0].bias.zero_()
    fixed = certify.certify(net, plant, task="roa", options=SINGLE)
    assert fixed.certified, fixed.reason
