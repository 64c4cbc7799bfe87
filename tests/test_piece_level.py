"""The local certificate on the controller's affine piece (certify.roa.refine.piece_level):
levels checked against exact maps written here in numpy (the published PVTOL's Euler step
from Yang et al.'s equations, a cubic loop with two saddles), refusals, and re-proofs."""

import json
import math

import numpy as np
import pytest
import sympy
import torch
from torch import nn

from certify.benchmarks import load_published
from certify.loops.plant import Plant
from certify.poly.polynomial import variables
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.piece_level import KIND, piece_certificate, piece_holds
from certify.roa.refine.proof import RefinementProof
from certify.roa.refine.s_procedure import ellipsoid_volume
from certify.roa.refine.user_candidate import user_candidate

STATES = ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")


def _pvtol_step(z: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One Euler step (Δt = 0.05) of Yang et al.'s planar quadrotor, u the thrusts' deviation
    from the hover 19.6 N, clamped (their ``PvtolDynamics``, m = 4, I = 0.0475, arm 0.25)."""
    x, y, th, xd, yd, thd = z.T
    t = np.clip(u + 19.6, 0.0, 39.2)
    c, s = np.cos(th), np.sin(th)
    f = np.stack([xd * c - yd * s, xd * s + yd * c, thd, yd * thd - 9.8 * s,
                  -xd * thd - 9.8 * c + (t[:, 0] + t[:, 1]) / 4.0,
                  (t[:, 0] - t[:, 1]) * 0.25 / 0.0475], axis=1)
    return z + 0.05 * f


def _in_ellipsoid(P: np.ndarray, gamma: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, len(P)))
    u *= rng.uniform(size=(n, 1)) ** (1 / len(P)) / np.linalg.norm(u, axis=1, keepdims=True)
    return np.linalg.solve(np.linalg.cholesky(P).T, (math.sqrt(gamma) * u).T).T


def test_published_pvtol_their_level_is_proved_and_holds_in_simulation():
    pub = load_published("yang2024-pvtol")
    V = user_candidate(pub.lyapunov.polynomial(STATES), STATES)
    loc = piece_certificate(pub.model, pub.plant, V, pub.box)
    assert not isinstance(loc, str), loc
    assert loc.kind == KIND
    # their level 0.6441 reaches just past θ̇ = 1; ours stops at the box: 99.99 % of theirs
    assert 0.6440 < loc.gamma <= pub.level
    assert ellipsoid_volume(V, loc.gamma) > 0.9999 * ellipsoid_volume(V, pub.level)
    M = pub.lyapunov.M.numpy()
    z = _in_ellipsoid(M, loc.gamma, 400, 0)
    v = np.einsum("ni,ij,nj->n", z, M, z)
    for _ in range(1500):
        with torch.no_grad():
            u = pub.model(torch.from_numpy(z)).numpy()
        z = _pvtol_step(z, u)
        w = np.einsum("ni,ij,nj->n", z, M, z)
        assert np.all((w < v) | (v < 1e-12))  # V decreases along every trajectory
        v = w
    assert v.max() < 1e-6
    assert piece_holds(pub.model, pub.plant, V, loc.gamma, pub.box)[0]
    ok, why = piece_holds(pub.model, pub.plant, V, 0.7, pub.box)
    assert not ok and "exceeds the level" in why


def _cubic_loop(sign: float = 1.0, cubic: int = 4) -> tuple[nn.Sequential, Plant]:
    """x⁺ = x + 0.1 y, y⁺ = y + 0.1(x + 4x³ + u) with u = relu(a + 1) − relu(1 − a),
    a = −3x − 2y, i.e. u = 2a/2·… = a on |a| < 1 (a ReLU net with biases): saddles at
    x = ±1/√2 (y = 0) bound the true region of attraction. ``sign`` −1 makes the loop
    unstable at the origin; ``cubic`` replaces the 4 (40: saddles at x = ±1/√20)."""
    lin1 = nn.Linear(2, 2, dtype=torch.float64)
    lin2 = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        lin1.weight.copy_(sign * torch.tensor([[-3.0, -2.0], [3.0, 2.0]]))
        lin1.bias.fill_(1.0)
        lin2.weight.copy_(torch.tensor([[0.5, -0.5]]))
    x, y, u = sympy.symbols("x y u")
    h = sympy.Rational(1, 10)
    plant = Plant((x, y), (u,), [x + h * y, y + h * (x + cubic * x**3 + u)], time="discrete",
                  region={"x": (-2.0, 2.0), "y": (-2.0, 2.0)})
    return nn.Sequential(lin1, nn.ReLU(), lin2).eval(), plant


def _cubic_step(z: np.ndarray, model: nn.Module) -> np.ndarray:
    with torch.no_grad():
        u = model(torch.from_numpy(z)).numpy()[:, 0]
    x, y = z.T
    return np.stack([x + 0.1 * y, y + 0.1 * (x + 4 * x**3 + u)], axis=1)


def test_cubic_loop_level_excludes_the_saddles_and_its_states_converge():
    model, plant = _cubic_loop()
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    x, y = variables("x y")
    V = user_candidate(2.0 * x**2 + x * y + y**2, ("x", "y"))
    loc = piece_certificate(model, plant, V, plant.region.boxes)
    assert not isinstance(loc, str), loc
    saddle = np.array([1 / math.sqrt(2), 0.0])
    assert saddle @ P @ saddle > loc.gamma > 0.05
    z = _in_ellipsoid(P, loc.gamma, 2000, 1)
    for _ in range(600):
        z = _cubic_step(z, model)
    assert np.abs(z).max() < 1e-6
    # beyond the saddles' level no level holds: a certificate there would be false
    assert not piece_holds(model, plant, V, 1.2 * float(saddle @ P @ saddle),
                           plant.region.boxes)[0]


def test_refusals():
    model, plant = _cubic_loop(sign=-1.0)
    x, y = variables("x y")
    V = user_candidate(x**2 + y**2, ("x", "y"))
    assert "does not decrease at the linearisation" in piece_certificate(
        model, plant, V, plant.region.boxes)
    model, plant = _cubic_loop()
    shift = nn.Linear(1, 1, dtype=torch.float64)
    with torch.no_grad():
        shift.weight.fill_(1.0)
        shift.bias.fill_(2.0**-10)  # u(0) = 2⁻¹⁰: the fixed point leaves the origin
    assert "not exactly the origin" in piece_certificate(nn.Sequential(*model, shift), plant,
                                                         V, plant.region.boxes)
    cubic = user_candidate(x**4 + y**2, ("x", "y"))
    assert "not a positive definite quadratic form" in piece_certificate(
        model, plant, cubic, plant.region.boxes)


@pytest.mark.parametrize("tamper", [False, True])
def test_refinement_rests_on_the_piece_and_verify_re_proves_it(tamper):
    model, plant = _cubic_loop()
    cert = refined_roa(model, plant, options=RefineOptions(candidate="local"))
    assert cert.certified, cert.reason
    proof = RefinementProof.from_json(json.loads(json.dumps(cert.proof.to_json())))
    assert proof.local_kind == KIND and proof.gamma_loc > 0.05
    if tamper:  # the local level past the saddles' level: the re-proof must fail
        proof.gamma_loc *= 4
    ok, why = proof.verify(model, plant)
    assert ok is not tamper, why


def test_sampled_level_finds_the_lowest_failure_a_dense_grid_finds():
    """The level search starts below the lowest failure of the program's requirement that
    sampling finds; on the cubic loop it matches a dense polar grid of the ellipsoid to 1 %,
    and it lies below the saddles (where V stops decreasing at all)."""
    from fractions import Fraction

    from certify.roa.refine.piece_level import _program, _setup

    model, plant = _cubic_loop()
    x, y = variables("x y")
    V = user_candidate(2.0 * x**2 + x * y + y**2, ("x", "y"))
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    saddle = float(np.array([1 / math.sqrt(2), 0.0]) @ P @ np.array([1 / math.sqrt(2), 0.0]))
    setup = _setup(model, plant, V)
    prog = _program(plant, setup, V, Fraction(1.5 * saddle))
    found = prog.sampled_level()
    assert found is not None
    a = np.linspace(0, 2 * np.pi, 4001)
    d = np.linalg.solve(np.linalg.cholesky(P).T, np.stack([np.cos(a), np.sin(a)])).T
    t = np.linspace(1e-3, 1.0, 4000) * math.sqrt(1.5 * saddle)
    z = (d[:, None, :] * t[None, :, None]).reshape(-1, 2)
    bad = prog._violation(z) > 0
    grid = float(np.einsum("ni,ij,nj->n", z[bad], P, z[bad]).min())
    assert grid <= float(found) <= 1.01 * grid
    assert float(found) < saddle


def test_sampled_violation_covers_the_true_remainders():
    """The worst case over the sector corners is at least the requirement at the true sin
    and cos remainders (PVTOL, their V, states past their level)."""
    from fractions import Fraction

    from certify.roa.refine.piece_level import _program, _setup

    pub = load_published("yang2024-pvtol")
    V = user_candidate(pub.lyapunov.polynomial(STATES), STATES)
    setup = _setup(pub.model, pub.plant, V)
    prog = _program(pub.plant, setup, V, Fraction(0.6))
    z = _in_ellipsoid(pub.lyapunov.M.numpy(), 0.6, 3000, 2)
    assert prog.enclosures
    r = []
    for e in prog.enclosures:
        f = sympy.lambdify([sympy.Symbol(s) for s in STATES],
                           getattr(sympy, e.term.split("(")[0])(e.argument) - e.taylor, "numpy")
        r.append(np.broadcast_to(f(*z.T), (len(z),)))
    true = prog.U.evaluate(np.hstack([z, np.stack(r, axis=1)])) + prog.eps * np.sum(z * z, 1)
    assert np.all(prog._violation(z) >= true - 1e-12)


def test_time_limit_keeps_the_first_level_proved():
    """With time_limit=0 the search stops after its first proved level (no bisection), a
    level below the full search's; both hold and lie below the saddles (V = 0.1)."""
    model, plant = _cubic_loop(cubic=40)
    x, y = variables("x y")
    V = user_candidate(2.0 * x**2 + x * y + y**2, ("x", "y"))
    full = piece_certificate(model, plant, V, plant.region.boxes)
    quick = piece_certificate(model, plant, V, plant.region.boxes, time_limit=0.0)
    assert not isinstance(full, str) and not isinstance(quick, str)
    assert 0 < quick.gamma < full.gamma < 0.1
    assert piece_holds(model, plant, V, quick.gamma, plant.region.boxes)[0]
