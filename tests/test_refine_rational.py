"""Rational plant terms p/q in per-cell enclosures (docs/certify.md, "Rational plant
terms"): 1/q is enclosed where q's enclosure stays off 0, a cell reaching 0 gets no bound,
and a q that vanishes on the region is refused with where. Checked on the cart-pole of the
earlier method's baseline (Yang et al. 2024, ``baselines/nlc_discrete``; its LQR gain K) and
a 2-state pendulum with a rational inertia, by numpy written out here (their formulas)."""

import numpy as np
import sympy as sp
import torch
from published_maps import cartpole_step
from torch import nn

from certify.benchmarks import load_published
from certify.bounds.batched import Enclosure
from certify.loops.plant import Plant
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.local import local_certificate


def test_reciprocal_encloses_values_and_slopes_and_is_unbounded_across_zero():
    rng = np.random.default_rng(0)
    lo = rng.uniform(-3, 3, (2000, 1))
    hi = lo + rng.uniform(0, 1, lo.shape)
    e = Enclosure.boxes(lo, hi)[0].reciprocal()
    t = lo[:, 0] + rng.uniform(0, 1, len(lo)) * (hi - lo)[:, 0]
    off = (lo[:, 0] > 0) | (hi[:, 0] < 0)
    assert np.all((e.lo[off] <= 1 / t[off]) & (1 / t[off] <= e.hi[off]))
    d = -1 / t**2
    assert np.all((e.glo[off, 0] <= d[off]) & (d[off] <= e.ghi[off, 0]))
    assert np.all(np.isneginf(e.lo[~off]) & np.isposinf(e.hi[~off])) and (~off).any()


def test_cartpole_cells_enclose_the_map_and_lemma_l_holds():
    pub = load_published("nlc-cartpole")
    cp, net, box = pub.plant, pub.model, pub.box
    b = LoopBounds(net, cp, ExactPolynomial.from_dict(cp.states, {}), box, None, 0.0, {})
    rng = np.random.default_rng(1)
    lo = rng.uniform(-1, 0.8, (1000, 4))
    hi = lo + rng.uniform(0.001, 0.2, lo.shape)
    _, _, _, h, _ = b._pipeline(Enclosure.boxes(lo, hi))
    z = lo + rng.uniform(0, 1, lo.shape) * (hi - lo)
    with torch.no_grad():
        F = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -30, 30)
    step = cartpole_step(z, F) - z
    for i in range(4):
        assert np.all((h[i].lo <= step[:, i] + 1e-12) & (step[:, i] - 1e-12 <= h[i].hi))
    assert local_certificate(b, box) is not None


def test_a_rational_inertia_certifies_and_a_vanishing_denominator_is_refused():
    """θ̈ = (m g l sin θ − μ ω + sat(u))/(m l² (1 + ½ sin²θ)) (Euler, Δt 0.02) with a
    linear gain: certified by refinement, the claim's samples converge in numpy."""
    th, om, u = sp.symbols("theta omega u")
    m, ln, mu, g = sp.Rational(3, 20), sp.Rational(1, 2), sp.Rational(1, 2), 10
    acc = (m * g * ln * sp.sin(th) - mu * om + u) / (m * ln**2 * (1 + sp.sin(th) ** 2 / 2))
    plant = Plant((th, om), (u,), [om, acc], time="continuous",
                  input_saturation=(-1.0, 1.0)).euler(sp.Rational(1, 50))
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[-2.0, -0.5]], dtype=torch.float64))
    box = {"theta": (-1.0, 1.0), "omega": (-3.0, 3.0)}
    c = refined_roa(net, plant, box, RefineOptions(candidate="local", grid=16, max_depth=12,
                                                   max_cells=40_000))
    assert c.certified and c.area > 0.5, c.reason
    z = c.sample(200, seed=1)
    for _ in range(600):
        uu = np.clip(z @ np.array([-2.0, -0.5]), -1, 1)
        a = (0.15 * 10 * 0.5 * np.sin(z[:, 0]) - 0.5 * z[:, 1] + uu) / (
            0.15 * 0.25 * (1 + np.sin(z[:, 0]) ** 2 / 2))
        z = np.stack([z[:, 0] + 0.02 * z[:, 1], z[:, 1] + 0.02 * a], 1)
        assert np.all(np.abs(z) <= [1.0, 3.0])
    assert np.abs(z).max() < 1e-4
    x = sp.Symbol("x")
    bad = Plant((x,), (u,), [x / (2 * x - 1) + u], time="discrete", input_saturation=(-1, 1))
    c = refined_roa(nn.Linear(1, 1, bias=False, dtype=torch.float64), bad, {"x": (-1.0, 1.0)})
    assert not c.certified and "2*x - 1 vanishes on the region near {'x': 0.5" in c.reason
