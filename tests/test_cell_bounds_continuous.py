"""Cell bounds of a polynomial V in continuous time (docs/certify.md, "Refinement"): V's
Taylor form and the Lie derivative split at the linearisation, ∇V·f = ∇V·Ax + ∇V·(f − Ax),
hold the values that the lag pendulum's right-hand side in numpy gives at sampled states of
random cells, and the split is what proves cells near the equilibrium."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from lag_pendulum import lag_loop

from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.expressions import ExactPolynomial, _semidefinite

BOX = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0), "a": (-2.0, 2.0)}
P = np.array([[30.0, 6.0, 1.0], [6.0, 2.0, 0.3], [1.0, 0.3, 0.2]])


def _v() -> ExactPolynomial:
    terms = {}
    for i in range(3):
        for j in range(i, 3):
            terms[tuple(int(k == i) + int(k == j) for k in range(3))] = \
                Fraction(P[i, j] * (1 + (i != j)))
    terms[(4, 0, 0)] = Fraction(-3)
    terms[(2, 2, 0)] = Fraction(1, 4)
    terms[(0, 0, 4)] = Fraction(1, 8)
    return ExactPolynomial.from_dict(tuple(BOX), terms)


def _lie(V: ExactPolynomial, z: np.ndarray, rhs) -> np.ndarray:
    grads = np.stack([V.derivative(i).evaluate(z) for i in range(3)], axis=1)
    f = np.array([rhs(0.0, p) for p in z])
    return np.sum(grads * f, axis=1)


def test_bounds_hold_the_sampled_values_and_the_split_proves_more() -> None:
    net, plant, rhs = lag_loop()
    V = _v()
    b = LoopBounds(net, plant, V, BOX, None, 0.0, {})
    assert b.lie_split is not None
    rng = np.random.default_rng(0)
    c = rng.normal(size=(300, 3)) * np.array([0.05, 0.1, 0.1]) * rng.uniform(0.2, 4, (300, 1))
    r = np.abs(c) * rng.uniform(0.05, 0.4, (300, 1))
    lo, hi = np.clip(c - r, -1, 1), np.clip(c + r, -1, 1)
    cb = b((lo, hi))
    for k in range(len(lo)):
        z = rng.uniform(lo[k], hi[k], (40, 3))
        v = V.evaluate(z)
        assert cb.v_lo[k] <= v.min() + 1e-12 and v.max() <= cb.v_hi[k] + 1e-12
        assert _lie(V, z, rhs).max() <= cb.dv_hi[k] + 1e-9
    split, b.lie_split = b.lie_split, None
    plain = b((lo, hi))
    b.lie_split = split
    assert np.all(cb.dv_hi <= plain.dv_hi)
    assert np.sum(cb.dv_hi < 0) > np.sum(plain.dv_hi < 0) + 10


def test_semidefinite_blocks_agree_with_the_eigenvalues() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, 3, 3))
    M = np.einsum("nij,nkj->nik", X, X) * rng.choice([-1.0, 1.0], (400, 1, 1))
    M += rng.normal(scale=0.7, size=(400, 1, 1)) * np.eye(3)  # some indefinite
    rad = np.abs(rng.normal(scale=0.01, size=M.shape))
    rad = rad + np.swapaxes(rad, 1, 2)
    psd, nsd = _semidefinite(M - rad, M + rad)
    ev = np.linalg.eigvalsh(M)
    slack = np.sqrt(np.sum(rad**2, axis=(1, 2)))
    assert not np.any(psd & (ev[:, 0] < slack)) and not np.any(nsd & (ev[:, -1] > -slack))
    assert np.all(psd[ev[:, 0] > 1.01 * slack + 1e-6])
    assert np.all(nsd[ev[:, -1] < -1.01 * slack - 1e-6])
    assert psd.sum() > 50 and nsd.sum() > 50
