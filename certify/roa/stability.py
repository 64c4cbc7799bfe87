"""``certify(model, plant)``: Lyapunov stability and regions of attraction of a neural
feedback loop by SOS (paper, section "Stability of Neural Feedback Loops using Sum of
Squares": Proposition nflstability and eq. (sosroa)).

The pieces, in the order the proof uses them: the closed loop in centred coordinates
(:mod:`certify.loops.loop`, with the derived sectors of :mod:`certify.loops.sectors`),
the Lyapunov program (:mod:`certify.roa.lyapunov`), the rounding charged to its margin
(:mod:`certify.roa.margin`), the enlargement rounds (:mod:`certify.roa.enlarge`) and
the level set of eq. (sosroa) (:mod:`certify.roa.level_set`)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Any

from torch import nn

from certify.bounds.model import flatten
from certify.bounds.rules.table import check_configuration
from certify.errors import InvalidParameterError, UnsupportedModuleError
from certify.loops.centring import Refused
from certify.loops.loop import Loop, check_inputs, parameter_vertices, region_and_box
from certify.loops.progress import note, reporting, solver_verbose
from certify.poly.polynomial import Polynomial
from certify.roa.certificate import Certificate
from certify.roa.elimination import reduce_quadratic
from certify.roa.enlarge import enlarge
from certify.roa.equilibrium import EquilibriumUndecided, equilibrium_residual
from certify.roa.level_set import ellipse_area, level_program
from certify.roa.lyapunov import lyapunov_program, solve_interior, solve_program
from certify.roa.margin import charged
from certify.roa.obligations import check_claim
from certify.roa.options import SINGLE_LYAPUNOV_DEGREE, CertifyOptions, resolve_options
from certify.roa.refine.roa import refined_roa, refinement_applies

__all__ = ["certify"]

log = logging.getLogger(__name__)
_TASKS = ("stability", "roa")
NEAR = 1e-6
"""How far (per state, relative to the region's widest side) the unique equilibrium that
refinement proves may lie from z* for its region of attraction to stand for z*'s: a
float-rounding offset (a bias that cancels π(0) only in floats). Farther, z* is no
equilibrium of the loop and the call is refused (docs/certify.md, "Networks with biases")."""


def certify(model: nn.Module, plant: Any, task: str = "stability", region: Any = None,
            options: CertifyOptions | None = None, **deprecated: Any) -> Certificate:
    """Certify the loop ``plant`` + ``model``: ``task="stability"`` proves a Lyapunov
    function on the region (Prop. nflstability), ``"roa"`` also the largest level set
    {V ≤ γ} inside the region, a region of attraction (eq. (sosroa)).

    ``region``: a :class:`SemialgebraicSet` over the states or a box (default
    ``plant.region``; its box is where the network is exported). ``options``: how to prove
    it (:class:`CertifyOptions`: degrees, ε, bounds, sparsity, solver; automatic
    defaults; ``method="refine"``: a region of attraction proved cell by cell, docs/certify.md
    "Refinement"). The keywords of the previous release (``lyapunov_degree=``, ``epsilon=``,
    ...) still work for one release, with a :class:`DeprecationWarning`.

    ``certified`` is True only when every SOS constraint was validated. Raises
    :class:`DimensionError` (network and plant do not match), :class:`EmptySetError` (no
    bounded region), :class:`InvalidParameterError` (a float32 model, a bad option),
    :class:`DegreeError` (an odd degree), :class:`NotPolynomialError` (a plant term that
    cannot be handled)."""
    if task not in _TASKS:
        raise InvalidParameterError(f"task must be one of {_TASKS}, got {task!r}")
    if isinstance(region, (int, float)) and not isinstance(region, bool):
        raise InvalidParameterError(
            f"region={region!r}: the fourth argument of certify() is the region; pass the "
            f"Lyapunov degree as options=certify.CertifyOptions(lyapunov_degree={region!r})")
    opts = resolve_options(options, deprecated)
    t_start = time.perf_counter()
    with reporting(opts.verbose) as status:
        cert = _prove(model, plant, task, region,
                      replace(opts, verbose=solver_verbose(opts.verbose)))
        cert.details["options"] = replace(cert.details["options"], verbose=opts.verbose)
        if not cert.certified:
            note("diagnosing the refusal")
            _diagnose(cert)
        _summary(cert, time.perf_counter() - t_start)
        if status is not None:
            size = cert.area if cert.area is not None else cert.volume
            status.final = ("certified" + (f", {'area' if cert.area is not None else 'volume'}"
                                           f" {size:.4g}" if size is not None else "")
                            if cert.certified else "NOT certified (see cert.reason)")
    return cert


def _summary(cert: Certificate, seconds: float) -> None:
    """The INFO lines of ``verbose=True``: each solve, the outcome, the diagnosis."""
    for name, sol in cert.solutions.items():
        log.info("certify: %s program: %s %s, %s, %.2f s", name, sol.solver, sol.status,
                 "validated" if sol.validated else "not validated",
                 sum(sol.timings.values()))
    log.info("certify: %s in %.2f s: %s", "certified" if cert.certified else "NOT certified",
             seconds, cert.reason)
    for line in str(cert.diagnosis or "").splitlines():
        log.info("certify: %s", line)


def _diagnose(cert: Certificate) -> None:
    """Attach the diagnosis of a refused certificate (:mod:`certify.roa.diagnosis`); a
    failure of the diagnosis itself is logged, never raised (it is a hint, not a proof)."""
    t0 = time.perf_counter()
    try:
        cert.explain()
    except Exception as e:  # noqa: BLE001 - the certificate stands without its diagnosis
        log.warning("certify: no diagnosis of the refusal (%s: %s)", type(e).__name__, e)
    cert.timings["diagnosis"] = time.perf_counter() - t0


def _refines(task: str, opts: CertifyOptions, model: nn.Module, plant: Any, region: Any
             ) -> bool:
    """Whether ``task`` is proved by refinement (``method``: "refine" always for a region of
    attraction, "auto" when :func:`refinement_applies` and no single-program option is set,
    "single" never)."""
    if task != "roa" or opts.method == "single":
        return False
    single = opts.single_program_options()
    if opts.method == "refine":
        if single:
            raise InvalidParameterError(
                f"CertifyOptions({', '.join(single)}): options of the single SOS program, "
                "which method='refine' does not read; set refinement's in "
                "CertifyOptions(refine=RefineOptions(...)) or use method='single'")
        return True
    why = refinement_applies(model, plant, region) if not single else \
        f"options of the single program set: {', '.join(single)}"
    if why is not None:
        log.info("certify: one SOS program instead of refinement (%s)", why)
    return why is None


def _widest(box: Any) -> float:
    """The widest side of the region's box (1 where the box is not known)."""
    try:
        return max(float(hi) - float(lo) for lo, hi in dict(box).values())
    except (TypeError, ValueError, AttributeError):
        return 1.0


def _no_equilibrium(model: nn.Module, plant: Any) -> str | None:
    """The residual that shows the plant's equilibrium is not one of the loop, decided
    exactly (:func:`certify.roa.equilibrium.equilibrium_residual`); None when it is, or when
    no exact value exists (then the single program's float check and refinement's own
    exact check decide)."""
    try:
        why = equilibrium_residual(model, plant)
    except (EquilibriumUndecided, UnsupportedModuleError):
        return None
    return None if why is None else f"no equilibrium at z*: {why}"


def _prove(model: nn.Module, plant: Any, task: str, region: Any, opts: CertifyOptions
           ) -> Certificate:
    """The programs of :func:`certify`, with resolved options."""
    t_start = time.perf_counter()
    for position, m in flatten(model):  # training mode etc., before any forward pass
        check_configuration(position, m)
    check_inputs(model, plant)
    reg, box = region_and_box(region, plant)  # a finite box with z* inside, on either path
    refines = _refines(task, opts, model, plant, region)
    # refinement decides the equilibrium itself: exactly, or a unique one near z* by the
    # contraction of its local certificate (docs/certify.md, "Networks with biases")
    refusal = None if refines else _no_equilibrium(model, plant)
    if refusal is not None:
        cert = Certificate(False, refusal, task, None, None, (), reg, {}, {}, plant, model,
                           box=box)
        cert.details["options"] = opts
        return cert
    if refines:
        ref = opts.refine if opts.lyapunov_degree is None else \
            replace(opts.refine, lyapunov_degree=opts.lyapunov_degree)
        cert = refined_roa(model, plant, region, ref)
        cert.details["options"] = replace(opts, lyapunov_degree=ref.lyapunov_degree,
                                          method="refine", refine=ref)
        near = cert.details.get("equilibrium_box")
        if cert.certified and near and max(near.values()) > NEAR * _widest(box):
            why = (f"{_no_equilibrium(model, plant) or 'z* is not an equilibrium'}; "
                   f"refinement proved a unique equilibrium only within "
                   f"{max(near.values()):.3g} of z* (more than {NEAR:g} of the region's "
                   "widest side), so no region of attraction of z* is claimed")
            refused = Certificate(False, why, task, None, None, (), reg, {}, cert.timings,
                                  plant, model, box=box)
            refused.details.update(options=cert.details["options"], equilibrium_box=near)
            return refused
        return cert
    opts = replace(opts, lyapunov_degree=opts.lyapunov_degree or SINGLE_LYAPUNOV_DEGREE,
                   method="single")
    timings: dict[str, float] = {}
    cert = Certificate(False, "", task, None, None, (), reg, {}, timings, plant, model,
                       box=box)
    cert.details["options"] = opts
    if any(hi > lo for lo, hi in plant.disturbances.values()):
        cert.reason = ("the plant has disturbances: asymptotic stability of an equilibrium "
                       "cannot hold under persistent disturbances (use reachability)")
        return cert
    try:
        t0 = time.perf_counter()
        note("building the Lyapunov program")
        loop = Loop(model, plant, reg, box, opts.taylor_degree, opts.bounds, opts.linear)
        check_claim(loop)
        loop.network_degree = opts.network_degree
        loop.terms = opts.terms
        cert.details["eliminated"] = len(reduce_quadratic(loop, opts))
        cert.model = loop.model
        cert.states = loop.states
        vertices = parameter_vertices(loop, opts.lyapunov_degree)
        prog, V, D, ledger = lyapunov_program(loop, opts.lyapunov_degree,
                                              opts.multiplier_degree, opts.epsilon, task,
                                              opts.cliques, vertices)
        timings["build"] = time.perf_counter() - t0
    except Refused as e:
        cert.reason = str(e)
        timings["build"] = time.perf_counter() - t_start
        return cert
    cert.details.update(program_degree=D, variables=len(loop.vars),
                        blocks=prog.block_sizes, saturated=loop.net is not model)
    log.info("certify: %d variables, Psatz degree %d, Gram blocks %s", len(loop.vars), D,
             sorted(prog.block_sizes)[-5:])
    t0 = time.perf_counter()
    note("solving the Lyapunov program", variables=len(loop.vars), degree=D)
    sol = solve_interior(prog, opts.solver, opts.verbose) if task == "roa" else \
        solve_program(prog, opts.solver, opts.verbose)
    timings["lyapunov"] = time.perf_counter() - t0
    cert.solutions["lyapunov"] = sol
    if not sol.validated:
        cert.reason = (f"no validated Lyapunov function (solver status {sol.status!r}; "
                       f"{sol.validation.reason if sol.validation else 'not validated'})")
        return cert
    Vc = sol.value(V, certificate=True)
    ok, why = charged(loop, Vc, sol, vertices, ledger)
    cert.details["coefficients"] = why
    if not ok:
        cert.reason = why
        return cert
    if task == "roa" and opts.expand:
        t0 = time.perf_counter()
        note("enlarging {V ≤ 1}", rounds=opts.expand)
        Vc, why = enlarge(loop, Vc, why, opts, vertices, cert)
        timings["expand"] = time.perf_counter() - t0
    cert.details["V_centered"] = Vc
    cert.details["center"] = {s: loop.center[s] for s in loop.states}
    cert.V = Vc.subs({s: Polynomial.variable(s) - loop.center[s] for s in loop.states
                      if loop.center[s] != 0.0})
    if task == "stability":
        cert.certified = True
        where = " ∩ region" if loop.region_ineqs else ""
        cert.reason = (f"Lyapunov function of degree {opts.lyapunov_degree} validated on the "
                       f"box {box}{where} (Prop. nflstability); {why}")
    else:
        _level_set(cert, loop, Vc, opts, why)
    timings["total"] = time.perf_counter() - t_start
    return cert


def _level_set(cert: Certificate, loop: Loop, Vc: Polynomial, opts: CertifyOptions,
               why: str) -> None:
    """``task="roa"``: γ by eq. (sosroa) (1 when the region is the box, proved by the
    Lyapunov program's containment), and the size of {V ≤ γ}."""
    gamma = 1.0 if not loop.region_ineqs else None
    t0 = time.perf_counter()
    note("solving the level-set program")
    lprog, _ = level_program(loop, Vc, opts.lyapunov_degree)
    lsol = solve_program(lprog, opts.solver, opts.verbose)
    cert.timings["level_set"] = time.perf_counter() - t0
    cert.solutions["level_set"] = lsol
    if lsol.validated and lsol.validated_bound is not None and lsol.validated_bound > 0:
        gamma = max(gamma or 0.0, float(lsol.validated_bound))
    if gamma is None:
        cert.reason = (f"the level set inside the region was not validated "
                       f"({lsol.status}: {lsol.validation.reason if lsol.validation else ''})")
        return
    cert.gamma = gamma
    cert.certified = True
    size = ellipse_area(Vc, loop, gamma)
    cert.details["size_method"] = "exact ellipse area πγ/√det P" if size is not None else \
        "Monte Carlo (Certificate.estimate_size)"
    size = cert.estimate_size() if size is None else size
    if loop.plant.n_states == 2:
        cert.area = size
    else:
        cert.volume = size
    cert.reason = (f"region of attraction {{V ≤ {gamma:.4g}}} validated inside the box "
                   f"(eq. (sosroa)); {why}")
