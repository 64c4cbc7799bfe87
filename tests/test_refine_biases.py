"""Networks with biases through refinement (docs/certify.md, "Networks with biases"): π(0)
is evaluated in exact rationals; an exact fixed point is the origin, an inexact one is the
unique equilibrium of the local ellipsoid (contraction), said in the claim; a large offset is
refused. Checked by scipy's solve_ivp on the paper's pendulum (tests/paper_pendulum.py)."""

import numpy as np
import paper_pendulum
import pytest
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.loops.plants import pendulum
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.local import exact_equilibrium

BOX = {"theta": (-1.5, 1.5), "omega": (-4.0, 4.0)}
K = torch.tensor([[-3.0, -0.6]], dtype=torch.float64)
OPTS = RefineOptions(candidate="local", grid=16, max_depth=10, max_cells=40_000)


def _twin() -> nn.Linear:
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(K)
    return net


def _biased(extra: float, subtract: bool = True, c: float = 2.0) -> nn.Sequential:
    """½relu(Kx + c) − ½relu(−Kx + c) = Kx for |Kx| ≤ c (so sat₁ of it is the twin's
    sat₁(Kx)), plus ``extra``·relu(0.1), then the last bias less the float π(0)."""
    f64 = torch.float64
    net = nn.Sequential(nn.Linear(2, 3, dtype=f64), nn.ReLU(), nn.Linear(3, 1, dtype=f64))
    with torch.no_grad():
        net[0].weight.copy_(torch.cat([K, -K, torch.zeros(1, 2, dtype=f64)]))
        net[0].bias.copy_(torch.tensor([c, c, 0.1], dtype=f64))
        net[2].weight.copy_(torch.tensor([[0.5, -0.5, extra]], dtype=f64))
        net[2].bias.zero_()
        if subtract:
            net[2].bias -= net(torch.zeros(1, 2, dtype=f64))[0]
    return net


def _converges(net: nn.Module, z: np.ndarray) -> bool:
    sol = solve_ivp(paper_pendulum.ode(net), (0, 20), z, rtol=1e-8, atol=1e-10)
    return bool(np.abs(sol.y[:, -1]).max() < 1e-3)


@pytest.fixture(scope="module")
def twin_area() -> float:
    c = refined_roa(_twin(), pendulum(time="continuous"), BOX, OPTS)
    assert c.certified, c.reason
    return c.area


def test_biases_with_an_exact_zero_certify_as_the_bias_free_twin(twin_area):
    plant = pendulum(time="continuous")
    net = _biased(0.0)
    assert exact_equilibrium(net, plant) is None  # ½·2 − ½·2 = 0 in rationals
    c = refined_roa(net, plant, BOX, OPTS)
    assert c.certified, c.reason
    assert c.area >= twin_area
    assert "equilibrium_box" not in c.details and "not exactly the origin" not in c.reason
    assert all(_converges(net, z) for z in c.sample(10, seed=2))


def test_subtracted_pi0_certifies_the_equilibrium_near_the_origin(twin_area):
    plant = pendulum(time="continuous")
    net = _biased(0.3)  # 0.3·0.1 − fl(0.3·0.1) ≠ 0: π(0) = 0 in floats only
    why = exact_equilibrium(net, plant)
    assert why is not None and "π(z*)" in why
    c = certify.certify(net, plant, task="roa", region=BOX,
                        options=certify.CertifyOptions(refine=OPTS))
    assert c.certified and c.details["method"] == "refinement", c.reason
    assert c.area >= twin_area
    assert "unique equilibrium" in c.reason and max(c.details["equilibrium_box"].values()) < 1e-6
    ok, msg = c.proof.verify(net, plant)
    assert ok, msg
    assert all(_converges(net, z) for z in c.sample(10, seed=3))


def test_a_large_offset_is_refused_and_a_proof_does_not_transfer_to_it():
    """π(0) = 0.3 (the bias not subtracted): the loop's equilibrium is θ_e ≈ −0.4, far from
    the origin; nothing about the origin may be claimed."""
    plant = pendulum(time="continuous")
    bad = _biased(3.0, subtract=False)
    c = refined_roa(bad, plant, BOX, OPTS)
    assert not c.certified and "offset" in c.reason
    good = _biased(0.3)
    proof = refined_roa(good, plant, BOX, OPTS).proof
    ok, msg = proof.verify(bad, plant)
    assert not ok


def test_the_single_program_uses_the_phases_the_box_fixes():
    """On θ, ω ±0.01 every ReLU of the biased twin is active, so its export is the affine
    controller Kx (φ − v = 0 per neuron) and one SOS program certifies it as it does the
    bias-free twin (with the three ReLU constraints per neuron it was infeasible)."""
    plant = pendulum(time="continuous")
    box = {"theta": (-0.01, 0.01), "omega": (-0.01, 0.01)}
    single = certify.CertifyOptions(method="single")
    for net in (_twin(), _biased(0.0)):
        c = certify.certify(net, plant, task="roa", region=box, options=single)
        assert c.certified, c.reason
        for z in c.sample(5, seed=4):
            assert _converges(net, z)
