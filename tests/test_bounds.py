"""certify.bounds.interval: interval bound propagation, and the tanh/sigmoid relaxations on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_export_helpers import make_module, make_stack, sample_box, trace
from torch import nn

import certify
from certify.bounds.interval import (
    affine_bounds,
    flatten,
    input_box,
    interval_bounds,
    polynomial_bounds,
)
from certify.encode.relaxations import sigmoid_relaxation, tanh_relaxation
from certify.errors import (
    DimensionError,
    EmptySetError,
    InvalidParameterError,
    UnsupportedModuleError,
)
from certify.sets.semialgebraic import SemialgebraicSet
from torch_ratnn import IReLU, Rsig, Rtanh

ELEMENTWISE = ("relu", "hardtanh", "relu6", "tanh", "sigmoid", "rtanh", "rsig", "irelu",
               "pade", "rational_activation")
CRITICAL = np.array([0.0, -2.0, 2.0, -4.0, 4.0, 6.0])


def interval(sign: str):
    """Intervals with l < 0 < u, l >= 0, u <= 0, or of zero width."""
    a, b = st.floats(0, 12), st.floats(0, 12)
    if sign == "mixed":
        return st.tuples(a, b).map(lambda t: (-t[0] - 1e-3, t[1] + 1e-3))
    if sign == "pos":
        return st.tuples(a, b).map(lambda t: (t[0], t[0] + t[1]))
    if sign == "neg":
        return st.tuples(a, b).map(lambda t: (-t[0] - t[1], -t[0]))
    return a.map(lambda t: (t - 6, t - 6))


def dense(lo: float, hi: float) -> np.ndarray:
    inside = CRITICAL[(CRITICAL >= lo) & (CRITICAL <= hi)]
    return np.unique(np.concatenate([np.linspace(lo, hi, 4001), [lo, hi], inside]))


def refined_extremes(m: nn.Module, v: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """The sampled min and max of ``m``, each refined by zooming a grid onto the bracket
    around the best sample (so sharp peaks, e.g. at the kinks of |Q|, are found)."""
    out = []
    for sign in (1.0, -1.0):
        grid, vals = v, f
        for _ in range(6):
            i = int(np.argmin(sign * vals))
            grid = np.linspace(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)], 1001)
            with torch.no_grad():
                vals = m(torch.tensor(grid[:, None])).numpy()[:, 0]
        out.append(sign * min((sign * f).min(), (sign * vals).min()))
    return out[0], out[1]


@pytest.mark.parametrize("kind", ELEMENTWISE)
@pytest.mark.parametrize("sign", ["mixed", "pos", "neg", "point"])
@settings(max_examples=15, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**20))
def test_elementwise_bounds_are_sound_and_tight(kind, sign, data, seed):
    lo, hi = data.draw(interval(sign))
    m, _ = make_module(kind, 1, seed)
    v = dense(lo, hi)
    with torch.no_grad():
        f = m(torch.tensor(v[:, None])).numpy()[:, 0]
    (rec,) = interval_bounds(m, [(lo, hi)])
    assert rec.post[0][0] <= f.min() and f.max() <= rec.post[1][0]
    low, high = refined_extremes(m, v, f)  # tight: the true extremes are the bounds
    span = 1 + np.abs(f).max()
    assert low - rec.post[0][0] <= 1e-8 * span and rec.post[1][0] - high <= 1e-8 * span


def test_closed_form_extrema():
    (rec,) = interval_bounds(Rtanh(), [(-10, 10)])
    assert rec.post[0][0] == pytest.approx(-1) and rec.post[1][0] == pytest.approx(1)
    (rec,) = interval_bounds(Rsig(), [(-10, 10)])
    assert rec.post[0][0] == pytest.approx(0, abs=1e-10) and rec.post[1][0] == pytest.approx(1)
    (rec,) = interval_bounds(IReLU(), [(-1, 2)])
    assert rec.internal["aux"][0][0] == pytest.approx(1)  # √(v²+1) at v = 0
    assert rec.post[1][0] == pytest.approx(np.sqrt(5) + 1)


def test_widening_is_tiny_but_outward():
    (rec,) = interval_bounds(nn.Tanh(), [(0.3, 0.3)])
    assert rec.post[0][0] < np.tanh(0.3) < rec.post[1][0]
    assert rec.post[1][0] - rec.post[0][0] < 1e-11


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**20), n=st.integers(1, 3))
def test_affine_bounds_are_exact(seed, n):
    rng = np.random.default_rng(seed)
    w, b = rng.normal(size=(3, n)), rng.normal(size=3)
    lo = rng.uniform(-2, 0, n)
    hi = lo + rng.uniform(0, 2, n)
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(n, -1).T
    values = corners @ w.T + b
    blo, bhi = affine_bounds(w, b, lo, hi)
    np.testing.assert_allclose(blo, values.min(axis=0), atol=1e-10)
    np.testing.assert_allclose(bhi, values.max(axis=0), atol=1e-10)
    assert np.all(blo <= values.min(axis=0)) and np.all(values.max(axis=0) <= bhi)


def test_polynomial_bounds_by_monomial_interval_arithmetic():
    # p = x² − 2xy + 3 on x ∈ [−1, 2], y ∈ [0, 1]: x² ∈ [0, 4], xy ∈ [−1, 2]
    exps = np.array([[0, 0], [2, 0], [1, 1]])
    lo, hi = polynomial_bounds(np.array([3.0, 1.0, -2.0]), exps, np.array([-1.0, 0]),
                               np.array([2.0, 1]))
    assert lo == pytest.approx(3 + 0 - 4) and hi == pytest.approx(3 + 4 + 2)


@pytest.mark.parametrize("kind", ["rational_layer", "refined", "batchnorm", "linear"])
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**20), n=st.integers(1, 3), lo=st.floats(-2, 1),
       width=st.floats(0, 2))
def test_multivariate_bounds_are_sound(kind, seed, n, lo, width):
    box = [(lo, lo + width)] * n
    model = make_stack([kind], n, seed)
    values, io = trace(model, tuple(f"x{i}" for i in range(n)), sample_box(box, 200, seed))
    for rec, (_, b) in zip(interval_bounds(model, box), io, strict=True):
        assert np.all(rec.post[0] <= b.min(axis=0)) and np.all(b.max(axis=0) <= rec.post[1])
        for key, (ilo, ihi) in rec.internal.items():  # the controller's hidden layers
            got = np.stack([values[f"layer0.{key.split('.')[0]}.neuron{i}.{key.split('.')[1]}"]
                            for i in range(ilo.size)], axis=1)
            assert np.all(ilo <= got.min(axis=0)) and np.all(got.max(axis=0) <= ihi)


def tanh_constraints(relax, v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    c = relax.offset
    return np.stack([
        phi - relax.slope * v - relax.lower,
        relax.slope * v + relax.upper - phi,
        (phi - c - relax.sector_lo * v) * (relax.sector_hi * v - phi + c),
    ])


@pytest.mark.parametrize("sign", ["mixed", "pos", "neg", "point"])
@pytest.mark.parametrize("fn", ["tanh", "sigmoid"])
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_sshape_relaxations_are_sound(sign, fn, data):
    lo, hi = data.draw(interval(sign))
    v = np.concatenate([np.linspace(lo, hi, 2001), [lo, hi, 0.0 if lo <= 0 <= hi else lo]])
    if fn == "tanh":
        relax, phi = tanh_relaxation(np.array([lo]), np.array([hi])), np.tanh(v)
    else:
        relax = sigmoid_relaxation(np.array([lo]), np.array([hi]))
        phi = torch.sigmoid(torch.tensor(v)).numpy()
    assert tanh_constraints(relax, v, phi).min() >= -1e-12


def test_sshape_band_is_chord_and_tangent_on_convex_and_concave_parts():
    r = tanh_relaxation(np.array([0.5]), np.array([2.0]))
    chord = (np.tanh(2) - np.tanh(0.5)) / 1.5
    assert r.slope[0] == pytest.approx(chord)
    assert r.lower[0] == pytest.approx(np.tanh(0.5) - chord * 0.5)  # chord below (concave)
    assert r.sector_lo[0] == pytest.approx(np.tanh(2) / 2)
    assert r.sector_hi[0] == pytest.approx(np.tanh(0.5) / 0.5)
    wide = tanh_relaxation(np.array([-1e4]), np.array([1e4]))
    assert np.isfinite(wide.lower).all() and wide.upper[0] - wide.lower[0] < 2.01


def test_records_chain_and_name_positions():
    model = nn.Sequential(nn.Linear(2, 3), nn.Sequential(nn.ReLU(), nn.Linear(3, 1)))
    recs = interval_bounds(model.double(), [(-1, 1), (0, 1)])
    assert [r.position for r in recs] == ["model[0]", "model[1][0]", "model[1][1]"]
    assert recs[1].module == "model[1][0] (nn.ReLU)" and recs[2].index == 2
    for a, b in zip(recs, recs[1:], strict=False):
        assert np.array_equal(a.post[0], b.pre[0]) and np.array_equal(a.post[1], b.pre[1])
    assert [p for p, _ in flatten(model)] == [r.position for r in recs]


def test_input_box_forms_and_errors():
    names, lo, hi = input_box({"a": (0, 1), "b": (-1, 2)})
    assert names == ("a", "b") and lo.tolist() == [0, -1] and hi.tolist() == [1, 2]
    names, _, _ = input_box(SemialgebraicSet.box([(0, 1)]))
    assert names == ("x0",)
    with pytest.raises(EmptySetError, match="'x1'.*finite"):
        input_box([(0, 1), (0, np.inf)])
    with pytest.raises(EmptySetError, match="'b'"):
        input_box(SemialgebraicSet("a b", boxes={"a": (0, 1)}))
    with pytest.raises(EmptySetError, match="empty"):
        input_box([(1, 0)])
    with pytest.raises(DimensionError, match="pairs"):
        input_box([0, 1])


def test_propagation_errors_name_the_module():
    with pytest.raises(UnsupportedModuleError, match=r"model\[1\] \(nn.GELU\).*register_enc"):
        interval_bounds(nn.Sequential(nn.Linear(1, 1), nn.GELU()), [(0, 1)])
    lin = nn.Linear(2, 2)
    with torch.no_grad():
        lin.bias[1] = float("nan")
    with pytest.raises(InvalidParameterError, match=r"model\[0\] \(nn.Linear\).*'bias'"):
        interval_bounds(nn.Sequential(lin), [(0, 1)] * 2)
    with pytest.raises(DimensionError, match=r"model\[2\].*expects 3 .* receives 2"):
        interval_bounds(nn.Sequential(nn.Linear(1, 2), nn.ReLU(), nn.Linear(3, 1)).double(),
                        [(0, 1)])
    with pytest.raises(UnsupportedModuleError, match="training mode"):
        interval_bounds(nn.BatchNorm1d(1).double(), [(0, 1)])
    with pytest.raises(InvalidParameterError, match=r"torch.float32.*model\.double\(\)"):
        interval_bounds(nn.Sequential(nn.Linear(1, 1)), [(0, 1)])


def test_overflowing_bounds_become_infinite_never_nan():
    """Interval arithmetic through a deep stack of high-degree layers overflows; the
    bounds must then widen to ±inf (sound), never become NaN (found by hypothesis)."""
    model = make_stack(["rational_activation", "rational_layer", "refined", "refined",
                        "linear"], n_in=1, seed=3)
    records = interval_bounds(model, [(0.0, 1.0)])
    for rec in records:
        for side in (*rec.pre, *rec.post):
            assert not np.isnan(side).any(), rec.position
    assert records[-1].post[0].max() < -1e300 and records[-1].post[1].min() > 1e300
    certify.export(model, [(0.0, 1.0)])  # no EmptySetError for a NaN box
