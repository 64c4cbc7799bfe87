"""Rtanh pre-activations substituted out of quadratic programs (certify.roa.elimination):
the substituted sectors hold on the network's forward passes, the program shrinks to the
tanh network's size, and the certificate is validated as before."""

from __future__ import annotations

import numpy as np
import torch

import certify
from certify.benchmarks import load_controller
from certify.bounds.model import flatten
from certify.loops import plants
from certify.loops.loop import Loop, region_and_box
from certify.roa.elimination import eliminate_rtanh_pre, reduce_quadratic
from certify.roa.options import CertifyOptions

BOX = {"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def _loop(name: str) -> Loop:
    net, plant = load_controller(name), plants.pendulum()
    reg, box = region_and_box(BOX, plant)
    return Loop(net, plant, reg, box, 2, "interval", "substitute")


def _forward(loop: Loop, n: int = 2000) -> dict[str, np.ndarray]:
    """Every exported variable at n forward passes over the box (the network's graph)."""
    rng = np.random.default_rng(0)
    z = rng.uniform([-0.3, -0.6], [0.3, 0.6], (n, 2))
    vals = {"theta": z[:, 0], "omega": z[:, 1]}
    a = torch.tensor(z)
    with torch.no_grad():
        for k, (_, m) in enumerate(flatten(loop.net)):
            b = m(a)
            for i in range(b.shape[1]):
                vals[f"layer{k}.neuron{i}.post"] = b[:, i].numpy()
                if i < a.shape[1]:
                    vals[f"layer{k}.neuron{i}.pre"] = a[:, i].numpy()
            a = b
    return vals


def test_substituted_sectors_hold_on_forward_passes_and_drop_the_pre_variables() -> None:
    loop = _loop("paper-pendulum-rtanh")
    before = len(loop.vars)
    gone = eliminate_rtanh_pre(loop)
    assert len(gone) == 25 and len(loop.vars) == before - 25
    assert len(loop.vars) == len(_loop("paper-pendulum-tanh").vars)
    for g, _, _ in loop.equalities + loop.inequalities + loop.box_ineqs:
        assert not set(gone) & {v for v, u in zip(g.vars, g.exponents.any(axis=0),
                                                   strict=True) if u}
    vals = _forward(loop)
    sectors = [(g, err) for g, err, lab in loop.inequalities if "over w·x + b" in lab]
    assert len(sectors) == 25
    for g, err in sectors:
        cols = {v: vals[v] for v in g.vars}
        slack = np.asarray(err.evaluate({v: np.abs(vals[v]) for v in err.vars})) \
            if err.n_terms else 0.0
        assert np.all(np.asarray(g.evaluate(cols)) + slack >= -1e-12)


def test_only_quadratic_programs_are_reduced() -> None:
    loop = _loop("paper-pendulum-rtanh")
    assert reduce_quadratic(loop, CertifyOptions(multiplier_degree=4)) == []
    assert len(reduce_quadratic(loop, CertifyOptions())) == 25


def test_rtanh_loop_certifies_at_the_tanh_loop_size() -> None:
    net = load_controller("paper-pendulum-rtanh")
    cert = certify.certify(net, plants.pendulum(), task="roa", region=BOX, options=SINGLE)
    assert cert.certified and len(cert.check(1000)) == 0
    tanh = certify.certify(load_controller("paper-pendulum-tanh"), plants.pendulum(),
                           task="roa", region=BOX, options=SINGLE)
    assert cert.details["variables"] == tanh.details["variables"]
    assert max(cert.details["blocks"]) == max(tanh.details["blocks"])
