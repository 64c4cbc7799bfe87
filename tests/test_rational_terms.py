"""Rational plant terms p/q in the polynomial model, in reach and in the single SOS program
(docs/certify.md, "Rational plant terms"; docs/reach.md): 1/q enclosed by a Taylor
polynomial with a boxed remainder over q's range, which must stay off 0; a q that may vanish
is refused with where. Checked against true maps written out here in numpy and scipy's
solve_ivp."""

import numpy as np
import pytest
import sympy as sp
import torch
from published_maps import cartpole_step
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.benchmarks import load_published
from certify.errors import NotPolynomialError
from certify.loops.plant import Plant
from certify.reachability.reach import reach

TH, OM, U = sp.symbols("theta omega u")
X1, X2 = sp.symbols("x1 x2")


def _inertia_pendulum(dt: float = 0.05) -> Plant:
    """θ̈ = (m g l sin θ − μ ω + sat(u))/(m l² (1 + ½ sin²θ)), explicit Euler."""
    m, ln, mu, g = sp.Rational(3, 20), sp.Rational(1, 2), sp.Rational(1, 2), 10
    acc = (m * g * ln * sp.sin(TH) - mu * OM + U) / (m * ln**2 * (1 + sp.sin(TH) ** 2 / 2))
    return Plant((TH, OM), (U,), [OM, acc], time="continuous",
                 input_saturation=(-1.0, 1.0)).euler(sp.Rational(dt))


def _inertia_step(z: np.ndarray, u: np.ndarray, dt: float = 0.05) -> np.ndarray:
    th, om = z.T
    acc = (0.15 * 10 * 0.5 * np.sin(th) - 0.5 * om + np.clip(u, -1, 1)) / (
        0.15 * 0.25 * (1 + np.sin(th) ** 2 / 2))
    return np.stack([th + dt * om, om + dt * acc], 1)


def test_the_reciprocal_enclosure_holds_at_the_true_values():
    pm = _inertia_pendulum().polynomial_model({"theta": (-1.0, 1.0), "omega": (-3.0, 3.0)})
    inv = [e for e in pm.enclosures if e.term.startswith("1/")]
    sin = [e for e in pm.enclosures if e.term == "sin(theta)"]
    assert len(inv) == 1 and len(sin) == 1
    th = np.linspace(-1, 1, 2001)
    r_sin = np.sin(th) - sp.lambdify(TH, sin[0].taylor)(th)
    q_model = sp.lambdify((TH, sp.Symbol(sin[0].remainder)), inv[0].argument)(th, r_sin)
    q_true = 0.15 * 0.25 * (1 + np.sin(th) ** 2 / 2)
    assert np.allclose(q_model, q_true, rtol=1e-14, atol=0)
    assert inv[0].box[0] <= q_true.min() and q_true.max() <= inv[0].box[1]
    r = 1 / q_true - sp.lambdify((TH, sp.Symbol(sin[0].remainder)), inv[0].taylor)(th, r_sin)
    d = q_true - inv[0].center
    a, b = inv[0].sector
    assert np.all(np.abs(r) <= inv[0].bound)
    assert np.all((r - a * d >= -1e-12) & (b * d - r >= -1e-12))
    at_eq = float(inv[0].taylor.subs({TH: 0, sp.Symbol(sin[0].remainder): 0}))
    assert at_eq == pytest.approx(80 / 3, rel=1e-14)  # T(q*) = 1/q*: r vanishes at z*


def test_a_reach_step_with_a_rational_term_holds_every_true_successor():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 4, dtype=torch.float64), nn.Tanh(),
                        nn.Linear(4, 1, dtype=torch.float64))
    x0 = {"theta": (0.3, 0.5), "omega": (-0.2, 0.0)}
    r = reach(net, _inertia_pendulum(), x0, 2, executor="serial", progress=False)
    facets = sum(len(p.inequalities()) for p in r.polytopes[1:])
    assert len(r.fallbacks) <= facets // 4  # the SOS bounds hold the rational model
    rng = np.random.default_rng(3)
    z = rng.uniform([0.3, -0.2], [0.5, 0.0], (3000, 2))
    for t in (1, 2):
        with torch.no_grad():
            u = net(torch.from_numpy(z)).numpy()[:, 0]
        z = _inertia_step(z, u)
        assert r.polytopes[t].contains(z).all()
    box = r.polytopes[2].box()
    assert box["omega"][1] - box["omega"][0] < 1.0  # a set, not the whole plane


def _rational_loop(gain: tuple[float, float]) -> tuple[nn.Module, Plant]:
    """ẋ₁ = x₂, ẋ₂ = (−x₁ − x₂ + u)/(1 + x₁²/4), u = k·x."""
    plant = Plant((X1, X2), (U,), [X2, (-X1 - X2 + U) / (1 + X1**2 / 4)], time="continuous")
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([gain], dtype=torch.float64))
    return net, plant


def _rhs(gain):
    def f(_t, z):
        u = gain[0] * z[0] + gain[1] * z[1]
        return [z[1], (-z[0] - z[1] + u) / (1 + z[0] ** 2 / 4)]
    return f


def test_the_single_program_certifies_a_rational_loop_whose_claim_converges():
    net, plant = _rational_loop((-1.0, -1.0))
    c = certify.certify(net, plant, task="roa", region=[(-1, 1), (-1, 1)],
                        options=certify.CertifyOptions(method="single"))
    assert c.certified, c.reason
    assert c.area > 1.0
    for z0 in c.sample(20, seed=2):
        sol = solve_ivp(_rhs((-1.0, -1.0)), (0, 40), z0, rtol=1e-9, atol=1e-12)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_the_single_program_with_sin_inside_the_denominator():
    """The continuous pendulum with the rational inertia m l²(1 + ½ sin²θ), u = −2θ − ½ω
    (no saturation) on [−½, ½] × [−1, 1]: sin θ is enclosed inside q as well."""
    m, ln, mu, g = sp.Rational(3, 20), sp.Rational(1, 2), sp.Rational(1, 2), 10
    acc = (m * g * ln * sp.sin(TH) - mu * OM + U) / (m * ln**2 * (1 + sp.sin(TH) ** 2 / 2))
    plant = Plant((TH, OM), (U,), [OM, acc], time="continuous")
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[-2.0, -0.5]], dtype=torch.float64))
    c = certify.certify(net, plant, task="roa", region=[(-0.5, 0.5), (-1, 1)],
                        options=certify.CertifyOptions(method="single"))
    assert c.certified and c.area > 0.5, c.reason

    def f(_t, z):
        uu = -2.0 * z[0] - 0.5 * z[1]
        return [z[1], (0.15 * 10 * 0.5 * np.sin(z[0]) - 0.5 * z[1] + uu) / (
            0.15 * 0.25 * (1 + np.sin(z[0]) ** 2 / 2))]

    for z0 in c.sample(15, seed=5):
        sol = solve_ivp(f, (0, 60), z0, rtol=1e-9, atol=1e-12, method="LSODA")
        assert np.abs(sol.y[:, -1]).max() < 1e-3


@pytest.mark.slow
def test_an_unstable_rational_loop_is_not_certified():
    """u = x₁ + 2x₂ makes ẋ₂ = x₂/(1 + x₁²/4): x₂ grows from any x₂ ≠ 0."""
    net, plant = _rational_loop((1.0, 2.0))
    sol = solve_ivp(_rhs((1.0, 2.0)), (0, 10), [0.0, 0.01], rtol=1e-9)
    assert abs(sol.y[1, -1]) > 1.0
    c = certify.certify(net, plant, task="roa", region=[(-1, 1), (-1, 1)],
                        options=certify.CertifyOptions(method="single"))
    assert not c.certified


def test_a_vanishing_denominator_is_refused_with_where():
    plant = Plant((X1, X2), (U,), [X2, U / (2 * X1 - 1)], time="discrete")
    with pytest.raises(NotPolynomialError, match=r"2\*x1 - 1 may vanish.*near \{'x1': 0\.49"):
        plant.polynomial_model({"x1": (-1.0, 1.0), "x2": (-1.0, 1.0)})
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with pytest.raises(NotPolynomialError, match="may vanish"):
        reach(net, plant, [(-1.0, 1.0), (-1.0, 1.0)], 1, executor="serial", progress=False)
    cont = Plant((X1, X2), (U,), [X2, U / (2 * X1 - 1)], time="continuous")
    with pytest.raises(NotPolynomialError, match="may vanish"):
        certify.certify(net, cont, task="roa", region=[(-1, 1), (-1, 1)],
                        options=certify.CertifyOptions(method="single"))
    assert plant.polynomial_model({"x1": (0.6, 1.0), "x2": (-1.0, 1.0)}).enclosures
    # (x₁ − 1)² + 1 ≥ 1, written expanded: its interval range on [−3, 3] is [−4, 17], the
    # bisection shows it off 0
    off = Plant((X1, X2), (U,), [X2, U / (X1**2 - 2 * X1 + 2)], time="discrete")
    (inv,) = off.polynomial_model({"x1": (-3.0, 3.0), "x2": (-1.0, 1.0)}).enclosures
    assert 0 < inv.box[0] <= 1 and 17 <= inv.box[1] < 17.1


def test_a_cartpole_reach_step_holds_every_true_successor():
    """Its 1/(m_c + m_p sin²θ) in reach; the facets of degree-7 objectives that no Psatz
    of the step can match fall back to their interval bounds, recorded."""
    pub = load_published("nlc-cartpole")
    lo, hi = 0.05, 0.1
    r = reach(pub.model, pub.plant, {s: (lo, hi) for s in pub.plant.states}, 1,
              executor="serial", progress=False)
    assert all(f.source == "interval" and "DegreeError" in f.status or f.validated
               for f in r.fallbacks)
    z = np.random.default_rng(4).uniform(lo, hi, (5000, 4))
    with torch.no_grad():
        F = np.clip(pub.model(torch.from_numpy(z)).numpy()[:, 0], -30, 30)
    assert r.polytopes[1].contains(cartpole_step(z, F)).all()
    box = r.polytopes[1].box()
    assert box["x_dot"][1] - box["x_dot"][0] < 0.5
