"""SOSProgram: unknowns, constraints, basis reduction, cliques, errors, statuses, cvxpy."""

from __future__ import annotations

import cvxpy
import numpy as np
import pytest

from certify import Polynomial, SOSProgram, variables
from certify.errors import (
    DegreeError,
    DimensionError,
    NonlinearInDecisionVariablesError,
    NotPolynomialError,
    SolverError,
    UndeclaredVariableError,
)
from certify.sos.compile import compile_program


def test_bad_input_raises_named_errors():
    x, y = variables("x y")
    prog = SOSProgram("x")
    with pytest.raises(DegreeError, match="odd degree 3"):
        prog.add_sos(x**3 + x**2)
    with pytest.raises(UndeclaredVariableError, match="'y'"):
        prog.add_sos(y**2)
    with pytest.raises(NotPolynomialError):
        prog.add_sos("sin(x)")
    with pytest.raises(DegreeError, match="x\\^4"):
        prog.add_sos(x**4 + 1, basis=[Polynomial.constant(1, "x"), x])
    with pytest.raises(DegreeError):
        prog.sos_poly("x", 3)
    V = prog.poly("x", 2)
    with pytest.raises(NonlinearInDecisionVariablesError):
        prog.add_sos(V * V)
    with pytest.raises(DimensionError):
        prog.add(V >= 0)
    with pytest.raises(DimensionError):
        SOSProgram().add_sos(SOSProgram().poly("x", 2))


def test_newton_and_diagonal_reduction_and_switches():
    x, y = variables("x y")
    p = x**4 * y**2 + x**2 * y**4 + 1
    sizes = {}
    for key, kw in [("default", {}), ("no-diagonal", {"diagonal": False}),
                    ("full", {"basis": "full"})]:
        prog = SOSProgram("x y")
        prog.add_sos(p, **kw)
        sizes[key] = prog.block_sizes
        assert prog.solve().status == "optimal"
    assert sizes == {"default": [3], "no-diagonal": [4], "full": [10]}
    # Newton keeps 1, xy, x²y, xy²; xy has no x²y² in p and no cross term: dropped


def test_term_sparsity_splits_blocks_and_keeps_the_bound():
    x, y = variables("x y")
    out = {}
    for terms in ("full", "sparse"):
        prog = SOSProgram("x y")
        g = prog.scalar("g")
        prog.add_sos(x**4 - 2 * x**2 + y**4 + 3 - g, terms=terms)
        prog.maximize(g)
        sol = prog.solve()
        assert sol.validated and abs(sol.validated_bound - 2.0) < 1e-4
        out[terms] = sorted(prog.block_sizes), int(compile_program(prog).n_zero)
    # full: one block {1, x, y, x², xy, y²}; sparse: {1, x², y²} (1·x² = x², x²·y² = (xy)²),
    # and x, y, xy alone (x·1 = x, x·y = xy, ... are neither in the support nor doubles)
    assert out["full"][0] == [6] and out["sparse"][0] == [1, 1, 1, 3]
    assert out["sparse"][1] < out["full"][1]
    with pytest.raises(DegreeError, match="terms"):
        SOSProgram("x y").add_sos(x**2, terms="dense")


def test_scalar_linear_constraints_and_objective():
    x, y = variables("x y")
    prog = SOSProgram("x y")
    a = prog.scalar("a")
    b = prog.scalar("b", nonneg=True)
    prog.add(a >= 0.1)
    prog.add([a + b <= 2, 2 * b == a])
    prog.add_sos(a * x**2 + b * y**2)
    prog.maximize(a)
    sol = prog.solve()
    assert sol.validated
    assert np.isclose(sol.value(a), 4 / 3, atol=1e-6) and np.isclose(sol.value(b), 2 / 3,
                                                                     atol=1e-6)


def test_add_eq_identity_and_sos_poly_values():
    x, y = variables("x y")
    prog = SOSProgram("x y")
    s = prog.sos_poly("x y", 2)
    t = prog.poly("x y", 2)
    prog.add_eq(s + t - (x**2 + x * y + y**2) - 1)
    prog.add_eq(t.diff("x"))
    prog.add_eq(t.diff("y"))
    sol = prog.solve()
    assert sol.validated
    assert (sol.value(s) + sol.value(t)).allclose(x**2 + x * y + y**2 + 1, 1e-6)
    assert np.abs(sol.value(t).coeffs[1:]).max() < 1e-8  # t is constant
    vars_, basis = sol.basis(0)
    assert vars_ == ("x", "y") and basis.shape == (3, 2)
    q = sol.gram(0)
    assert np.allclose(q, q.T) and np.linalg.eigvalsh(q).min() > -1e-9


def test_statuses_infeasible_and_unbounded_are_distinct():
    (x,) = variables("x")
    prog = SOSProgram("x")
    prog.add_sos(-(x**2) - 1)
    sol = prog.solve()
    assert sol.status == "infeasible" and sol.solver_status == "PrimalInfeasible"
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**2 + g)
    prog.maximize(g)
    sol = prog.solve()
    assert sol.status == "unbounded" and not sol.validated
    with pytest.raises(SolverError):
        prog.solve(solver="nope")
    with pytest.raises(SolverError):
        prog.solve(no_such_setting=1)


def test_clarabel_and_scs_triangle_orders_agree():
    x, y, z = variables("x y z")
    p = (x - y + 2 * z) ** 2 + (x * y - z) ** 2 + x**2 + y**2 + z**2 + 0.5
    vals = {}
    for solver in ("clarabel", "scs"):
        prog = SOSProgram("x y z")
        g = prog.scalar("g")
        prog.add_sos(p - g)
        prog.maximize(g)
        sol = prog.solve(solver=solver)
        assert sol.status in ("optimal", "inaccurate")
        vals[solver] = sol.value(g)
    assert abs(vals["clarabel"] - vals["scs"]) < 1e-3
    conic = compile_program(prog, order="scs")
    assert conic.psd == prog.block_sizes


def test_cliques_give_one_block_per_clique_and_sixty_four_indeterminates():
    names = [f"x{i}" for i in range(65)]
    xs = variables(names)
    cliques = [names[8 * k: 8 * k + 9] for k in range(8)]
    p = 1 + sum(x**2 for x in xs)
    for i in range(64):
        p = p + 0.4 * xs[i] * xs[i + 1]
    prog = SOSProgram(names)
    prog.add_sos(p, cliques=cliques)
    assert len(prog.blocks) == 8 and max(prog.block_sizes) <= 10
    sol = prog.solve()
    assert sol.validated, sol.validation


def test_to_cvxpy_with_extra_constraints():
    x1, x2 = variables("x1 x2")
    p = 2 * x1**4 + 2 * x1**3 * x2 - x1**2 * x2**2 + 5 * x2**4
    prog = SOSProgram("x1 x2")
    g = prog.scalar("g")
    prog.add_sos(p - g * (x1**2 + x2**2) ** 2)
    prog.maximize(g)
    model = prog.to_cvxpy()
    free = model.solve()
    capped = model.solve(constraints=[model.expr(g) <= 0.25])
    assert free.validated and capped.validated
    assert capped.value(g) <= 0.25 + 1e-6 < free.value(g)
    assert abs(free.value(g) - prog.solve().value(g)) < 1e-5


@pytest.mark.skipif("MOSEK" in cvxpy.installed_solvers(), reason="MOSEK is installed here")
def test_mosek_without_installation_is_a_clear_solver_error():
    (x,) = variables("x")
    prog = SOSProgram()
    prog.add_sos(x**2 + 1)
    with pytest.raises(SolverError, match="(?i)mosek"):
        prog.solve(solver="mosek")


def test_timings_and_block_sizes_reported():
    x1, x2 = variables("x1 x2")
    prog = SOSProgram()
    prog.add_sos(x1**4 + x2**4 + 1)
    sol = prog.solve()
    assert {"build", "compile", "solve", "validate"} <= set(sol.timings)
    assert sol.block_sizes == prog.block_sizes


def test_add_nonneg_uses_half_infinite_boxes_as_one_sided_inequalities():
    from certify import SemialgebraicSet

    (x,) = variables("x")
    half_line = SemialgebraicSet(["x"], boxes={"x": (1.0, float("inf"))})
    prog = SOSProgram()
    m = prog.add_nonneg(x**2 - 0.5, on=half_line, degree=2)  # = (x−1)² + 2(x−1) + 1/2
    assert [g.degree for g in m.inequalities] == [1]  # x − 1 >= 0, finite coefficients
    sol = prog.solve()
    assert sol.validated, sol.validation
    prog = SOSProgram()
    prog.add_nonneg(x**2 - 1.5, on=half_line, degree=2)  # false at x = 1
    assert not prog.solve().validated
