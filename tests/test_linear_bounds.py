"""certify.bounds.linear: CROWN-style backward linear bounds (Zhang et al. 2018)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_export_helpers import KINDS, assert_satisfies, make_module, make_stack, sample_box, trace
from torch import nn

import certify
from certify.benchmarks import load_controller
from certify.bounds.interval import interval_bounds
from certify.bounds.linear import linear_bounds, relaxation

ACTIVATIONS = ("relu", "relu6", "hardtanh", "tanh", "sigmoid", "rtanh", "rsig", "irelu")
AFFINE = ("linear", "batchnorm", "identity")

boxes = st.lists(st.tuples(st.floats(-3, 2), st.floats(0, 3)), min_size=1, max_size=3).map(
    lambda pairs: [(lo, lo + w) for lo, w in pairs])
seeds = st.integers(0, 2**20)


def interval(draw_kind: str):
    """Intervals of mixed sign, one sign, zero width, or very wide."""
    a, b = st.floats(0, 12), st.floats(0, 12)
    return {
        "mixed": st.tuples(a, b).map(lambda t: (-t[0] - 1e-3, t[1] + 1e-3)),
        "pos": st.tuples(a, b).map(lambda t: (t[0], t[0] + t[1])),
        "neg": st.tuples(a, b).map(lambda t: (-t[0] - t[1], -t[0])),
        "point": a.map(lambda t: (t - 6, t - 6)),
        "wide": st.tuples(st.floats(-1e6, 1e6), st.floats(0, 1e6)).map(
            lambda t: (t[0], t[0] + t[1])),
    }[draw_kind]


def assert_inside(box, values: np.ndarray) -> None:
    lo, hi = box
    assert np.all(lo <= values.min(axis=0)) and np.all(values.max(axis=0) <= hi), (
        lo, values.min(axis=0), values.max(axis=0), hi)


def assert_within(inner, outer) -> None:
    assert np.all(outer[0] <= inner[0]) and np.all(inner[1] <= outer[1])


@pytest.mark.parametrize("kind", ACTIVATIONS)
@pytest.mark.parametrize("sign", ["mixed", "pos", "neg", "point", "wide"])
@settings(max_examples=15, deadline=None)
@given(data=st.data(), seed=seeds)
def test_relaxation_lines_enclose_the_activation(kind, sign, data, seed):
    lo, hi = data.draw(interval(sign))
    m, _ = make_module(kind, 1, seed)
    v = np.concatenate([np.linspace(lo, hi, 20001), [lo, hi],
                        np.clip([0.0, -2, 2, -4, 4, 6], lo, hi)])
    with torch.no_grad():
        f = m(torch.tensor(v[:, None])).numpy()[:, 0]
    r = relaxation(m, np.array([lo]), np.array([hi]))
    assert np.all(r.slope_lo * v + r.icpt_lo <= f) and np.all(f <= r.slope_hi * v + r.icpt_hi)


def test_modules_without_a_relaxation():
    m, _ = make_module("pade", 2, 0)
    assert relaxation(m, np.zeros(2), np.ones(2)) is None
    assert relaxation(nn.Linear(2, 2), np.zeros(2), np.ones(2)) is None


def check_linear_bounds(model: nn.Module, box, seed: int) -> None:
    """Forward values lie in every linear bound, which lie in the interval bounds."""
    x = sample_box(box, 200, seed)
    _, io = trace(model, tuple(f"x{i}" for i in range(len(box))), x)
    lin, ibp = linear_bounds(model, box), interval_bounds(model, box)
    assert [r.module for r in lin] == [r.module for r in ibp]
    for rec, ref, (a, b) in zip(lin, ibp, io, strict=True):
        assert_inside(rec.pre, a)
        assert_inside(rec.post, b)
        assert_within(rec.pre, ref.pre)
        assert_within(rec.post, ref.post)
        assert set(rec.internal) == set(ref.internal)
        for key, box_ in rec.internal.items():
            assert_within(box_, ref.internal[key])


@pytest.mark.parametrize("kind", ACTIVATIONS + AFFINE)
@settings(max_examples=15, deadline=None)
@given(box=boxes, seed=seeds)
def test_every_module_kind_is_sound(kind, box, seed):
    check_linear_bounds(make_stack(["linear", "tanh", "linear", kind, "linear"], len(box), seed),
                        box, seed)


@settings(max_examples=60, deadline=None)
@given(kinds=st.lists(st.sampled_from(KINDS), min_size=2, max_size=7), box=boxes, seed=seeds,
       nest=st.booleans())
def test_random_deep_stacks_are_sound(kinds, box, seed, nest):
    # every kind, including those bounded by interval arithmetic (a new chain starts there)
    check_linear_bounds(make_stack(kinds, len(box), seed, nest), box, seed)


@settings(max_examples=30, deadline=None)
@given(acts=st.lists(st.sampled_from(ACTIVATIONS), min_size=1, max_size=4), box=boxes,
       seed=seeds)
def test_alternating_affine_activation_stacks_are_sound(acts, box, seed):
    kinds = ["linear"]
    for act in acts:
        kinds += [act, "linear"]
    check_linear_bounds(make_stack(kinds, len(box), seed), box, seed)


def deep_net(seed: int = 0) -> nn.Sequential:
    torch.manual_seed(seed)
    layers: list[nn.Module] = []
    sizes = [3, 16, 16, 16, 16, 2]
    for i, (n, m) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(n, m))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU() if i % 2 == 0 else nn.Tanh())
    return nn.Sequential(*layers).double()


def test_strictly_tighter_than_interval_bounds_on_a_deep_network():
    model, box = deep_net(), [(-0.5, 0.5)] * 3
    lin, ibp = linear_bounds(model, box), interval_bounds(model, box)
    check_linear_bounds(model, box, 0)
    w_lin = lin[-1].post[1] - lin[-1].post[0]
    w_ibp = ibp[-1].post[1] - ibp[-1].post[0]
    assert np.all(w_lin <= 0.25 * w_ibp), (w_lin, w_ibp)  # measured: ≈ 0.04


def test_published_double_integrator_controller():
    model = load_controller("nfl-veripy-double-integrator").double()
    box = [(2.5, 3.0), (-0.25, 0.25)]
    lin, ibp = linear_bounds(model, box), interval_bounds(model, box)
    lo, hi = np.array(box).T
    x = lo + (hi - lo) * np.random.default_rng(0).random((100_000, 2))
    x = np.concatenate([x, sample_box(box, 0, 0)])
    with torch.no_grad():
        u = model(torch.tensor(x)).numpy()
    assert_inside(lin[-1].post, u)
    for rec, ref in zip(lin, ibp, strict=True):
        assert_within(rec.pre, ref.pre)
        assert_within(rec.post, ref.post)
    width = (lin[-1].post[1] - lin[-1].post[0])[0]
    assert width < 0.5 * (ibp[-1].post[1] - ibp[-1].post[0])[0]
    assert width < 1.05 * (u.max() - u.min())


@pytest.mark.parametrize("linear", ["substitute", "equality"])
@settings(max_examples=15, deadline=None)
@given(acts=st.lists(st.sampled_from(ACTIVATIONS + ("pade",)), min_size=1, max_size=3),
       box=boxes, seed=seeds)
def test_export_with_linear_bounds_contains_the_forward_pass(linear, acts, box, seed):
    kinds = ["linear"]
    for act in acts:
        kinds += [act, "linear"]
    model = make_stack(kinds, len(box), seed)
    s = certify.export(model, box, linear=linear, bounds="linear")
    values, _ = trace(model, s.input_vars, sample_box(box, 40, seed))
    assert_satisfies(s, values)
    ref = certify.export(model, box, linear=linear, bounds="interval")
    assert set(s.boxes) == set(ref.boxes)
    for v, (lo, hi) in s.boxes.items():
        assert ref.boxes[v][0] <= lo and hi <= ref.boxes[v][1]


def test_export_bounds_option():
    model, box = deep_net(), [(-0.5, 0.5)] * 3
    assert certify.export(model, box, bounds=True).boxes == \
        certify.export(model, box, bounds="interval").boxes
    assert set(certify.export(model, box, bounds=False).boxes) == {"x0", "x1", "x2"}
    with pytest.raises(ValueError, match="bounds must be"):
        certify.export(model, box, bounds="crown")
