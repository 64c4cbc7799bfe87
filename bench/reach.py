"""Reachable sets of neural feedback loops: ``certify.reach`` (validated SOS support
functions, the paper's "ReachSparsePsatz") against closed-loop propagation with CROWN-style
linear bounds (the method of Reach-LP) and with interval bounds.

    .venv/bin/python bench/reach.py double-integrator [--unroll 5] [--partition greedy:8]
                                                      [--workers 2] [--figures DIR]
    .venv/bin/python bench/reach.py pendulum [--steps 6] [--template 8] [--unroll 0]
                                             [--partition uniform:2] [--only rtanh]
                                             [--rtanh-degree 2] [--workers 2] [--figures DIR]
    .venv/bin/python bench/reach.py cells [--partition uniform:3] [--steps 2] [--workers 2]
    .venv/bin/python bench/reach.py depth [--min-depth 1] [--max-depth 8] [--degree 2]
                                          [--limit 120]

Per step, the area of each method's set divided by the area of the bounding box of 10⁵
sampled true states (1 is the limit for a box; a polytope with more facets can go below
it), and the cumulative runtime (with a partition: the cells' seconds summed), then each
method's wall and CPU seconds (this process and its workers). ``--partition``:
``none``, ``uniform:K`` (K×K cells) or ``greedy:N[:K]`` (greedy simulation-guided
bisection from K×K up to N cells, :class:`certify.reachability.reach.Greedy`); the cells run on a
process pool of ``--workers``. ``cells``: cells per second of one partitioned reach,
serial against a ``--workers``-worker Dask ``LocalCluster``, and whether the sets are the
same. ``depth``: one step of ``reach`` (all four box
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
import resource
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
from certify.reachability.reach import Greedy, ReachResult, Uniform, propagate, reach  # noqa: E402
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


def partition(spec: str) -> Uniform | Greedy | None:
    """``none``, ``uniform:K`` or ``greedy:N[:K]``."""
    kind, *num = spec.split(":")
    if kind == "none":
        return None
    if kind == "uniform":
        return Uniform(int(num[0]))
    return Greedy(int(num[0]), start=int(num[1]) if len(num) > 1 else 1)


def cpu() -> float:
    """CPU seconds of this process and of its finished child processes."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def timed(runs: dict, name: str, fn, *args, **kwargs) -> None:
    """``runs[name] = fn(*args, **kwargs)`` with its wall and CPU seconds."""
    t0, c0 = time.perf_counter(), cpu()
    runs[name] = fn(*args, **kwargs)
    runs[name].options["bench"] = (time.perf_counter() - t0, cpu() - c0)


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
    lines.append("")
    for k, v in results.items():
        bad = len(v.check(samples))
        wall, secs = v.options.get("bench", (float("nan"), float("nan")))
        cells = f", {len(v.cells)} cells" if v.cells else ""
        lines.append(f"{k}: {bad} of {samples:.0e} sampled trajectories leave a set"
                     + ("" if v.method != "sos" else
                        f"; validated={v.validated}, fallbacks={len(v.fallbacks)}")
                     + f"; {wall:.1f} s wall, {secs:.1f} s CPU{cells}")
    return "\n".join(lines)


def figure(result: ReachResult, title: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 4))
    result.plot(ax=fig.subplots())
    fig.axes[0].set_title(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def bench_double_integrator(args) -> None:
    net = load_controller("nfl-veripy-double-integrator")
    plant = double_integrator()
    part = partition(args.partition)
    runs: dict[str, ReachResult] = {}
    timed(runs, "SOS, 1 cell", reach, net, plant, X0_DI, 5, executor="serial",
          progress=False)
    name = f"SOS, {args.partition}, unroll {args.unroll}"
    timed(runs, name, reach, net, plant, X0_DI, 5, unroll=args.unroll, partition=part,
          executor=args.cells if part else "serial", progress=False)
    timed(runs, "Reach-LP (linear)", propagate, net, plant, X0_DI, 5, method="linear")
    timed(runs, "interval", propagate, net, plant, X0_DI, 5, method="interval")
    print(f"## double integrator (nfl_veripy), five steps, box template, {args.workers} "
          "workers\n")
    print(table(runs))
    r = ratios(runs[name], runs[name].sampled_boxes(100_000))[1:]
    print(("\nPASS" if max(r) <= 1.5 else "\nMISS") + f": {name}: every step's ratio ≤ 1.5 "
          f"(largest {max(r):.3f}); {runs[name].options['bench'][0]:.1f} s wall "
          f"({'<' if runs[name].options['bench'][0] < 120 else '≥'} 120 s)")
    if args.figures:
        figure(runs[name], f"Double integrator, {len(runs[name].cells)} cells, 5 steps",
               Path(args.figures) / "reach_double_integrator_partition.png")


def bench_cells(args) -> None:
    """Cells per second, serial against a Dask LocalCluster of ``--workers`` workers."""
    from distributed import Client, LocalCluster

    net = load_controller("nfl-veripy-double-integrator")
    plant = double_integrator()
    part = partition(args.partition)
    out = {}
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.run(lambda: None)  # the workers are up before the clock starts
        for label, ex in (("serial", "serial"), (f"Dask, {args.workers} workers", client)):
            t0 = time.perf_counter()
            r = reach(net, plant, X0_DI, args.steps, partition=part, executor=ex,
                      progress=False)
            wall = time.perf_counter() - t0
            out[label] = r
            print(f"{label}: {len(r.cells)} cells in {wall:.1f} s wall: "
                  f"{len(r.cells) / wall:.3f} cells/s")
    a, b = out.values()
    same = all(np.array_equal(p.b, q.b) for p, q in zip(a.polytopes, b.polytopes, strict=True))
    print(f"same sets: {same}")


PENDULUM_CONTROLLERS = ("tanh", "rtanh", "rtanh-swap")


def bench_pendulum(args) -> None:
    plant = certify.loops.plants.pendulum()
    part = partition(args.partition)
    ratio = {}
    for act in args.only or PENDULUM_CONTROLLERS:
        net = load_controller(f"paper-pendulum-{act}")
        degree = args.degree if act == "tanh" else args.rtanh_degree
        runs: dict[str, ReachResult] = {}
        name = f"SOS {act} (degree {degree}, {args.partition})"
        timed(runs, name, reach, net, plant, X0_PENDULUM, args.steps, template=args.template,
              degree=degree, unroll=args.unroll, partition=part,
              executor=args.cells if part else "serial", progress=False)
        timed(runs, f"Reach-LP {act}", propagate, net, plant, X0_PENDULUM, args.steps)
        print(f"## pendulum, {act} controller, {args.steps} steps, template {args.template}, "
              f"unroll {args.unroll}, partition {args.partition}\n")
        print(table(runs))
        sos = runs[name]
        print("\nseconds per step (summed over the cells): "
              + ", ".join(f"{x:.1f}" for x in sos.timings) + "\n")
        ratio[act] = ratios(sos, sos.sampled_boxes(100_000))[1:]
        if args.figures:
            figure(sos, f"Reachable sets, {act} controller ({args.steps} steps)",
                   Path(args.figures) / f"reach_pendulum_{act}_{args.partition.replace(':', '')}"
                   f"_d{degree}.png")
    for act, r in ratio.items():
        verdict = "PASS" if max(r) <= 2 else "MISS"
        print(f"{verdict}: {act}: every step's ratio ≤ 2 (largest {max(r):.3f})")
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
    p.add_argument("part", choices=("double-integrator", "pendulum", "cells", "depth"))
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
    p.add_argument("--partition", default=None,
                   help="none, uniform:K or greedy:N[:K] (default: double-integrator "
                        "greedy:8:2, pendulum none, cells uniform:3)")
    p.add_argument("--workers", type=int, default=2, help="processes for the cells")
    p.add_argument("--serial", action="store_true", help="the cells in this process")
    args = p.parse_args()
    args.cells = "serial" if args.serial else args.workers
    if args.partition is None:
        args.partition = {"double-integrator": "greedy:8:2", "cells": "uniform:3"}.get(
            args.part, "none")
    if args.part == "double-integrator" and "--unroll" not in sys.argv:
        args.unroll = 5
    if args.part == "cells" and "--steps" not in sys.argv:
        args.steps = 2
    print(f"machine: {machine()}\n")
    {"double-integrator": bench_double_integrator, "pendulum": bench_pendulum,
     "cells": bench_cells, "depth": bench_depth}[args.part](args)


if __name__ == "__main__":
    main()
