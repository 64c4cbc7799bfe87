"""Region of attraction of Yin et al.'s published pendulum loop: their ellipsoidal
quadratic-constraint SDP (the baseline the paper argues against) against ours, and the
true region estimated by simulation.

    .venv/bin/python bench/roa_pendulum.py [--quick] [--out bench-results]

The loop, the three methods and their settings are those of the ``published``
experiment (``certify/experiments/published.py``; ``ratnn reproduce published``); this
script prints every number, the times and the load, and takes the settings as options.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from certify.benchmarks import load_controller  # noqa: E402
from certify.experiments.published import (  # noqa: E402
    BOX,
    EXPAND,
    THETA_BAR,
    certified_roa,
    qc_ellipsoid,
    true_roa,
)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarser grid, fewer checks")
    parser.add_argument("--out", type=Path, default=None, help="write results.json and a plot")
    parser.add_argument("--box", type=float, nargs=2, default=BOX)
    parser.add_argument("--theta", type=float, default=THETA_BAR, help="the slab |θ| ≤ θ̄")
    parser.add_argument("--expand", type=int, default=EXPAND)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    net = load_controller("yin2021-pendulum")
    res = {"machine": "shared 2-core machine (timings indicative)",
           "load": os.getloadavg()}
    res["true"] = true_roa(net, n=81 if args.quick else 201)
    print(f"true ROA (grid {res['true']['grid']}²): area {res['true']['area']:.3g}")
    res["iqc"] = qc_ellipsoid(net)
    print(f"IQC ellipsoid: area {res['iqc']['area']} ({res['iqc']['status']}, "
          f"{res['iqc']['seconds']:.2f} s)")
    res["ours"], cert = certified_roa(net, tuple(args.box), 2000 if args.quick else 10_000,
                             args.theta, args.expand)
    o = res["ours"]
    print(f"ours: certified={o['certified']} area {o['area']} ({o['seconds']:.1f} s wall, "
          f"{o['cpu_seconds']:.1f} s CPU; {o['expand_rounds']} expand rounds kept): "
          f"{o['reason']}")
    if o["certified"]:
        print(f"check({o['check_samples']}): {o['check_failures']} failures")
    if o["area"] and res["iqc"]["area"]:
        res["ratio_ours_to_iqc"] = o["area"] / res["iqc"]["area"]
        print(f"certified area: ours {o['area']:.4f}, IQC ellipsoid {res['iqc']['area']:.4f}; "
              f"ratio ours / IQC = {res['ratio_ours_to_iqc']:.3f}; "
              f"ours / true = {o['area'] / res['true']['area']:.3f}")
    print(json.dumps({k: v for k, v in res.items()}, default=str))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "roa_pendulum.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
