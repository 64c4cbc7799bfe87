"""Reachable sets of neural feedback loops: ``certify.reach`` (validated SOS support
functions, the paper's "ReachSparsePsatz") against closed-loop propagation with CROWN-style
linear bounds (the method of Reach-LP) and with interval bounds.

    .venv/bin/python bench/reach.py double-integrator [--unroll 5]
    .venv/bin/python bench/reach.py pendulum [--steps 6] [--template 8] [--unroll 0]
                                             [--only rtanh] [--rtanh-degree 2] [--figures DIR]
    .venv/bin/python bench/reach.py depth [--min-depth 1] [--max-depth 8] [--degree 2]
                                          [--limit 120]

Per step, the area of each method's set divided by the area of the bounding box of 10⁵
sampled true states (1 is the limit for a box; a polytope with more facets can go below
it), and the cumulative runtime. ``depth``: one step of ``reach`` (all four box
facets) for seeded networks of 1 … 8 hidden layers of 5 Rtanh neurons on the double
integrator, sparse (correlative sparsity, ``cliques="auto"``) against dense, each run in a
child process stopped after ``--limit`` seconds (reported as "> limit"). Orientation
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
from certify.loops.reach import ReachResult, propagate, reach  # noqa: E402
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


PENDULUM_CONTROLLERS = ("tanh", "rtanh", "rtanh-swap")


def bench_pendulum(args) -> None:
    plant = certify.loops.plants.pendulum()
    ratio = {}
    for act in args.only or PENDULUM_CONTROLLERS:
        net = load_controller(f"paper-pendulum-{act}")
        degree = args.degree if act == "tanh" else args.rtanh_degree
        c0 = time.process_time()
        runs = {f"SOS {act} (degree {degree})": reach(net, plant, X0_PENDULUM, args.steps,
                                                      template=args.template, degree=degree,
                                                      unroll=args.unroll,
                                                      executor=args.executor),
                f"Reach-LP {act}": propagate(net, plant, X0_PENDULUM, args.steps)}
        print(f"## pendulum, {act} controller, {args.steps} steps, template {args.template}, "
              f"unroll {args.unroll} "
              f"(CPU {time.process_time() - c0:.1f} s in this process)\n")
        print(table(runs))
        print()
        sos = next(iter(runs.values()))
        ratio[act] = ratios(sos, sos.sampled_boxes(100_000))[1:]
        if args.figures:
            from matplotlib.figure import Figure

            fig = Figure(figsize=(5, 4))
            sos.plot(ax=fig.subplots())
            fig.axes[0].set_title(f"Reachable sets, {act} controller ({args.steps} steps)")
            Path(args.figures).mkdir(parents=True, exist_ok=True)
            fig.savefig(Path(args.figures) / f"reach_pendulum_{act}.png", dpi=120,
                        bbox_inches="tight")
    for other in ("rtanh", "rtanh-swap"):
        if "tanh" in ratio and other in ratio:
            q = [b / a for a, b in zip(ratio["tanh"], ratio[other], strict=True)]
            verdict = "PASS" if all(x <= 1 + 1e-9 for x in q) else "MISS"
            print(f"{verdict}: {other} sets at least as tight as tanh sets (ratio to the "
                  f"sampled box, per step, {other} / tanh: "
                  + ", ".join(f"{x:.3f}" for x in q) + ")")


def rtanh_net(depth: int, seed: int = 0) -> nn.Sequential:
    """``depth`` hidden layers of 5 Rtanh neurons, seeded default initialisation."""
    torch.manual_seed(seed)
    layers, width = [], 2
    for _ in range(depth):
        layers += [nn.Linear(width, 5, dtype=torch.float64), Rtanh()]
        width = 5
    layers.append(nn.Linear(width, 1, dtype=torch.float64))
    return nn.Sequential(*layers)


def _one_step(depth: int, sparse: bool, degree: int, queue) -> None:
    """Child process: one step of ``reach`` (all four box facets) on the double integrator
    with :func:`rtanh_net`; puts (wall s, CPU s, validated, largest block, escaped)."""
    t0, c0 = time.perf_counter(), time.process_time()
    r = reach(rtanh_net(depth), double_integrator(), X0_DI, 1, degree=degree, sparse=sparse,
              executor="serial", progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    queue.put((wall, cpu, r.validated, max(x.max_block for x in r.records),
               len(r.check(10_000))))


def timed_step(depth: int, sparse: bool, degree: int, limit: float) -> tuple | None:
    """:func:`_one_step` in a child process stopped after ``limit`` s (``None`` then)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_one_step, args=(depth, sparse, degree, queue))
    proc.start()
    try:
        return queue.get(timeout=limit)
    except Exception:  # queue.Empty: over the limit
        return None
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join()


def bench_depth(args) -> None:
    limit = args.limit
    print(f"## one step, all 4 box facets, vs depth (hidden layers of 5 Rtanh neurons), "
          f"degree {args.degree}, double integrator, time limit {limit:.0f} s per run\n")
    print("| hidden layers | sparse wall s | sparse CPU s | sparse largest block | "
          "dense wall s | dense CPU s | dense largest block |")
    print("|---|---|---|---|---|---|---|")
    depths, sparse_s, sparse_cpu, dense = [], [], [], []
    dense_over = False
    for depth in range(args.min_depth, args.max_depth + 1):
        row = [str(depth)]
        for sparse in (True, False):
            if not sparse and dense_over:
                row += [f"> {limit:.0f} (not run: a shallower one was over)", "—", "—"]
                continue
            res = timed_step(depth, sparse, args.degree, limit)
            if res is None:
                row += [f"> {limit:.0f}", "—", "—"]
                dense_over = dense_over or not sparse
                continue
            wall, cpu, ok, block, bad = res
            note = "" if ok and bad == 0 else f" (validated={ok}, {bad} escaped)"
            row += [f"{wall:.2f}{note}", f"{cpu:.2f}", str(block)]
            if sparse:
                depths.append(depth)
                sparse_s.append(wall)
                sparse_cpu.append(cpu)
            else:
                dense.append((depth, cpu))
        print("| " + " | ".join(row) + " |", flush=True)
    if len(depths) >= 2:
        L = np.array(depths, float)
        for what, t in (("wall", np.array(sparse_s)), ("CPU", np.array(sparse_cpu))):
            slope, icpt = np.polyfit(L, t, 1)
            expo = np.polyfit(np.log(L), np.log(t), 1)[0]
            print(f"\nsparse {what} s: least-squares line t ≈ {slope:.2f}·L + {icpt:.2f}; "
                  f"log-log exponent {expo:.2f} (1 = linear); t(L)·L₀/(L·t(L₀)): "
                  + ", ".join(f"{x * L[0] / (d * t[0]):.2f}" for d, x in zip(depths, t,
                                                                      strict=True)))
        if len(dense) >= 2:
            d = np.array(dense, float)
            print(f"\ndense CPU s: log-log exponent "
                  f"{np.polyfit(np.log(d[:, 0]), np.log(d[:, 1]), 1)[0]:.2f} over L = "
                  f"{int(d[0, 0])} … {int(d[-1, 0])} (the runs within the limit)")
        print(("PASS" if expo <= 1.1 else "MISS") + ": sparse CPU time grows at most linearly "
              f"in the number of layers (log-log exponent {expo:.2f} ≤ 1.1; CPU time, as the "
              "machine may be shared)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=("double-integrator", "pendulum", "depth"))
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--unroll", type=int, default=0)
    p.add_argument("--min-depth", type=int, default=1)
    p.add_argument("--max-depth", type=int, default=8)
    p.add_argument("--degree", type=int, default=2, help="Psatz degree (depth; pendulum tanh)")
    p.add_argument("--limit", type=float, default=120.0, help="depth: seconds per run")
    p.add_argument("--figures", default=None)
    p.add_argument("--only", nargs="*", choices=PENDULUM_CONTROLLERS,
                   help="pendulum controllers")
    p.add_argument("--template", type=lambda t: int(t) if t.isdigit() else t, default=8,
                   help="pendulum: 'box' or k directions")
    p.add_argument("--rtanh-degree", type=int, default=2, help="pendulum: Rtanh's Psatz degree")
    p.add_argument("--serial", action="store_true", help="no process pool")
    args = p.parse_args()
    args.executor = "serial" if args.serial else None
    print(f"machine: {machine()}\n")
    {"double-integrator": bench_double_integrator, "pendulum": bench_pendulum,
     "depth": bench_depth}[args.part](args)


if __name__ == "__main__":
    main()
