"""The export side of the adversary (issue 13, classes 4 and 5 and the caveats): the
exported set contains the network's forward passes in exact arithmetic of its float64
parameters, and every box contains the exact values and extrema.

The reference is computed in :class:`fractions.Fraction` (the networks here are rational
functions of their inputs) or with mpmath at 60 digits: never by the float code under test.
"""

from __future__ import annotations

from fractions import Fraction

import mpmath
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.encode import export
from certify.errors import DimensionError, EmptySetError, InvalidParameterError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities
from torch_ratnn import PadeActivation, RationalActivation, Rsig, Rtanh

mpmath.mp.dps = 60


# --------------------------------------------------------------------------- exact reference


def _poly(c, x: Fraction) -> Fraction:
    out = Fraction(0)
    for ck in reversed([Fraction(float(v)) for v in c]):
        out = out * x + ck
    return out


def exact_trace(model: nn.Sequential, x: list[float], prefix: str = "layer") -> dict:
    """Every variable export creates, in exact arithmetic of the float64 parameters, for
    chains of Linear, Rtanh, Rsig, ReLU, LeakyReLU, Padé and rational activations."""
    vals: dict[str, Fraction] = {f"x{i}": Fraction(v) for i, v in enumerate(x)}
    sig = [Fraction(v) for v in x]
    for k, m in enumerate(model):
        name = f"{prefix}{k}"
        for i, v in enumerate(sig):
            vals[f"{name}.neuron{i}.pre"] = v
        if isinstance(m, nn.Linear):
            w = m.weight.detach().double().numpy()
            b = np.zeros(w.shape[0]) if m.bias is None else m.bias.detach().double().numpy()
            sig = [sum((Fraction(float(w[i, j])) * sig[j] for j in range(len(sig))),
                       Fraction(float(b[i]))) for i in range(w.shape[0])]
        elif isinstance(m, Rtanh):
            sig = [4 * v / (v * v + 4) for v in sig]
        elif isinstance(m, Rsig):
            sig = [(v + 4) ** 2 / (2 * (v * v + 16)) for v in sig]
        elif isinstance(m, nn.ReLU):
            sig = [max(v, Fraction(0)) for v in sig]
        elif isinstance(m, nn.LeakyReLU):
            a = Fraction(float(m.negative_slope))
            for i, v in enumerate(sig):
                vals[f"{name}.neuron{i}.aux0"] = max(v, Fraction(0))
                vals[f"{name}.neuron{i}.aux1"] = max(-v, Fraction(0))
            sig = [v if v >= 0 else a * v for v in sig]
        elif isinstance(m, PadeActivation):
            p = m.numerator_coefficients().detach().numpy()
            q = m.denominator_coefficients().detach().numpy()
            out = []
            for i, v in enumerate(sig):
                qv = _poly(q, v)
                vals[f"{name}.neuron{i}.aux"] = abs(qv)
                vals[f"{name}.neuron{i}.q"] = qv
                out.append(_poly(p, v) / (1 + abs(qv)))
            sig = out
        elif isinstance(m, RationalActivation):
            p = m.numerator_coefficients().detach().numpy()
            q = m.denominator_coefficients().detach().numpy()
            eps = Fraction(m.denominator_lower_bound)
            out = []
            for i, v in enumerate(sig):
                qv = _poly(q, v)
                vals[f"{name}.neuron{i}.den"] = qv
                vals[f"{name}.neuron{i}.clamp"] = max(qv, eps)
                out.append(_poly(p, v) / max(qv, eps))
            sig = out
        else:
            raise TypeError(type(m))
        for i, v in enumerate(sig):
            vals[f"{name}.neuron{i}.post"] = v
    return vals


def _eval(p: Polynomial, point: dict) -> Fraction:
    total = Fraction(0)
    for row, c in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=True):
        term = Fraction(c)
        for v, e in zip(p.vars, row, strict=True):
            if e:
                term *= point[v] ** e
        total += term
    return total


def assert_exact_member(s: SemialgebraicSet, point: dict) -> None:
    """The exact point satisfies every equality exactly, every inequality and every box."""
    for h, label in zip(s.equalities, s.equality_labels, strict=True):
        assert _eval(h, point) == 0, label
    for g, label in zip(s.inequalities, s.inequality_labels, strict=True):
        assert _eval(g, point) >= 0, label
    for v, (lo, hi) in s.boxes.items():
        assert Fraction(lo) <= point[v] <= Fraction(hi), (v, lo, float(point[v]), hi)


def check_chain(model: nn.Sequential, box, xs, linear: str = "substitute") -> SemialgebraicSet:
    s = export(model, box, linear=linear)
    for x in xs:
        assert_exact_member(s, exact_trace(model, list(map(float, x))))
    return s


def linear(w, b) -> nn.Linear:
    w = torch.as_tensor(w, dtype=torch.float64)
    m = nn.Linear(w.shape[1], w.shape[0]).double()
    with torch.no_grad():
        m.weight.copy_(w)
        m.bias.copy_(torch.as_tensor(b, dtype=torch.float64))
    return m


# --------------------------------------------------------------------------- class 4


def test_issue_example_cancelling_biases_keep_the_exact_output():
    model = nn.Sequential(linear([[1.0]], [1e12]), linear([[0.1]], [-1e11]))
    s = check_chain(model, [(-1.0, 1.0)], [[1.0], [-1.0], [0.3]])
    exact = exact_trace(model, [1.0])["layer1.neuron0.post"]
    assert float(exact) == pytest.approx(0.1000055511, abs=1e-10)
    out = s.output_vars[0]
    assert s.boxes[out][1] >= exact  # main: out = 0.1 x, whose maximum is 0.1


@pytest.mark.parametrize("seed", range(4))
def test_random_chains_with_cancelling_biases_are_exact(seed):
    rng = np.random.default_rng(seed)
    big = 10.0 ** rng.integers(6, 13)
    w1, w2, w3 = rng.normal(size=(3, 2)), rng.normal(size=(2, 3)) / 3, rng.normal(size=(1, 2))
    b1 = rng.normal(size=3) * big
    b2 = -(w2 @ b1) + rng.normal(size=2)  # cancels b1 up to rounding
    model = nn.Sequential(linear(w1, b1), linear(w2, b2), Rtanh(), linear(w3, [0.0]))
    box = [(-1.0, 1.0), (-2.0, 0.5)]
    check_chain(model, box, rng.uniform([-1, -2], [1, 0.5], size=(5, 2)))


@pytest.mark.parametrize("mode", ["substitute", "equality"])
def test_substituted_products_that_are_not_float64_are_bound_to_variables(mode):
    model = nn.Sequential(linear([[0.1, 0.3], [0.7, -0.2]], [0.1, 1e-3]), Rtanh(),
                          linear([[0.3, 0.1]], [0.0]), Rsig())
    s = check_chain(model, [(-1.0, 1.0), (-1.0, 1.0)], [[0.5, -0.25], [1.0, 1.0]], mode)
    assert "layer1.neuron0.pre" in s.variables  # 0.1² is not a float64: no substitution


def test_pade_square_of_q_stays_exact():
    m = PadeActivation(3, 2).double()
    with torch.no_grad():
        m.numerator.copy_(torch.tensor([0.1, 1.0, 0.3, 0.2], dtype=torch.float64))
        m.denominator.copy_(torch.tensor([0.3, -0.7, 0.1], dtype=torch.float64))
    model = nn.Sequential(linear([[0.5]], [0.1]), m)
    s = check_chain(model, [(-3.0, 3.0)], [[-2.0], [0.5], [3.0]])
    assert "layer1.neuron0.q" in s.variables


def test_leaky_relu_is_exact_for_any_slope():
    for slope in (0.01, 0.5, -0.3, 1.7):
        model = nn.Sequential(linear([[1.0], [-0.5]], [0.1, 0.2]), nn.LeakyReLU(slope))
        check_chain(model, [(-2.0, 2.0)], [[-2.0], [-0.1], [0.0], [1.5]])


# --------------------------------------------------------------------------- class 5


def valley_activation(scale: float = 3e5, eps: float = 0.01) -> RationalActivation:
    """1/Q with Q = ε + (scale (0.3 + x))², a valley of depth ε and width ~ 1/scale."""
    m = RationalActivation(3, 2, denominator_lower_bound=eps).double()
    with torch.no_grad():
        m.numerator.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64))
        m.denominator_factor.copy_(torch.tensor([[0.3 * scale, 0.0], [scale, 0.0]],
                                                dtype=torch.float64))
    return m


def mp_extrema(f, lo: float, hi: float, critical) -> tuple:
    """min and max of f over [lo, hi] at 60 digits from the endpoints and ``critical``."""
    pts = [mpmath.mpf(lo), mpmath.mpf(hi)] + [c for c in critical if lo <= c <= hi]
    vals = [f(p) for p in pts]
    return min(vals), max(vals)


def _mp(c):
    return [mpmath.mpf(float(v)) for v in c]


def rational_critical(p, q, floor=None):
    """Real roots of P'Q − PQ' (and of Q − floor) at 60 digits."""
    x = mpmath.mpf
    pp, qq = _mp(p), _mp(q)

    def ev(c, t):
        return mpmath.polyval(c[::-1], t)

    out = []
    dp = [k * pp[k] for k in range(1, len(pp))] or [x(0)]
    dq = [k * qq[k] for k in range(1, len(qq))] or [x(0)]
    n = max(len(dp) + len(qq), len(pp) + len(dq))
    num = [x(0)] * n
    for i, a in enumerate(dp):
        for j, b in enumerate(qq):
            num[i + j] += a * b
    for i, a in enumerate(pp):
        for j, b in enumerate(dq):
            num[i + j] -= a * b
    polys = [num] + ([[qq[0] - floor] + qq[1:]] if floor is not None else [])
    for c in polys:
        while len(c) > 1 and c[-1] == 0:
            c = c[:-1]
        if len(c) > 1:
            out += [r.real for r in mpmath.polyroots(c[::-1], maxsteps=200, extraprec=200)
                    if abs(r.imag) < 1e-30]
    return out, ev


@pytest.mark.parametrize("scale", [3e5, 1e4, 2e6])
def test_valley_of_a_rational_activation_is_inside_its_box(scale):
    m = valley_activation(scale)
    p = m.numerator_coefficients().detach().numpy()
    q = m.denominator_coefficients().detach().numpy()
    eps = m.denominator_lower_bound
    crit, ev = rational_critical(p, q, eps)
    low, high = mp_extrema(lambda t: ev(_mp(p), t) / max(ev(_mp(q), t), eps),
                           -1.0, 1.0, crit)
    (rec,) = interval_bounds(m, [(-1.0, 1.0)])
    lo, hi = rec.post[0][0], rec.post[1][0]
    assert lo <= low and high <= hi  # main: 99.9024 < exact maximum 99.9268 for 3e5
    assert hi - high <= 1e-9 * (1 + abs(high))  # and tight


def test_valley_of_a_pade_unit_is_inside_its_box():
    m = PadeActivation(2, 2).double()
    with torch.no_grad():  # 1 + |Q| with Q = 1e4 (x − 0.2)², a sharp kink of 1 + |Q|
        m.numerator.copy_(torch.tensor([1.0, 0.5, 0.0], dtype=torch.float64))
        m.denominator.copy_(torch.tensor([400.0, -4000.0, 1e4], dtype=torch.float64))
    p = m.numerator_coefficients().detach().numpy()
    q = m.denominator_coefficients().detach().numpy()
    pp, qq = _mp(p), _mp(q)

    def f(t):
        return mpmath.polyval(pp[::-1], t) / (1 + abs(mpmath.polyval(qq[::-1], t)))

    one_plus_q = [q[0] + 1.0, *q[1:]]  # Q ≥ 0 here, so the unit is P/(1 + Q)
    crit, _ = rational_critical(p, one_plus_q)
    low, high = mp_extrema(f, -1.0, 1.0, crit + [mpmath.mpf(0.2)])
    assert high > 1.1  # the maximum is just right of the kink at 0.2
    (rec,) = interval_bounds(m, [(-1.0, 1.0)])
    assert rec.post[0][0] <= low and high <= rec.post[1][0]
    assert rec.post[1][0] - high <= 1e-9 * (1 + abs(high))


@pytest.mark.parametrize("unit, point", [(Rtanh(), 2.0), (Rtanh(), -2.0), (Rsig(), 4.0),
                                         (Rsig(), -4.0)])
def test_fixed_units_at_their_extrema(unit, point):
    for width in (1e-12, 1e-6, 1.0):
        box = [(point - width, point + width)]
        (rec,) = interval_bounds(unit, box)
        model = nn.Sequential(unit)
        for x in (point - width, point, point + width):
            v = exact_trace(model, [x], "layer")["layer0.neuron0.post"]
            assert Fraction(rec.post[0][0]) <= v <= Fraction(rec.post[1][0])


def test_irelu_box_at_large_negative_inputs():
    from torch_ratnn import IReLU

    for lo in (-1e8, -1e15):
        (rec,) = interval_bounds(IReLU(), [(lo, lo + 1.0)])
        exact = [mpmath.sqrt(mpmath.mpf(v) ** 2 + 1) + v - 1 for v in (lo, lo + 1.0)]
        assert rec.post[0][0] <= min(exact) and max(exact) <= rec.post[1][0]


# --------------------------------------------------------------------------- caveats


def test_degenerate_box_polynomial_is_nonnegative_on_its_point():
    for value in (0.1, 1 / 3, 1e-300, 12345.678):
        (g,) = box_inequalities({"x": (value, value)})
        assert _eval(g, {"x": Fraction(value)}) >= 0
    for lo, hi in ((0.1, 0.7), (-1e-17, 3.3)):
        (g,) = box_inequalities({"x": (lo, hi)})
        for x in (lo, hi, (lo + hi) / 2):
            assert _eval(g, {"x": Fraction(x)}) >= 0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float16])
def test_low_precision_models_are_refused_with_the_conversion(dtype):
    model = nn.Sequential(nn.Linear(2, 2), Rtanh()).to(dtype)
    with pytest.raises(InvalidParameterError, match=r"model\.double\(\)"):
        export(model, [(-1, 1), (-1, 1)])
    export(model.double(), [(-1, 1), (-1, 1)])


def test_huge_and_non_finite_weights_are_refused_naming_the_parameter():
    model = nn.Sequential(linear([[1e160]], [0.0]), Rtanh())
    with pytest.raises(InvalidParameterError, match=r"model\[0\] \(nn.Linear\).*'weight'"):
        export(model, [(-1, 1)])
    model = nn.Sequential(linear([[1.0]], [float("nan")]))
    with pytest.raises(InvalidParameterError, match="'bias'"):
        export(model, [(-1, 1)])


def test_bad_boxes_raise_specific_errors():
    model = nn.Sequential(nn.Linear(2, 1).double())
    with pytest.raises(EmptySetError, match="x0"):
        export(model, [(np.inf, np.inf), (0, 1)])
    with pytest.raises(DimensionError, match="x0.*pair"):
        export(model, [(0, 1, 2), (0, 1, 2)])
    with pytest.raises(DimensionError, match="flat"):
        export(model, [-1, 1, -1, 1])
    with pytest.raises(DimensionError, match="'a'"):
        export(model, {"a": (0, 1, 2), "b": (0, 1)})
    with pytest.raises(EmptySetError, match="NaN"):
        export(model, [(np.nan, 1), (0, 1)])
    with pytest.raises(EmptySetError, match="empty"):
        SemialgebraicSet.box({"x": (np.inf, np.inf)})
    with pytest.raises(DimensionError, match="flat"):
        SemialgebraicSet.box([-1, 1, -1, 1])


def test_nan_inside_the_input_set_is_refused():
    bad = SemialgebraicSet(["x0", "x1"], inequalities=[Polynomial.variable("x0") - 0.5],
                           boxes={"x0": (0, 1), "x1": (0, 1)})
    # a NaN coefficient, however it got there (Polynomial arithmetic with a NaN scalar)
    bad.inequalities[0] = Polynomial._raw(("x0",), np.array([[1]]), np.array([np.nan]))
    with pytest.raises(InvalidParameterError, match="inequality 0"):
        export(nn.Sequential(nn.Linear(2, 1).double()), bad)


# --------------------------------------------------------------------------- hypothesis


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**20), big=st.integers(3, 14), depth=st.integers(2, 4),
       mode=st.sampled_from(["substitute", "equality"]))
def test_search_affine_chains_with_cancelling_biases(seed, big, depth, mode):
    rng = np.random.default_rng(seed)
    layers, width, bias = [], 2, np.zeros(2)
    for _ in range(depth):
        out = int(rng.integers(1, 4))
        w = rng.normal(size=(out, width))
        b = -(w @ bias) + rng.normal(size=out) * 10.0 ** rng.integers(-3, 1)
        if len(layers) == 0:
            b = rng.normal(size=out) * 10.0**big
        layers.append(linear(w, b))
        width, bias = out, b
    layers.append(Rtanh())
    model = nn.Sequential(*layers)
    check_chain(model, [(-1.0, 1.0), (-1.0, 1.0)], rng.uniform(-1, 1, size=(3, 2)), mode)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**20), log_scale=st.floats(0, 5.5), centre=st.floats(-0.9, 0.9),
       log_eps=st.floats(-4, 0))
def test_search_rational_units_near_their_poles(seed, log_scale, centre, log_eps):
    rng = np.random.default_rng(seed)
    scale, eps = 10.0**log_scale, 10.0**log_eps
    m = RationalActivation(3, 2, denominator_lower_bound=eps).double()
    with torch.no_grad():
        m.numerator.copy_(torch.tensor(rng.normal(size=4), dtype=torch.float64))
        m.denominator_factor.copy_(torch.tensor(
            [[-centre * scale, rng.normal() * 0.1], [scale, rng.normal() * 0.1]],
            dtype=torch.float64))
    p = m.numerator_coefficients().detach().numpy()
    q = m.denominator_coefficients().detach().numpy()
    crit, ev = rational_critical(p, q, eps)
    low, high = mp_extrema(lambda t: ev(_mp(p), t) / max(ev(_mp(q), t), eps),
                           -1.0, 1.0, crit)
    (rec,) = interval_bounds(m, [(-1.0, 1.0)])
    assert rec.post[0][0] <= low and high <= rec.post[1][0]
    xs = rng.uniform(-1, 1, size=4).tolist() + [centre]
    check_chain(nn.Sequential(m), [(-1.0, 1.0)], [[x] for x in xs])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**20))
def test_search_float32_networks(seed):
    torch.manual_seed(seed)
    model = nn.Sequential(nn.Linear(2, 4), Rtanh(), nn.Linear(4, 1), Rtanh())
    box = [(-1.0, 1.0), (-1.0, 1.0)]
    with pytest.raises(InvalidParameterError, match=r"float32.*model\.double\(\)"):
        export(model, box)
    double = model.double()
    s = export(double, box)
    x = torch.rand(2000, 2, dtype=torch.float64) * 2 - 1
    with torch.no_grad():
        y = double(x).numpy()[:, 0]
    lo, hi = s.boxes[s.output_vars[0]]
    assert lo <= y.min() and y.max() <= hi  # torch's float64 forward passes, in the box
    for row in x[:3].tolist():
        assert_exact_member(s, exact_trace(double, row))
