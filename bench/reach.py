"""Reachable sets of neural feedback loops: ``certify.reach`` (validated SOS support
functions, the paper's "ReachSparsePsatz") against closed-loop propagation with CROWN-style
linear bounds (the method of Reach-LP) and with interval bounds.

    .venv/bin/python bench/reach.py double-integrator [--unroll 5]
    .venv/bin/python bench/reach.py pendulum [--steps 6] [--only rtanh] [--figures DIR]
    .venv/bin/python bench/reach.py depth [--max-depth 8] [--dense-max 3]

Per step, the area of each method's set divided by the area of the bounding box of 10⁵
sampled true states (1 is the limit for a box; a polytope with more facets can go below
it), and the cumulative runtime. ``depth``: one facet program of the first step for
networks of 1 … 8 hidden layers of 5 Rtanh neurons on the double integrator, sparse
(correlative sparsity, ``cliques="auto"``) against dense, at Psatz degree 4. Orientation
from nfl_veripy's documentation (double integrator, five steps): Reach-SDP 42.6 s (error
207), Reach-LP 0.017 s (error 1590).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

import certify  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402
from certify.reach import (  # noqa: E402
    Polytope,
    ReachResult,
    _program,
    _record,
    _step,
    _tasks,
    propagate,
    reach,
    saturated,
)
from torch_ratnn import Rtanh  # noqa: E402

X0_DI = [(2.5, 3.0), (-0.25, 0.25)]
X0_PENDULUM = [(0.4, 0.5), (0.4, 0.5)]


def double_integrator() -> certify.Plant:
    """nfl_veripy's double integrator: x⁺ = [[1, 1], [0, 1]] x + [[0.5], [1]] clip(u, −1, 1)."""
    return certify.Plant(("x0", "x1"), ("u",), ["x0 + x1 + u/2", "x1 + u"], time="discrete",
                         input_saturation=(-1.0, 1.0), name="double integrator")


def machine() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"load {load:.1f}, torch {torch.__version__}, {torch.get_num_threads()} threads")


def ratios(result: ReachResult, boxes: list) -> list[float]:
    return [p.area() / float(np.prod(hi - lo)) for p, (lo, hi) in
            zip(result.polytopes, boxes, strict=True)]


def table(results: dict[str, ReachResult], samples: int = 100_000) -> str:
    """Markdown: per step, area / sampled box and cumulative seconds of every method."""
    first = next(iter(results.values()))
    boxes = first.sampled_boxes(samples)
    heads = " | ".join(f"{k} ratio | {k} s" for k in results)
    lines = [f"| step | {heads} |", "|---" * (1 + 2 * len(results)) + "|"]
    r = {k: ratios(v, boxes) for k, v in results.items()}
    for t in range(1, first.steps + 1):
        cells = " | ".join(f"{r[k][t]:.3g} | {sum(v.timings[:t]):.2f}"
                           for k, v in results.items())
        lines.append(f"| {t} | {cells} |")
    for k, v in results.items():
        bad = len(v.check(10_000))
        lines.append(f"\n{k}: {bad} of 10⁴ sampled trajectories leave a set"
                     + ("" if v.method != "sos" else
                        f"; validated={v.validated}, fallbacks={len(v.fallbacks)}"))
    return "\n".join(lines)


def bench_double_integrator(args) -> None:
    net = load_controller("nfl-veripy-double-integrator")
    plant = double_integrator()
    runs = {
        "SOS sparse": reach(net, plant, X0_DI, 5, executor=args.executor),
        "SOS dense": reach(net, plant, X0_DI, 5, sparse=False, executor=args.executor),
    }
    if args.unroll:
        runs[f"SOS unroll {args.unroll}"] = reach(net, plant, X0_DI, 5, unroll=args.unroll,
                                                  executor=args.executor)
    runs["Reach-LP (linear)"] = propagate(net, plant, X0_DI, 5, method="linear")
    runs["interval"] = propagate(net, plant, X0_DI, 5, method="interval")
    print("## double integrator (nfl_veripy), five steps\n")
    print(table(runs))
    sos, lin = runs["SOS sparse"].areas(), runs["Reach-LP (linear)"].areas()
    pairs = list(zip(sos[1:], lin[1:], strict=True))
    shown = ", ".join(f"{a / b:.3f}" for a, b in pairs)
    verdict = "PASS" if all(a < b for a, b in pairs) else "MISS"
    print(f"\n{verdict}: SOS tighter than Reach-LP at every step (area SOS/Reach-LP: {shown})")


def bench_pendulum(args) -> None:
    plant = certify.plants.pendulum()
    runs = {}
    for act in args.only or ("tanh", "rtanh"):
        net = load_controller(f"paper-pendulum-{act}")
        runs[f"SOS {act}"] = reach(net, plant, X0_PENDULUM, args.steps,
                                   degree=2 if act == "tanh" else 4, executor=args.executor)
        runs[f"Reach-LP {act}"] = propagate(net, plant, X0_PENDULUM, args.steps)
        print(f"## pendulum, {act} controller, {args.steps} steps\n")
        print(table({k: v for k, v in runs.items() if k.endswith(act)}))
        print()
        if args.figures:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(5, 4))
            runs[f"SOS {act}"].plot(ax=ax)
            ax.set_title(f"Reachable sets, {act} controller ({args.steps} steps)")
            Path(args.figures).mkdir(parents=True, exist_ok=True)
            fig.savefig(Path(args.figures) / f"reach_pendulum_{act}.png", dpi=120,
                        bbox_inches="tight")
            plt.close(fig)
    if "SOS tanh" in runs and "SOS rtanh" in runs:
        a_t, a_r = runs["SOS tanh"].areas(), runs["SOS rtanh"].areas()
        print("areas per step, tanh vs Rtanh:", ", ".join(
            f"{x:.4g}/{y:.4g}" for x, y in zip(a_t[1:], a_r[1:], strict=True)))


def rtanh_net(depth: int, seed: int = 0) -> nn.Sequential:
    torch.manual_seed(seed)
    layers, width = [], 2
    for _ in range(depth):
        layers += [nn.Linear(width, 5, dtype=torch.float64), Rtanh()]
        width = 5
    layers.append(nn.Linear(width, 1, dtype=torch.float64))
    return nn.Sequential(*layers)


def facet_seconds(net: nn.Module, plant: certify.Plant, sparse: bool) -> tuple[float, int, bool]:
    """Build and solve the first step's facet program in the direction (1, 1): seconds,
    largest Gram block, validated."""
    n = len(plant.states)
    box = np.array([hi for _, hi in X0_DI] + [-lo for lo, _ in X0_DI])
    prev = Polytope(np.vstack([np.eye(n), -np.eye(n)]), box, plant.states)
    t0 = time.perf_counter()
    s = _step(saturated(net, plant), plant, prev, None, sparse, True)
    task = _tasks(1, s, np.array([[1.0, 1.0]]), 4, {"boxes": 0, "inequalities": 0},
                  "auto")[0]
    prog = _program(task)
    rec = _record(task, prog, prog.solve(solver="auto"))
    return time.perf_counter() - t0, rec.max_block, rec.validated


def bench_depth(args) -> None:
    plant = double_integrator()
    print("## one facet program vs depth (hidden layers of 5 Rtanh neurons), degree 4\n")
    print("| hidden layers | sparse s | sparse largest block | dense s | dense largest block |")
    print("|---|---|---|---|---|")
    for depth in range(1, args.max_depth + 1):
        net = rtanh_net(depth)
        row = [str(depth)]
        for sparse in (True, False):
            if not sparse and depth > args.dense_max:
                row += ["not run", "—"]
                continue
            secs, block, ok = facet_seconds(net, plant, sparse)
            row += [f"{secs:.2f}" + ("" if ok else " (not validated)"), str(block)]
        print("| " + " | ".join(row) + " |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=("double-integrator", "pendulum", "depth"))
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--unroll", type=int, default=0)
    p.add_argument("--max-depth", type=int, default=8)
    p.add_argument("--dense-max", type=int, default=3)
    p.add_argument("--figures", default=None)
    p.add_argument("--only", nargs="*", choices=("tanh", "rtanh"), help="pendulum controllers")
    p.add_argument("--serial", action="store_true", help="no process pool")
    args = p.parse_args()
    args.executor = "serial" if args.serial else None
    print(f"machine: {machine()}\n")
    {"double-integrator": bench_double_integrator, "pendulum": bench_pendulum,
     "depth": bench_depth}[args.part](args)


if __name__ == "__main__":
    main()
