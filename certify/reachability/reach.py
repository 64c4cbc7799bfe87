"""Multi-step reachable sets of discrete-time neural feedback loops ("ReachSparsePsatz", the
paper's section "Rational Approximation of Tanh Activation Function", after Newton &
Papachristodoulou, ref. mnew3).

For a plant ``z⁺ = F(z, u)``, a controller ``u = sat(π(z))`` and an initial set ``X₀``,
step ``t`` bounds the support function of ``X_t`` in every template direction ``c``:

    b_c = min γ   s.t.   γ − cᵀF(z, u) ≥ 0   on   {z ∈ X_{t−1}} × {network set of π over
                                                     the bounding box of X_{t−1}},

a Positivstellensatz program (eq. (psatz), :meth:`SOSProgram.add_nonneg`) over the set
:func:`certify.export` gives for the network (:mod:`certify.reachability.step`). Only
*validated* bounds (``Solution.validated_bound``) enter ``b``; a facet whose certificate
does not validate falls back to a sound interval bound and is recorded as such.
``X_t = {x : C x ≤ b}`` starts step ``t + 1``. With ``partition=``, the initial set is split
into cells whose reachable sets are computed independently (on the executor of
:mod:`certify.loops.executor`), and each step's set is their template hull
(:mod:`certify.reachability.partition`). :func:`propagate` is the closed-loop propagation with
interval or CROWN-style linear bounds (the method of Reach-LP) for comparison.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any

import numpy as np
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.bounds.linear import linear_bounds
from certify.errors import InvalidParameterError
from certify.loops.executor import Cells
from certify.poly.polynomial import Polynomial
from certify.reachability.model import (
    as_initial_set,
    bound_component,
    check_plant,
    controller_lines,
    pinned,
    polynomial_model_on,
    rounding_bound,
    sample_initial,
    saturated,
    slope_margin,
)
from certify.reachability.partition import (
    Box,
    Greedy,
    Uniform,
    as_partition,
    bisect,
    facet_gaps,
    hull,
    to_split,
    uniform_cells,
)
from certify.reachability.polytope import Polytope, template_directions
from certify.reachability.result import FacetRecord, ReachResult
from certify.reachability.step import (
    built_and_solved,
    facet_record,
    facet_tasks,
    one_step,
    unrolled_step,
)
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["FacetRecord", "Greedy", "Polytope", "ReachResult", "Uniform", "controller_lines",
           "propagate", "reach", "saturated", "template_directions"]

log = logging.getLogger(__name__)


def _solver(solver: str) -> str:
    """``"auto"`` where the engine does not know it yet means Clarabel."""
    import inspect

    from certify.sos.solve import solve_program

    default = inspect.signature(solve_program).parameters["solver"].default
    return "clarabel" if solver == "auto" and default != "auto" else solver


@dataclass
class _Cell:
    """One cell's reach: everything a worker needs (picklable)."""

    index: int
    net: nn.Module
    plant: Any
    init: SemialgebraicSet
    steps: int
    directions: np.ndarray
    options: dict[str, Any]


@dataclass
class _CellOut:
    bounds: np.ndarray          # (steps, m): the cell's facet bounds, steps 1 …
    timings: list[float]
    records: list[FacetRecord]


def _box_polytope(s: SemialgebraicSet, states: tuple[str, ...]) -> Polytope:
    n = len(states)
    b = np.array([s.boxes[v][1] for v in states] + [-s.boxes[v][0] for v in states])
    return Polytope(np.vstack([np.eye(n), -np.eye(n)]), b, states)


def _run_cell(cell: _Cell, executor: Any = "serial", progress: bool = False) -> _CellOut:
    """The step-by-step reach of one cell (facet programs on ``executor``)."""
    from tqdm.auto import tqdm

    o = cell.options
    states = tuple(cell.plant.states)
    init = cell.init
    polytopes = [_box_polytope(init, states)]
    is_box = not (init.equalities or init.inequalities)
    records: list[FacetRecord] = []
    timings: list[float] = []
    m = len(cell.directions)
    for t in tqdm(range(1, cell.steps + 1), desc="reach steps", disable=not progress):
        t0 = time.perf_counter()
        s = one_step(cell.net, cell.plant, polytopes[-1], None if (t > 1 or is_box) else init,
                     o["sparse"], o["cuts"])
        args = (cell.directions, o["degree"], o["multiplier_degrees"], o["solver"])
        tasks = facet_tasks(t, s, *args, terms=o["terms"])
        if 2 <= t <= o["unroll"]:
            u = unrolled_step(cell.net, cell.plant, polytopes, init, t, o["sparse"], o["cuts"])
            tasks += facet_tasks(t, u, *args, unrolled=True, terms=o["terms"])
        programs, sols = built_and_solved(tasks, executor, o["solver"])
        step = [facet_record(*x) for x in zip(tasks, programs, sols, strict=True)]
        for r in step:
            r.cell = cell.index
        records += step
        polytopes.append(Polytope(cell.directions, _combine(step, m), states))
        timings.append(time.perf_counter() - t0)
        log.info("cell %d, step %d: %d facets, %d without a validated bound, %.2f s",
                 cell.index, t, len(step), sum(not r.validated for r in step), timings[-1])
    return _CellOut(np.stack([p.b for p in polytopes[1:]]), timings, records)


def _reach_cell(cell: _Cell) -> _CellOut:
    """A worker's job: one cell, its facet programs in the worker's process."""
    return _run_cell(cell)


def _combine(records: list[FacetRecord], m: int) -> np.ndarray:
    """Per direction, the least of its bounds (one-step and, if any, unrolled)."""
    b = np.full(m, math.inf)
    for k, r in enumerate(records):
        b[k % m] = min(b[k % m], r.bound)
    return b


def _cell_set(init: SemialgebraicSet, box: Box, states: tuple[str, ...]) -> SemialgebraicSet:
    """The initial set restricted to the cell ``box``."""
    return SemialgebraicSet(init.variables, init.equalities, init.inequalities,
                            {**init.boxes, **dict(zip(states, box, strict=True))},
                            equality_labels=init.equality_labels,
                            inequality_labels=init.inequality_labels)


def reach(model: nn.Module, plant: Any, initial_set: SemialgebraicSet | Any, steps: int,
          template: str | int | Any = "box", degree: int = 2, sparse: bool = True,
          executor: Any = None, solver: str = "auto", unroll: int = 0, cuts: bool = True,
          multiplier_degrees: dict[str, int] | None = None, terms: str = "auto",
          partition: int | Uniform | Greedy | None = None,
          progress: bool = True) -> ReachResult:
    """Over-approximate the reachable sets ``X_1 … X_steps`` of ``z⁺ = F(z, sat(model(z)))``
    from ``initial_set`` (a :class:`SemialgebraicSet` over the plant's states or a box of
    ``(lo, hi)`` pairs / a mapping state → ``(lo, hi)``) by template polytopes whose facets
    are validated SOS bounds (see the module docstring).

    ``template``: ``"box"``, ``k`` directions (2 states) or an array of directions; the axis
    directions are always included. ``degree``: the Psatz degree (raised to the degree the
    objective needs). Rtanh's exact cubic equality enters from degree 4; below that (with
    ``cuts``) it is left out and its neuron is bounded by the lines and local sector of
    :func:`certify.bounds.neuron_cuts.rtanh_cuts`. ``sparse``: correlative sparsity
    (``add_nonneg(..., cliques="auto")``: one Gram block per clique of the network's
    layered variable graph); ``False`` for the dense program. ``terms``: term sparsity of
    the SOS part (``add_nonneg(..., terms=...)``); ``"auto"`` is ``"sparse"`` from degree
    4 on and ``"full"`` below. ``partition``: ``None`` (one cell), an integer ``k``
    (``kⁿ`` equal cells), :class:`Uniform` or :class:`Greedy` (simulation-guided
    bisection up to a cell budget); each cell's sets are computed on their own and every
    step's set is their template hull. ``executor``: where independent work runs. Without a
    partition the facet programs of a step: ``None`` (a local process pool when there is more
    than one core and spawning is safe), ``"serial"``, ``"process"``, a number of processes, or
    any executor with ``.map`` (a ``concurrent.futures`` executor, a Dask ``Client``). With a
    partition the cells, by :class:`certify.loops.executor.Cells` (``None``: ``"auto"``, a
    process pool where spawning is safe, else this process); the result does not depend on it. A
    plain script without ``if __name__ == "__main__":`` works with the defaults
    (:func:`certify.sos.parallel.spawn_refusal`). ``unroll``:
    steps ``2 … unroll`` are also bounded by the exact multi-step unrolling from the
    initial set (of each cell), and the tighter bound of each facet is kept (recorded as
    ``FacetRecord.unrolled``). ``cuts``: add the controller's CROWN lines
    (:func:`controller_lines`) to the Psatz set as valid inequalities, so that every facet
    is at least as tight as the Reach-LP bound up to the certificate's back-off, and every
    Rtanh neuron's lines and local sector (:mod:`certify.bounds.neuron_cuts`). A facet
    whose certificate does not validate uses the better of the interval and Reach-LP
    bounds. ``multiplier_degrees`` (as :meth:`SOSProgram.add_nonneg` takes it; default
    :func:`certify.reachability.step.lean_multipliers`: constant multipliers for the boxes
    and inequalities and affine ones for the equalities, which changes nothing at degree 2
    and makes a degree-4 facet program of the paper's pendulum cost a second instead of
    two minutes, docs/reach.md, "Degree 4").

    Raises :class:`PlantError` (continuous-time plant), :class:`DimensionError` (initial set
    of the wrong dimension), :class:`EmptySetError` (an unbounded initial set),
    :class:`InvalidParameterError` (a bad ``partition``, ``terms`` or ``executor``).
    """
    t_start = time.perf_counter()
    check_plant(plant)
    states = tuple(plant.states)
    init = as_initial_set(initial_set, states)
    if int(steps) < 1:
        raise ValueError(f"steps must be ≥ 1, got {steps!r}")
    if terms not in ("auto", "full", "sparse"):
        raise InvalidParameterError(f"terms must be 'auto', 'full' or 'sparse', got {terms!r}")
    part = as_partition(partition)
    options = {"template": template, "degree": degree, "sparse": sparse, "terms": terms,
               "solver": _solver(solver), "unroll": int(unroll), "cuts": cuts,
               "multiplier_degrees": multiplier_degrees}
    directions = template_directions(len(states), template)
    net = saturated(model, plant)
    job = _Cell(0, net, plant, init, int(steps), directions, options)
    if part is None:
        if not (executor is None or executor == "serial" or _wraps(executor)
                or hasattr(executor, "map") or hasattr(executor, "submit")):
            raise InvalidParameterError(
                f"executor must be None, 'serial', 'process', a number of processes or have "
                f".map/.submit (a concurrent.futures executor, a Dask Client), got {executor!r}")
        with Cells(executor) if _wraps(executor) else nullcontext(executor) as ex:
            out = _run_cell(job, ex, progress)
        cells: list[Box] = []
        bounds, timings, records = out.bounds, out.timings, out.records
    else:
        cells, outs, ran_on = _partitioned(job, part, executor, progress)
        bounds = hull([o.bounds for o in outs])
        timings = [float(sum(o.timings[t] for o in outs)) for t in range(int(steps))]
        records = [r for o in outs for r in o.records]
        options["partition"] = part
        options["executor"] = ran_on
    polytopes = [_box_polytope(init, states)] + [Polytope(directions, b, states)
                                                 for b in bounds]
    return ReachResult(polytopes, timings, records, plant, model, init, "sos", options,
                       cells=cells, wall=time.perf_counter() - t_start)


def _wraps(executor: Any) -> bool:
    """Executors :func:`certify.sos.solve_many` does not take itself."""
    return executor == "process" or (isinstance(executor, int) and not isinstance(
        executor, bool)) or type(executor).__name__ == "Client"


def _cell_executor(executor: Any) -> Any:
    return "auto" if executor is None else executor


def _partitioned(job: _Cell, part: Uniform | Greedy, executor: Any,
                 progress: bool) -> tuple[list[Box], list[_CellOut], str]:
    """The cells of ``part`` and their reach, in cell order (greedy: refined by
    :func:`certify.reachability.partition.to_split` until the budget), and what ran them."""
    from tqdm.auto import tqdm

    states = tuple(job.plant.states)
    box0 = tuple(job.init.boxes[v] for v in states)
    cells = uniform_cells(box0, part.k if isinstance(part, Uniform) else part.start)
    budget = len(cells) if isinstance(part, Uniform) else max(part.cells, len(cells))
    scale = [hi - lo for lo, hi in box0]

    def jobs(boxes: list[Box], first: int) -> list[_Cell]:
        return [_Cell(first + i, job.net, job.plant, _cell_set(job.init, b, states), job.steps,
                      job.directions, job.options) for i, b in enumerate(boxes)]

    bar = tqdm(total=budget, desc="reach cells", disable=not progress)
    with Cells(_cell_executor(executor)) as runner:
        chunk = 4 * max(1, runner.workers)
        outs: list[_CellOut] = []
        for i in range(0, len(cells), chunk):
            outs += runner.map(_reach_cell, jobs(cells[i:i + chunk], i))
            bar.update(min(chunk, len(cells) - i))
        if isinstance(part, Greedy) and len(cells) < budget:
            traj = _sampled(job, part)
        while len(cells) < budget:
            gaps = facet_gaps(hull([o.bounds for o in outs]), job.directions, traj)
            split = to_split(gaps, [o.bounds for o in outs],
                             min(part.per_round, budget - len(cells)))
            if not split:
                break
            halves = [h for k in split for h in bisect(cells[k], scale)]
            log.info("greedy partition: %d cells, largest gap %.3g; bisecting cells %s",
                     len(cells), float(np.nanmax(gaps)), split)
            fresh = runner.map(_reach_cell, jobs(halves, len(cells)))
            keep = [k for k in range(len(cells)) if k not in split]
            cells = [cells[k] for k in keep] + halves
            outs = [outs[k] for k in keep] + fresh
            bar.update(len(split))
        ran_on = runner.kind
    bar.close()
    for i, o in enumerate(outs):  # renumber the cells' records in the final order
        for r in o.records:
            r.cell = i
    return cells, outs, ran_on


def _sampled(job: _Cell, part: Greedy) -> np.ndarray:
    """True states of steps 1 … of ``part.samples`` trajectories from the initial set."""
    import torch

    z0 = sample_initial(job.init, tuple(job.plant.states), part.samples, part.seed)
    out = job.plant.simulate(job.net, torch.from_numpy(z0), job.steps)
    traj = out.detach().cpu().numpy() if hasattr(out, "detach") else np.asarray(out)
    return np.asarray(traj, dtype=np.float64)[:, 1:]


def propagate(model: nn.Module, plant: Any, initial_set: SemialgebraicSet | Any, steps: int,
              method: str = "linear") -> ReachResult:
    """Box-by-box closed-loop propagation, for comparison with :func:`reach`: each step
    bounds every ``z⁺_i`` over the previous box with the controller replaced by CROWN-style
    lines (``method="linear"``, the method of Reach-LP: ``F`` affine in ``z, u, aux`` keeps
    the lines' dependence on ``z``) or by its interval box (``"interval"``). Sound, in
    float64 with outward widening."""
    if method not in ("linear", "interval"):
        raise ValueError(f"method must be 'linear' or 'interval', got {method!r}")
    check_plant(plant)
    states = tuple(plant.states)
    init = as_initial_set(initial_set, states)
    net = saturated(model, plant)
    n = len(states)
    A0 = np.vstack([np.eye(n), -np.eye(n)])
    polytopes = [Polytope(A0, np.array([init.boxes[v][1] for v in states] +
                                       [-init.boxes[v][0] for v in states]), states)]
    timings = []
    for _ in range(int(steps)):
        t0 = time.perf_counter()
        box = polytopes[-1].box()
        pm = polynomial_model_on(plant, box)
        u_box = interval_bounds(net, box)[-1].post if method == "interval" else \
            linear_bounds(net, box)[-1].post
        F, slopes, cons = pinned(pm, {})
        boxes = {**cons.boxes, **box,
                 **{u: (float(u_box[0][k]), float(u_box[1][k]))
                    for k, u in enumerate(plant.inputs)}}
        lines = controller_lines(net, box) if method == "linear" else None
        lo, hi = np.empty(n), np.empty(n)
        for i, f in enumerate(F):
            lo[i], hi[i] = bound_component(f, states, plant.inputs, boxes, lines)
            if slopes:
                e = np.eye(n)[i]
                r = rounding_bound(Polynomial.from_terms(f.vars, f.exponents, np.abs(f.coeffs)), 1,
                              boxes)
                hi[i] = np.nextafter(hi[i] + r + slope_margin(slopes, e, boxes), math.inf)
                lo[i] = np.nextafter(lo[i] - r - slope_margin(slopes, -e, boxes), -math.inf)
        polytopes.append(Polytope(A0, np.concatenate([hi, -lo]), states))
        timings.append(time.perf_counter() - t0)
    return ReachResult(polytopes, timings, [], plant, model, init, method)
