"""The plain call ``certify.certify(model, plant, task="roa", region=box)`` (no options: the
region of attraction by refinement, docs/certify.md) on every loop of the table in
docs/certify.md, "Regions of attraction by refinement, measured": certified area, the
simulated true area, their ratio, wall and CPU seconds, the rounds (which candidate V won),
``check(10_000)``, an independent numpy Euler map (pendulums) or scipy's ``solve_ivp``
(Van der Pol) from samples of the certified set, and ``save`` + ``certify.load`` (which
re-verifies the proof from scratch).

    OMP_NUM_THREADS=1 .venv/bin/python bench/roa_plain.py [--only yin tanh rtanh vdp vdp2]
    OMP_NUM_THREADS=1 .venv/bin/python bench/roa_plain.py --only yin-nodt

``yin-nodt`` is Yin et al.'s loop written as a user may write it, the Euler step inside the
dynamics and no ``dt=`` (so the plant's Δt is the default 1): it also prints the library's
simulated area beside an independent numpy simulation of the same quantity (the share of a
100 × 100 grid of the box whose trajectories stay in the box and converge).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify.benchmarks import load_controller
from certify.experiments.published import true_roa
from certify.experiments.roa import true_area
from certify.loops import plants

PI_BOX = {"theta": (-np.pi, np.pi), "omega": (-8.0, 8.0)}
YIN_BOX = {"theta": (-4.0, 4.0), "omega": (-14.0, 14.0)}
VDP_BOX = {"x1": (-3.0, 3.0), "x2": (-3.0, 3.0)}
VDP_TRUE = 13.72  # the reversed Van der Pol's region of attraction within the box (docs)


def _euler_converges(z: np.ndarray, net: nn.Module, m, ln, mu, g, u_max, dt, steps: int
                     ) -> bool:
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -u_max, u_max)
        acc = (m * g * ln * np.sin(z[:, 0]) - mu * z[:, 1] + u) / (m * ln**2)
        z = np.stack([z[:, 0] + dt * z[:, 1], z[:, 1] + dt * acc], 1)
    return bool(np.abs(z).max() < 1e-3)


def _yin_without_dt() -> certify.Plant:
    th, om, u = sympy.symbols("theta omega u")
    m, ln, mu, g, h = (sympy.Rational(v) for v in ("0.15", "0.5", "0.05", "10", "0.02"))
    acc = (m * g * ln * sympy.sin(th) - mu * om + u) / (m * ln**2)
    return certify.Plant((th, om), (u,), [th + h * om, om + h * sympy.expand(acc)],
                         time="discrete", region=YIN_BOX, input_saturation=(-0.7, 0.7))


def _yin_box_truth(net: nn.Module, n: int = 100, steps: int = 6000) -> float:
    """Area of the n × n cell centres of YIN_BOX whose numpy Euler trajectory (Δt 0.02)
    stays in the box and ends within 1e-2 of the origin."""
    (a0, a1), (b0, b1) = YIN_BOX.values()
    th = a0 + (a1 - a0) * (np.arange(n) + 0.5) / n
    om = b0 + (b1 - b0) * (np.arange(n) + 0.5) / n
    tt, ww = np.meshgrid(th, om)
    z = np.column_stack([tt.ravel(), ww.ravel()])
    inside = np.ones(len(z), dtype=bool)
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -0.7, 0.7)
        acc = (0.15 * 10 * 0.5 * np.sin(z[:, 0]) - 0.05 * z[:, 1] + u) / (0.15 * 0.25)
        z = np.stack([z[:, 0] + 0.02 * z[:, 1], z[:, 1] + 0.02 * acc], 1)
        inside &= (np.abs(z[:, 0]) <= a1) & (np.abs(z[:, 1]) <= b1)
        z[~inside] = 0.0
    return float((inside & (np.abs(z).max(1) < 1e-2)).mean() * (a1 - a0) * (b1 - b0))


def _vdp_converges(z: np.ndarray) -> bool:
    def rhs(t, x):
        return [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]]
    return all(np.abs(solve_ivp(rhs, (0, 40), z0, rtol=1e-9, atol=1e-11).y[:, -1]).max() < 1e-3
               for z0 in z[:100])


def loops() -> dict:
    x1, x2, u = sympy.symbols("x1 x2 u")
    vdp = certify.Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])
    zero = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(zero.weight)
    quad = certify.CertifyOptions(refine=certify.RefineOptions(
        candidate="local", lyapunov_degree=2, max_depth=24))
    yin, tanh, rtanh = (load_controller(k) for k in
                        ("yin2021-pendulum", "paper-pendulum-tanh", "paper-pendulum-rtanh"))
    paper = (0.15, 0.5, 0.5, 10.0, 1.0, 0.2)
    return {
        "yin": (yin, plants.yin_pendulum(), YIN_BOX, None, lambda: true_roa(yin)["area"],
                lambda z: _euler_converges(z, yin, 0.15, 0.5, 0.05, 10.0, 0.7, 0.02, 5000)),
        "yin-nodt": (yin, _yin_without_dt(), YIN_BOX, None, lambda: _yin_box_truth(yin),
                     lambda z: _euler_converges(z, yin, 0.15, 0.5, 0.05, 10.0, 0.7, 0.02,
                                                5000)),
        "tanh": (tanh, plants.pendulum(), PI_BOX, None, lambda: true_area(tanh),
                 lambda z: _euler_converges(z, tanh, *paper, 400)),
        "rtanh": (rtanh, plants.pendulum(), PI_BOX, None, lambda: true_area(rtanh),
                  lambda z: _euler_converges(z, rtanh, *paper, 400)),
        "vdp": (zero, vdp, VDP_BOX, None, lambda: VDP_TRUE, _vdp_converges),
        "vdp2": (zero, vdp, VDP_BOX, quad, lambda: VDP_TRUE, _vdp_converges),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", default=["yin", "tanh", "rtanh", "vdp", "vdp2"])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}")
    table = loops()
    for name in args.only:
        net, plant, box, options, truth, converges = table[name]
        t0, c0 = time.perf_counter(), time.process_time()
        cert = certify.certify(net, plant, task="roa", region=box, options=options)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        true = truth()
        rounds = {k: (v.get("candidate"), v["area"] and round(v["area"], 3))
                  for k, v in cert.details.items() if k.startswith("round")}
        if not cert.certified:
            print(f"{name}: NOT certified ({cert.reason}); {wall:.0f} s")
            continue
        bad = len(cert.check(10_000))
        indep = converges(cert.sample(1000, seed=7))
        t0 = time.perf_counter()
        path = Path(tempfile.mkdtemp()) / f"{name}.json"
        cert.save(path)
        back = certify.load(path, plant=plant, controller=net)
        reload = f"{back.certified} ({time.perf_counter() - t0:.0f} s)"
        sim = cert.details.get("simulated_area")
        print(f"{name}: the library's simulated area {sim:.2f}, independent {true:.2f} "
              f"({sim / true - 1:+.1%})" if sim else f"{name}: no simulated area")
        print(f"{name}: certified {cert.area:.3f} of {true:.2f} ({cert.area / true:.3f}); "
              f"{wall:.0f} s wall / {cpu:.0f} s CPU; rounds {rounds}; check(10000) failures "
              f"{bad}; independent simulation converges: {indep}; saved, loaded and "
              f"re-verified: {reload}", flush=True)


if __name__ == "__main__":
    main()
