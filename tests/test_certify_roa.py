"""Enlarging certified regions of attraction (issue 8): regions with affine inequalities
tighten the plant's enclosures soundly, and ``expand`` grows the certified set; unstable
loops stay refused."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import torch
from torch import nn

import certify
from certify import plants
from certify.loops.enclosure import affine_box, box_max, lp_bound
from certify.loops.loop import Loop
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

LQR = [[-1.70411188, -0.78955656]]  # LQR gain of the Euler model of Yin et al.'s pendulum
th = Polynomial.variable("theta")

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def linear(weights) -> nn.Linear:
    w = torch.tensor(weights, dtype=torch.float64)
    m = nn.Linear(w.shape[1], w.shape[0], bias=False, dtype=torch.float64)
    with torch.no_grad():
        m.weight.copy_(w)
    return m


def slab_region(theta_bar: float) -> SemialgebraicSet:
    return SemialgebraicSet(("theta", "omega"), [], [theta_bar - th, th + theta_bar],
                            {"theta": (-0.6, 0.6), "omega": (-0.7, 0.7)})


def test_lp_bound_is_an_upper_bound_and_tight():
    rng = np.random.default_rng(3)
    a, b = Polynomial.variable("a"), Polynomial.variable("b")
    boxes = {"a": (-1.0, 2.0), "b": (-1.5, 1.0)}
    rows = [0.7 - a * 0.9 - b * 0.4, 0.5 + a * 0.3 - b, 1.1 - a + b * 0.2]
    pts = rng.uniform([-1.0, -1.5], [2.0, 1.0], (200_000, 2))
    feas = np.all([r.evaluate({"a": pts[:, 0], "b": pts[:, 1]}) >= 0 for r in rows], axis=0)
    for c in ([1.0, 0.0], [-0.3, 1.0], [0.6, -0.8]):
        lin = {"a": Fraction(c[0]), "b": Fraction(c[1])}
        bound = float(lp_bound(lin, boxes, rows))
        sampled = float((pts[feas] @ np.array(c)).max())
        assert sampled <= bound <= sampled + 0.02
        assert bound <= float(box_max(lin, boxes))


def test_slab_tightens_the_enclosure():
    p = plants.yin_pendulum()
    box = {"theta": (-0.6, 0.6), "omega": (-0.7, 0.7)}
    loose = p.polynomial_model(box=box).enclosures[0]
    tight = p.polynomial_model(box=box, polytope=[0.35 - th, th + 0.35]).enclosures[0]
    assert loose.box[1] >= 0.6 and 0.35 <= tight.box[1] < 0.35 + 1e-9
    assert tight.sector[0] > loose.sector[0]  # r/θ ≥ a: a closer to 0
    import sympy

    assert affine_box(sympy.Symbol("theta"), box, [0.35 - th])[1] >= 0.35


def test_slab_region_certified_inside_the_slab():
    net = nn.Sequential(linear(LQR))
    c = certify.certify(net, plants.yin_pendulum(), task="roa", region=slab_region(0.35),
                        options=SINGLE)
    assert c.certified, c.reason
    assert c.model.enclosures[0].box[1] < 0.36
    z = c.sample(2000)
    assert len(z) == 2000 and np.abs(z[:, 0]).max() <= 0.35
    assert 0.6 < c.area < 0.7 * 1.4 and len(c.check(300)) == 0


def test_expand_grows_the_area_and_unstable_loops_stay_refused():
    p = plants.yin_pendulum()
    net = nn.Sequential(linear(LQR))
    region = {"theta": (-0.35, 0.35), "omega": (-0.7, 0.7)}
    base = certify.certify(net, p, task="roa", region=region, options=SINGLE)
    grown = certify.certify(net, p, task="roa", region=region,
                            options=certify.CertifyOptions(method="single", expand=2))
    assert base.certified and grown.certified, grown.reason
    assert grown.details["expand_rounds"] >= 1 and grown.area > base.area * 1.005
    assert len(grown.check(500)) == 0
    wrong = certify.certify(nn.Sequential(linear([[1.7, 0.79]])), p, task="roa",
                            region=slab_region(0.35), options=certify.CertifyOptions(expand=2))
    assert not wrong.certified and wrong.reason and wrong.gamma is None


def test_generalised_saturation_sector_certifies_larger_boxes():
    """With only the sector sat(v)/v ∈ [α, 1] this box is refused (infeasible, measured);
    the generalised sectors (v − sat v)(sat v − Gz) ≥ 0 certify it."""
    net = nn.Sequential(linear(LQR))
    p = plants.yin_pendulum()
    c = certify.certify(net, p, task="roa", region={"theta": (-0.6, 0.6), "omega": (-1.2, 1.2)},
                        options=SINGLE)
    assert c.certified, c.reason
    assert any("generalised saturation" in lab for _, _, lab in
               Loop(net, p, c.region, c.box, 2, "interval").inequalities)
    assert c.area > 1.5 and len(c.check(1000)) == 0
    assert c.details["size_method"].startswith("exact")
    assert abs(c.estimate_size() - c.area) < 0.02 * c.area  # Monte Carlo agrees
    weak = certify.certify(nn.Sequential(linear([[-0.2, -0.05]])), p, task="roa",
                           region={"theta": (-0.6, 0.6), "omega": (-1.2, 1.2)}, options=SINGLE)
    assert not weak.certified and weak.reason  # too weak a gain: θ = 0 is not stabilised


def test_plot_of_a_one_state_loop_draws_the_interval():
    import matplotlib

    matplotlib.use("Agg")
    import sympy

    x, u = sympy.symbols("x u")
    plant = certify.Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                          time="discrete", region={"x": (-2.0, 2.0)})
    c = certify.certify(nn.Sequential(linear([[-5.0]])), plant, task="roa", options=SINGLE)
    assert c.certified, c.reason
    ax = c.plot(trajectories=5, steps=20)
    assert len(ax.lines) == 5 and ax.get_ylabel() == "x"
    (band,) = ax.patches
    y0, y1 = band.get_y(), band.get_y() + band.get_height()
    assert -2.0 <= y0 < -1.9 and 1.9 < y1 <= 2.0  # the certified [−2, 2]


def test_network_degree_keeps_quartic_programs_small():
    import sympy

    from torch_ratnn import Rtanh

    x, u = sympy.symbols("x u")
    plant = certify.Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                          time="discrete", region={"x": (-1.0, 1.0)})
    net = nn.Sequential(linear([[1.0], [0.5]]), Rtanh(), linear([[-4.0, -2.0]]))
    full = certify.certify(net, plant, task="roa",
                           options=certify.CertifyOptions(method="single", lyapunov_degree=4))
    small = certify.certify(net, plant, task="roa",
                            options=certify.CertifyOptions(lyapunov_degree=4, network_degree=2))
    assert full.certified and small.certified, (full.reason, small.reason)
    assert max(small.details["blocks"]) < max(full.details["blocks"])
    assert small.V.degree == 4 and len(small.check(300)) == 0
    bad = nn.Sequential(linear([[1.0], [0.5]]), Rtanh(), linear([[0.4, 0.2]]))
    refused = certify.certify(bad, plant, task="roa",
                              options=certify.CertifyOptions(lyapunov_degree=4, network_degree=2))
    assert not refused.certified and refused.reason


def test_term_sparse_decrease_is_smaller_and_still_refuses_unstable_loops():
    import sympy

    from torch_ratnn import Rtanh

    x, u = sympy.symbols("x u")
    plant = certify.Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                          time="discrete", region={"x": (-1.0, 1.0)})

    def net(out: list[list[float]]) -> nn.Sequential:
        return nn.Sequential(linear([[1.0], [0.5]]), Rtanh(), linear([[1.0, 0.5], [0.3, 1.0]]),
                             Rtanh(), linear(out))

    full = certify.certify(net([[-3.0, -2.0]]), plant, task="roa",
                           options=certify.CertifyOptions(method="single", lyapunov_degree=4))
    sparse = certify.certify(net([[-3.0, -2.0]]), plant, task="roa",
                             options=certify.CertifyOptions(lyapunov_degree=4, terms="sparse"))
    assert full.certified and sparse.certified, (full.reason, sparse.reason)
    assert max(sparse.details["blocks"]) < max(full.details["blocks"])
    assert len(sparse.check(300)) == 0
    refused = certify.certify(net([[0.4, 0.2]]), plant, task="roa",
                              options=certify.CertifyOptions(lyapunov_degree=4, terms="sparse"))
    assert not refused.certified and refused.reason
