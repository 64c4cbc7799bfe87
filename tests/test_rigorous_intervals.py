"""The float interval arithmetic of certify.bounds.rigorous against exact rationals: every
enclosure contains the exact values, and the ranges are as tight as the exact path's."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from certify.bounds import rigorous
from certify.bounds.linear import relaxation
from torch_ratnn import Rtanh


def _exact(c: list[Fraction], x: Fraction) -> Fraction:
    out = Fraction(0)
    for ck in reversed(c):
        out = out * x + ck
    return out


def _points(lo: float, hi: float, n: int = 200) -> list[Fraction]:
    a, b = Fraction(lo), Fraction(hi)
    return [a + (b - a) * Fraction(k, n) for k in range(n + 1)]


@pytest.mark.parametrize("seed", range(20))
def test_polynomial_enclosure_contains_the_exact_values(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = rigorous.poly(list(rng.normal(size=int(rng.integers(2, 7))) * 10.0 ** rng.integers(-3, 4)))
    lo = float(rng.uniform(-5, 5))
    hi = lo + float(rng.uniform(1e-9, 4))
    e = rigorous._enclose(c, Fraction(lo), Fraction(hi))
    values = [_exact(c, x) for x in _points(lo, hi)]
    assert Fraction(e[0]) <= min(values) and max(values) <= Fraction(e[1])


@pytest.mark.parametrize("seed", range(20))
def test_rtanh_intercept_range_is_sound_and_tight(seed: int) -> None:
    # (P − a v Q)/Q for Rtanh = 4v/(v² + 4), the function whose range gives CROWN intercepts
    rng = np.random.default_rng(100 + seed)
    a = Fraction(float(rng.uniform(-0.2, 1.2)))
    lo = float(rng.uniform(-6, 3))
    hi = lo + float(rng.uniform(1e-6, 6))
    num = [Fraction(0), 4 - 4 * a, Fraction(0), -a]
    den = [Fraction(4), Fraction(0), Fraction(1)]
    r_lo, r_hi = rigorous.rational_range(num, den, lo, hi)
    values = [_exact(num, x) / _exact(den, x) for x in _points(lo, hi, 2000)]
    assert Fraction(r_lo) <= min(values) and max(values) <= Fraction(r_hi)
    scale = 1 + max(abs(float(v)) for v in values)
    assert float(min(values)) - r_lo < 1e-6 * scale and r_hi - float(max(values)) < 1e-6 * scale


def test_rtanh_lines_hold_at_exact_points() -> None:
    rng = np.random.default_rng(7)
    lo = rng.uniform(-4, 1, 30)
    hi = lo + rng.uniform(1e-3, 5, 30)
    r = relaxation(Rtanh(), lo, hi)
    for i in range(30):
        for v in _points(float(lo[i]), float(hi[i]), 300):
            f = 4 * v / (v * v + 4)
            assert Fraction(float(r.slope_lo[i])) * v + Fraction(float(r.icpt_lo[i])) <= f
            assert f <= Fraction(float(r.slope_hi[i])) * v + Fraction(float(r.icpt_hi[i]))
