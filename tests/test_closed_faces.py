"""Closed faces of the region's box (certify.loops.faces): found exactly, used by
Theorem A's cells, re-derived from the plant by ``verify()``, and judged by scipy's
``solve_ivp`` on a loop whose true region of attraction is the whole box."""

import numpy as np
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

from certify.loops.faces import closed_faces, open_sides
from certify.loops.plant import Plant
from certify.roa.refine import RefineOptions, refined_roa
from tests.lag_pendulum import lag_loop

BOX = {"x": (-4.0, 4.0), "a": (-1.0, 1.0)}


def _actuator(sat: float) -> tuple[nn.Linear, Plant]:
    """ẋ = −x + 5a, ȧ = 10(u − a), u = −2x saturated at ±sat: with sat = 1 the faces
    a = ±1 of BOX are closed (ȧ ≤ 0 at a = 1), the faces x = ±4 are not (ẋ = 1 at (4, 1))."""
    x, a, u = sympy.symbols("x a u")
    plant = Plant((x, a), (u,), [-x + 5 * a, 10 * (u - a)], time="continuous",
                  input_saturation=(-sat, sat))
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[-2.0, 0.0]]))
    return net, plant


def test_closed_faces_are_found_exactly():
    _, plant, _ = lag_loop()
    box = {"theta": (-3.0, 3.0), "omega": (-6.0, 6.0), "a": (-2.0, 2.0)}
    assert closed_faces(plant, box) == {("a", -1), ("a", 1)}  # ȧ = 10(u − a), |u| ≤ 2
    lower, upper = open_sides(plant, box)
    assert lower.tolist() == upper.tolist() == [True, True, False]
    assert closed_faces(plant, {**box, "a": (-1.9, 2.0)}) == {("a", 1)}  # u − a reaches 0.1
    assert closed_faces(_actuator(1.0)[1], BOX) == {("a", -1), ("a", 1)}
    assert closed_faces(_actuator(1.0 + 2**-40)[1], BOX) == frozenset()  # exactly
    x, a, u = sympy.symbols("x a u")
    rough = Plant((x, a), (u,), [sympy.sqrt(sympy.Abs(x)) - x + 5 * a, 10 * (u - a)],
                  time="continuous", input_saturation=(-1.0, 1.0))
    assert closed_faces(rough, BOX) == frozenset()  # √|x|: solutions need not be unique
    step = Plant((x,), (u,), [x + u / 10], time="discrete", input_saturation=(-1.0, 1.0))
    assert closed_faces(step, {"x": (-1.0, 1.0)}) == frozenset()  # discrete: F(z) ∈ R instead


def test_the_set_reaches_closed_faces_the_claim_holds_and_verify_rederives_them():
    net, plant = _actuator(1.0)
    cert = refined_roa(net, plant, BOX, RefineOptions(candidate="local", level_set=False))
    assert cert.certified, cert.reason
    edge = np.array([[0.0, 1.0], [0.0, -1.0], [2.0, 1.0], [-2.0, -1.0]])
    assert cert.contains(edge).all()  # on the closed faces: no V > γ asked there
    assert not cert.contains(np.array([[4.0, 0.0], [-4.0, 0.0]])).any()  # open faces

    def rhs(t, z):
        return [-z[0] + 5 * z[1], 10 * (np.clip(-2 * z[0], -1, 1) - z[1])]

    for z in np.vstack([edge, cert.sample(60, seed=1)]):
        sol = solve_ivp(rhs, (0, 20), z, rtol=1e-9, atol=1e-12, max_step=0.1)
        assert np.all(np.abs(sol.y[0]) <= 4) and np.all(np.abs(sol.y[1]) <= 1 + 1e-9)
        assert np.abs(sol.y[:, -1]).max() < 1e-6
    ok, why = cert.proof.verify(net, plant)
    assert ok, why
    # saturated at ±1.5 the faces a = ±1 can be crossed: the same proof is refused
    twin_net, twin = _actuator(1.5)
    ok, why = cert.proof.verify(twin_net, twin)
    assert not ok and "cells fail" in why
    own = refined_roa(twin_net, twin, BOX, RefineOptions(candidate="local", level_set=False))
    assert own.certified and not own.contains(edge[:2]).any()
