"""The envelope fit (docs/certify.md, "The envelope fit"): the decaying box envelope and the
squared-hinge solver against their definitions, the candidate plan, and on a 3-state
pendulum with an actuator lag a V whose certified set is larger than the local V's, every
claimed state converging under solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lag_pendulum import lag_loop
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.candidate import _decrease_at, _monomials, simulate_samples
from certify.roa.refine.envelope import RATE, _decrease, _envelope, _newton, fit_envelope
from certify.roa.refine.roa import fit_plan

BOX = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0), "a": (-2.0, 2.0)}


def test_the_envelope_is_the_sup_of_the_decaying_box_norm():
    rng = np.random.default_rng(0)
    tr = rng.normal(size=(3, 40, 2))
    lo, hi = np.array([-1.0, -2.0]), np.array([3.0, 0.5])
    got = _envelope(tr, lo, hi, 0.1)
    r = np.maximum(tr / hi, tr / lo).max(axis=2)
    for i in range(3):
        for k in range(40):
            want = max(np.exp(RATE * 0.1 * (j - k)) * r[i, j] for j in range(k, 40))
            assert got[i, k] == pytest.approx(want ** 2, rel=1e-12)


def test_the_newton_solver_finds_the_squared_hinge_minimum():
    rng = np.random.default_rng(1)
    E, e = rng.normal(size=(30, 5)), rng.normal(size=30)
    G, g = rng.normal(size=(40, 5)), rng.normal(size=40) - 0.5

    def f(c):
        return np.sum((E @ c - e) ** 2) + np.sum(np.maximum(G @ c - g, 0) ** 2)

    c = _newton(E, e, G, g, np.zeros(5))
    ref = minimize(f, np.zeros(5), method="BFGS", options={"gtol": 1e-10})
    assert (G @ c > g).any()  # the hinge is active: not a plain least-squares problem
    assert f(c) <= ref.fun + 1e-8


def test_the_plan_fits_the_envelope_in_continuous_time_from_three_states():
    opt = RefineOptions()
    assert fit_plan(3, opt, "auto", True) == [("local", 2), ("quadratic", 2), ("envelope", 6),
                                              ("envelope", 6)]
    assert fit_plan(3, opt, "fit", True) == [("envelope", 6), ("envelope", 6)]
    assert fit_plan(3, opt, "auto", False) == [("local", 2), ("quadratic", 2), ("fit", 4),
                                               ("fit", 6), ("fit", 6)]
    assert fit_plan(2, opt, "auto", True) == [("local", 2), ("fit", 6), ("fit", 6)]
    assert fit_plan(4, opt, "local", True) == [("local", 2)]


def test_its_rows_are_those_of_the_linear_program():
    """∇V·f rows, ‖x̃‖² and the monomials from the table of powers equal those the linear
    program builds monomial by monomial."""
    net, plant, _ = lag_loop()
    z = np.random.default_rng(2).uniform(-1.0, 1.0, (500, 3))
    mons, scale = _monomials(3, 6), np.array([1.0, 2.0, 2.0])
    for a, b in zip(_decrease(net, plant, z, mons, scale),
                    _decrease_at(net, plant, z, mons, scale, np.zeros(3)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_the_envelope_v_decreases_where_the_trajectories_go():
    """On states of converging trajectories not used by the fit, V > 0 and ∇V·f < 0 at
    nearly all; its sampled decrease region is over half the sampled true region."""
    net, plant, _ = lag_loop()
    lo, hi = np.array([-1.0, -2.0, -2.0]), np.array([1.0, 2.0, 2.0])
    sims = simulate_samples(net, plant, lo, hi, 600, 0)
    V, rec = fit_envelope(net, plant, lo, hi, 4, sims, 600)
    assert V.degree == 4 and rec["true_area"] > 10.0
    z0, tr, conv, _ = simulate_samples(net, plant, lo, hi, 200, 5)
    z = tr[conv][:, ::50].reshape(-1, 3)
    z = z[np.abs(z).max(axis=1) > 1e-2]
    assert (V.evaluate(z) > 0).all()
    grads = np.stack([V.derivative(i).evaluate(z) for i in range(3)], axis=1)
    with torch.no_grad():
        u = plant.saturate(net(torch.as_tensor(z)).reshape(-1, 1))
        f = plant.step(torch.as_tensor(z), u, [], []).numpy()
    assert np.mean(np.sum(grads * f, axis=1) < 0) > 0.98
    assert rec["sampled_area"] > 0.5 * rec["true_area"]


@pytest.mark.slow
def test_the_plain_call_tries_the_envelope_v_keeps_the_best_and_it_converges():
    """The plain call in three states fits the envelope V after the local one and keeps the
    larger proved set; every sampled state of it converges under solve_ivp. (On this
    loop the envelope V is weak — its sampled decrease region is about 3 of a simulated
    30 — so the local V's set wins.)"""
    net, plant, rhs = lag_loop()
    # a cell budget, not a time limit, so that the verdict does not depend on the load
    local = refined_roa(net, plant, BOX, RefineOptions(candidate="local", level_set=False,
                                                       max_cells=20_000))
    c = refined_roa(net, plant, BOX, RefineOptions(samples=1000, max_cells=20_000))
    assert c.certified, c.reason
    assert c.details["round 2"]["candidate"] == "envelope"
    assert c.volume >= local.volume > 0.5
    for z in c.sample(20, seed=3):
        sol = solve_ivp(rhs, (0, 30), z, rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3
