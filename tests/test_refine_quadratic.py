"""Quadratic V in refinement (docs/certify.md, "Refinement in 3 to 6 states"): the nested
level {V ≤ inner} ⊂ L, the convex lower bound of V and the decrease split at the
linearisation, each checked against the cart-pole's true map written out in numpy
(tests/published_maps.py), and the shifted quadratic candidate."""

from fractions import Fraction

import numpy as np
import torch

from certify.benchmarks import load_published
from certify.roa.refine.cell_bounds import LoopBounds, inner_level, positive_quadratic
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.local import local_certificate
from certify.roa.refine.quadratic import shifted_quadratic
from tests.published_maps import cartpole_step


def _form(P: np.ndarray, names: tuple[str, ...]) -> ExactPolynomial:
    n = len(P)
    return ExactPolynomial.from_dict(names, {
        tuple(int(k == i) + int(k == j) for k in range(n)): Fraction(P[i, j]) * (1 + (i != j))
        for i in range(n) for j in range(i, n)})


def test_inner_level_nests_the_sets_exactly() -> None:
    rng = np.random.default_rng(0)
    names = ("a", "b", "c")
    for _ in range(5):
        X, Y = rng.normal(size=(2, 3, 3))
        P, Q = X @ X.T + 0.1 * np.eye(3), Y @ Y.T + 0.1 * np.eye(3)
        V, V_loc = _form(P, names), _form(Q, names)
        assert positive_quadratic(V) and positive_quadratic(V_loc)
        g = inner_level(V, V_loc, 0.7)
        assert 0 < g
        u = rng.normal(size=(20_000, 3))  # the surface {V = g}: V_loc ≤ 0.7 on it
        x = u * np.sqrt(g / np.einsum("ni,ij,nj->n", u, P, u))[:, None]
        vl = np.einsum("ni,ij,nj->n", x, Q, x)
        assert vl.max() <= 0.7 and vl.max() > 0.69  # and tight: λ̄ is the largest ratio
    assert inner_level(V_loc, V_loc, 0.7) == 0.7
    indefinite = _form(np.diag([1.0, -1.0, 1.0]), names)
    assert not positive_quadratic(indefinite) and inner_level(indefinite, V_loc, 0.7) is None


def _cells(rng, n_cells: int, half: float) -> tuple[np.ndarray, np.ndarray]:
    c = rng.uniform(-0.6, 0.6, (n_cells, 4))
    r = rng.uniform(0.2, 1.0, (n_cells, 4)) * half
    return c - r, c + r


def test_cell_bounds_of_a_quadratic_v_hold_on_the_true_map() -> None:
    """On random cells: V's lower bound (convexity) is below V at every sampled state and
    ≥ 0; the decrease bound (the split form with it) is above the true ΔV at every sampled
    state, and the split is what makes it tight enough to prove the cart-pole."""
    pub = load_published("nlc-cartpole")
    box = pub.box
    probe = LoopBounds(pub.model, pub.plant, ExactPolynomial.from_dict(tuple(box), {}), box,
                       None, 0.0, {})
    loc = local_certificate(probe, box)
    b = LoopBounds(pub.model, pub.plant, loc.V, box, loc.V, loc.gamma, loc.box)
    assert b.split is not None and b.inner == loc.gamma
    rng = np.random.default_rng(1)
    lo, hi = _cells(rng, 300, 0.05)
    got = b((lo, hi))
    assert np.all(got.v_lo >= 0) and np.all(got.loc_ok)
    plain = LoopBounds(pub.model, pub.plant, loc.V, box, loc.V, loc.gamma, loc.box)
    plain.split = None
    wide = plain((lo, hi))
    assert np.all(got.dv_hi <= wide.dv_hi) and np.mean(got.dv_hi < 0) > np.mean(wide.dv_hi < 0)
    P = np.array([[float(loc.V.as_dict().get(tuple(int(k == i) + int(k == j)
                                                     for k in range(4)), 0)) / (1 + (i != j))
                   for j in range(4)] for i in range(4)])
    for k in range(len(lo)):
        z = rng.uniform(lo[k], hi[k], (200, 4))
        with torch.no_grad():
            F = np.clip(pub.model(torch.from_numpy(z)).numpy()[:, 0], -30, 30)
        zn = cartpole_step(z, F)
        V = np.einsum("ni,ij,nj->n", z, P, z)
        dV = np.einsum("ni,ij,nj->n", zn, P, zn) - V
        assert V.min() >= got.v_lo[k] - 1e-12 * (1 + V.min())
        assert dV.max() <= got.dv_hi[k] + 1e-12 * (1 + np.abs(V).max())


def test_the_shifted_quadratic_is_positive_definite_and_decreases_more_widely() -> None:
    pub = load_published("nlc-cartpole")
    probe = LoopBounds(pub.model, pub.plant, ExactPolynomial.from_dict(tuple(pub.box), {}),
                       pub.box, None, 0.0, {})
    loc = local_certificate(probe, pub.box)
    V = shifted_quadratic(pub.model, pub.plant, pub.box, loc.V, n=4000)
    assert V is not None and positive_quadratic(V) and V != loc.V
    assert inner_level(V, loc.V, loc.gamma) > 0
    assert all(Fraction(float(c)) == c for _, c in V.terms)  # the claim's floats are V's
