"""Parametric programs: built and compiled once, re-solved for new data, validated with it;
the answers and verdicts equal those of freshly built programs."""

from __future__ import annotations

import numpy as np
import pytest

from certify import Polynomial, SemialgebraicSet, SOSProgram, variables
from certify.errors import DimensionError, InvalidParameterError, UndeclaredVariableError
from certify.sos.check import check

x, u, v = variables("x u v")
BOX = SemialgebraicSet(["u", "v"], boxes={"u": (-1.0, 1.0), "v": (-1.0, 1.0)})


def _bound_program(p, c):
    """max t: p(x) + c − t SOS (t = min p + c)."""
    prog = SOSProgram("x")
    t = prog.scalar("t")
    prog.add_sos(p + c - t)
    prog.maximize(t)
    return prog


@pytest.mark.parametrize("solver", ["clarabel", "scs"])
def test_resolved_bound_equals_a_fresh_build(solver):
    prog = SOSProgram("x")
    t = prog.scalar("t")
    p = prog.parameter_poly("p", "x", degree=4)
    c = prog.parameter("c")
    prog.add_sos(p + c - t)
    prog.maximize(t)
    build = prog.build_time
    datas = [(x**4 - 2 * x**2 + 1, 0.0), (x**4 + x, 1.5), (2 * x**4 - 3 * x**3 + x**2, -2.0)]
    for data, cv in datas:
        prog.set_parameters(p=data, c=cv)
        sol = prog.solve(solver=solver)
        fresh = _bound_program(data, cv).solve(solver=solver)
        assert sol.validated and fresh.validated, (sol.attempts, fresh.attempts)
        assert sol.validated_bound == pytest.approx(fresh.validated_bound, abs=1e-4)
        assert sol.validated_bound <= fresh.objective + 1e-6
        assert sol.parameters["c"][0] == cv
    assert prog.build_time == build  # re-solving built nothing
    assert len(prog._compiled) == 1  # and compiled once
    conic, _ = next(iter(prog._compiled.values()))
    assert len(conic.solvers) == 1  # the back end was set up once, then updated


def _cell_fresh(coeffs, exps):
    prog = SOSProgram("u v")
    data = Polynomial._raw(("u", "v"), exps, coeffs)
    prog.add_nonneg(data, on=BOX, degree=4)
    return prog.solve()


def test_cell_programs_validate_or_are_refused_like_fresh_ones():
    """p ≥ 0 on the unit box, p a parametric quartic: true, true, false (infeasible)."""
    prog = SOSProgram("u v")
    p = prog.parameter_poly("p", "u v", degree=4)
    prog.add_nonneg(p, on=BOX, degree=4)
    exps = prog.parameters["p"].exponents
    cases = [u**2 + v**2 + 0.1, 1 + 0.5 * u * v - 0.3 * u**4, u**2 + v**2 - 0.3]
    verdicts = []
    for q in cases:
        prog.set_parameters(p=q)
        sol = prog.solve()
        coeffs = prog.parameters["p"].values
        fresh = _cell_fresh(coeffs, exps)
        assert sol.validated == fresh.validated
        assert sol.status == fresh.status
        verdicts.append(sol.validated)
        if sol.validated:  # the certificate proves the program with these data
            assert check(prog, sol.certificate_y).ok
    assert verdicts == [True, True, False]
    assert len(prog._compiled) == 1


def test_a_certificate_for_old_data_fails_the_check_with_new_data():
    prog = SOSProgram("u v")
    p = prog.parameter_poly("p", "u v", degree=2, value=u**2 + v**2 + 1.0)
    prog.add_nonneg(p, on=BOX, degree=2)
    sol = prog.solve()
    assert sol.validated
    prog.set_parameters(p=u**2 + v**2 - 0.5)  # false at the origin
    assert not check(prog, sol.certificate_y).ok  # checked with the new data
    prog.set_parameters(p=u**2 + v**2 + 1.0)
    assert check(prog, sol.certificate_y).ok


def test_parameter_errors():
    prog = SOSProgram("x")
    prog.parameter("c")
    p = prog.parameter_poly("p", "x", degree=2)
    with pytest.raises(InvalidParameterError):
        prog.parameter("c")
    with pytest.raises(UndeclaredVariableError):
        prog.set_parameters(d=1.0)
    with pytest.raises(InvalidParameterError):
        prog.set_parameters(c=float("nan"))
    with pytest.raises(DimensionError):
        prog.set_parameters(p=x**3)  # outside the declared monomials
    with pytest.raises(DimensionError):
        prog.set_parameters(p=[1.0, 2.0])
    with pytest.raises(InvalidParameterError):
        prog.set_parameters(c=p)
    prog.set_parameters(p=np.array([1.0, 0.0, 2.0]))
    assert list(prog.parameters["p"].values) == [1.0, 0.0, 2.0]
