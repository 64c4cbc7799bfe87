"""Bounds past the float64 range (issue 32): an exact rational too large for a float is
rounded outward to ±inf (or the float range's end), or refused with an error naming the
piece, never an OverflowError; exact numbers below the range or between floats are rounded
outward, not to nearest."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import sympy
import torch
from test_export_helpers import make_stack
from test_linear_bounds import check_linear_bounds
from torch import nn

from certify import Plant, encode
from certify.bounds.interval import interval_bounds
from certify.bounds.linear import linear_bounds
from certify.bounds.model import input_box
from certify.encode.core import export
from certify.encode.exact import ExactPoly
from certify.encode.relaxations import tanh_relaxation
from certify.errors import EmptySetError, InvalidParameterError
from certify.loops.centring import shift_with_error
from certify.loops.enclosure import expression_range
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import bracket, round_down, round_up, sqrt_enclosure
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities
from certify.sos.check import rational as check_rational
from torch_ratnn import Rsig, Rtanh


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


# ------------------------------------------------------------ bounds past the float range

def _chain(*weights, act=None):
    """1-D linear layers with the given weights (then ``act``), float64."""
    layers = []
    for w in weights:
        lin = nn.Linear(1, 1).double()
        with torch.no_grad():
            lin.weight.fill_(w)
            lin.bias.fill_(0.0)
        layers.append(lin)
    return nn.Sequential(*layers, *([act] if act is not None else [])).double()


HUGE = (1e150, 1e150, 1e150 / 3)  # at x = 1 the exact output is 1e450/3, past the range


@pytest.mark.parametrize("bounds", [interval_bounds, linear_bounds])
def test_an_output_past_the_float_range_is_bounded_by_inf(bounds):
    """The exact value 1e450/3 has no float: its upper bound is inf, never the float range's
    end (numpy's nan_to_num made ±inf into ±1.8e308, excluding the true value)."""
    lo, hi = bounds(_chain(*HUGE), [(0.0, 1.0)])[-1].post
    assert hi[0] == math.inf and lo[0] <= 0.0
    exact = Fraction(HUGE[0]) * Fraction(HUGE[1]) * Fraction(HUGE[2])
    assert exact > Fraction(float(np.finfo(np.float64).max))


@pytest.mark.parametrize("act, whole", [(nn.Tanh(), (-1.0, 1.0)), (nn.Sigmoid(), (0.0, 1.0)),
                                        (Rtanh(), (-1.0, 1.0)), (Rsig(), (0.0, 1.0))])
def test_bounded_units_keep_their_range_after_an_overflow(act, whole):
    """Past an infinite pre-activation a bounded unit's post is still within its range."""
    for bounds in (interval_bounds, linear_bounds):
        rec = bounds(_chain(*HUGE, act=act), [(0.0, 1.0)])[-1]
        assert math.isinf(rec.pre[1][0])
        lo, hi = rec.post
        assert whole[0] - 1e-9 <= lo[0] <= whole[0] and whole[1] <= hi[0] <= whole[1] + 1e-9


def test_tanh_band_is_sound_on_an_unbounded_pre_activation():
    """The band of tanh on (−inf, inf) is −1 ≤ φ ≤ 1 (slope 0), its sector 0 ≤ φ/v ≤ 1;
    the export of the overflowing chain has finite coefficients."""
    r = tanh_relaxation(np.array([-np.inf, -1e308]), np.array([np.inf, 1e308]))
    assert np.all(np.isfinite(r.lower)) and np.all(np.isfinite(r.upper))
    assert np.all(r.sector_lo == 0.0) and np.all(r.sector_hi >= 1.0)
    v = np.array([-1e300, -30.0, -1.0, 0.0, 2.0, 1e300])
    for i in range(2):
        phi = np.tanh(v)
        assert np.all(phi - r.slope[i] * v - r.lower[i] >= 0)
        assert np.all(r.slope[i] * v + r.upper[i] - phi >= 0)
    s = export(_chain(*HUGE, act=nn.Tanh()), [(0.0, 1.0)])
    assert all(np.isfinite(p.coeffs).all() for p in s.inequalities + s.equalities)


@pytest.mark.parametrize("linear", ["substitute", "equality"])
def test_units_after_an_overflow_export_or_refuse_clearly(linear):
    """Past an unbounded pre-activation: sigmoid's sector is exact (a = 0, its substituted
    form rebound to a variable instead of an infinite rounding bound) and its coefficients
    finite; a BatchNorm whose scale is not a float refuses, naming the neuron (was
    OverflowError)."""
    s = export(_chain(*HUGE, act=nn.Sigmoid()), [(0.0, 1.0)], linear=linear)
    assert all(np.isfinite(p.coeffs).all() for p in s.inequalities + s.equalities)
    bn = nn.BatchNorm1d(1).double().eval()
    with torch.no_grad():
        bn.running_var.fill_(3.0)
    with pytest.raises(InvalidParameterError, match=r"layer4\.neuron0: batchnorm"):
        export(nn.Sequential(_chain(*HUGE, act=nn.ReLU()), bn), [(0.0, 1.0)], linear=linear)


# ------------------------------------------------------------ exact numbers rounded outward

@pytest.mark.parametrize("x", [Fraction(1, 3), Fraction(2, 3), sympy.Rational(-7, 10),
                               Fraction(10) ** 400, -sympy.Integer(10) ** 400,
                               Fraction(1, 3 * 10**320), Fraction(1, 10**400)])
def test_bracket_rounds_an_exact_number_outward(x):
    lo, hi = bracket(x)
    q = Fraction(int(x.numerator), int(x.denominator))
    assert (lo == -math.inf or Fraction(lo) <= q) and (hi == math.inf or q <= Fraction(hi))
    assert lo <= hi and (math.isinf(lo) or math.isinf(hi) or
                         hi - lo <= 2 * math.ulp(max(abs(lo), abs(hi))))


def test_exact_box_ends_are_rounded_outward():
    """(1/3, 2/3) as Fractions or sympy Rationals: the box holds both exact ends (to nearest,
    2/3 became 0.666…6 < 2/3); an end past the float range is an unbounded box, refused."""
    for pair in [(Fraction(1, 3), Fraction(2, 3)), (sympy.Rational(1, 3), sympy.Rational(2, 3))]:
        _, lo, hi = input_box({"x": pair})
        assert Fraction(lo[0]) <= Fraction(1, 3) and Fraction(2, 3) <= Fraction(hi[0])
        a, b = SemialgebraicSet.box({"x": pair}).boxes["x"]
        assert Fraction(a) <= Fraction(1, 3) and Fraction(2, 3) <= Fraction(b)
    with pytest.raises(EmptySetError, match="'x'"):
        input_box({"x": (0, Fraction(10) ** 400)})


@pytest.mark.parametrize("box", [(1e308, 1.5e308), (-1.7e308, 1.7e308), (-1e308, -5e307),
                                 (1e200, 1e300), (5e-324, 1e-323), (0.1, 0.3)])
def test_box_inequality_of_a_huge_box_holds_on_it(box):
    """(x − lo)(hi − x) ≥ 0 with lo + hi or lo·hi past the float range: scaled by a power
    of two, finite, and ≥ 0 at the ends and the middle (exactly), < 0 past hi."""
    (g,) = box_inequalities({"x": box})
    assert np.isfinite(g.coeffs).all()

    def value(t: Fraction) -> Fraction:
        return sum((Fraction(c) * t ** int(e[0]) for c, e in zip(g.coeffs, g.exponents,
                                                                 strict=True)), Fraction(0))

    lo, hi = Fraction(box[0]), Fraction(box[1])
    assert all(value(t) >= 0 for t in (lo, hi, (lo + hi) / 2))
    assert value(hi + (hi - lo) + 1) < 0


# ------------------------------------------------------------ export coefficients

def test_a_constraint_coefficient_past_the_float_range_is_a_clear_error(monkeypatch):
    """An encoder whose exact inequality has the coefficient 10⁴⁰⁰/3: an
    InvalidParameterError naming the layer, the label and the term (was OverflowError)."""
    from test_export import private_registries

    private_registries(monkeypatch)

    class Huge(nn.Module):
        def forward(self, x):
            return x

    def encode_huge(module, ctx):
        (v,) = ctx.pre()
        ctx.inequality(v * Fraction(10**400, 3) + 1, "huge")
        return [v]

    encode.register_encoding(Huge, encode_huge, bounder=lambda m, lo, hi: (lo, hi))
    with pytest.raises(InvalidParameterError, match=r"layer0\.huge.*10\^400 of x0"):
        export(nn.Sequential(Huge()), [(0.0, 1.0)])


def test_exact_polynomials_take_sympy_rationals_exactly():
    x = ExactPoly.variable("x")
    assert (x * sympy.Rational(1, 3)).terms == {(("x", 1),): Fraction(1, 3)}
    with pytest.raises(OverflowError, match="x\\^2"):
        (x * x * Fraction(10**400, 3)).upper_polynomial({"x": (0.0, 1.0)})


# ------------------------------------------------------------ plants and loops

@pytest.mark.parametrize("c", [sympy.Integer(10) ** 400, -sympy.Rational(10**400, 3),
                               sympy.Rational(1, 3 * 10**320), sympy.pi * sympy.Integer(10) ** 400])
def test_plant_coefficients_of_any_size_are_bracketed(c):
    """κ brackets its exact coefficient (±inf past the float range), never OverflowError."""
    x, u = sympy.symbols("x u")
    m = Plant((x,), (u,), [-x + c * x**3 + u]).polynomial_model({"x": (-1, 1)})
    ((lo, hi),) = m.coefficients.values()
    assert lo <= hi
    assert lo == -math.inf or sympy.Rational(lo) <= c
    assert hi == math.inf or c <= sympy.Rational(hi)


def test_plant_parameter_ranges_are_rounded_outward():
    x, u, d = sympy.symbols("x u d")
    p = Plant((x,), (u,), [-x + d * x + u], parameters={"d": (Fraction(1, 3), Fraction(2, 3))})
    lo, hi = p.parameters["d"]
    assert Fraction(lo) <= Fraction(1, 3) and Fraction(2, 3) <= Fraction(hi)
    with pytest.raises(EmptySetError, match="d"):
        Plant((x,), (u,), [-x + d * x + u], parameters={"d": (0, Fraction(10) ** 400)})


def test_enclosures_past_the_float_range_are_refused_clearly():
    """1/(x² + 10⁴⁰⁰): its range has no finite float bound (EmptySetError, was
    OverflowError); sin(10²⁰⁰ x): its Taylor remainder is past the range
    (InvalidParameterError naming the term)."""
    x, u = sympy.symbols("x u")
    big = sympy.Integer(10) ** 400
    with pytest.raises(EmptySetError, match="bounded box"):
        Plant((x,), (u,), [-x + 1 / (big + x**2) - 1 / big + u]).polynomial_model(
            {"x": (-1, 1)}, recast=False)
    with pytest.raises(InvalidParameterError, match="Taylor remainder of sin"):
        Plant((x,), (u,), [-x + sympy.sin(sympy.Integer(10) ** 200 * x) + u]).polynomial_model(
            {"x": (-1, 1)}, recast=False)


@pytest.mark.parametrize("e, box", [("x**3", (1e200, 1e201)), ("x**2 + 10**400", (0, 1)),
                                    ("exp(x)", (800, 900)), ("x + 10**300 - 10**300", (0, 1)),
                                    ("1/x**4", (1e-200, 1e-100))])
def test_expression_ranges_hold_past_the_float_range(e, box):
    """Interval ranges of plant terms: ±inf where a value is past the range (Python's float
    ** and exp raise, fsum overflows), otherwise containing exact values."""
    expr = sympy.sympify(e)
    lo, hi = expression_range(expr, {"x": box})
    assert lo <= hi and not (math.isnan(lo) or math.isnan(hi))
    for t in (sympy.Rational(box[0]), sympy.Rational(box[1])):
        v = expr.subs("x", t)
        assert (lo == -math.inf or sympy.Rational(lo) <= v) and \
            (hi == math.inf or v <= sympy.Rational(hi))


def test_centring_past_the_float_range_is_a_clear_error():
    x = Polynomial.variable("x")
    q, err = shift_with_error(3.0 * x * x + x, {"x": 1e100})  # 3e200: still in range
    assert np.isfinite(q.coeffs).all() and np.isfinite(err.coeffs).all()
    with pytest.raises(InvalidParameterError, match="10\\^400 of the constant term"):
        shift_with_error(3.0 * x * x + x, {"x": 1e200})


# ------------------------------------------------------------ SOS validation

@pytest.mark.parametrize("q", [Fraction(10) ** 400, -Fraction(10) ** 400, Fraction(1, 3),
                               Fraction(1, 10**400), -Fraction(7, 10**330)])
def test_validated_values_round_outward_at_any_size(q):
    """down(q) ≤ q ≤ up(q): above the float range down is its end (it was +inf, above q)."""
    lo, hi = check_rational.down(q), check_rational.up(q)
    assert lo == -math.inf or Fraction(lo) <= q
    assert hi == math.inf or q <= Fraction(hi)
    assert lo < math.inf and hi > -math.inf


def test_a_margin_past_the_float_range_is_not_absorbed(monkeypatch):
    """The rounding charge W^(deg−2) past the float range (Python's ** raised OverflowError)
    exceeds any validated margin: the certificate is not accepted."""
    from types import SimpleNamespace

    from certify.roa import margin

    x = Polynomial.variable("x")
    p = Polynomial.from_terms(["x"], [[40]], [1.0])  # W^38 with W = 1e10
    monkeypatch.setattr(margin, "_perturbations", lambda *a: [p])
    monkeypatch.setattr(margin, "centred_box", lambda loop, v: (-1e10, 1e10))
    block = SimpleNamespace(vars=("x",), basis=np.array([[1]]))
    sol = SimpleNamespace(
        validation=SimpleNamespace(sos=[SimpleNamespace(label="d", blocks=[0],
                                                        method="gram float", min_margin=1.0)]),
        program=SimpleNamespace(sos=[SimpleNamespace(label="d", blocks=[0])], blocks=[block]))
    ok, why = margin._rounding_margin(None, x, sol, "d", [])
    assert not ok and "exceeds" in why


@pytest.mark.parametrize("make", [lambda: Polynomial.constant(Fraction(10) ** 400),
                                  lambda: Polynomial.from_terms(["x"], [[1]], [10**400]),
                                  lambda: Polynomial.from_terms(["x"], [[1]],
                                                                [-Fraction(10) ** 400])])
def test_a_float_polynomial_refuses_a_coefficient_past_the_range(make):
    with pytest.raises(InvalidParameterError, match="finite"):
        make()


@pytest.mark.parametrize("act", [nn.Tanh(), nn.Sigmoid(), nn.ReLU(), nn.LeakyReLU(0.1),
                                 nn.Hardtanh()])
def test_batched_enclosures_past_the_float_range_have_no_nan(act):
    """The refinement's batched enclosures of the overflowing chain: ±inf, never NaN (a NaN
    lower bound compared False against every level, so its cell counted as outside
    {V ≤ γ}); a bounded unit keeps its range."""
    from certify.bounds.batched import Enclosure, network_enclosure

    model = nn.Sequential(_chain(*HUGE, act=act), _chain(1.0))
    lo, hi = np.array([[0.0], [0.5]]), np.array([[1.0], [0.5]])
    with np.errstate(over="ignore", invalid="ignore"):  # the overflow is the point
        e = network_enclosure(model, Enclosure.boxes(lo, hi))
        c = network_enclosure(model, Enclosure.boxes((lo + hi) / 2, (lo + hi) / 2,
                                                     gradient=False))
        bounds = [e.lo, e.hi, e.glo, e.ghi, e[0].upper(c[0], (hi - lo) / 2),
                  e[0].lower(c[0], (hi - lo) / 2)]
    assert not any(np.isnan(b).any() for b in bounds)
    assert np.all(e.lo <= e.hi)
    if isinstance(act, (nn.Tanh, nn.Sigmoid, nn.Hardtanh)):
        assert np.all(e.lo >= -1 - 1e-9) and np.all(e.hi <= 1 + 1e-9)


def test_a_saved_local_certificate_past_the_float_range_is_not_certified():
    """Lemma L's check of a V_loc whose coefficient is 10⁴⁰⁰ (a saved or edited proof):
    "not floats", not an OverflowError."""
    from types import SimpleNamespace

    from certify.roa.refine.expressions import ExactPolynomial
    from certify.roa.refine.proof import RefinementProof

    V = ExactPolynomial.from_dict(("x", "y"), {(2, 0): Fraction(10) ** 400, (0, 2): Fraction(1)})
    proof = SimpleNamespace(V_loc=V, gamma_loc=1e-3, local_box={"x": (-1.0, 1.0),
                                                                "y": (-1.0, 1.0)})
    ok, why = RefinementProof._local(proof, SimpleNamespace(states=("x", "y")), True)
    assert not ok and "not floats" in why
    with pytest.raises(ValueError, match="not float64"):
        RefinementProof.polynomial(SimpleNamespace(V=V))


def test_float_checks_of_exact_coefficients_past_the_range_answer_no():
    """"Is this exact coefficient a float64?" past the float range: no (the round trip
    through float() raised OverflowError) — a saved V with the coefficient 10⁴⁰⁰ is refused
    as not written by Certificate.save, an exact V with it has no float form."""
    from certify.roa.certificate import _poly_from
    from certify.roa.refine.expressions import ExactPolynomial
    from certify.roa.refine.s_procedure import _as_float

    saved = {"vars": ["x"], "exponents": [[2]], "coefficients": [str(10**400)]}
    with pytest.raises(InvalidParameterError, match="not a float64"):
        _poly_from(saved)
    assert _poly_from({**saved, "coefficients": ["3/4"]}).coeffs.tolist() == [0.75]
    assert _as_float(ExactPolynomial.from_dict(("x",), {(2,): Fraction(10) ** 400})) is None
    assert _as_float(ExactPolynomial.from_dict(("x",), {(2,): Fraction(3, 4)})) is not None


def test_a_lower_bound_that_overflowed_is_not_the_float_range_end():
    """x0 ∈ [0.25e308, 1.75e308], x1 = 1e308, y = x0 + x1 ≥ 1.25e308: the centre 2e308
    overflows to inf, so a lower bound computed from it (inf − r, inf − inf) is −inf in the
    interval, linear and batched bounds (the batched one was NaN), never a float above the
    true minimum 1.25e308 such as nextafter(inf) = 1.8e308."""
    from certify.bounds.batched import Enclosure, network_enclosure

    lin = nn.Linear(2, 1).double()
    with torch.no_grad():
        lin.weight.fill_(1.0)
        lin.bias.fill_(0.0)
    box = [(0.25e308, 1.75e308), (1e308, 1e308)]
    least = Fraction(0.25e308) + Fraction(1e308)
    for bounds in (interval_bounds, linear_bounds):
        lo, hi = bounds(nn.Sequential(lin), box)[-1].post
        assert lo[0] == -math.inf or Fraction(lo[0]) <= least
        assert hi[0] == math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        e = network_enclosure(nn.Sequential(lin), Enclosure.boxes(
            np.array([[0.25e308, 1e308]]), np.array([[1.75e308, 1e308]])))
    assert e.lo[0, 0] == -math.inf or Fraction(e.lo[0, 0]) <= least
