"""``ExactPolynomial.enclose`` (the cells' V and W, docs/certify.md "Refinement"): on random
exact polynomials and boxes, its value and gradient intervals hold the exact values at
sampled points (rational arithmetic, not floats), with the variables as the box's
coordinates and as composed enclosures; on coordinates it is as tight as the term-by-term
product rule of :class:`~certify.bounds.batched.Enclosure` written out here."""

from __future__ import annotations

from fractions import Fraction as F

import numpy as np
import pytest

from certify.bounds.batched import Enclosure
from certify.roa.refine.expressions import ExactPolynomial


def random_polynomial(rng: np.random.Generator, n: int) -> ExactPolynomial:
    terms = {}
    for _ in range(int(rng.integers(1, 30))):
        a = tuple(int(v) for v in rng.multinomial(int(rng.integers(0, 7)), [1 / n] * n))
        terms[a] = F(int(rng.integers(-999, 1000)), int(rng.integers(1, 97)))
    return ExactPolynomial.from_dict(tuple(f"x{i}" for i in range(n)), terms)


def exact(p: ExactPolynomial, x: list[F]) -> F:
    total = F(0)
    for a, c in p.terms:
        m = c
        for xi, k in zip(x, a, strict=True):
            m *= xi**k
        total += m
    return total


def product_rule(p: ExactPolynomial, xs: list[Enclosure]) -> Enclosure:
    """The enclosure term by term with Enclosure's own arithmetic (the former method)."""
    total = xs[0].constant_like(0.0, 0.0)
    for a, c in p.terms:
        term = xs[0].constant_like(float(np.nextafter(float(c), -np.inf)),
                                   float(np.nextafter(float(c), np.inf)))
        for i, k in enumerate(a):
            if k:
                term = term * xs[i].power(k)
        total = total + term
    return total


def holds(lo: float, hi: float, v: F) -> bool:
    return F(lo) <= v <= F(hi)


@pytest.mark.parametrize("composed", [False, True])
def test_values_and_gradients_hold_the_exact_ones(composed: bool) -> None:
    rng = np.random.default_rng(3)
    for _ in range(25):
        n = int(rng.integers(1, 5))
        p = random_polynomial(rng, n)
        c = rng.uniform(-2, 2, (6, n))
        r = rng.uniform(0, 0.6, (6, n)) * (rng.uniform(size=(6, n)) > 0.1)
        z = Enclosure.boxes(c - r, c + r)
        xs = [z[i] for i in range(n)]
        if composed:  # x_i = z_i + z_{i+1}²
            xs = [x + xs[(i + 1) % n].power(2) for i, x in enumerate(xs)] if n > 1 else xs
        e = p.enclose(xs)
        grads = [p.derivative(i) for i in range(n)]
        for cell in range(6):
            for t in rng.uniform(size=(4, n)):
                zz = [F(float(v)) for v in (c[cell] - r[cell]) + 2 * r[cell] * t]
                xx = [zz[i] + zz[(i + 1) % n] ** 2 for i in range(n)] if composed and n > 1 \
                    else zz
                assert holds(e.lo[cell], e.hi[cell], exact(p, xx))
                for j in range(n):  # ∂/∂z_j of P(x(z)) by the chain rule, exactly
                    d = exact(grads[j], xx)
                    if composed and n > 1:
                        d += exact(grads[j - 1], xx) * 2 * zz[j]
                    assert holds(e.glo[cell, j], e.ghi[cell, j], d)


def test_on_coordinates_it_is_as_tight_as_the_product_rule() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = int(rng.integers(1, 5))
        p = random_polynomial(rng, n)
        c = rng.uniform(-2, 2, (50, n))
        r = rng.uniform(0, 0.5, (50, n))
        z = Enclosure.boxes(c - r, c + r)
        new, old = p.enclose([z[i] for i in range(n)]), product_rule(p, [z[i] for i in range(n)])
        scale = 1e-12 * (1 + np.abs(old.lo) + np.abs(old.hi))
        assert (new.lo >= old.lo - scale).all() and (new.hi <= old.hi + scale).all()
        gscale = 1e-12 * (1 + np.abs(old.glo) + np.abs(old.ghi))
        assert (new.glo >= old.glo - gscale).all() and (new.ghi <= old.ghi + gscale).all()


def test_point_enclosures_and_the_zero_polynomial() -> None:
    p = ExactPolynomial.from_dict(("x", "y"), {(2, 0): F(1, 3), (1, 1): F(-2), (0, 0): F(5)})
    pts = np.array([[0.5, -1.0], [2.0, 3.0]])
    e = p.enclose([Enclosure(pts[:, 0], pts[:, 0]), Enclosure(pts[:, 1], pts[:, 1])])
    assert e.glo is None
    for (x, y), lo, hi in zip(pts, e.lo, e.hi, strict=True):
        assert holds(lo, hi, exact(p, [F(x), F(y)])) and hi - lo < 1e-13
    zero = ExactPolynomial.from_dict(("x", "y"), {})
    z = Enclosure.boxes(np.zeros((3, 2)), np.ones((3, 2)))
    e = zero.enclose([z[0], z[1]])
    assert (e.lo == 0).all() and (e.hi == 0).all() and (e.glo == 0).all() and (e.ghi == 0).all()


def test_centred_range_holds_the_exact_values_and_beats_intervals_far_out() -> None:
    """The Taylor form about the centres (the cells' range of V): every exact value at
    sampled points (and at the corners, where it can be tight) lies in it; on boxes away
    from the origin it is narrower than the interval form, whose terms no longer cancel."""
    rng = np.random.default_rng(5)
    narrower = 0
    for _ in range(25):
        n = int(rng.integers(1, 5))
        p = random_polynomial(rng, n)
        c = rng.uniform(-2, 2, (6, n))
        r = rng.uniform(0, 0.3, (6, n)) * (rng.uniform(size=(6, n)) > 0.1)
        lo, hi = c - r, c + r
        tlo, thi = p.centred_range(lo, hi)
        for k in range(len(c)):
            corners = [np.where(np.array([(m >> i) & 1 for i in range(n)]) == 1, hi[k], lo[k])
                       for m in range(2 ** n)]
            for x in corners + list(rng.uniform(lo[k], hi[k], (20, n))):
                assert holds(tlo[k], thi[k], exact(p, [F(float(v)) for v in x]))
        z = Enclosure.boxes(lo, hi)
        e = p.enclose([z[i] for i in range(n)])
        narrower += int(np.sum(thi - tlo < e.hi - e.lo))
    assert narrower > 75  # of 150 boxes
    zero = ExactPolynomial.from_dict(("x0",), {})
    assert zero.centred_range(np.zeros((2, 1)), np.ones((2, 1)))[0].tolist() == [0.0, 0.0]
