"""The adversary of issue #13 (SOS side) and #7 item 2, as tests: every float computation
whose result enters a proof is exact or rounded outward (docs/sos.md, "The rigour argument").

Each class holds several variants that validated a false bound (or crashed, or hid a bad
status) before the fix; a validated bound is compared with the exact optimum in rationals.
"""

from __future__ import annotations

import logging
import warnings
from fractions import Fraction

import numpy as np
import pytest

from certify import SOSProgram, variables
from certify.errors import DegreeError, InvalidParameterError, SolutionWarning
from certify.sets.semialgebraic import SemialgebraicSet
from certify.sos import validate
from certify.sos.compile import compile_program
from certify.sos.solve import diagnose_failure, resolve_options, run

(x,) = variables("x")
BOX = SemialgebraicSet("x", boxes={"x": (-1, 1)})


def _global_min(offset, scale=1, sense="max"):
    """max scale·g + offset s.t. x² + 200 − g SOS (optimum scale·200 + offset), or the
    mirrored minimisation."""
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**2 + 200 - g)
    if sense == "max":
        prog.maximize(scale * g + offset)
    else:
        prog.minimize(-(scale * g) - offset)
    return prog.solve()


# -- class 1: the bound is rounded outward ---------------------------------------------------
@pytest.mark.parametrize("offset, scale", [(2**60, 1), (2**60 + 2**10, 1), (2**57, 3),
                                           (-(2**61), 1), (2**54, 0.1)])
def test_bound_is_rounded_down_when_maximising(offset, scale):
    sol = _global_min(offset, scale)
    assert sol.validated
    assert Fraction(sol.validated_bound) <= Fraction(scale) * 200 + offset


@pytest.mark.parametrize("offset", [2**60, 2**62 + 2**12, 2**55])
def test_bound_is_rounded_up_when_minimising(offset):
    sol = _global_min(offset, sense="min")
    assert sol.validated
    assert Fraction(sol.validated_bound) >= -(200 + Fraction(offset))


# -- class 2: linear rows and identities are checked exactly --------------------------------
@pytest.mark.parametrize("c", [1e-6, 1e-9, 3e-7])
def test_scaled_linear_row_cannot_hide_a_violation(c):
    prog = SOSProgram("x")
    g, t = prog.scalar("g"), prog.scalar("t")
    prog.add_sos(x**2 + 1 - g)
    prog.add(c * (g - t) >= 0)
    prog.maximize(t)
    sol = prog.solve()
    assert sol.validated_bound is None or sol.validated_bound <= 1.0


@pytest.mark.parametrize("c", [1e-6, 1e-9])
def test_scaled_linear_equality_and_chain(c):
    prog = SOSProgram("x")
    g, m, t = prog.scalar("g"), prog.scalar("m"), prog.scalar("t")
    prog.add_sos(x**2 + 1 - g)
    prog.add(c * (g - m) == 0)
    prog.add(c * (m - t) >= 0)
    prog.maximize(t)
    sol = prog.solve()
    assert sol.validated_bound is None or sol.validated_bound <= 1.0


@pytest.mark.parametrize("c", [1e-6, 1e-8])
def test_scaled_identity_cannot_hide_a_violation(c):
    prog = SOSProgram("x")
    t = prog.scalar("t")
    q = prog.poly("x", 2)
    prog.add_sos(q - t)
    prog.add_eq(c * (q - (x**2 + 1)))
    prog.maximize(t)
    sol = prog.solve()
    assert sol.validated_bound is None or sol.validated_bound <= 1.0


def test_nonneg_scalar_is_checked_exactly():
    prog = SOSProgram("x")
    g, s = prog.scalar("g"), prog.scalar("s", nonneg=True)
    prog.add_sos(x**2 + 1 - g - 1e6 * s)
    prog.maximize(g)
    sol = prog.solve()
    assert sol.validated_bound is None or sol.validated_bound <= 1.0


def test_violated_linear_row_fails_exactly():
    prog = SOSProgram("x")
    g, t = prog.scalar("g"), prog.scalar("t")
    prog.add_sos(x**2 + 1 - g)
    prog.add(1e-6 * (g - t) >= 0)
    prog.maximize(t)
    sol = prog.solve()
    y = sol.certificate_y.copy()
    y[1] = np.nextafter(y[0], 2.0)  # t one ulp above g: a violation of 1e-22 in the row
    v = validate(prog, y, support=False, exact=False, box=False)
    assert not v.ok and v.linear


# -- class 3: non-finite input never reaches a proof ----------------------------------------
def test_validate_refuses_non_finite_values():
    prog = SOSProgram("x")
    prog.add_sos(x**2 - 1)  # false
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(InvalidParameterError, match="non-finite"):
            validate(prog, np.full(prog.space.n, bad))


@pytest.mark.parametrize("build", [
    lambda p, g: p.add_sos(float("nan") * x**2),
    lambda p, g: p.add_sos(x**2 + float("inf")),
    lambda p, g: p.add_eq(float("nan") * x - g),
    lambda p, g: p.add(float("inf") * g >= 0),
    lambda p, g: p.maximize(float("nan") * g),
    lambda p, g: p.minimize(g + float("inf")),
    lambda p, g: p.add_nonneg(x - g, on=SemialgebraicSet("x", inequalities=[float("nan") * x])),
])
def test_non_finite_coefficients_raise_at_add_time(build):
    prog = SOSProgram("x")
    g = prog.scalar("g")
    with pytest.raises(InvalidParameterError, match="finite"):
        build(prog, g)


# -- statuses (#13 item 4, #7 item 6) --------------------------------------------------------
def test_bounded_below_program_is_not_reported_unbounded():
    x_, y_ = variables("x y")
    prog = SOSProgram("x y")
    g = prog.scalar("g")
    prog.add_sos((x_ - 1000) ** 4 + (y_ + 1000) ** 4 - 5 - g)  # minimum −5 at (1000, −1000)
    prog.maximize(g)
    sol = prog.solve()
    assert sol.status != "unbounded"
    assert sol.validated_bound is None or sol.validated_bound <= -5


def test_truly_unbounded_stays_unbounded():
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**2 + g)
    prog.maximize(g)
    assert prog.solve().status == "unbounded"


def test_scs_resolves_have_a_budget():
    prog = SOSProgram("x")
    prog.add_sos(x**2)
    sol = prog.solve(solver="scs")
    opts = resolve_options(sol, {"max_iters": 10**6})
    assert opts["max_iters"] <= 20_000  # an iteration budget, never the clock (load)
    assert "time_limit_secs" not in opts
    assert resolve_options(sol, {"time_limit_secs": 5})["time_limit_secs"] == 5  # the user's


def test_value_of_a_non_optimal_solution_warns():
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(-(x**2) - 1 - g)
    prog.add(g >= 0)
    sol = prog.solve()
    assert sol.status == "infeasible"
    with pytest.warns(SolutionWarning, match="infeasible"):
        sol.value(g)
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**2 + 1 - g)
    prog.maximize(g)
    sol = prog.solve()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol.value(g)  # optimal: no warning


def test_failed_solve_is_diagnosed_without_a_claim():
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(-(x**2) - 1 - g)
    prog.add(g >= 0)
    conic = compile_program(prog)
    raw = run(conic, "clarabel", False)
    assert raw.status == "infeasible" and raw.z is not None
    raw.status, raw.solver_status = "failed", "NumericalError"
    assert "evidence that the program is infeasible, not a proof" in diagnose_failure(conic, raw)
    raw.z = np.ones_like(raw.z)
    assert "not shown infeasible" in diagnose_failure(conic, raw)
    raw.z = None
    assert "no claim" in diagnose_failure(conic, raw)


def test_resolve_is_logged_and_reprs_are_short(caplog):
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**4 + 1 - g)  # the optimum puts the Gram matrix on the boundary
    prog.maximize(g)
    with caplog.at_level(logging.INFO, logger="certify.sos.solve"):
        sol = prog.solve()
    assert sol.validated
    if not sol.attempts[0].startswith(("solver optimum: 1 SOS constraints proved",
                                       "shifted solve")):  # one solve: no re-solve
        assert any("re-solving" in r.message for r in caplog.records)
    assert len(repr(sol)) < 400 and len(repr(sol.validation)) < 800


# -- bounded sets (#7 item 2): box-charged residuals ----------------------------------------
@pytest.mark.parametrize("fact", [x + 1, 1 - x**2, 1 - x**4, (1 - x) * (2 + x)])
def test_tight_box_facts_validate(fact):
    prog = SOSProgram("x")
    prog.add_nonneg(fact, on=BOX)
    sol = prog.solve()
    assert sol.validated, sol.attempts


@pytest.mark.parametrize("fact", [x + 1 - 1e-9, 1 - x**2 - 2.0**-40, x**3 + 1 - 1e-12,
                                  1 - 2 * x**4])
def test_false_box_facts_never_validate(fact):
    prog = SOSProgram("x")
    prog.add_nonneg(fact, on=BOX)
    assert not prog.solve().validated


def _rational_unit_bound(degree):
    x_, z = variables("x z")
    s = SemialgebraicSet("x z", equalities=[z * (1 + x_**2) - x_],
                         boxes={"x": (-1, 1), "z": (-1, 1)})
    prog = SOSProgram("x z")
    u = prog.scalar("u")
    prog.add_nonneg(u - z, on=s, degree=degree)
    prog.minimize(u)
    return prog.solve()


@pytest.mark.parametrize("degree", [4, 6])
def test_bound_on_a_box_validates_and_is_sound(degree):
    sol = _rational_unit_bound(degree)  # max x/(1 + x²) on [−1, 1] is 1/2
    assert sol.status == "optimal" and sol.validated
    assert sol.validated_bound >= 0.5 and sol.validated_bound - 0.5 < 1e-5
    assert sol.validation.argument.startswith("box-charge") or sol.validation.charged == 0


def test_box_argument_refused_without_boxes():
    x_, z = variables("x z")
    s = SemialgebraicSet("x z", equalities=[z * (1 + x_**2) - x_])  # unboxed
    prog = SOSProgram("x z")
    u = prog.scalar("u")
    prog.add_nonneg(u - z, on=s, degree=4)
    prog.minimize(u)
    sol = prog.solve()
    assert sol.validated_bound is None or sol.validated_bound >= 0.5
    assert sol.validation is None or sol.validation.charged == 0


def _decrease(coeff, eps=1e-3):
    x_, y_ = variables("x y")
    s = SemialgebraicSet("x y", boxes={"x": (-0.5, 0.5), "y": (-0.5, 0.5)})
    prog = SOSProgram("x y")
    mult = prog.add_nonneg(x_**2 + y_**2 - coeff * x_**4 - x_**3 * y_, on=s, degree=4,
                           margin=eps * (x_**2 + y_**2))
    return prog, mult, prog.solve()


def test_margin_absorbs_residuals_of_a_true_decrease():
    _, _, sol = _decrease(1.0)  # x² + y² − x⁴ − x³y >= 0.5 (x² + y²) on the box
    assert sol.validated, sol.attempts


def test_margin_cannot_prove_a_false_decrease():
    _, _, sol = _decrease(8.0)  # x²(1 − 8x²) < 0 at x = 0.5, y = 0
    assert not sol.validated


def test_margin_form_is_checked():
    prog = SOSProgram("x")
    with pytest.raises(DegreeError, match="margin"):
        prog.add_nonneg(x, on=BOX, margin=x**2 - 1)
    with pytest.raises(DegreeError, match="margin"):
        prog.add_nonneg(x, on=BOX, margin=-(x**2))


@pytest.mark.parametrize("seed", [0, 1])
def test_network_bound_on_its_box_validates(seed):
    import torch
    from torch import nn

    import certify
    import torch_ratnn

    torch.manual_seed(seed)
    act = (torch_ratnn.Rtanh, torch_ratnn.Rsig)[seed]
    model = nn.Sequential(nn.Linear(2, 4), act(), nn.Linear(4, 1)).double()
    s = certify.export(model, [(-1, 1), (-1, 1)])
    prog = SOSProgram()
    u = prog.scalar("u")
    prog.add_nonneg(u - certify.Polynomial.variable(s.output_vars[0]), on=s)
    prog.minimize(u)
    sol = prog.solve()
    assert sol.status == "optimal" and sol.validated, sol.attempts
    with torch.no_grad():
        top = float(model(torch.rand(20_000, 2, dtype=torch.float64) * 2 - 1).max())
    assert sol.validated_bound >= top


@pytest.mark.parametrize("terms", ["full", "sparse"])
def test_motzkin_is_not_validated_with_or_without_term_sparsity(terms):
    x, y = variables("x y")
    prog = SOSProgram("x y")
    prog.add_sos(x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1, terms=terms)
    assert not prog.solve().validated


def test_term_sparse_bound_never_beats_the_true_minimum():
    """A restriction can only weaken a bound: the term-sparse lower bound of a polynomial
    whose minimum is known stays below it."""
    x, y = variables("x y")
    prog = SOSProgram("x y")
    g = prog.scalar("g")
    p = (x**2 - 0.5) ** 2 + x * y + y**2 + 0.5
    prog.add_sos(p - g, terms="sparse")
    prog.maximize(g)
    sol = prog.solve()
    grid = np.linspace(-2, 2, 801)
    X, Y = np.meshgrid(grid, grid)
    true_min = float(((X**2 - 0.5) ** 2 + X * Y + Y**2 + 0.5).min())
    assert sol.validated_bound is None or sol.validated_bound <= true_min + 1e-9
