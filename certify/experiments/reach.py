"""Reachable sets of the paper's discretised pendulum with the 5×5 tanh controller, its
Rtanh twin and the tanh weights with Rtanh (figures ReachTanhAF, ReachRationalAF), with the
initial set partitioned (docs/reach.md, "Partitioned initial sets"), and of nfl_veripy's
double integrator against closed-loop propagation with CROWN-style linear bounds
(Reach-LP), one cell and partitioned.

Every set is a template polytope whose facets are validated SOS bounds
(:func:`certify.reach`); each row also reports how many of 10⁴ sampled trajectories leave a
set (0 for a sound set) and, per step, the area of the set over the area of the sampled
states' bounding box.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from matplotlib.figure import Figure

import certify
from certify.benchmarks import load_controller
from certify.experiments.report import Row
from certify.reachability.reach import Greedy, ReachResult, Uniform, propagate

X0_PENDULUM = [(0.4, 0.5), (0.4, 0.5)]
X0_DI = [(2.5, 3.0), (-0.25, 0.25)]
PENDULUM_PARTITION = Uniform(2)
"""The pendulum's cells (full run): 2×2."""
DI_PARTITION, DI_UNROLL = Greedy(8, start=2), 5
"""The double integrator's cells (full run): greedy from 2×2 to 8 cells, each unrolled."""
RTANH_DEGREE = 4
"""The Rtanh controllers' Psatz degree: their exact equality (v² + 4)φ = 4v is cubic and
enters from degree 4 (with the lean multipliers of
:func:`certify.reachability.step.lean_multipliers`, a step costs seconds); tanh, which has
no exact polynomial encoding, stays at degree 2."""
WHY_RTANH = (
    "Rtanh at degree 4 uses its exact equality (v² + 4)φ = 4v; tanh, which has no exact "
    "polynomial encoding, is bounded by its band and sector at degree 2. Each controller "
    "has its own true reachable set, so the ratios compare how tightly each set is wrapped")


def double_integrator() -> certify.Plant:
    """nfl_veripy's x⁺ = [[1, 1], [0, 1]] x + [[0.5], [1]] clip(u, −1, 1)."""
    return certify.Plant(("x0", "x1"), ("u",), ["x0 + x1 + u/2", "x1 + u"], time="discrete",
                         input_saturation=(-1.0, 1.0), name="double integrator")


def _figure(path: Path, result: ReachResult, title: str) -> None:
    fig = Figure(figsize=(5, 4))
    ax = fig.subplots()
    result.plot(ax=ax)
    ax.set_title(title)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def _summary(result: ReachResult, n: int = 10_000) -> dict:
    bad = len(result.check(n))
    lo, hi = result.sampled_boxes(n)[-1]
    return {"validated": result.validated, "escaped": bad,
            "last_ratio": result.polytopes[-1].area() / float((hi - lo).prod()),
            "areas": result.areas(), "seconds": sum(result.timings),
            "boxes": [p.box() for p in result.polytopes]}


def _status(s: dict) -> str:
    return "validated" if s["validated"] and s["escaped"] == 0 else "not certified"


def _ratios(result: ReachResult, n: int = 100_000) -> list[float]:
    """Per step ``t ≥ 1``: the set's area over the area of the sampled states' box."""
    boxes = result.sampled_boxes(n)
    return [p.area() / float((hi - lo).prod()) for p, (lo, hi) in
            zip(result.polytopes[1:], boxes[1:], strict=True)]


def _per_step(xs: list[float]) -> str:
    return ", ".join(f"{x:.3g}" for x in xs)


def _pendulum(out: Path, act: str, steps: int, template, degree: int, partition,
              figure: str | None) -> tuple[Row, dict]:
    t0 = time.perf_counter()
    net = load_controller(f"paper-pendulum-{act}")
    pendulum = certify.loops.plants.pendulum()
    r = certify.reach(net, pendulum, X0_PENDULUM, steps, template=template, degree=degree,
                      partition=partition, executor="serial", progress=False)
    lin = propagate(net, pendulum, X0_PENDULUM, steps)
    s = _summary(r)
    s.update(reach_lp_areas=lin.areas(), ratios=_ratios(r), cells=r.cells,
             step_seconds=r.timings, degree=degree)
    if figure:
        _figure(out / figure, r, f"Pendulum, {act} controller: {steps} steps"
                + (f", {len(r.cells)} cells" if r.cells else ""))
    paper = "Fig. ReachTanhAF" if act == "tanh" else "Fig. ReachRationalAF"
    cells = f"{len(r.cells)} cells" if r.cells else "1 cell"
    row = Row(
        "reach", f"reachable sets, pendulum, {act} controller ({steps} steps, degree {degree}, "
        f"{cells})", paper, "area / sampled box per step: " + _per_step(s["ratios"])
        + f"; last area {s['areas'][-1]:.4g} (Reach-LP {lin.areas()[-1]:.4g})", _status(s),
        time.perf_counter() - t0, figure,
        f"{s['escaped']} of 10⁴ sampled trajectories leave a set; template {template}; "
        "seconds per step (summed over the cells): " + _per_step(r.timings)
        + (" ; Rtanh lines and sectors (certify.bounds.neuron_cuts)" if act != "tanh" and
           degree < 4 else "")
        + (" ; exact Rtanh equality, term sparsity, lean multipliers" if degree >= 4 else ""))
    return row, s


def run(out: Path, quick: bool = False) -> list[Row]:
    """Rows: the pendulum's reachable sets with the tanh controller, its Rtanh twin and the
    tanh weights with Rtanh (six steps, Psatz degree 2 for tanh and :data:`RTANH_DEGREE`
    for Rtanh, 8 template directions, the initial
    set in :data:`PENDULUM_PARTITION`; quick: two steps, box template, one cell, the swap
    left out), the per-step ratio Rtanh / tanh beside the paper's claim, and the double
    integrator against Reach-LP (five steps; one cell, and :data:`DI_PARTITION` unrolled;
    quick: two steps, one cell); figures ``reach_pendulum_{tanh,rtanh}.png``,
    ``reach_double_integrator*.png`` and ``reach.json``."""
    out = Path(out)
    rows, record, ratio = [], {}, {}
    steps, template, part = (2, "box", None) if quick else (6, 8, PENDULUM_PARTITION)
    for act in ("tanh", "rtanh") if quick else ("tanh", "rtanh", "rtanh-swap"):
        fig = f"reach_pendulum_{act}.png" if act != "rtanh-swap" else None
        row, s = _pendulum(out, act, steps, template, 2 if act == "tanh" else RTANH_DEGREE,
                           part, fig)
        rows.append(row)
        record[f"pendulum_{act}"] = s
        ratio[act] = s["ratios"]
    for other in ("rtanh", "rtanh-swap"):
        if other not in ratio:
            continue
        q = [b / a for a, b in zip(ratio["tanh"], ratio[other], strict=True)]
        tight = all(x <= 1 + 1e-9 for x in q)
        rows.append(Row(
            "reach", f"{other} sets at least as tight as tanh sets (area / sampled box, "
            f"{other} over tanh, per step, degree {RTANH_DEGREE} against 2)",
            "Rtanh tighter (Figs. ReachTanhAF, "
            "ReachRationalAF)", ", ".join(f"{x:.3f}" for x in q), "no certificate", 0.0,
            None, f"{'holds' if tight else 'does not hold'} at every step; {WHY_RTANH}",
            match="same claim" if tight else "does not match",
            match_reason="ours is at least as tight at every step" if tight else
            "ours is looser than the tanh sets at some step"))
    rows += _double_integrator(out, quick, record)
    (out / "reach.json").write_text(json.dumps(record, indent=1, default=float))
    return rows


def _double_integrator(out: Path, quick: bool, record: dict) -> list[Row]:
    t0 = time.perf_counter()
    net = load_controller("nfl-veripy-double-integrator")
    plant = double_integrator()
    di_steps = 2 if quick else 5
    r = certify.reach(net, plant, X0_DI, di_steps, executor="serial", progress=False)
    lin = propagate(net, plant, X0_DI, di_steps)
    s = _summary(r)
    s["reach_lp_areas"] = lin.areas()
    s["reach_lp_seconds"] = sum(lin.timings)
    record["double_integrator"] = s
    ratios = [a / b for a, b in zip(s["areas"][1:], lin.areas()[1:], strict=True)]
    _figure(out / "reach_double_integrator.png", r, f"Double integrator: {di_steps} steps")
    rows = [Row(
        "reach", "double integrator (nfl_veripy), area ours / Reach-LP per step",
        "Reach-SDP 42.6 s, Reach-LP 0.017 s (nfl_veripy docs)",
        ", ".join(f"{x:.3f}" for x in ratios) + f" ({s['seconds']:.1f} s vs "
        f"{s['reach_lp_seconds']:.2f} s)", _status(s), time.perf_counter() - t0,
        "reach_double_integrator.png",
        f"{s['escaped']} of 10⁴ sampled trajectories leave a set; tighter at every step: "
        f"{all(x < 1 for x in ratios)}")]
    if quick:
        return rows
    t0 = time.perf_counter()
    r = certify.reach(net, plant, X0_DI, di_steps, unroll=DI_UNROLL, partition=DI_PARTITION,
                      executor="process", progress=False)
    s = _summary(r)
    s.update(ratios=_ratios(r), cells=r.cells, wall=r.wall)
    record["double_integrator_partitioned"] = s
    fig = "reach_double_integrator_partition.png"
    _figure(out / fig, r, f"Double integrator: {di_steps} steps, {len(r.cells)} cells")
    rows.append(Row(
        "reach", f"double integrator, {len(r.cells)} greedy cells, unrolled: area / sampled box "
        "per step", "nfl_veripy: partitioning closes most of the gap (Everett et al. 2021)",
        _per_step(s["ratios"]) + f" ({r.wall:.1f} s wall)", _status(s),
        time.perf_counter() - t0, fig,
        f"{s['escaped']} of 10⁴ sampled trajectories leave a set; every step ≤ 1.5: "
        f"{max(s['ratios']) <= 1.5}"))
    return rows
