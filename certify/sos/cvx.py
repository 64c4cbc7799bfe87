"""cvxpy view of an SOS program, for users who add their own objectives and constraints.

``model = prog.to_cvxpy()`` gives ``model.problem`` (a ``cvxpy.Problem``), ``model.y`` (the
decision vector) and ``model.expr(e)`` (a scalar program expression as a cvxpy expression).
``model.solve(constraints=[...])`` solves with extra constraints through cvxpy and returns a
:class:`~certify.sos.solution.Solution` checked exactly as :meth:`SOSProgram.solve` does.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from certify.errors import SolverError
from certify.sos.compile import compile_program
from certify.sos.gram import triangle
from certify.sos.solution import Solution

_STATUS = {"optimal": "optimal", "infeasible": "infeasible", "unbounded": "unbounded",
           "optimal_inaccurate": "inaccurate", "infeasible_inaccurate": "inaccurate",
           "unbounded_inaccurate": "inaccurate"}


class CvxpyModel:
    """The cvxpy problem equivalent to an :class:`~certify.sos.program.SOSProgram`."""

    def __init__(self, prog) -> None:
        import cvxpy as cp

        self.program = prog
        conic = compile_program(prog)
        n_y = prog.space.n
        self.y = cp.Variable(n_y, name="y")
        m0, m1 = conic.n_zero, conic.n_nonneg
        a = conic.A.tocsr()
        cons = []
        if m0:
            cons.append(a[:m0] @ self.y == conic.b[:m0])
        if m1:
            cons.append(a[m0:m0 + m1] @ self.y <= conic.b[m0:m0 + m1])
        self.grams = []
        for b in prog.blocks:
            q = cp.Variable((b.size, b.size), symmetric=True)
            i, j = triangle(b.size)
            cons += [q >> 0, q[i, j] == self.y[b.index]]
            self.grams.append(q)
        self.constraints = cons
        obj = cp.Minimize(conic.c @ self.y + conic.c0) if prog.objective is not None else \
            cp.Minimize(0)
        self.sign = conic.sign
        self.problem = cp.Problem(obj, cons)

    def expr(self, e: Any):
        """A scalar program expression as a cvxpy affine expression of ``y``."""
        row = self.program._expr(e).scalar_row().toarray().ravel()
        coef = np.zeros(self.program.space.n)
        coef[: len(row) - 1] = row[1:]
        return coef @ self.y + row[0]

    def solve(self, constraints: list | None = None, objective: Any = None,
              solver: str | None = None, verbose: bool = False, **kwargs: Any) -> Solution:
        """Solve through cvxpy (any installed solver) with extra ``constraints`` (and an
        optional cvxpy ``objective``), then check the program's own constraints at the
        result as :meth:`SOSProgram.solve` does (the extra constraints are the user's)."""
        import cvxpy as cp

        from certify.sos.check.core import validate
        from certify.sos.outcome import objective as objective_at

        if solver is not None and solver.upper() not in cp.installed_solvers():
            raise SolverError(f"solver {solver} is not installed for cvxpy (installed: "
                              f"{cp.installed_solvers()}); use 'clarabel' or 'scs'")
        prob = cp.Problem(objective if objective is not None else self.problem.objective,
                          self.constraints + list(constraints or []))
        t0 = time.perf_counter()
        try:
            prob.solve(solver=solver, verbose=verbose, **kwargs)
        except cp.error.SolverError as err:
            raise SolverError(f"cvxpy/{solver}: {err}") from err
        secs = time.perf_counter() - t0
        status = _STATUS.get(prob.status, "failed")
        y = None if self.y.value is None else np.asarray(self.y.value, dtype=np.float64)
        sol = Solution(self.program, status, f"cvxpy/{solver or 'default'}", str(prob.status),
                       y, objective_at(self.program, y),
                       {"build": self.program.build_time, "solve": secs})
        if status == "optimal" and y is not None and np.all(np.isfinite(y)):
            from certify.sos.outcome import set_certificate

            v = validate(self.program, y)
            sol.validation, sol.certificate_y, sol.certificate_status = v, y, status
            if v.ok:
                set_certificate(sol, v, y, status)
        return sol
