"""Refined regions of attraction (docs/certify.md, "Refinement"): Theorem A on cells, the
bounds-only local certificate (Lemma L), the proof's JSON and its independent re-check,
checked against simulations the library did not write (scipy's solve_ivp, numpy maps)."""

from __future__ import annotations

import json

import numpy as np
import paper_pendulum
import pytest
import sympy as sp
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.bounds.batched import Enclosure, network_enclosure
from certify.errors import InvalidParameterError
from certify.loops.plant import Plant
from certify.loops.plants import pendulum
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.proof import RefinementProof

BOX = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}


def _zero_controller(n_in: int = 2) -> nn.Module:
    net = nn.Linear(n_in, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    return net


def _vdp(sign: float = -1.0) -> Plant:
    """Reversed Van der Pol (sign −1: stable origin, unstable limit cycle) or the ordinary one
    (sign +1: unstable origin)."""
    x1, x2, u = sp.symbols("x1 x2 u")
    s = sp.Integer(int(sign))
    return Plant((x1, x2), (u,), [s * x2, s * (-x1 + (1 - x1**2) * x2) + 0 * u])


def _vdp_rhs(t, x):
    return [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]]


@pytest.fixture(scope="module")
def vdp_local():
    opts = RefineOptions(candidate="local", level_set=False, lyapunov_degree=2, grid=16,
                         max_depth=14, max_cells=60_000)  # cells only
    return refined_roa(_zero_controller(), _vdp(), BOX, opts)


def test_enclosure_contains_network_values_and_gradients():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 6, dtype=torch.float64), nn.Tanh(),
                        nn.Linear(6, 1, dtype=torch.float64), nn.Hardtanh(-0.5, 0.5))
    lo = np.array([[-0.3, 0.1], [0.5, -1.0]])
    hi = lo + 0.2
    e = network_enclosure(net, Enclosure.boxes(lo, hi))
    rng = np.random.default_rng(1)
    for k in range(2):
        z = torch.tensor(rng.uniform(lo[k], hi[k], (500, 2)), requires_grad=True)
        y = net(z)
        (g,) = torch.autograd.grad(y.sum(), z)
        y = y.detach().numpy()[:, 0]
        assert np.all(y >= e.lo[k, 0]) and np.all(y <= e.hi[k, 0])
        assert np.all(g.numpy() >= e.glo[k, 0] - 1e-15) and np.all(g.numpy() <= e.ghi[k, 0]
                                                                   + 1e-15)


def test_van_der_pol_quadratic_matches_the_level_set_bound(vdp_local):
    """With the linearisation's quadratic V the certified area approaches the largest level
    set on which V̇ < 0 (6.478 by a fine grid; Drake's RegionOfAttraction: 6.475)."""
    c = vdp_local
    assert c.certified, c.reason
    assert 6.3 <= c.area <= 6.48
    z0 = c.sample(60, seed=3)
    for z in z0:
        sol = solve_ivp(_vdp_rhs, (0, 30), z, rtol=1e-9, atol=1e-11)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_refined_proof_round_trips_and_rechecks(vdp_local):
    c = vdp_local
    assert c.verify(), c.details["verify"]
    d = json.loads(json.dumps(c.proof.to_json()))
    p = RefinementProof.from_json(d)
    assert p.gamma == c.proof.gamma and p.V == c.proof.V and p.codes == c.proof.codes
    assert p.verify(c.controller, c.plant)[0]
    p.gamma = p.gamma * 1.2  # a claim larger than the proof
    ok, why = p.verify(c.controller, c.plant)
    assert not ok and "cells fail" in why


def test_unstable_and_marginal_loops_are_refused():
    c = refined_roa(_zero_controller(), _vdp(+1.0), BOX, RefineOptions(candidate="local"))
    assert not c.certified and "Lemma L" in c.reason
    x1, x2, u = sp.symbols("x1 x2 u")
    centre = Plant((x1, x2), (u,), [x2, -x1 + 0 * u])  # a centre: marginally stable
    c = refined_roa(_zero_controller(), centre, BOX, RefineOptions(candidate="local"))
    assert not c.certified and "marginally" in c.reason


def test_bad_input_is_named():
    with pytest.raises(InvalidParameterError, match="region"):
        refined_roa(_zero_controller(), _vdp(), None)
    with pytest.raises(InvalidParameterError, match="lyapunov_degree"):
        refined_roa(_zero_controller(), _vdp(), BOX, RefineOptions(lyapunov_degree=3))


def test_continuous_pendulum_with_sin_certifies_through_cell_enclosures():
    """ω̇ = (m g l sin θ − μ ω + sat(u))/(m l²) with a controller reading θ: no recast, the
    sin θ range is taken on each cell; checked by solve_ivp."""
    plant = pendulum(time="continuous")
    net = nn.Sequential(nn.Linear(2, 4, bias=False, dtype=torch.float64), nn.Tanh(),
                        nn.Linear(4, 1, bias=False, dtype=torch.float64))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]))
        net[2].weight.copy_(torch.tensor([[-3.0, -0.6, 0.0, 0.0]]))
    box = {"theta": (-1.5, 1.5), "omega": (-4.0, 4.0)}
    c = refined_roa(net, plant, box, RefineOptions(candidate="local", grid=16, max_depth=10,
                                                   max_cells=40_000))
    assert c.certified, c.reason
    assert c.area > 0.5

    for z in c.sample(15, seed=1):
        sol = solve_ivp(paper_pendulum.ode(net), (0, 20), z, rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_a_claim_is_only_made_with_the_proofs_own_v():
    """{V ≤ γ} is evaluated in floats: a proof whose V is not float64 exactly is refused."""
    from fractions import Fraction

    from certify.roa.refine.expressions import ExactPolynomial

    def proof(c: Fraction) -> RefinementProof:
        V = ExactPolynomial.from_dict(("x",), {(2,): c})
        return RefinementProof(V, 0.1, 1.0, 1e-9, V, 0.1, {"x": (-1.0, 1.0)},
                               {"x": (-1.0, 1.0)}, [(-1.0, 1.0)], ["b"])

    assert proof(Fraction(3, 4)).polynomial().coefficient([2]) == 0.75
    with pytest.raises(ValueError, match="not float64"):
        proof(Fraction(1, 3)).polynomial()


def test_the_plain_call_refines_on_a_box_and_keeps_one_program_elsewhere():
    """``certify(task="roa")`` without options refines on a box (the local quadratic V
    first: on the paper's pendulum on θ ±1, ω ±2 it is already enough of the simulated
    region, so nothing is fitted); a single-program option uses one SOS program."""
    import certify
    from certify.benchmarks import load_controller

    net = load_controller("paper-pendulum-tanh")
    region = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0)}
    c = certify.certify(net, pendulum(), task="roa", region=region)
    assert c.certified and c.details["method"] == "refinement"
    assert [c.details[k]["candidate"] for k in c.details if k.startswith("round")] == ["local"]
    assert 0.9 * c.details["simulated_area"] <= c.area <= 1.02 * c.details["simulated_area"]
    z, stayed = paper_pendulum.euler(net, c.sample(300, seed=4), 300, (1.0, 2.0))
    assert stayed and np.abs(z).max() < 1e-3
    single = certify.certify(net, pendulum(), task="roa", region=region,
                             options=certify.CertifyOptions(expand=1))
    assert single.details["options"].method == "single" and single.proof is None


def test_a_fit_is_kept_only_when_it_proves_more():
    """candidate="auto" keeps the larger proved region of the local V and the fitted one;
    with enough=1 a fit is always tried after the local V."""
    opts = RefineOptions(grid=8, max_depth=10, max_cells=20_000, samples=400, cegis_rounds=0,
                         enough=1.0)
    c = refined_roa(_zero_controller(), _vdp(), BOX, opts)
    assert c.certified
    rounds = [c.details[k] for k in c.details if k.startswith("round")]
    assert [r["candidate"] for r in rounds] == ["local", "fit"]
    proved = [r["area"] for r in rounds if r["area"] is not None]
    assert c.area == max(proved)
    with pytest.raises(InvalidParameterError, match="enough"):
        RefineOptions(enough=0.0)


@pytest.mark.slow
def test_a_trained_controller_on_the_continuous_pendulum_certifies():
    """A tanh network trained here (imitation of the continuous LQR law, bias-free) on the
    ODE with sin θ: refinement's first stage (the local quadratic V, as the plain call
    starts) certifies on θ ±1.5, ω ±4, and the plain call (the fit asks V above the level on
    the box's faces, as Theorem A needs in continuous time) most of the simulated region;
    solve_ivp from the certified set converges."""
    import scipy.linalg

    plant = pendulum(time="continuous")
    a, b = plant.linearize()
    k = b.T @ scipy.linalg.solve_continuous_are(a, b, np.eye(2), np.eye(1))
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 8, bias=False), nn.Tanh(), nn.Linear(8, 8, bias=False),
                        nn.Tanh(), nn.Linear(8, 1, bias=False)).double()
    z = (torch.rand(4096, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
         * 2 - 1) * torch.tensor([1.5, 4.0], dtype=torch.float64)
    target = (-(z @ torch.tensor(k).T)).clamp(-1, 1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(400):
        opt.zero_grad()
        ((net(z) - target) ** 2).mean().backward()
        opt.step()
    region = {"theta": (-1.5, 1.5), "omega": (-4.0, 4.0)}
    local = refined_roa(net, plant, region, RefineOptions(candidate="local"))
    assert local.certified and local.area > 4.0, local.reason
    c = certify.certify(net, plant, task="roa", region=region)
    assert c.certified and c.details["method"] == "refinement", c.reason
    assert c.area >= max(local.area, 0.8 * c.details["simulated_area"])

    for s in c.sample(15, seed=5):
        sol = solve_ivp(paper_pendulum.ode(net), (0, 20), s, rtol=1e-8, atol=1e-10)
        assert np.all(np.abs(sol.y[0]) <= 1.5) and np.all(np.abs(sol.y[1]) <= 4.0)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_cells_on_a_two_worker_dask_cluster_give_the_serial_proof(vdp_local):
    """The same refinement with its cells on a 2-worker Dask LocalCluster: the same levels
    and the same leaves as in this process (the cells' results return in their order)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        opts = RefineOptions(candidate="local", level_set=False, lyapunov_degree=2, grid=16,
                             max_depth=14, max_cells=60_000, executor=client)
        c = refined_roa(_zero_controller(), _vdp(), BOX, opts)
    assert c.certified
    assert c.proof.gamma == vdp_local.proof.gamma and c.proof.gamma0 == vdp_local.proof.gamma0
    assert c.proof.codes == vdp_local.proof.codes
