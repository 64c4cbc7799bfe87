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

from certify.sos.backends import Raw, choose, flops, normalize, run
from certify.sos.boundary.shift import SHIFT_SOLVERS, epsilon, shift_cost, shifted
from certify.sos.check.core import validate
from certify.sos.compile import Conic, compile_program, compiled
from certify.sos.outcome import BACKOFF, objective, objective_cut, set_certificate
from certify.sos.solution import Solution

log = logging.getLogger(__name__)

RESOLVE_ITERS = 20_000  # SCS iteration budget of one re-solve (no wall clock: a verdict
# must not depend on the machine's load; a user's own time limit passes through options)
RAY_TOL = 1e-7  # relative residual below which a solver's unboundedness ray is believed


def solve_program(prog, solver: str = "auto", verbose: bool = False,
                  validate: bool = True, fallback: bool = True, **options: Any) -> Solution:
    """Compile, solve, check (see :meth:`SOSProgram.solve`). ``solver="auto"`` picks the back
    end from the compiled sizes (:func:`certify.sos.backends.choose`); ``sol.solver`` records
    the one used, which every re-solve uses too; ``fallback``: see
    :meth:`SOSProgram.solve`."""
    solver = normalize(solver)
    if solver == "mosek":
        return prog.to_cvxpy().solve(solver="MOSEK", verbose=verbose, **options)
    order = "scs" if solver == "scs" else "clarabel"
    t0 = time.perf_counter()
    conic = compiled(prog, order=order)
    auto, solver = solver == "auto", choose(conic) if solver == "auto" else solver
    t_compile = time.perf_counter() - t0
    tried: list[str] = []
    shift_note = None  # why the shifted solve (certify.sos.boundary.shift) did not validate
    if validate and shift_first(prog, conic, solver):
        first = shifted_solve(prog, conic, solver, verbose, t_compile, options)
        if first.validated:
            first.tried = [solver] if auto else []
            return first
        log.info("the shifted solve did not validate (%s); solving unshifted",
                 _brief(first.attempts[-1]))
        shift_note = first.attempts[-1]
        t_shift = first.timings["solve"] + first.timings.get("validate", 0.0)
    if auto and validate and first_order_first(prog, conic, options):
        first = first_order(prog, verbose)
        if first.validated:
            first.timings["compile"] += t_compile
            return first
        tried = [f"{FIRST_ORDER}: " + "; ".join(first.attempts or [first.solver_status])]
        log.info("solver='auto': the first-order attempt did not validate; %s", solver)
        t_spent = sum(v for k, v in first.timings.items() if k != "build")
    raw = run(conic, solver, verbose, **options)
    if auto and fallback and solver != "clarabel" and raw.status == "failed":  # once
        log.warning("%s failed (%s); solver='auto' retries with clarabel", solver,
                    raw.solver_status)
        solver, spent = "clarabel", raw.seconds
        raw = run(conic, solver, verbose, **options)
        raw.seconds += spent
    y = _values(prog, raw.x)
    sol = Solution(prog, raw.status, solver, raw.solver_status, y, objective(prog, y),
                   {"build": prog.build_time, "compile": t_compile, "solve": raw.seconds},
                   parameters=prog.parameter_values() or None)
    review_status(sol, conic, raw)
    if shift_note is not None:
        sol.attempts.insert(0, shift_note)
        sol.timings["shifted"] = t_shift
    if tried:
        sol.attempts[:0] = tried
        sol.tried = [FIRST_ORDER, solver]
        sol.timings["first_order"] = t_spent
    elif auto:
        sol.tried = [solver]
    if validate:
        t1 = time.perf_counter()
        certify_solution(sol, order, verbose, options, first_order=auto and not options
                         and flops(conic, solver="clarabel") >= FIRST_FLOPS)
        sol.timings["validate"] = time.perf_counter() - t1 - sol.timings.get("resolve", 0.0) \
            - sol.timings.get("facial", 0.0)
    return sol


def certify_solution(sol: Solution, order: str = "clarabel", verbose: bool = False,
                     options: dict | None = None, facial: bool = True,
                     exact: bool = True,
                     first_order: bool = False) -> None:
    """Validate ``sol``; if its Gram matrices sit on the PSD boundary (or the solver was only
    ``inaccurate`` on a program with an objective), re-solve for a strictly feasible
    certificate — objective backed off by ``δ``, smallest Gram eigenvalue maximised — and
    validate that. If that fails too, the exact rational checks (:mod:`certify.sos.check.exact`)
    are tried on the solver's optimum and, if ``facial`` is set, a kernel forced on every
    Gram matrix is looked for and the program re-solved on that face
    (:mod:`certify.sos.boundary.facial`). Cheap first: the floating-point check with its rounding
    bounds (no exact rational arithmetic) decides the optimum and every re-solve; the
    exact checks, whose cost grows fast with the Gram size, run only where that fails. An
    inaccurate solve itself is never validated. Re-solves are bounded by their number (two
    per back-off target) and, for SCS, by :data:`RESOLVE_ITERS` iterations, never by the
    clock, so that the verdict does not depend on the machine's load. ``exact=False`` skips the
    exact checks. ``first_order`` (``solver="auto"`` on a large program): the first back-off is
    tried with SCS first (:func:`_first_order_backoff`)."""
    prog = sol.program
    if sol.y is None or sol.status not in ("optimal", "inaccurate"):
        return
    if not np.all(np.isfinite(sol.y)):
        sol.attempts.append("solver returned non-finite values: nothing to validate")
        return
    if sol.status == "optimal":
        sol.validation = validate(prog, sol.y, exact=False)
        if exact and not sol.validation.ok and not _margin_failure(sol.validation):
            sol.validation = validate(prog, sol.y)  # the exact checks decide
        sol.attempts.append(f"solver optimum: {sol.validation.reason}")
        if sol.validation.ok:
            set_certificate(sol, sol.validation, sol.y, sol.status)
            return
        sol.certificate_y, sol.certificate_status = sol.y, sol.status
        if not _margin_failure(sol.validation):
            return
        why = "the certificate is not proved (" + _brief(sol.validation.reason) + ")"
    elif prog.objective is None:
        return
    else:
        why = f"the solver was only {sol.solver_status!r}"
    opts = resolve_options(sol, options or {})
    targets = [None] if prog.objective is None else [
        d * (1.0 + abs(sol.objective)) for d in BACKOFF]
    log.info("re-solving for a strictly feasible certificate: %s", why)
    if first_order and targets[0] is not None and sol.solver != FIRST_ORDER and \
            _first_order_backoff(sol, targets[0], verbose):
        return
    if _backoffs(sol, targets, order, verbose, opts):
        return
    if exact and sol.status == "optimal":  # the exact checks of the optimum, deferred
        t0 = time.perf_counter()
        check = validate(prog, sol.y)
        sol.timings["exact"] = time.perf_counter() - t0
        sol.attempts.append(f"solver optimum, exact checks: {check.reason}")
        if check.ok:
            sol.validation = check
            set_certificate(sol, check, sol.y, sol.status)
            return
    if facial:  # a kernel forced on every Gram matrix? re-solve on that face
        from certify.sos.boundary.facial import facial_certify

        log.info("re-solving on a face of the PSD cone: the back-offs did not validate")
        t0 = time.perf_counter()
        facial_certify(sol, targets[-1], order, verbose, opts)
        sol.timings["facial"] = time.perf_counter() - t0


def shift_first(prog, conic: Conic, solver: str) -> bool:
    """Whether the first solve is the shifted one (:mod:`certify.sos.boundary.shift`): a
    program with an objective and Gram blocks, on an interior-point back end. A feasibility
    program's interior-point answer is strictly inside already (and has the margin re-solve)."""
    return prog.objective is not None and bool(conic.psd) and solver in SHIFT_SOLVERS


def shifted_solve(prog, conic: Conic, solver: str, verbose: bool, t_compile: float,
                  options: dict) -> Solution:
    """The shifted solve, checked in floating point (no exact checks: the unshifted path
    has them); a validated certificate is recorded as of any solve."""
    eps = epsilon(conic)
    raw = run(shifted(conic, eps), solver, verbose, **options)
    y = _values(prog, raw.x)
    sol = Solution(prog, raw.status, solver, raw.solver_status, y, objective(prog, y),
                   {"build": prog.build_time, "compile": t_compile, "solve": raw.seconds},
                   parameters=prog.parameter_values() or None)
    what = f"shifted solve ε={eps:.3g}"
    if raw.status != "optimal" or y is None or not np.all(np.isfinite(y)):
        sol.attempts.append(f"{what}: solver {raw.solver_status}")
        return sol
    why = shift_cost(eps, raw.gram_trace, sol.objective)
    if why:
        sol.attempts.append(f"{what}: {why}")
        return sol
    t0 = time.perf_counter()
    check = validate(prog, y, exact=False)
    sol.timings["validate"] = time.perf_counter() - t0
    sol.attempts.append(f"{what}: {check.reason}")
    sol.validation = check
    if check.ok:
        set_certificate(sol, check, y, raw.status)
    return sol


def _backoffs(sol: Solution, targets: list, order: str, verbose: bool, opts: dict) -> bool:
    """The back-off re-solves (an interior feasible point, else the widest margin, per
    target ``δ``), each checked in floating point; True when one validated."""
    prog = sol.program
    resolve = sol.timings.get("resolve", 0.0)
    try:
        for delta in targets:
            cut = None if delta is None else objective_cut(prog, sol.objective, delta)
            for margin in (False, True):  # an interior feasible point, else the widest margin
                conic = compile_program(prog, order=order, margin=margin, extra_ineq=cut,
                                        sense="feasibility")
                raw = run(conic, sol.solver, verbose, **opts)
                resolve += raw.seconds
                what = f"back-off δ={delta:.3g}" if delta is not None else "re-solve"
                what += " (max margin)" if margin else " (feasibility)"
                y = _values(prog, raw.x)
                if raw.status != "optimal" or y is None or not np.all(np.isfinite(y)):
                    sol.attempts.append(f"{what}: solver {raw.solver_status}")
                    continue
                check = validate(prog, y, exact=False)
                sol.attempts.append(f"{what}: {check.reason}")
                if check.ok:
                    set_certificate(sol, check, y, raw.status)
                    return True
        return False
    finally:
        sol.timings["resolve"] = resolve


def _first_order_backoff(sol: Solution, delta: float, verbose: bool) -> bool:
    """The back-off program is a feasibility program, which SCS solves well: its widest
    margin under the cut ``δ``, :data:`BACKOFF_ITERS` iterations at most, checked in
    floating point; True when it validated (the interior-point back-offs follow if not)."""
    prog = sol.program
    cut = objective_cut(prog, sol.objective, delta)
    conic = compile_program(prog, order="scs", margin=True, extra_ineq=cut, sense="feasibility")
    raw = run(conic, FIRST_ORDER, verbose, max_iters=BACKOFF_ITERS, eps_abs=FIRST_EPS,
              eps_rel=FIRST_EPS, time_limit_secs=0)
    sol.timings["resolve"] = sol.timings.get("resolve", 0.0) + raw.seconds
    sol.tried = [*(sol.tried or [sol.solver]), FIRST_ORDER]
    what = f"back-off δ={delta:.3g} (max margin, {FIRST_ORDER})"
    y = _values(prog, raw.x)
    if raw.status != "optimal" or y is None or not np.all(np.isfinite(y)):
        sol.attempts.append(f"{what}: solver {raw.solver_status}")
        return False
    check = validate(prog, y, exact=False)
    sol.attempts.append(f"{what}: {check.reason}")
    if check.ok:
        set_certificate(sol, check, y, raw.status)
    return check.ok


def _values(prog, x: np.ndarray | None) -> np.ndarray | None:
    """The program's decision values from a solver's ``x``, parameters set exactly."""
    if x is None:
        return None
    y = x[: prog.space.n]
    return prog.pin(y) if getattr(prog, "parameters", None) else y


def resolve_options(sol: Solution, options: dict) -> dict:
    """The user's options with an iteration budget for one re-solve (SCS)."""
    opts = dict(options)
    if sol.solver == "scs":
        opts["max_iters"] = min(int(opts.get("max_iters", RESOLVE_ITERS)), RESOLVE_ITERS)
    return opts


FIRST_ORDER = "scs"  # the first attempt of solver="auto" (first_order_first)
FIRST_ITERS = 5_000  # its iteration budget, and that of its one strictly feasible re-solve
FIRST_EPS = 1e-7  # its tolerances (absolute and relative)
FIRST_FLOPS = 1e7  # programs whose interior-point iteration is estimated below stay on it
BACKOFF_ITERS = 1_000  # SCS iteration budget of the first back-off under solver="auto"


def first_order_first(prog, conic: Conic, options: dict) -> bool:
    """Whether ``solver="auto"`` tries SCS first: a feasibility program (no objective: a
    point inside the feasible set, which a first-order method finds and the floating-point
    check proves, not an optimum on the boundary of the PSD cone), no back-end options,
    and a program whose interior-point iteration is estimated above :data:`FIRST_FLOPS`
    (:func:`certify.sos.backends.flops`; below, Clarabel takes milliseconds)."""
    return (prog.objective is None and not options and bool(conic.psd)
            and flops(conic, solver="clarabel") >= FIRST_FLOPS)


def first_order(prog, verbose: bool = False) -> Solution:
    """The first-order attempt: SCS under an iteration budget (:data:`FIRST_ITERS`, never a
    wall clock: the verdict must not depend on the machine's load), checked in floating
    point, one strictly feasible re-solve (same budget) if the point is on the boundary;
    no exact or facial fallback (the interior-point path does those)."""
    t0 = time.perf_counter()
    conic = compiled(prog, order="scs")
    t_compile = time.perf_counter() - t0
    opts = {"max_iters": FIRST_ITERS, "eps_abs": FIRST_EPS, "eps_rel": FIRST_EPS,
            "time_limit_secs": 0}
    raw = run(conic, FIRST_ORDER, verbose, **opts)
    y = _values(prog, raw.x)
    sol = Solution(prog, raw.status, FIRST_ORDER, raw.solver_status, y, objective(prog, y),
                   {"build": prog.build_time, "compile": t_compile, "solve": raw.seconds},
                   parameters=prog.parameter_values() or None)
    sol.tried = [FIRST_ORDER]
    t1 = time.perf_counter()
    certify_solution(sol, "scs", verbose, opts, facial=False, exact=False)
    sol.timings["validate"] = time.perf_counter() - t1 - sol.timings.get("resolve", 0.0)
    return sol


def _brief(s: str, n: int = 120) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


def review_status(sol: Solution, conic: Conic, raw: Raw) -> None:
    """Statuses that claim more than the evidence: an ``unbounded`` whose ray does not
    satisfy the constraints becomes ``inaccurate``; a ``failed`` solve gets a diagnosis
    (infeasible or ill-posed, from the solver's last dual iterate), never a claim."""
    if sol.status == "unbounded":
        why = _ray_defect(sol.program, raw.x)
        if why:
            sol.status, sol.y, sol.objective = "inaccurate", None, None
            sol.attempts.append(f"the solver reported {raw.solver_status} but its ray {why}: "
                                "not unbounded (bad scaling?); rescale the variables")
            log.info("solver %s: %s, status set to inaccurate", raw.solver_status, why)
    elif sol.status == "failed":
        sol.attempts.append("diagnosis: " + diagnose_failure(conic, raw))


def _ray_defect(prog, x: np.ndarray | None) -> str:
    """Why ``x`` is not an improving ray of the program (relative tolerance
    :data:`RAY_TOL`, floating point: evidence, not proof), or ``""``."""
    if x is None or prog.objective is None or not np.all(np.isfinite(x)):
        return "is missing"
    d = x[: prog.space.n]
    scale = float(np.abs(d).max(initial=0.0))
    if scale == 0:
        return "is zero"
    d = d / scale
    width = 1 + prog.space.n
    eq = prog.eq_rows.stack(width)[:, 1:]
    ineq = prog.ineq_rows.stack(width)[:, 1:]
    tol = RAY_TOL * max(1.0, float(abs(eq).max()) if eq.nnz else 1.0)
    if eq.shape[0] and float(np.abs(eq @ d).max()) > tol:
        return f"violates the equality rows by {float(np.abs(eq @ d).max()):.3g}"
    if ineq.shape[0] and float((ineq @ d).min()) < -tol:
        return "violates an inequality row"
    for b in prog.blocks:
        if b.size and float(np.linalg.eigvalsh(b.matrix(d))[0]) < -RAY_TOL:
            return "leaves a Gram matrix indefinite"
    o = _dense_row(prog.objective, width)[1:] @ d
    gain = -o if prog.sense == "min" else o
    if gain <= tol:
        return "does not improve the objective"
    return ""


def _dense_row(row, width: int) -> np.ndarray:
    r = sp.csr_matrix(row).toarray().ravel()
    return np.pad(r, (0, width - len(r)))


def diagnose_failure(conic: Conic, raw: Raw) -> str:
    """Which of infeasible / ill-posed the solver's last dual iterate ``z`` supports: an
    approximate Farkas certificate (``Aᵀz ≈ 0``, ``z`` in the dual cone, ``bᵀz < 0``)
    supports infeasible; otherwise the program is ill-posed for the solver (no claim)."""
    z = getattr(raw, "z", None)
    if z is None or not np.all(np.isfinite(z)):
        return f"{raw.solver_status}: no dual iterate to judge; no claim of infeasibility"
    bz = float(conic.b @ z)
    if bz >= 0:
        return (f"{raw.solver_status}: the last dual iterate is no infeasibility certificate "
                "(bᵀz >= 0): ill-posed or numerically hard, not shown infeasible")
    z = z / -bz
    res = float(np.abs(conic.A.T @ z).max(initial=0.0))
    cone = float(-z[conic.n_zero:conic.n_zero + conic.n_nonneg].min(initial=0.0))
    if res <= 1e-6 and cone <= 1e-6:
        return (f"{raw.solver_status}: the last dual iterate is an approximate infeasibility "
                f"certificate (‖Aᵀz‖ = {res:.2g} at bᵀz = −1): evidence that the program is "
                "infeasible, not a proof")
    return (f"{raw.solver_status}: the last dual iterate is far from an infeasibility "
            f"certificate (‖Aᵀz‖ = {res:.2g} at bᵀz = −1): ill-posed, not shown infeasible")


def _margin_failure(v) -> bool:
    """Only Gram eigenvalue margins or linear rows failed (not residual support): a strictly
    feasible re-solve may help."""
    return all(c.ok or (c.outside_max == 0.0 and c.blocks) for c in v.sos)
