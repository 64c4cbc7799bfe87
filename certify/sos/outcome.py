"""What a validated solve leaves on its :class:`~certify.sos.solution.Solution`: the
objective at a point, the objective cut used by back-off re-solves, and the recorded
certificate (values, status, outward-rounded bound). Shared by the solve path
(:mod:`certify.sos.solve`), the facial reduction (:mod:`certify.sos.boundary.facial`) and the cvxpy
path (:mod:`certify.sos.cvx`)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from certify.sos.check.rational import objective_bound
from certify.sos.check.records import Validation
from certify.sos.solution import Solution

__all__ = ["BACKOFF", "checked_y", "objective", "objective_cut", "set_certificate"]

BACKOFF = (1e-7, 1e-5, 1e-4, 1e-3)  # relative objective back-offs tried for a strict certificate


def objective(prog, y: np.ndarray | None) -> float | None:
    """The program's objective at ``y`` (float; ``None`` without objective or point)."""
    if prog.objective is None or y is None:
        return None
    row = prog.objective.toarray().ravel()
    return float(row[0] + row[1:] @ y[: len(row) - 1])


def objective_cut(prog, value: float, delta: float) -> sp.csr_matrix:
    """The row ``objective >= value − δ`` (maximise) or ``objective <= value + δ``
    (minimise), as ``r·[1, y] >= 0``."""
    obj = sp.csr_matrix(prog.objective)
    sign, shift = (1.0, delta - value) if prog.sense == "max" else (-1.0, value + delta)
    row = sign * obj.toarray().ravel()  # one row: dense arithmetic, the same sums
    row[0] += shift
    return sp.csr_matrix(row[None, :])


def set_certificate(sol: Solution, v: Validation, y: np.ndarray, status: str) -> None:
    """Record a validated certificate on ``sol``: its values (a repair's or the exact
    rational point's, when one was found) and the objective there, rounded outward."""
    sol.validation, sol.certificate_status = v, status
    if v.exact_y is not None:
        sol.certificate_y = np.array([float(q) for q in v.exact_y])
        sol.validated_bound = objective_bound(sol.program, v.exact_y)
    else:
        sol.certificate_y = checked_y(v, y)
        sol.validated_bound = objective_bound(sol.program, sol.certificate_y)


def checked_y(v, y: np.ndarray) -> np.ndarray:
    """The decision values a validation checked: ``y``, or its exact-support repair."""
    return v.y if v.y is not None else y
