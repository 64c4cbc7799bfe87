"""Property tests: polynomial arithmetic, composition and differentiation agree with sympy."""

from __future__ import annotations

import numpy as np
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

from certify.poly.polynomial import Polynomial

VARS = ("x", "y", "z")
SYMS = sympy.symbols(VARS)


@st.composite
def polys(draw, max_terms: int = 5, max_deg: int = 3):
    n = draw(st.integers(1, 3))
    names = draw(st.permutations(VARS)).__getitem__(slice(0, n))
    t = draw(st.integers(0, max_terms))
    exps = draw(st.lists(st.lists(st.integers(0, max_deg), min_size=n, max_size=n),
                         min_size=t, max_size=t))
    coeffs = draw(st.lists(st.integers(-5, 5), min_size=t, max_size=t))
    return Polynomial.from_terms(names, np.array(exps, dtype=np.int64).reshape(t, n), coeffs)


def same(p: Polynomial, e) -> bool:
    return sympy.expand(p.to_sympy() - e) == 0


FAST = settings(max_examples=40, deadline=None)


@FAST
@given(polys(), polys())
def test_add_sub_mul_agree_with_sympy(p, q):
    ps, qs = p.to_sympy(), q.to_sympy()
    assert same(p + q, ps + qs)
    assert same(p - q, ps - qs)
    assert same(p * q, ps * qs)
    assert same(3 * p - 2, 3 * ps - 2)


@FAST
@given(polys(max_terms=3, max_deg=2), st.integers(0, 3))
def test_power_agrees_with_sympy(p, k):
    assert same(p**k, p.to_sympy() ** k)


@FAST
@given(polys(), st.sampled_from(VARS))
def test_diff_agrees_with_sympy(p, v):
    assert same(p.diff(v), sympy.diff(p.to_sympy(), sympy.Symbol(v)))


@FAST
@given(polys(max_deg=2), polys(max_terms=3, max_deg=2), polys(max_terms=3, max_deg=2))
def test_composition_agrees_with_sympy(p, q, r):
    got = p.subs({"x": q, "y": r})
    want = p.to_sympy().subs({sympy.Symbol("x"): q.to_sympy(), sympy.Symbol("y"): r.to_sympy()},
                             simultaneous=True)
    assert same(got, want)


@FAST
@given(polys(), st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_evaluate_agrees_with_sympy(p, point):
    vals = dict(zip(VARS, point, strict=False))
    want = float(p.to_sympy().subs({sympy.Symbol(k): v for k, v in vals.items()}))
    got = float(p({v: vals[v] for v in p.vars}))
    assert np.isclose(got, want, rtol=1e-9, atol=1e-9)


@FAST
@given(polys())
def test_from_sympy_round_trip(p):
    back = Polynomial.from_sympy(p.to_sympy(), vars=p.vars)
    assert back.allclose(p, 0.0)
