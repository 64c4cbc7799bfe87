"""A handful of the seeded networks of bench/network_bounds.py: each output bound through
``add_nonneg`` on the exported set validates and lies outside the sampled range."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

import certify

_SPEC = importlib.util.spec_from_file_location(
    "network_bounds", Path(__file__).resolve().parents[1] / "bench" / "network_bounds.py")
nb = sys.modules.setdefault("network_bounds", importlib.util.module_from_spec(_SPEC))
_SPEC.loader.exec_module(nb)
CASES = {c.name: c for c in nb.cases(24, seed=0)}


@pytest.mark.parametrize(("name", "degree"), [("net02", 2), ("net04", 2), ("net05", 2),
                                              ("net01", 4)])
def test_bounds_validate_and_contain_the_sampled_range(name, degree):
    case = CASES[name]
    net, box = case.build()
    S = certify.export(net, box)
    lo, hi = nb.sampled_range(net, box, 20_000, case.seed)
    up = nb.bound(S, "upper", degree, "clarabel")
    low = nb.bound(S, "lower", degree, "clarabel")
    assert up["validated"] and low["validated"], (up, low)
    assert up["bound"] >= hi and low["bound"] <= lo
    assert up["bound"] - hi < 1.0 and lo - low["bound"] < 1.0  # not vacuous


def test_degree_below_the_equalities_is_not_applicable():
    case = CASES["net00"]  # Rtanh: cubic equalities
    net, box = case.build()
    assert nb.bound(certify.export(net, box), "upper", 2, "clarabel")["status"] == "n/a"


def test_cases_cover_the_suite():
    cs = list(CASES.values())
    assert {c.kind for c in cs} == set(nb.KINDS)
    assert {len(c.widths) for c in cs} == {1, 2, 3}
    assert all(3 <= w <= 6 for c in cs for w in c.widths)
    assert all(0.5 <= c.half_width <= 3 for c in cs)
