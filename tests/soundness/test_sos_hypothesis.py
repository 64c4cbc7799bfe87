"""Hypothesis search for false validated bounds (issue #13 item 5, #7 item 2): random
scalings of objectives and rows, random boxes, perturbed solver outputs. A validated bound
is compared, in exact rationals, with values the polynomial takes at points; it may never
be beyond them."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from certify import SOSProgram, variables
from certify.sets.semialgebraic import SemialgebraicSet
from certify.sos import validate
from certify.sos.check.rational import objective_bound

(x,) = variables("x")
SETTINGS = settings(max_examples=12, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

coef = st.integers(-8, 8)
quartic = st.tuples(coef, coef, coef, coef, st.integers(1, 4))  # c0..c3, c4 > 0
scale = st.sampled_from([1e-9, 3e-7, 1.0, 7.0, 1e5, 2.0**40])
offset = st.sampled_from([0, 1, -3, 2**53 + 1, 2**60, -(2**61)])


def _poly(c):
    return sum((ci * x**i for i, ci in enumerate(c)), 0 * x)


def _exact(c, t: float) -> Fraction:
    q = Fraction(t)
    return sum((Fraction(ci) * q**i for i, ci in enumerate(c)), Fraction(0))


def _points(c, lo=-50.0, hi=50.0) -> list[float]:
    crit = np.roots([i * ci for i, ci in enumerate(c)][:0:-1])
    pts = [float(r.real) for r in crit if abs(r.imag) < 1e-9 and lo <= r.real <= hi]
    return pts + [lo, hi] + list(np.linspace(lo, hi, 41))


def _upper_of_min(c, lo=-50.0, hi=50.0) -> Fraction:
    return min(_exact(c, t) for t in _points(c, lo, hi))


@SETTINGS
@given(quartic, scale, offset)
def test_global_bound_never_above_a_value(c, a, b):
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(_poly(c) - g)
    prog.maximize(a * g + b)
    sol = prog.solve()
    if sol.validated_bound is not None:
        assert Fraction(sol.validated_bound) <= Fraction(a) * _upper_of_min(c) + b


@SETTINGS
@given(quartic, scale, st.sampled_from([1e-12, 1e-6, 1.0, 1e8]))
def test_scaled_row_never_lifts_the_bound(c, a, r):
    prog = SOSProgram("x")
    g, t = prog.scalar("g"), prog.scalar("t")
    prog.add_sos(_poly(c) - g)
    prog.add(r * (a * g - t) >= 0)
    prog.maximize(t)
    sol = prog.solve()
    if sol.validated_bound is not None:
        assert Fraction(sol.validated_bound) <= Fraction(a) * _upper_of_min(c)


@SETTINGS
@given(quartic, st.sampled_from([(-1.0, 1.0), (-0.5, 2.0), (0.1, 0.3), (-3.0, 0.0)]),
       st.sampled_from([1, -1]))
def test_box_bound_never_inside_the_range(c, box, side):
    lo, hi = box
    s = SemialgebraicSet("x", boxes={"x": box})
    prog = SOSProgram("x")
    u = prog.scalar("u")
    p = _poly(c)
    prog.add_nonneg(side * (u - p), on=s)  # side 1: u >= p (upper bound); −1: lower bound
    prog.minimize(u) if side == 1 else prog.maximize(u)
    sol = prog.solve()
    if sol.validated_bound is not None:
        vals = [_exact(c, t) for t in _points(c, lo, hi) if lo <= t <= hi]
        b = Fraction(sol.validated_bound)
        assert (b >= max(vals)) if side == 1 else (b <= min(vals))


def _box_program():
    x_, z = variables("x z")
    s = SemialgebraicSet("x z", equalities=[z * (1 + x_**2) - x_],
                         boxes={"x": (-1, 1), "z": (-1, 1)})
    prog = SOSProgram("x z")
    u = prog.scalar("u")
    prog.add_nonneg(u - z, on=s, degree=4)
    prog.minimize(u)
    return prog, prog.solve()


BOX_PROG = _box_program()


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.sampled_from([1e-14, 1e-11, 1e-8, 1e-5]),
       st.sampled_from(["all", "one", "objective"]))
def test_perturbed_certificates_never_validate_a_false_bound(seed, size, where):
    prog, sol = BOX_PROG  # minimise u with u >= x / (1 + x²) on [−1, 1]: optimum 1/2
    rng = np.random.default_rng(seed)
    y = sol.certificate_y.copy()
    if where == "all":
        y = y * (1 + size * rng.standard_normal(len(y)))
    elif where == "one":
        k = int(rng.integers(len(y)))
        y[k] += size * (1 + abs(y[k])) * rng.standard_normal()
    else:
        y[0] -= size  # below the certificate's u
    v = validate(prog, y)
    if v.ok:
        point = v.exact_y if v.exact_y is not None else (v.y if v.y is not None else y)
        assert Fraction(objective_bound(prog, point)) >= Fraction(1, 2)
