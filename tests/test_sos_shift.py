"""One solve for a program with an objective: every Gram block shifted by εI
(certify.sos.boundary.shift), else the unshifted path with its back-offs, exact checks and facial
reduction. Counts solves and attempts, never wall time."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import certify.sos.solve as solve_mod
from certify import SOSProgram, variables
from certify.sos.boundary.shift import SHIFT_COST, shift_cost

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import vdp_programs as vdp  # noqa: E402

(x,) = variables("x")


@pytest.fixture
def solves(monkeypatch):
    """The back-end runs of the solve path, as (solver, conic) pairs."""
    seen = []
    real = solve_mod.run

    def spy(conic, solver, verbose, **options):
        seen.append((solver, conic))
        return real(conic, solver, verbose, **options)

    monkeypatch.setattr(solve_mod, "run", spy)
    return seen


def test_level_program_validates_with_one_solve(solves):
    sol, rho, _ = vdp.level(vdp.quadratic_v())
    assert sol.validated and len(solves) == 1
    assert len(sol.attempts) == 1 and sol.attempts[0].startswith("shifted solve")
    assert "resolve" not in sol.timings and "shifted" not in sol.timings
    unshifted = sol.program.solve(validate=False)  # the plain optimum, not validated
    assert unshifted.status == "optimal"
    opt = unshifted.objective
    assert sol.validated_bound <= opt  # the optimum of a subset of the feasible set
    assert opt - sol.validated_bound <= SHIFT_COST * (1 + abs(opt))
    assert sol.validated_bound == sol.objective  # the certificate is the solver's point


def test_no_strict_interior_validates_through_the_unshifted_path(solves):
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos((x**2 - 1) ** 2 + 0 * g)  # zeros at ±1: every Gram matrix is singular
    prog.add(g <= 1)
    prog.maximize(g)
    sol = prog.solve()
    assert sol.validated and abs(sol.validated_bound - 1) < 1e-6
    assert sol.attempts[0].startswith("shifted solve") and "shifted" in sol.timings
    assert len(solves) > 2 and sol.attempts[1].startswith("solver optimum")


def test_infeasible_program_reports_infeasible():
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(-(x**2) - 1 - g)
    prog.add(g >= 0)
    prog.maximize(g)
    sol = prog.solve()
    assert sol.status == "infeasible" and not sol.validated
    assert sol.attempts[0].startswith("shifted solve") and "Infeasible" in sol.attempts[0]


def test_feasibility_programs_are_not_shifted(solves):
    prog = SOSProgram("x")
    prog.add_sos(x**4 + 1)
    sol = prog.solve(solver="clarabel")
    assert sol.validated and len(solves) == 1
    assert not any(a.startswith("shifted") for a in sol.attempts)
    conic = solves[0][1]
    assert len(conic.diag) == 3 and not np.any(conic.b[conic.diag])  # Q ⪰ 0, not Q ⪰ εI


@pytest.mark.parametrize("solver", ["clarabel", "qics"])
def test_parametric_program_re_solves_shifted_for_new_data(solver, solves):
    if solver == "qics":
        pytest.importorskip("qics")
    prog = SOSProgram("x")
    t = prog.parameter("t", 1.0)
    g = prog.scalar("g")
    prog.add_sos(x**4 + x + t - g)
    prog.maximize(g)
    got = []
    for value in (1.0, 5.0, 1.0):
        prog.set_parameters(t=value)
        sol = prog.solve(solver=solver)
        assert sol.validated and sol.attempts[0].startswith("shifted solve"), sol.attempts
        got.append(sol.validated_bound)
    assert len(solves) == 3
    assert got[0] == pytest.approx(got[1] - 4, abs=1e-5) and got[2] == pytest.approx(got[0])


def test_the_shift_is_refused_where_it_would_cost_more_than_its_bound():
    assert shift_cost(1e-8, 10.0, 1.0) == ""
    assert "more than" in shift_cost(1e-3, 10.0, 1.0)
    assert "no dual" in shift_cost(1e-8, None, 1.0)
