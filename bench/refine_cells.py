"""Refinement of a region of attraction (docs/certify.md, "Refinement"): cells per second
serially, on a local process pool and on a Dask ``LocalCluster`` (``--workers`` each) in
one run, and how the cost grows with the certified area as the cell budget grows.

    OMP_NUM_THREADS=1 .venv/bin/python bench/refine_cells.py [--loop vdp|tanh|lag3|lag4]
        [--workers 2] [--budgets 10000 40000 160000]

The loop: reversed Van der Pol (ẋ₁ = −x₂, ẋ₂ = x₁ + (x₁² − 1)x₂, zero controller, box
±3², true ROA area 13.72) or the paper's pendulum with its 5 × 5 tanh controller (box ±π ×
±8), or the 3-state pendulum with an actuator lag of ``bench/dimensions.py`` (its local
quadratic V: no fit), or its 4-state loop (``lag4``: the degree-6 envelope V, whose cells
cost about a millisecond each). One candidate V is fitted once (so every run proves the
same V) and the cells are bounded with each executor; the certified areas must agree.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import certify  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402
from certify.loops import plants  # noqa: E402
from certify.roa.refine.annulus import RefineOptions, refine_levels  # noqa: E402
from certify.roa.refine.candidate import fit_lyapunov, simulate_samples  # noqa: E402
from certify.roa.refine.cell_bounds import LoopBounds  # noqa: E402
from certify.roa.refine.envelope import fit_envelope  # noqa: E402
from certify.roa.refine.expressions import ExactPolynomial  # noqa: E402
from certify.roa.refine.local import local_certificate  # noqa: E402


def loop(name: str):
    """(controller, plant, box) of the loop ``name``."""
    if name == "vdp":
        x1, x2, u = sp.symbols("x1 x2 u")
        plant = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
        net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
        nn.init.zeros_(net.weight)
        return net, plant, {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}
    if name in ("lag3", "lag4"):
        sys.path.insert(0, str(ROOT / "bench"))
        import dimensions

        n = int(name[-1])
        return dimensions.train(n), dimensions.plant(n), dimensions.BOXES[n]
    box = {"theta": (-float(np.pi), float(np.pi)), "omega": (-8.0, 8.0)}
    return load_controller("paper-pendulum-tanh"), plants.pendulum(), box


def area(V: ExactPolynomial, gamma: float, lo: np.ndarray, hi: np.ndarray) -> float:
    z = np.random.default_rng(0).uniform(lo, hi, (200_000, len(lo)))
    return float(np.prod(hi - lo) * np.mean(V.evaluate(z) <= gamma))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--loop", choices=("vdp", "tanh", "lag3", "lag4"), default="vdp")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--budgets", type=int, nargs="*", default=[10_000, 40_000, 160_000])
    args = p.parse_args()
    net, plant, box = loop(args.loop)
    states = tuple(plant.states)
    lo = np.array([box[s][0] for s in states])
    hi = np.array([box[s][1] for s in states])
    print(f"machine: {os.uname().machine}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, torch {torch.__version__}, loop {args.loop}")
    probe = LoopBounds(net, plant, ExactPolynomial.from_dict(states, {}), box, None, 0.0, {})
    loc = local_certificate(probe, box)
    t0 = time.perf_counter()
    if args.loop == "lag3":
        V = loc.V
    elif args.loop == "lag4":
        sims = simulate_samples(net, plant, lo, hi, 3000, 0)
        V, _ = fit_envelope(net, plant, lo, hi, 6, sims, 3000)
        print(f"envelope fit: {time.perf_counter() - t0:.1f} s (degree 6, once)\n")
    else:
        V, _ = fit_lyapunov(net, plant, lo, hi, 6, quadratic=loc.V)
        print(f"fit: {time.perf_counter() - t0:.1f} s (degree 6, once)\n")
    bounds = LoopBounds(net, plant, V, box, loc.V, loc.gamma, loc.box)

    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.run(lambda: None)
        print("| cell budget | executor | cells | wall s | cells/s | speed-up | γ | area |")
        print("|---:|---|---:|---:|---:|---:|---:|---:|")
        base = 0.0
        for budget in args.budgets:
            areas = []
            for label, ex in (("serial", "serial"),
                              (f"process pool, {args.workers} workers", args.workers),
                              (f"Dask, {args.workers} workers", client)):
                opt = RefineOptions(max_cells=budget, executor=ex)
                t0 = time.perf_counter()
                ref = refine_levels(bounds, lo, hi, opt)
                wall = time.perf_counter() - t0
                cells = ref.counts.get("cells", 0)
                areas.append(area(V, ref.gamma, lo, hi))
                base = base if label != "serial" else wall
                print(f"| {budget} | {label} | {cells} | {wall:.1f} | {cells / wall:.0f} | "
                      f"{base / wall:.2f}× | {ref.gamma:.5g} | {areas[-1]:.3f} |")
            same = len(set(areas)) == 1
            print(f"| | same level on every executor: {same} | | | | | | |")


if __name__ == "__main__":
    main()
