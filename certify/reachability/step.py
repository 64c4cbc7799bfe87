"""The programs of one reach step (the paper's "ReachSparsePsatz", after Newton &
Papachristodoulou, ref. mnew3): for each template direction ``c``, ``min γ`` s.t.
``γ − cᵀF(z, u) ≥ 0`` on the Psatz set of the previous set and the exported network
(eq. (psatz)); and the exact multi-step unrolling from the initial set. Only validated
bounds are used (docs/reach.md, "What one step proves")."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import nn

from certify.bounds.neuron_cuts import rtanh_cuts, without_cut_equalities
from certify.encode import export
from certify.errors import DegreeError, DimensionError
from certify.poly.polynomial import Polynomial
from certify.reachability.model import (
    EPS,
    bound_component,
    interval_bound,
    lines_or_none,
    lines_set,
    pinned,
    polynomial_model_on,
    rounding_bound,
    slope_margin,
    support,
)
from certify.reachability.polytope import Polytope
from certify.reachability.result import FacetRecord
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["FacetTask", "Step", "built_and_solved", "facet_program", "facet_record", "facet_tasks",
           "lean_multipliers", "one_step", "solve_facets", "unrolled_step"]

log = logging.getLogger(__name__)


@dataclass
class Step:
    """What every facet program of one step shares."""

    F: list[Polynomial]          # z⁺ as polynomials over states, network variables, aux
    region: SemialgebraicSet     # the Psatz set
    cliques: str                 # "auto" (correlative sparsity) or "dense"
    states: tuple[str, ...] = ()  # the variables the controller lines are affine in
    outputs: tuple[str, ...] = ()
    lines: Any = None             # controller_lines over the step's box (None: none)
    slopes: list[tuple[float, list[Polynomial]]] = field(default_factory=list)
    # (w, ∂F/∂κ) per coefficient parameter κ ∈ [κ⁻, κ⁻ + w]: F holds κ = κ⁻, and
    # cᵀF(κ) ≤ cᵀF(κ⁻) + w·max(0, cᵀ∂F/∂κ) bounds the rest (F is affine in κ)


def one_step(net: nn.Module, plant: Any, prev: Polytope, extra: SemialgebraicSet | None,
          sparse: bool, cuts: bool) -> Step:
    box = prev.box()
    pm = polynomial_model_on(plant, box)
    network = export(net, box, bounds="linear")
    outs = network.output_vars
    if len(outs) != len(plant.inputs):
        raise DimensionError(f"the controller has {len(outs)} outputs, the plant "
                             f"{len(plant.inputs)} inputs {tuple(plant.inputs)}")
    F, slopes, cons = pinned(pm, {u: Polynomial.variable(o)
                                   for u, o in zip(plant.inputs, outs, strict=True)})
    region = network.intersect(cons)
    if cuts:
        region = _with_neuron_cuts(region, network)
    if extra is not None:
        region = region.intersect(extra)
    facets = prev.inequalities()
    if facets:
        region = region.intersect(SemialgebraicSet(prev.states, inequalities=facets,
                                                   inequality_labels=["template facet"] *
                                                   len(facets)))
    lines = lines_or_none(net, box)
    if cuts and lines is not None:
        region = region.intersect(lines_set(lines, prev.states, outs))
    return Step(F, region, cliques_of(sparse), prev.states, tuple(outs), lines, slopes)


def _with_neuron_cuts(region: SemialgebraicSet, network: SemialgebraicSet) -> SemialgebraicSet:
    """``region`` with the Rtanh neurons' lines and local sectors
    (:func:`certify.bounds.neuron_cuts.rtanh_cuts`), valid on the exported network's set."""
    extra = rtanh_cuts(network)
    return region if extra is None else region.intersect(extra)


def cliques_of(sparse: bool) -> str:
    """``"auto"``: one Gram block per clique of the chordal extension of the constraints'
    variable graph, which for a network is its layered structure (ref. mnew3); ``"dense"``:
    one block over all variables."""
    return "auto" if sparse else "dense"


@dataclass
class FacetTask:
    step: int
    direction: np.ndarray
    objective: Polynomial
    region: SemialgebraicSet
    cliques: str
    degree: int
    multiplier_degrees: dict[str, int] | None
    solver: str
    margin: float
    interval: float
    unrolled: bool = False
    terms: str = "full"


def facet_program(task: FacetTask) -> Any:
    """``min γ s.t. γ − cᵀF ≥ 0 on the region`` (eq. (psatz) via ``add_nonneg``)."""
    from certify.sos import SOSProgram

    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_nonneg(gamma - task.objective, on=task.region, degree=task.degree,
                    cliques=task.cliques, multiplier_degrees=task.multiplier_degrees,
                    terms=task.terms)
    prog.minimize(gamma)
    return prog


def facet_record(task: FacetTask, prog: Any, sol: Any) -> FacetRecord:
    """The facet's bound: the validated one (plus the rounding margin of ``cᵀF``), or the
    fallback when there is none (``sol`` may be the exception a failed solve raised) or the
    fallback is tighter. An unvalidated solver value is recorded, never used."""
    status, objective, validated, sos, validation, secs = "failed", None, False, None, None, 0.0
    if isinstance(sol, BaseException):
        status = f"failed: {type(sol).__name__}: {sol}"
    else:
        status, objective, validation = sol.status, sol.objective, sol.validation
        secs = float(sum(sol.timings.values()))
        validated = bool(sol.validated) and sol.validated_bound is not None and \
            math.isfinite(sol.validated_bound)
        if validated:
            sos = float(sol.validated_bound) + task.margin
            sos = float(np.nextafter(sos, math.inf)) if task.margin else sos
    use_sos = sos is not None and sos <= task.interval
    return FacetRecord(
        task.step, task.direction, sos if use_sos else task.interval,
        "sos" if use_sos else "interval", status, validated, sos, task.interval, objective,
        secs, 0 if prog is None else len(prog.blocks),
        0 if prog is None else max(prog.block_sizes, default=0), validation, task.unrolled)


def built_and_solved(tasks: list[FacetTask], executor: Any, solver: str) -> tuple[list, list]:
    """The facet programs and their solutions; a program that cannot be built (a
    :class:`DegreeError`: its Psatz cannot match the objective's terms, e.g. an odd top
    degree) is ``None`` with the error as its solution, so the facet falls back to its
    sound bound."""
    programs: list = []
    for task in tasks:
        try:
            programs.append(facet_program(task))
        except DegreeError as err:
            programs.append(err)
    built = [p for p in programs if not isinstance(p, DegreeError)]
    solved = iter(solve_facets(built, executor, solver))
    sols = [p if isinstance(p, DegreeError) else next(solved) for p in programs]
    return [None if isinstance(p, DegreeError) else p for p in programs], sols


def solve_facets(programs: list, executor: Any, solver: str) -> list:
    """Solutions (or the exception of a failed solve) of the facet programs of a step, in
    parallel by :func:`certify.sos.solve_many` unless ``executor == "serial"``."""
    from certify.sos import solve_many

    if executor != "serial" and len(programs) > 1:
        try:
            return solve_many(programs, executor=executor, solver=solver)
        except Exception as err:  # one failed solve: redo them one by one, keep the others
            log.warning("solve_many failed (%s: %s); solving the facets one by one",
                        type(err).__name__, err)
    out = []
    for prog in programs:
        try:
            out.append(prog.solve(solver=solver))
        except Exception as err:  # recorded; the facet falls back to a sound bound
            out.append(err)
    return out


def lean_multipliers(region: SemialgebraicSet, degree: int) -> dict[str, int]:
    """The reach step's default multiplier degrees at Psatz degree ``degree``: constants for
    the boxes and inequalities, and for every equality ``h`` the affine multiplier it fits,
    ``min(1, degree − deg h)`` (the smallest over equalities sharing a label). At degree 2
    this is the full Psatz. At degree 4 it keeps what the exact Rtanh equality
    ``(v² + 4)φ = 4v`` contributes (its multiplier can be at most affine anyway) and drops
    the cubic multipliers of the linear pre-activation equalities, which made the program
    ~15× larger (docs/reach.md, "Degree 4")."""
    out: dict[str, int] = {"boxes": 0, "inequalities": 0}
    shared = set(region.inequality_labels)  # a label naming both kinds keeps the default
    for h, lab in zip(region.equalities, region.equality_labels, strict=True):
        if lab in shared:
            continue
        k = max(0, min(1, int(degree) - h.degree))
        out[lab] = min(k, out.get(lab, k))
    return out


def facet_tasks(step: int, s: Step, directions: np.ndarray, degree: int,
                multiplier_degrees: dict[str, int] | None, solver: str,
                unrolled: bool = False, terms: str = "auto") -> list[FacetTask]:
    """One program per direction; ``terms="auto"`` is term sparsity (``"sparse"``) from
    Psatz degree 4 on and the full bases below; ``multiplier_degrees=None`` is
    :func:`lean_multipliers`."""
    n = len(s.F)
    out = []
    for c in directions:
        g, a = support(s.F, c)
        d = max(int(degree), g.degree + g.degree % 2)
        region = _within_degree(without_cut_equalities(s.region, d), d)
        fallback = interval_bound(g, s.region.boxes)
        if s.lines is not None:
            fallback = min(fallback, bound_component(g, s.states, s.outputs, s.region.boxes,
                                                     s.lines)[1])
        margin = rounding_bound(a, n, s.region.boxes) + slope_margin(s.slopes, c,
                                                                     s.region.boxes)
        if margin:
            fallback = float(np.nextafter(fallback + margin, math.inf))
        t = ("sparse" if d >= 4 else "full") if terms == "auto" else terms
        md = lean_multipliers(region, d) if multiplier_degrees is None else multiplier_degrees
        out.append(FacetTask(step, c, g, region, s.cliques, d, md, solver, margin, fallback,
                             unrolled, t))
    return out


def _within_degree(region: SemialgebraicSet, degree: int) -> SemialgebraicSet:
    """``region`` without the remainder sectors of degree above ``degree`` (a rational
    term's 1/q with q of degree ≥ 2; its remainder keeps its box): a Psatz of that degree
    cannot use them, and dropping a constraint only enlarges the set."""
    keep = [k for k, (g, lab) in enumerate(zip(region.inequalities, region.inequality_labels,
                                                strict=True))
            if g.degree <= degree or "remainder sector" not in lab]
    if len(keep) == len(region.inequalities):
        return region
    return SemialgebraicSet(region.variables, region.equalities,
                            [region.inequalities[k] for k in keep], region.boxes,
                            equality_labels=region.equality_labels,
                            inequality_labels=[region.inequality_labels[k] for k in keep])


def _renamed(p: Polynomial, names: Mapping[str, str]) -> Polynomial:
    return p.subs({k: Polynomial.variable(v) for k, v in names.items() if k in p.vars})


def unrolled_step(net: nn.Module, plant: Any, polytopes: list[Polytope], initial: SemialgebraicSet,
              t: int, sparse: bool, cuts: bool) -> Step:
    """The exact ``t``-step unrolling: ``z_s = F(z_{s−1}, π(z_{s−1}))`` as equalities (or,
    with pinned coefficient parameters, as the two inequalities of their sound slack), one
    exported network per step over the step's (already sound) bounding box, ``z_0`` in the
    initial set; ``F`` of the returned step is ``z_t`` as polynomials in the last step's
    variables."""
    states = tuple(plant.states)
    names = {v: f"{v}@0" for v in states}
    region = _renamed_set(initial, names)
    F: list[Polynomial] = []
    slopes: list[tuple[float, list[Polynomial]]] = []
    outs: tuple[str, ...] = ()
    for s in range(t):
        box = polytopes[s].box()
        names = {v: f"{v}@{s}" for v in states}
        pm = polynomial_model_on(plant, box)
        network = export(net, {names[v]: box[v] for v in states}, bounds="linear",
                         name_prefix=f"step{s}.layer")
        outs = tuple(network.output_vars)
        coeffs = getattr(pm, "coefficients", {}) or {}
        ren = {**names, **{a: f"{a}@{s}" for a in pm.aux if a not in coeffs}}
        Fs, slopes_s, cons = pinned(pm, {u: Polynomial.variable(o)
                                          for u, o in zip(plant.inputs, outs, strict=True)})
        Fs = [_renamed(f, ren) for f in Fs]
        slopes_s = [(w, [_renamed(d, ren) for d in ds]) for w, ds in slopes_s]
        region = region.intersect(network).intersect(_renamed_set(cons, ren))
        if cuts:
            region = _with_neuron_cuts(region, network)
        lines = lines_or_none(net, box) if cuts else None
        if lines is not None:
            region = region.intersect(lines_set(lines, list(names.values()), outs))
        if s:  # z_s = F(z_{s−1}, u_{s−1})
            region = region.intersect(_link(names, states, F, slopes, region.boxes))
        F, slopes = Fs, slopes_s
    last = tuple(f"{v}@{t - 1}" for v in states)
    return Step(F, region, cliques_of(sparse), last, outs, None, slopes)


def _renamed_set(c: SemialgebraicSet, ren: Mapping[str, str]) -> SemialgebraicSet:
    return SemialgebraicSet([ren.get(v, v) for v in c.variables],
                            [_renamed(h, ren) for h in c.equalities],
                            [_renamed(g, ren) for g in c.inequalities],
                            {ren.get(v, v): b for v, b in c.boxes.items()},
                            equality_labels=c.equality_labels,
                            inequality_labels=c.inequality_labels)


def _link(names: Mapping[str, str], states: Sequence[str], F: list[Polynomial],
          slopes: list[tuple[float, list[Polynomial]]],
          boxes: Mapping[str, tuple[float, float]]) -> SemialgebraicSet:
    """``z_s − F = 0``, or ``−lo ≤ z_s − F ≤ hi`` with the slack of pinned coefficients
    (``Σ w·max(0, ±∂F/∂κ)`` plus the rounding of the pinning)."""
    eqs, ineqs = [], []
    for i, v in enumerate(states):
        diff = Polynomial.variable(names[v]) - F[i]
        if not slopes:
            eqs.append(diff)
            continue
        a = Polynomial.from_terms(F[i].vars, F[i].exponents, np.abs(F[i].coeffs))
        r = rounding_bound(a, 1, boxes)
        hi = r + sum(w * max(0.0, interval_bound(d[i], boxes)) for w, d in slopes)
        lo = r + sum(w * max(0.0, interval_bound(-d[i], boxes)) for w, d in slopes)
        hi, lo = (float(np.nextafter(x * (1 + 4 * EPS), math.inf)) for x in (hi, lo))
        ineqs += [hi - diff, diff + lo]
    used = list(names.values()) + list(dict.fromkeys(x for f in F for x in f.vars))
    return SemialgebraicSet(list(dict.fromkeys(used)), eqs, ineqs,
                            equality_labels=["dynamics"] * len(eqs),
                            inequality_labels=["dynamics (pinned coefficients)"] * len(ineqs))
