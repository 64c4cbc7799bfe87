"""Soundness and exactness of certify.export (issue 4, "Done when"): forward values satisfy
every constraint of the exported set and lie in the propagated boxes; for the exact
encodings the set's fibre over an input is exactly the forward pass."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from test_export_helpers import (
    EXACT,
    KINDS,
    assert_satisfies,
    fibre,
    make_stack,
    sample_box,
    trace,
)

from certify.bounds.interval import interval_bounds
from certify.encode import export

boxes = st.lists(st.tuples(st.floats(-3, 2), st.floats(0, 3)), min_size=1, max_size=3).map(
    lambda pairs: [(lo, lo + w) for lo, w in pairs])
seeds = st.integers(0, 2**20)
modes = st.sampled_from(["substitute", "equality"])


def check_sound(kinds: list[str], box, seed: int, linear: str, nest: bool = False) -> None:
    model = make_stack(kinds, len(box), seed, nest)
    s = export(model, box, linear=linear)
    x = sample_box(box, 40, seed)
    values, io = trace(model, s.input_vars, x)
    assert_satisfies(s, values)
    for rec, (a, b) in zip(interval_bounds(model, box), io, strict=True):
        assert np.all(rec.pre[0] <= a.min(axis=0)) and np.all(a.max(axis=0) <= rec.pre[1])
        assert np.all(rec.post[0] <= b.min(axis=0)) and np.all(b.max(axis=0) <= rec.post[1])


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=20, deadline=None)
@given(box=boxes, seed=seeds, linear=modes, after_linear=st.booleans())
def test_every_module_is_sound(kind, box, seed, linear, after_linear):
    check_sound(["linear", kind] if after_linear else [kind], box, seed, linear)


@settings(max_examples=60, deadline=None)
@given(kinds=st.lists(st.sampled_from(KINDS), min_size=2, max_size=6), box=boxes, seed=seeds,
       linear=modes, nest=st.booleans())
def test_random_deep_stacks_are_sound(kinds, box, seed, linear, nest):
    check_sound(kinds, box, seed, linear, nest)


def check_exact(kinds: list[str], box, seed: int, linear: str) -> None:
    model = make_stack(kinds, len(box), seed)
    s = export(model, box, linear=linear)
    x = sample_box(box, 3, seed)[:4]
    values, _ = trace(model, s.input_vars, x)
    for n in range(len(x)):
        solutions = fibre(s, {v: float(values[v][n]) for v in s.input_vars})
        assert solutions, "the forward pass is not a point of the set"
        for sol in solutions:
            for v in s.variables:
                assert sol[v] == pytest.approx(values[v][n], rel=1e-6, abs=1e-6), v


@pytest.mark.parametrize("kind", EXACT)
@settings(max_examples=6, deadline=None)
@given(box=boxes, seed=seeds, linear=modes)
def test_exact_encodings_have_the_forward_pass_as_fibre(kind, box, seed, linear):
    check_exact(["linear", kind], box, seed, linear)


@settings(max_examples=15, deadline=None)
@given(kinds=st.lists(st.sampled_from(EXACT), min_size=2, max_size=4), box=boxes, seed=seeds,
       linear=modes)
@example(kinds=["rational_layer", "relu"], box=[(0.0, 1.0)], seed=4565, linear="substitute")
def test_exact_stacks_have_the_forward_pass_as_fibre(kinds, box, seed, linear):
    check_exact(kinds, box, seed, linear)
