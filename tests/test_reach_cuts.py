"""Rtanh neurons' lines and local sectors (certify.bounds.neuron_cuts) and the degree-2 reachable
sets they allow (the paper's pendulum with its Rtanh controller, Fig. ReachRationalAF)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import certify
from certify.benchmarks import load_controller
from certify.bounds.neuron_cuts import rtanh_cuts, without_cut_equalities
from certify.encode import export
from certify.reachability.reach import propagate, reach
from torch_ratnn import Rtanh


def _net() -> nn.Sequential:
    torch.manual_seed(1)
    return nn.Sequential(nn.Linear(2, 4, dtype=torch.float64), Rtanh(),
                         nn.Linear(4, 3, dtype=torch.float64), Rtanh(),
                         nn.Linear(3, 1, dtype=torch.float64))


def _values(net: nn.Sequential, x: torch.Tensor) -> dict[str, np.ndarray]:
    """``layer{k}.neuron{i}.pre`` / ``.post`` of every Rtanh module ``k`` at the inputs."""
    out, h = {}, x
    for k, m in enumerate(net):
        nxt = m(h)
        if isinstance(m, Rtanh):
            for i in range(h.shape[1]):
                out[f"layer{k}.neuron{i}.pre"] = h[:, i].detach().numpy()
                out[f"layer{k}.neuron{i}.post"] = nxt[:, i].detach().numpy()
        h = nxt
    return out


@pytest.mark.parametrize("box", [[(-2.0, 2.0), (-1.0, 3.0)], [(0.5, 0.7), (1.0, 1.2)]])
def test_cuts_hold_on_sampled_forward_passes_and_are_tight(box):
    """Every cut is ≥ 0 at 20 000 true forward passes (box corners included) over a box
    around 0 and one away from it; each is nearly active somewhere (not vacuous); a sector
    with α raised by 1 % is violated (the check can fail)."""
    net = _net()
    S = export(net, box, bounds="linear")
    cuts = rtanh_cuts(S)
    assert cuts is not None and len(cuts.inequalities) == 3 * 7
    rng = np.random.default_rng(0)
    lo, hi = np.array(box).T
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(2, -1).T
    x = torch.from_numpy(np.vstack([corners, rng.uniform(lo, hi, (20_000, 2))]))
    vals = _values(net, x)
    for g, label in zip(cuts.inequalities, cuts.inequality_labels, strict=True):
        y = g.evaluate({v: vals[v] for v in g.vars})
        scale = 1 + np.abs(y).max()
        assert y.min() >= -1e-12 * scale, label
        assert y.min() <= 0.05 * scale, label
    # a wrong sector: α 1 % above 4/(M² + 4) on the first neuron's box
    name = "layer1.neuron0"
    v, phi = vals[f"{name}.pre"], vals[f"{name}.post"]
    m = max(abs(b) for b in S.boxes[f"{name}.pre"])
    a, b = 1.01 * 4 / (m * m + 4), 1.0
    assert ((phi - a * v) * (b * v - phi)).min() < 0


def test_equalities_are_dropped_only_below_their_degree():
    S = export(_net(), [(-1.0, 1.0), (-1.0, 1.0)], bounds="linear")
    T = S.intersect(rtanh_cuts(S))
    rtanh = sum(lab.endswith(": Rtanh") for lab in T.equality_labels)
    assert rtanh == 7
    assert without_cut_equalities(T, 4) is T
    low = without_cut_equalities(T, 2)
    assert not any(lab.endswith(": Rtanh") for lab in low.equality_labels)
    assert len(low.equalities) == len(T.equalities) - 7
    assert without_cut_equalities(S, 2) is S  # no cuts: nothing dropped (the engine refuses)


def test_paper_pendulum_rtanh_at_degree_two_is_sound_and_beats_reach_lp():
    """One step of the paper's pendulum with the trained Rtanh controller at Psatz degree 2:
    every facet validated, 10⁴ sampled trajectories inside, never looser than Reach-LP with
    the box template, and with 8 directions well inside Reach-LP's box. (Reach-LP shares the
    step's plant model: since sin θ is enclosed about the box's midpoint, its step-1 box is
    within 6 % of the sampled one, and the SOS box equals it to rounding.)"""
    plant = certify.loops.plants.pendulum()
    net = load_controller("paper-pendulum-rtanh")
    x0 = [(0.4, 0.5), (0.4, 0.5)]
    lin = propagate(net, plant, x0, 1).areas()[1]
    r = reach(net, plant, x0, 1, degree=2, executor="serial", progress=False)
    assert r.validated and not r.fallbacks
    assert r.check(10_000).size == 0
    assert r.areas()[1] <= lin * (1 + 1e-9)
    r8 = reach(net, plant, x0, 1, template=8, degree=2, executor="serial", progress=False)
    assert r8.validated and r8.check(10_000).size == 0
    assert r8.areas()[1] < 0.7 * lin
