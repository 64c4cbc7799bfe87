"""Certify time of the same closed loop with a tanh and with an Rtanh controller: the paper's
pendulum (Euler, Δt = 0.2) with its 5 × 5 networks, ``task="roa"``, quadratic V.

    .venv/bin/python bench/certify_rtanh.py [--boxes 0.3,0.6 0.45,0.9] [--repeats 1]
    .venv/bin/python bench/certify_rtanh.py --keep-pre   # the Rtanh program as before

Prints wall and CPU seconds of ``certify.certify`` for each controller and box, the
certified areas, the Rtanh/tanh ratio of the wall times, and PASS / MISS against the
target ratio ≤ 3. ``--keep-pre`` keeps the Rtanh pre-activation variables in the
quadratic program (:mod:`certify.roa.elimination` switched off), for comparison.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import certify  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402
from certify.loops import plants  # noqa: E402
from certify.roa import elimination  # noqa: E402

TARGET = 3.0


def _time(name: str, box: tuple[float, float], repeats: int) -> tuple[float, float, object]:
    net = load_controller(name)
    region = {"theta": (-box[0], box[0]), "omega": (-box[1], box[1])}
    best = (float("inf"), float("inf"), None)
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        cert = certify.certify(net, plants.pendulum(), task="roa", region=region)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best[0]:
            best = (wall, cpu, cert)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boxes", nargs="+", default=["0.3,0.6", "0.45,0.9"],
                        help="half-widths θ̄,ω̄ of the boxes")
    parser.add_argument("--repeats", type=int, default=1, help="best of N per loop")
    parser.add_argument("--keep-pre", action="store_true",
                        help="keep the Rtanh pre-activation variables (the former program)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.keep_pre:
        elimination.eliminate_rtanh_pre = lambda loop: []  # noqa: ARG005
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread, "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.2f} "
          "(a shared machine: wall times indicative, CPU times beside them)")
    worst = 0.0
    for spec in args.boxes:
        box = tuple(float(x) for x in spec.split(","))
        t = _time("paper-pendulum-tanh", box, args.repeats)
        r = _time("paper-pendulum-rtanh", box, args.repeats)
        for label, (wall, cpu, cert) in (("tanh", t), ("Rtanh", r)):
            print(f"box ±{box[0]:g} × ±{box[1]:g}  {label:<6} {wall:7.2f} s wall "
                  f"{cpu:7.2f} s CPU  certified={cert.certified} area={cert.area} "
                  f"variables={cert.details.get('variables')}")
        ratio = r[0] / t[0]
        worst = max(worst, ratio)
        print(f"box ±{box[0]:g} × ±{box[1]:g}  Rtanh/tanh = {ratio:.2f} (wall), "
              f"{r[1] / t[1]:.2f} (CPU)")
    verdict = "PASS" if worst <= TARGET else "MISS"
    print(f"{verdict}  Rtanh/tanh certify time ≤ {TARGET:g}×: worst {worst:.2f}× "
          f"({TARGET / worst:.2f}× {'to spare' if worst <= TARGET else 'missing'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
