"""Explaining a failed SOS step: infeasible, or only weakly infeasible?

Each condition ``p ≥ 0`` of the step is relaxed to ``p + t·(1 + ‖ξ‖²) ≥ 0`` and ``t`` is
minimised with every unknown coefficient bounded by ``B``, for growing ``B``. A minimum
``t* > 0`` that stays put says the program is infeasible at these degrees; one that tends
to 0 as ``B`` grows says it is *weakly* infeasible — feasible only in the limit of
unbounded coefficients, where interior-point solvers report numerical errors instead of
"infeasible" (the case of the paper's programs with positive denominators)."""

from __future__ import annotations

import logging
from collections.abc import Callable

from certify.sos import SOSProgram
from certify.synthesis.psatz import bound_coefficients

__all__ = ["slack_diagnosis"]

log = logging.getLogger(__name__)

TOL = 1e-6


def slack_diagnosis(build: Callable, bound: float, solver: str = "clarabel",
                    factors: tuple[float, ...] = (1.0, 100.0)) -> str:
    """``build(prog, t)`` adds the relaxed conditions and returns the unknown polynomials
    (bounded here by ``B = bound·factor``). Returns a sentence. The slack values are the
    solver's estimates (a diagnosis, not a proof: nothing is validated)."""

    found = []
    for f in factors:
        prog = SOSProgram()
        t = prog.scalar("slack")
        for p in build(prog, t):
            bound_coefficients(prog, p, bound * f)
        prog.add(t <= 1e3)
        prog.add(t >= -1.0)
        prog.minimize(t)
        sol = prog.solve(solver=solver, validate=False)
        value = sol.objective
        log.info("slack diagnosis B=%g: %s", bound * f, sol)
        found.append((bound * f, sol.status, value))
    shown = ", ".join(f"t*={v:.3g} at B={b:g}" if v is not None else f"{s} at B={b:g}"
                      for b, s, v in found) + "; solver estimates"
    values = [v for _, s, v in found if v is not None and s == "optimal"]
    if len(values) < len(found):
        return f"slack diagnosis inconclusive ({shown})"
    if values[-1] <= TOL:
        return (f"the relaxed program is feasible with slack ≤ {TOL:g} ({shown}): the failure "
                "is numerical, try other scaling or degrees")
    if values[-1] < 0.5 * values[0]:
        return (f"weakly infeasible: the slack needed tends to 0 only as the coefficient bound "
                f"grows ({shown}); no bounded controller of these degrees exists")
    return f"infeasible at these degrees: a slack of at least {values[-1]:.3g} is needed ({shown})"
