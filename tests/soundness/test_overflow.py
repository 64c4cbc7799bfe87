"""Bounds past the float64 range (issue 32): an exact rational too large for a float is
rounded outward to ±inf (or the float range's end), never an OverflowError."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from test_export_helpers import make_stack
from test_linear_bounds import check_linear_bounds

from certify.bounds.interval import interval_bounds
from certify.poly.rounding import round_down, round_up, sqrt_enclosure


def test_the_deep_stack_that_overflowed_is_bounded_soundly():
    """The example hypothesis drew on a clean checkout: three refined controllers then an
    IReLU on the box [0, 1] × [0, 0] (an OverflowError in sqrt_enclosure before)."""
    check_linear_bounds(make_stack(["refined", "refined", "refined", "irelu"], 2, 0, False),
                        [(0.0, 1.0), (0.0, 0.0)], 0)


@pytest.mark.parametrize("box", [[(0.0, 1.0), (0.0, 0.0)], [(-1.0, 1.0), (0.0, 0.5)]])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("depth", [3, 4])
def test_neighbours_of_that_stack_are_bounded_soundly(seed, depth, box):
    """Deeper and other draws: finite, ordered bounds (or ±inf) holding the forward pass."""
    net = make_stack(["refined"] * depth + ["irelu"], 2, seed, False)
    lo, hi = interval_bounds(net, box)[-1].post
    assert np.all(lo <= hi) and not np.isnan(lo).any() and not np.isnan(hi).any()
    check_linear_bounds(net, box, seed)


@pytest.mark.parametrize("q", [Fraction(10) ** 400, Fraction(10**700, 3), Fraction(7, 10**320),
                               Fraction(2), Fraction(0), Fraction(10) ** 308 * 3])
def test_sqrt_enclosure_brackets_the_root_at_any_size(q):
    lo, hi = sqrt_enclosure(q)
    assert lo >= 0 and lo * lo <= q <= hi * hi
    if q > 0:
        assert (hi - lo) / hi < Fraction(1, 10**14)
    assert round_down(lo) <= round_up(hi)
    if q > Fraction(10) ** 620:
        assert round_up(hi) == math.inf
