"""Solve a program: compile, run a back end (:mod:`certify.sos.backends`: Clarabel, qics, SCS
through their own Python APIs, no modelling layer; MOSEK through cvxpy when installed),
then the independent check and, for a certificate on the boundary of the PSD cone, one
strictly feasible re-solve (docs/sos.md)."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.sos.backends import choose, normalize, run
from certify.sos.compile import compile_program
from certify.sos.solution import Solution
from certify.sos.validate import validate

log = logging.getLogger(__name__)
BACKOFF = (1e-7, 1e-5, 1e-4, 1e-3)  # relative objective back-offs tried for a strict certificate


def _objective(prog, y: np.ndarray | None) -> float | None:
    if prog.objective is None or y is None:
        return None
    row = prog.objective.toarray().ravel()
    return float(row[0] + row[1:] @ y[: len(row) - 1])


def solve_program(prog, solver: str = "auto", verbose: bool = False,
                  validate: bool = True, **options: Any) -> Solution:
    """Compile, solve, check (see :meth:`SOSProgram.solve`). ``solver="auto"`` picks the back
    end from the compiled sizes (:func:`certify.sos.backends.choose`); ``sol.solver`` records
    the one used, which every re-solve uses too."""
    solver = normalize(solver)
    if solver == "mosek":
        return prog.to_cvxpy().solve(solver="MOSEK", verbose=verbose, **options)
    order = "scs" if solver == "scs" else "clarabel"
    t0 = time.perf_counter()
    conic = compile_program(prog, order=order)
    auto, solver = solver == "auto", choose(conic) if solver == "auto" else solver
    t_compile = time.perf_counter() - t0
    raw = run(conic, solver, verbose, **options)
    if auto and solver != "clarabel" and raw.status == "failed":  # auto: fall back once
        log.warning("%s failed (%s); solver='auto' retries with clarabel", solver,
                    raw.solver_status)
        solver, spent = "clarabel", raw.seconds
        raw = run(conic, solver, verbose, **options)
        raw.seconds += spent
    y = raw.x[: prog.space.n] if raw.x is not None else None
    sol = Solution(prog, raw.status, solver, raw.solver_status, y, _objective(prog, y),
                   {"build": prog.build_time, "compile": t_compile, "solve": raw.seconds})
    if validate:
        t1 = time.perf_counter()
        certify_solution(sol, order, verbose, options)
        sol.timings["validate"] = time.perf_counter() - t1 - sol.timings.get("resolve", 0.0)
    return sol


def certify_solution(sol: Solution, order: str = "clarabel", verbose: bool = False,
                     options: dict | None = None, facial: bool = True) -> None:
    """Validate ``sol``; if its Gram matrices sit on the PSD boundary (or the solver was only
    ``inaccurate`` on a program with an objective), re-solve for a strictly feasible
    certificate — objective backed off by ``δ``, smallest Gram eigenvalue maximised — and
    validate that. If that fails too, and ``facial`` is set, look for a kernel forced on
    every Gram matrix and re-solve on that face (:mod:`certify.sos.facial`). An inaccurate
    solve itself is never validated."""
    prog = sol.program
    if sol.y is None or sol.status not in ("optimal", "inaccurate"):
        return
    if sol.status == "optimal":
        sol.validation = validate(prog, sol.y)
        sol.certificate_y, sol.certificate_status = _checked_y(sol.validation, sol.y), sol.status
        sol.attempts.append(f"solver optimum: {sol.validation.reason}")
        if sol.validation.ok:
            sol.validated_bound = _objective(prog, sol.certificate_y)
            return
        if not _margin_failure(sol.validation):
            return
    elif prog.objective is None:
        return
    resolve = 0.0
    targets = [None] if prog.objective is None else [
        d * (1.0 + abs(sol.objective)) for d in BACKOFF]
    for delta in targets:
        cut = None if delta is None else objective_cut(prog, sol.objective, delta)
        for margin in (False, True):  # an interior feasible point, else the widest margin
            conic = compile_program(prog, order=order, margin=margin, extra_ineq=cut,
                                    sense="feasibility")
            raw = run(conic, sol.solver, verbose, **(options or {}))
            resolve += raw.seconds
            what = f"back-off δ={delta:.3g}" if delta is not None else "re-solve"
            what += " (max margin)" if margin else " (feasibility)"
            if raw.status != "optimal" or raw.x is None:
                sol.attempts.append(f"{what}: solver {raw.solver_status}")
                continue
            check = validate(prog, raw.x[: prog.space.n])
            y = _checked_y(check, raw.x[: prog.space.n])
            sol.attempts.append(f"{what}: {check.reason}")
            if check.ok:
                sol.validation, sol.certificate_y, sol.certificate_status = \
                    check, y, raw.status
                sol.validated_bound = _objective(prog, y)
                sol.timings["resolve"] = resolve
                return
    sol.timings["resolve"] = resolve
    if facial:  # a kernel forced on every Gram matrix? re-solve on that face
        from certify.sos.facial import facial_certify

        t0 = time.perf_counter()
        facial_certify(sol, targets[-1], order, verbose, options or {})
        sol.timings["facial"] = time.perf_counter() - t0


def objective_cut(prog, value: float, delta: float) -> sp.csr_matrix:
    """The row ``objective >= value − δ`` (maximise) or ``objective <= value + δ``
    (minimise), as ``r·[1, y] >= 0``."""
    obj = sp.csr_matrix(prog.objective)
    sign, shift = (1.0, delta - value) if prog.sense == "max" else (-1.0, value + delta)
    return sp.csr_matrix(sign * obj + sp.csr_matrix(([shift], ([0], [0])), shape=obj.shape))


def _margin_failure(v) -> bool:
    """Only Gram eigenvalue margins failed (not residual support, not linear constraints)."""
    return all(c.ok or (c.outside_max == 0.0 and c.blocks) for c in v.sos) and \
        v.linear_violation <= v.linear_tol


def _checked_y(v, y: np.ndarray) -> np.ndarray:
    """The decision values a validation checked: ``y``, or its exact-support repair."""
    return v.y if v.y is not None else y
