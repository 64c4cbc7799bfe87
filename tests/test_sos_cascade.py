"""solver="auto" as a cascade: a first-order attempt on feasibility programs, validated,
else the interior-point path; the attempts are recorded on the Solution."""

from __future__ import annotations

import pytest
from sos_programs import lyapunov_chain

from certify.sos.solve import FIRST_ORDER


def test_feasibility_program_is_certified_by_the_first_order_attempt():
    sol = lyapunov_chain(5).solve()
    assert sol.validated, sol.attempts
    assert sol.solver == FIRST_ORDER and sol.tried == [FIRST_ORDER]
    assert sol.certificate_status == "optimal"


def test_failed_first_attempt_falls_back_to_the_interior_point_path():
    sol = lyapunov_chain(5, sign=-1.0).solve()  # no quartic Lyapunov function: infeasible
    assert not sol.validated
    assert sol.tried[0] == FIRST_ORDER and sol.tried[-1] == sol.solver != FIRST_ORDER
    assert sol.attempts[0].startswith(FIRST_ORDER + ":")
    assert sol.status == "infeasible"


@pytest.mark.parametrize("kw", [{"max_iter": 200}, {"validate": False}])
def test_no_cascade_with_back_end_options_or_without_validation(kw):
    sol = lyapunov_chain(5).solve(**kw)
    assert sol.solver != FIRST_ORDER and sol.tried == [sol.solver]
