"""The nested level of a polynomial V (docs/certify.md, "Refinement"): {V ≤ g} ∩ C lies in
the local certificate's ellipsoid, checked on states sampled in the cube, and cells in C are
the ones the γ₀ stage takes as settled."""

from fractions import Fraction
from itertools import product

import numpy as np

from certify.roa.refine.cell_bounds import inner_cube
from certify.roa.refine.expressions import ExactPolynomial

NAMES = ("a", "b", "c")


def _form(P: np.ndarray) -> dict:
    n = len(P)
    return {tuple(int(k == i) + int(k == j) for k in range(n)): Fraction(P[i, j]) * (1 + (i != j))
            for i in range(n) for j in range(i, n)}


def _case(seed: int, scale: float) -> tuple[ExactPolynomial, ExactPolynomial, np.ndarray]:
    rng = np.random.default_rng(seed)
    X, Y = rng.normal(size=(2, 3, 3))
    P, Q = X @ X.T + 0.1 * np.eye(3), Y @ Y.T + 0.1 * np.eye(3)
    terms = _form(P)
    for a in product(range(7), repeat=3):
        if 3 <= sum(a) <= 6:
            terms[a] = Fraction(float(rng.normal() * scale))
    return ExactPolynomial.from_dict(NAMES, terms), ExactPolynomial.from_dict(NAMES, _form(Q)), Q


def test_inner_cube_nests_the_sets_on_samples() -> None:
    for seed in range(4):
        V, V_loc, Q = _case(seed, 0.001)
        out = inner_cube(V, V_loc, 0.7)
        assert out is not None
        g, rho = out
        r = np.array([float(v) for v in rho])
        x = np.random.default_rng(seed).uniform(-r, r, (400_000, 3))
        inside = V.evaluate(x) <= g
        vl = np.einsum("ni,ij,nj->n", x[inside], Q, x[inside])
        assert inside.sum() > 100 and vl.max() <= 0.7
        assert vl.max() > 0.35  # not vacuous: the level is within a factor 2 of the best
        # and the set stays well inside the cube (the cells off C must show V > g)
        assert np.all(np.abs(x[inside]) <= 0.8 * r)


def test_inner_cube_refuses_what_it_cannot_bound() -> None:
    V, V_loc, _ = _case(0, 0.5)  # higher terms too large for any cube: δ ≥ 1/2
    assert inner_cube(V, V_loc, 0.7) is None
    V, V_loc, _ = _case(0, 0.003)
    linear = ExactPolynomial.from_dict(NAMES, {**V.as_dict(), (1, 0, 0): Fraction(1, 8)})
    assert inner_cube(linear, V_loc, 0.7) is None  # V's minimum is not at the origin
    indefinite = ExactPolynomial.from_dict(NAMES, {**V.as_dict(), (2, 0, 0): Fraction(-1)})
    assert inner_cube(indefinite, V_loc, 0.7) is None
    assert inner_cube(V, None, 0.7) is None and inner_cube(V, V_loc, 0.0) is None


def test_a_polynomial_v_proves_its_level_from_the_cube_and_verify_checks_it() -> None:
    """On the lag pendulum a user's quartic V (the closed loop's Lyapunov quadratic plus
    θ⁴/4): γ₀ comes from the cube (every cell in it settled), the proof re-checks, and a
    γ₀ above the cube's level is refused by ``verify``."""
    import dataclasses

    import scipy.linalg
    import sympy as sp
    from lag_pendulum import lag_loop

    from certify.poly.polynomial import Polynomial
    from certify.roa.refine import RefineOptions, refined_roa

    net, plant, _ = lag_loop()
    box = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0), "a": (-2.0, 2.0)}
    A = np.array([[0, 1, 0], [20.0, -40 / 3, 80 / 3], [0, 0, -10.0]])
    A[2] += 10.0 * net.weight.detach().numpy()[0]  # ȧ = 10(u − a), u = Wx (W = −K)
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(3))
    th, om, a = sp.symbols("theta omega a")
    x = sp.Matrix([th, om, a])
    V = Polynomial.from_sympy(sp.expand((x.T * sp.Matrix(P) * x)[0] + th**4 / 4),
                              ("theta", "omega", "a"))
    c = refined_roa(net, plant, box, RefineOptions(candidate=V, max_cells=30_000))
    assert c.certified, c.reason
    b = c.proof.bounds(net, plant)
    assert b.inner_lo is not None and c.proof.gamma0 <= b.inner
    ok, why = c.proof.verify(net, plant)
    assert ok, why
    bad = dataclasses.replace(c.proof, gamma0=2 * b.inner)
    ok, why = bad.verify(net, plant)
    assert not ok and "exceeds the level" in why
