"""Reversed Van der Pol with the linearisation's quadratic V (issue: the level-set form): the
bare level-set ``SOSProgram`` of bench/vdp_programs.py (``level``, Drake's form) against
``certify.certify(task="roa")`` with ``RefineOptions(candidate="local")``, which now tries the
same form first (certify/roa/refine/s_procedure.py), and by cells alone (``level_set=False``).
Median wall seconds of ``--repeats`` calls after one warm-up, the areas, and PASS / MISS for
"Drake's area 6.475 in at most 10× the bare program's time".

    OMP_NUM_THREADS=1 .venv/bin/python bench/vdp_level_set.py [--repeats 5] [--cells]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import sympy as sp
import torch
import vdp_programs as bare
from torch import nn

import certify

BOX = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}


def _loop() -> tuple[nn.Module, certify.Plant]:
    x1, x2, u = sp.symbols("x1 x2 u")
    plant = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    return net, plant


def _bare() -> float:
    v = bare.quadratic_v()
    sol, _, _ = bare.level(v)
    assert sol.validated
    p = bare.lyapunov_p()
    return float(np.pi * sol.validated_bound / np.sqrt(np.linalg.det(p)))


def _through_certify(level_set: bool) -> float:
    net, plant = _loop()
    opts = certify.CertifyOptions(method="refine", refine=certify.RefineOptions(
        candidate="local", lyapunov_degree=2, level_set=level_set))
    c = certify.certify(net, plant, task="roa", region=BOX, options=opts)
    assert c.certified, c.reason
    return float(c.area)


def _time(f, repeats: int) -> tuple[float, float]:
    area = f()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        area = f()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), area


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cells", action="store_true", help="also time cells alone")
    a = ap.parse_args()
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, {platform.processor()}")
    rows = [("bare level-set SOSProgram", *_time(_bare, a.repeats)),
            ("certify.certify, candidate='local'", *_time(lambda: _through_certify(True),
                                                         a.repeats))]
    if a.cells:
        rows.append(("certify.certify, cells alone", *_time(lambda: _through_certify(False),
                                                           1)))
    for name, t, area in rows:
        print(f"{name:40s} {t:8.3f} s  area {area:.4f}")
    ratio = rows[1][1] / rows[0][1]
    ok = rows[1][2] >= 6.47 and ratio <= 10
    print(f"{'PASS' if ok else 'MISS'} area {rows[1][2]:.4f} ≥ 6.47 in {ratio:.1f}× the bare "
          f"program's time (target ≤ 10×)")


if __name__ == "__main__":
    main()
