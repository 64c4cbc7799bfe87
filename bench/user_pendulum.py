"""A user's own loop, never seen by the library: the plain call against one SOS program.

A damped pendulum (m = 0.3, l = 0.8, damping 0.2, g = 9.81, Euler Δt = 0.05, |u| ≤ 3) with
a 2-16-16-1 controller (tanh, and the same network with Rtanh), trained here by imitation
of the saturated LQR law; nothing of it ships with the library. For each controller:

* the single SOS program (``method="single"``) on the largest box of a sweep that certifies
  (the best a user gets by hand-tuning the box);
* the plain call ``certify.certify(model, plant, task="roa")`` on the plant's region
  θ ∈ [−4, 4], ω ∈ [−12, 12], no options;
* the true region of attraction in that box, by an independent numpy Euler simulation of a
  grid of initial states;

and prints areas, certified/true, plain/single and wall times, and the Rtanh/tanh ratio of
the plain call's wall time with PASS / MISS against the target ≤ 2 (the rational activation
should cost no more to bound than tanh).

    .venv/bin/python bench/user_pendulum.py [--steps 3000] [--activations tanh rtanh]
    .venv/bin/python bench/user_pendulum.py --no-single    # the plain calls only
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.linalg
import sympy
import torch
from torch import nn

import certify
from torch_ratnn import Rtanh

M, L, B, G, DT, U_MAX = 0.3, 0.8, 0.2, 9.81, 0.05, 3.0
REGION = {"theta": (-4.0, 4.0), "omega": (-12.0, 12.0)}
BOXES = [(0.3, 0.6), (0.5, 1.0), (0.7, 1.4), (0.9, 1.8), (1.2, 2.4)]
TARGET = 2.0  # Rtanh/tanh wall time of the plain call


def plant() -> certify.Plant:
    th, om, u = sympy.symbols("theta omega u")
    m, ln, b, g = (sympy.Rational(str(v)) for v in (M, L, B, G))
    acc = (m * g * ln * sympy.sin(th) - b * om + u) / (m * ln**2)
    cont = certify.Plant((th, om), (u,), [om, sympy.expand(acc)], region=REGION,
                         input_saturation=(-U_MAX, U_MAX))
    return cont.euler(sympy.Rational(str(DT)))


def lqr_gain() -> np.ndarray:
    a = np.array([[1.0, DT], [DT * G / L, 1.0 - DT * B / (M * L**2)]])
    b = np.array([[0.0], [DT / (M * L**2)]])
    p = scipy.linalg.solve_discrete_are(a, b, np.eye(2), np.eye(1))
    return np.linalg.solve(np.eye(1) + b.T @ p @ b, b.T @ p @ a)


def train(activation: type[nn.Module], steps: int, seed: int = 0) -> nn.Sequential:
    """2-16-16-1 without biases (π(0) = 0), float64, by imitation of sat(−K z) on the region."""
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(2, 16, bias=False), activation(),
                        nn.Linear(16, 16, bias=False), activation(),
                        nn.Linear(16, 1, bias=False)).double()
    lo = torch.tensor([v[0] for v in REGION.values()], dtype=torch.float64)
    hi = torch.tensor([v[1] for v in REGION.values()], dtype=torch.float64)
    z = lo + (hi - lo) * torch.rand(8192, 2, generator=torch.Generator().manual_seed(seed),
                                    dtype=torch.float64)
    target = (-(z @ torch.tensor(lqr_gain()).T)).clamp(-U_MAX, U_MAX)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        opt.zero_grad()
        torch.mean((net(z) - target) ** 2).backward()
        opt.step()
        sched.step()
    return net.eval()


def true_area(net: nn.Module, n: int = 200, steps: int = 2000) -> float:
    """Area of the grid states whose numpy Euler trajectory stays in the region and ends
    within 1e-3 of the origin (the true region of attraction within the region)."""
    (a0, a1), (b0, b1) = REGION.values()
    th, om = np.meshgrid(np.linspace(a0, a1, n), np.linspace(b0, b1, n))
    z = np.stack([th.ravel(), om.ravel()], 1)
    inside = np.ones(len(z), bool)
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -U_MAX, U_MAX)
        acc = (M * G * L * np.sin(z[:, 0]) - B * z[:, 1] + u) / (M * L**2)
        z = np.stack([z[:, 0] + DT * z[:, 1], z[:, 1] + DT * acc], 1)
        inside &= (np.abs(z[:, 0]) <= a1) & (np.abs(z[:, 1]) <= b1)
        z[~inside] = 0.0
    ok = inside & (np.abs(z).max(1) < 1e-3)
    return float(ok.mean() * (a1 - a0) * (b1 - b0))


def best_single(net: nn.Module, p: certify.Plant) -> tuple[float, tuple[float, float], float]:
    """The largest area of the single program over the box sweep, its box and the time."""
    best, box, t0 = 0.0, (0.0, 0.0), time.perf_counter()
    for a, b in BOXES:
        cert = certify.certify(net, p, task="roa",
                               region={"theta": (-a, a), "omega": (-b, b)},
                               options=certify.CertifyOptions(method="single"))
        if cert.certified and (cert.area or 0) > best:
            best, box = cert.area, (a, b)
    return best, box, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--activations", nargs="+", default=["tanh", "rtanh"])
    parser.add_argument("--no-single", action="store_true", help="skip the single-program sweep")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    p = plant()
    print(f"torch {torch.__version__}, 1 thread, load {os.getloadavg()[0]:.2f} (wall times "
          f"on a shared machine are indicative; CPU times beside them); region {REGION}")
    plain_times = {}
    for name in args.activations:
        net = train({"tanh": nn.Tanh, "rtanh": Rtanh}[name], args.steps)
        truth = true_area(net)
        single, box, t_single = (0.0, (0.0, 0.0), 0.0) if args.no_single else \
            best_single(net, p)
        t0, c0 = time.perf_counter(), time.process_time()
        cert = certify.certify(net, p, task="roa", options=certify.CertifyOptions(verbose=False))
        t_plain = time.perf_counter() - t0
        plain_times[name] = (t_plain, time.process_time() - c0)
        plain = cert.area if cert.certified else 0.0
        sweep = "" if args.no_single else (
            f"single {single:.3f} on ±{box[0]} × ±{box[1]} ({t_single:.0f} s for the sweep); ")
        ratio = "" if args.no_single else f", plain/single {plain / max(single, 1e-12):.1f}×"
        print(f"{name}: true {truth:.2f}; {sweep}plain call {plain:.2f} ({t_plain:.0f} s, "
              f"{cert.details.get('method', 'single')}); certified/true {plain / truth:.3f}"
              f"{ratio}")
        if cert.certified:
            print(f"  check(10000): {cert.check(10_000)}")
        else:
            print(f"  not certified: {cert.reason}")
    if {"tanh", "rtanh"} <= set(plain_times):
        (wr, cr), (wt, ct) = plain_times["rtanh"], plain_times["tanh"]
        ratio = wr / wt
        print(f"{'PASS' if ratio <= TARGET else 'MISS'}  Rtanh/tanh plain-call time ≤ "
              f"{TARGET:g}×: {ratio:.2f}× wall ({wr:.0f} s / {wt:.0f} s), {cr / ct:.2f}× CPU")


if __name__ == "__main__":
    main()
