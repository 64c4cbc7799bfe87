"""The enclosures' remainder sectors hold for the true plant (issue 28, soundness of the
default path): an argument coefficient that is not a float (3/160, 1/10) is never rounded on
its way into the constraint; checked in exact rational arithmetic at the true remainders
and at the sector's edges, on samples of the box and near its corners."""

from __future__ import annotations

import itertools
from fractions import Fraction

import mpmath
import numpy as np
import paper_pendulum
import sympy as sp
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify import Plant, plants

X, Y, U = sp.symbols("x y u")
BOX = {"x": (-0.75, 0.5), "y": (-1.0, 1.25)}


def _plant() -> Plant:
    """sin of an affine argument with the coefficient 3/160, the reciprocal of 1 + x²/10."""
    return Plant((X, Y), (U,), [X / 2 + sp.sin(X - sp.Rational(3, 160) * Y) / 4 + U,
                                Y / 2 + X / (1 + X**2 / 10) / 8], time="discrete")


def _value(g, point: dict[str, Fraction]) -> Fraction:
    """g (a float polynomial) at a rational point, exactly."""
    out = Fraction(0)
    for row, c in zip(g.exponents.tolist(), g.coeffs.tolist(), strict=True):
        term = Fraction(c)
        for v, k in zip(g.vars, row, strict=True):
            term *= point[v] ** k
        out += term
    return out


def _points() -> list[dict[str, Fraction]]:
    """The box's corners, points a few ulps inside them, and a random sample."""
    rng = np.random.default_rng(0)
    ends = [[lo, np.nextafter(lo, hi), hi, np.nextafter(hi, lo)] for lo, hi in BOX.values()]
    pts = list(itertools.product(*ends)) + [tuple(p) for p in rng.uniform(
        [b[0] for b in BOX.values()], [b[1] for b in BOX.values()], (300, 2))]
    return [{"x": Fraction(float(a)), "y": Fraction(float(b))} for a, b in pts]


def _exact_at(e, point: dict[str, Fraction]) -> Fraction:
    return Fraction(sp.Rational(e.subs({sp.Symbol(k): sp.Rational(v.numerator, v.denominator)
                                        for k, v in point.items()})))


def test_the_sectors_hold_at_the_true_remainders_and_the_sector_edges():
    pm = _plant().polynomial_model(BOX)
    encs = {e.term.split("(")[0]: e for e in pm.enclosures}
    assert set(encs) == {"sin", "1/"}
    labels = pm.constraints.inequality_labels
    checked = 0
    for name, enc in encs.items():
        g = next(p for p, lab in zip(pm.constraints.inequalities, labels, strict=True)
                 if lab.startswith(enc.term))
        a, b = (Fraction(t) for t in enc.sector)
        for pt in _points():
            arg = _exact_at(enc.argument, pt)  # 1 + x²/10, or x − 3y/160: exact
            d = arg - _exact_at(enc.exact_center, pt)
            taylor = _exact_at(enc.taylor, pt)
            with mpmath.workdps(60):
                a_mp = mpmath.mpf(arg.numerator) / arg.denominator
                true = mpmath.sin(a_mp) if name == "sin" else 1 / a_mp
                r_true = Fraction(str(mpmath.nstr(true, 55))) - taylor
            for r in (r_true, a * d, b * d):  # the true remainder, both edges of the sector
                val = _value(g, {**pt, enc.remainder: r})
                assert val >= 0, (enc.term, pt, r, float(val))
                checked += 1
    assert checked == 2 * 3 * len(_points())


def test_the_exact_sector_is_dominated_on_the_box():
    """The float constraint minus the exact one, (r − a d)(b d − r) expanded in rationals,
    is ≥ 0 at every sample (the rounding is moved onto even monomials, rounded up)."""
    pm = _plant().polynomial_model(BOX)
    enc = next(e for e in pm.enclosures if e.term.startswith("sin"))
    g = next(p for p, lab in zip(pm.constraints.inequalities, pm.constraints.inequality_labels,
                                 strict=True) if lab.startswith(enc.term))
    assert enc.argument == X - sp.Rational(3, 160) * Y  # the plant's coefficient, unrounded
    a, b = (sp.Rational(t) for t in enc.sector)
    r = sp.Symbol(enc.remainder)
    d = enc.argument - enc.exact_center
    exact = sp.expand((r - a * d) * (b * d - r))
    rng = np.random.default_rng(1)
    for pt in _points():
        for rv in rng.uniform(-enc.bound, enc.bound, 3).tolist() + [enc.bound]:
            full = {**pt, enc.remainder: Fraction(rv)}
            assert _value(g, full) >= _exact_at(exact, full)


def test_the_paper_pendulum_is_still_certified():
    """The claim: the continuous pendulum of the paper with a tanh controller is certified
    with its sin θ enclosed, and solve_ivp from the certified set converges."""
    net = nn.Sequential(nn.Linear(2, 4, bias=False, dtype=torch.float64), nn.Tanh(),
                        nn.Linear(4, 1, bias=False, dtype=torch.float64))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]))
        net[2].weight.copy_(torch.tensor([[-3.0, -0.6, 0.0, 0.0]]))
    c = certify.certify(net, plants.pendulum(time="continuous"), task="roa",
                        region={"theta": (-0.5, 0.5), "omega": (-1.0, 1.0)},
                        options=certify.CertifyOptions(method="single"))
    assert c.certified, c.reason
    assert c.model.enclosures and c.area > 0.5
    for z in c.sample(10, seed=3):
        sol = solve_ivp(paper_pendulum.ode(net), (0, 20), z, rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_a_plant_equality_keeps_a_coefficient_that_is_not_a_float():
    """y = x/3 as the plant equality y − x/3 = 0: 1/3 enters as a bracketed κ, never as the
    float 0.333…, so the true states satisfy the model's equality for a κ in its box."""
    plant = Plant((X, Y), (U,), [X / 2 + U, X / 6 + U / 3], time="discrete",
                  equalities=[Y - X / 3])
    pm = plant.polynomial_model(BOX)
    (h,) = pm.constraints.equalities
    (k,) = [v for v in h.vars if v.startswith("kappa") and
            int(h.exponents[:, h.vars.index(v)].max()) > 0]
    lo, hi = pm.coefficients[k]
    assert Fraction(lo) <= Fraction(-1, 3) <= Fraction(hi) and lo < hi  # h = y + κx
    for x in (Fraction(-3, 4), Fraction(1, 7), Fraction(1, 2)):
        assert _value(h, {"x": x, "y": x / 3, k: Fraction(-1, 3)}) == 0


def test_an_irrational_argument_coefficient_is_bracketed_and_the_sector_holds():
    """sin(x − πy/8)/4: the argument's range and the model's coefficient −π/32 are bracketed
    by floats (no TypeError from an exact rational of π), and at the true remainder,
    computed to 60 digits, the sector constraint holds at every sample."""
    plant = Plant((X, Y), (U,), [X / 2 + sp.sin(X - sp.pi * Y / 8) / 4 + U, Y / 2],
                  time="discrete")
    pm = plant.polynomial_model(BOX)
    (enc,) = pm.enclosures
    ((k, (lo, hi)),) = pm.coefficients.items()
    g = next(p for p, lab in zip(pm.constraints.inequalities,
                                 pm.constraints.inequality_labels, strict=True)
             if lab.startswith(enc.term))
    with mpmath.workdps(60):
        assert Fraction(lo) <= Fraction(str(mpmath.nstr(-mpmath.pi / 32, 55))) <= Fraction(hi)
        for pt in _points():
            a_mp = mpmath.mpf(pt["x"].numerator) / pt["x"].denominator - (
                mpmath.pi * pt["y"].numerator / pt["y"].denominator / 8)
            r_true = (Fraction(str(mpmath.nstr(mpmath.sin(a_mp), 55)))
                      - Fraction(str(mpmath.nstr(a_mp, 55))))  # the Taylor part is x − πy/8
            assert _value(g, {**pt, enc.remainder: r_true}) >= 0, pt
    assert enc.taylor == X - sp.pi * Y / 8
