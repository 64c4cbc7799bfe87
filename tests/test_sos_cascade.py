"""solver="auto" as a cascade: a first-order attempt on feasibility programs, validated,
else the interior-point path; the attempts are recorded on the Solution."""

from __future__ import annotations

import pytest

from certify import SOSProgram, variables
from certify.sos.solve import FIRST_ORDER


def _chain(n: int, sign: float = 1.0) -> SOSProgram:
    """Quartic V for ẋ_i = −x_i + x_{i+1}² − x_i³ (``sign=-1``: ẋ = −f, unstable)."""
    names = [f"x{i}" for i in range(n)]
    xs = variables(names)
    f = [sign * (-xs[i] + (xs[i + 1] ** 2 if i + 1 < n else 0) - xs[i] ** 3) for i in range(n)]
    prog = SOSProgram(names)
    v = prog.poly(names, 4, min_degree=2)
    norm = sum(x**2 for x in xs)
    prog.add_sos(v - 0.01 * norm)
    prog.add_sos(-sum(g * fi for g, fi in zip(v.grad(names), f, strict=True)) - 0.01 * norm)
    return prog


def test_feasibility_program_is_certified_by_the_first_order_attempt():
    sol = _chain(5).solve()
    assert sol.validated, sol.attempts
    assert sol.solver == FIRST_ORDER and sol.tried == [FIRST_ORDER]
    assert sol.certificate_status == "optimal"


def test_failed_first_attempt_falls_back_to_the_interior_point_path():
    sol = _chain(5, sign=-1.0).solve()  # no quartic Lyapunov function: infeasible
    assert not sol.validated
    assert sol.tried[0] == FIRST_ORDER and sol.tried[-1] == sol.solver != FIRST_ORDER
    assert sol.attempts[0].startswith(FIRST_ORDER + ":")
    assert sol.status == "infeasible"


@pytest.mark.parametrize("kw", [{"max_iter": 200}, {"validate": False}])
def test_no_cascade_with_back_end_options_or_without_validation(kw):
    sol = _chain(5).solve(**kw)
    assert sol.solver != FIRST_ORDER and sol.tried == [sol.solver]
