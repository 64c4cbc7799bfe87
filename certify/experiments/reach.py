"""Reachable sets of the paper's discretised pendulum with the 5×5 tanh controller, its
Rtanh twin and the tanh weights with Rtanh (figures ReachTanhAF, ReachRationalAF), and of
nfl_veripy's double integrator against closed-loop propagation with CROWN-style linear
bounds (Reach-LP).

Every set is a template polytope whose facets are validated SOS bounds
(:func:`certify.reach`); each row also reports how many of 10⁴ sampled trajectories leave a
set (0 for a sound set) and the area of the last set over the area of the sampled states'
bounding box.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from matplotlib.figure import Figure

import certify
from certify.benchmarks import load_controller
from certify.experiments.report import Row
from certify.loops.reach import ReachResult, propagate

X0_PENDULUM = [(0.4, 0.5), (0.4, 0.5)]
X0_DI = [(2.5, 3.0), (-0.25, 0.25)]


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


def run(out: Path, quick: bool = False) -> list[Row]:
    """Rows: the pendulum's reachable sets with the tanh controller, its Rtanh twin and the
    tanh weights with Rtanh (six steps, Psatz degree 2, 8 template directions; quick: two
    steps, box template, the swap left out), whether the Rtanh sets are at least as tight
    (area over the sampled box, per step), and the double integrator against Reach-LP (five
    steps; quick: two); figures ``reach_pendulum_{tanh,rtanh}.png``,
    ``reach_double_integrator.png`` and ``reach.json``."""
    out = Path(out)
    rows, record, ratio = [], {}, {}
    pendulum = certify.loops.plants.pendulum()
    steps, template = (2, "box") if quick else (6, 8)
    paper = {"tanh": "Fig. ReachTanhAF", "rtanh": "Fig. ReachRationalAF",
             "rtanh-swap": "Fig. ReachRationalAF"}
    for act in ("tanh", "rtanh") if quick else ("tanh", "rtanh", "rtanh-swap"):
        t0 = time.perf_counter()
        net = load_controller(f"paper-pendulum-{act}")
        r = certify.reach(net, pendulum, X0_PENDULUM, steps, template=template, degree=2,
                          executor="serial", progress=False)
        lin = propagate(net, pendulum, X0_PENDULUM, steps)
        s = _summary(r)
        s["reach_lp_areas"] = lin.areas()
        s["ratios"] = ratio[act] = _ratios(r)
        record[f"pendulum_{act}"] = s
        fig = f"reach_pendulum_{act}.png" if act != "rtanh-swap" else None
        if fig:
            _figure(out / fig, r, f"Pendulum, {act} controller: {steps} steps")
        rows.append(Row(
            "reach", f"reachable sets, pendulum, {act} controller ({steps} steps)", paper[act],
            "area / sampled box per step: " + ", ".join(f"{x:.3g}" for x in ratio[act])
            + f"; last area {s['areas'][-1]:.4g} (Reach-LP {lin.areas()[-1]:.4g})",
            _status(s), time.perf_counter() - t0, fig,
            f"{s['escaped']} of 10⁴ sampled trajectories leave a set; Psatz degree 2, "
            f"template {template}"
            + (" with the Rtanh lines and sectors (certify.bounds.neuron_cuts)" if act != "tanh"
               else "")))
    for other in ("rtanh", "rtanh-swap"):
        if other not in ratio:
            continue
        q = [b / a for a, b in zip(ratio["tanh"], ratio[other], strict=True)]
        tight = all(x <= 1 + 1e-9 for x in q)
        rows.append(Row(
            "reach", f"{other} sets at least as tight as tanh sets (area / sampled box, "
            f"{other} over tanh, per step)", "Rtanh tighter (Figs. ReachTanhAF, "
            "ReachRationalAF)", ", ".join(f"{x:.3f}" for x in q), "no certificate", 0.0,
            None, f"{'holds' if tight else 'does not hold'} at every step",
            match="same claim" if tight else "does not match",
            match_reason="ours is at least as tight at every step" if tight else
            "ours is looser than the tanh sets at some step"))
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
    rows.append(Row(
        "reach", "double integrator (nfl_veripy), area ours / Reach-LP per step",
        "Reach-SDP 42.6 s, Reach-LP 0.017 s (nfl_veripy docs)",
        ", ".join(f"{x:.3f}" for x in ratios) + f" ({s['seconds']:.1f} s vs "
        f"{s['reach_lp_seconds']:.2f} s)", _status(s), time.perf_counter() - t0,
        "reach_double_integrator.png",
        f"{s['escaped']} of 10⁴ sampled trajectories leave a set; tighter at every step: "
        f"{all(x < 1 for x in ratios)}"))
    (out / "reach.json").write_text(json.dumps(record, indent=1, default=float))
    return rows
