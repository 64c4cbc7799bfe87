"""Refinement against the dimension: the plain call ``certify.certify(net, plant, task="roa",
region=box)`` on loops of 2, 3 and 4 states, its time, its cells and its certified share of
the simulated true region of attraction.

The loops (none ships with the library; the controllers are trained here, seeded):

* ``2``: the paper's continuous pendulum θ̈ = (m g l sin θ − μ ω + sat(u))/(m l²)
  (m 0.15, l 0.5, μ 0.5, g 10, |u| ≤ 2), box θ ±3, ω ±6;
* ``3``: the same with an actuator lag, ȧ = (sat(u) − a)/τ (τ = 0.1), the torque a in place
  of sat(u), box θ ±3, ω ±6, a ±2 (|a| ≤ 2 is invariant);
* ``4``: the same with an integral state ξ̇ = θ, box ξ ±2 besides.

Each controller is n-16-16-1 tanh without biases, trained by imitation of the saturated LQR
law of the linearisation (Adam, 600 steps, seed 0). The simulated truth: 4000 uniform
initial states of the box integrated by scipy's ``solve_ivp`` (RK45, the whole batch as one
system, 30 time units, with the network evaluated in numpy from its weights: nothing of the
library), converged when within 1e-2 of the origin at the end without leaving the box.

    OMP_NUM_THREADS=1 .venv/bin/python bench/dimensions.py [--states 2 3 4] [--time-limit S]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.linalg
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify

M, L, MU, G, U_MAX, TAU = 0.15, 0.5, 0.5, 10.0, 2.0, 0.1
BOXES = {2: {"theta": (-3.0, 3.0), "omega": (-6.0, 6.0)},
         3: {"theta": (-3.0, 3.0), "omega": (-6.0, 6.0), "a": (-2.0, 2.0)},
         4: {"theta": (-3.0, 3.0), "omega": (-6.0, 6.0), "a": (-2.0, 2.0), "xi": (-2.0, 2.0)}}


def plant(n: int) -> certify.Plant:
    th, om, a, xi, u = sympy.symbols("theta omega a xi u")
    m, ln, mu, g, tau = (sympy.Rational(str(v)) for v in (M, L, MU, G, TAU))
    torque = u if n == 2 else a
    acc = (m * g * ln * sympy.sin(th) - mu * om + torque) / (m * ln**2)
    states, f = [th, om], [om, sympy.expand(acc)]
    if n >= 3:
        states.append(a)
        f.append((u - a) / tau)
    if n >= 4:
        states.append(xi)
        f.append(th)
    return certify.Plant(tuple(states), (u,), f, time="continuous", region=BOXES[n],
                         input_saturation=(-U_MAX, U_MAX))


def rhs(n: int, weights: list[np.ndarray]):
    """The closed loop in numpy (batched: z of shape (n, N)), from the network's weights."""
    def u_of(z: np.ndarray) -> np.ndarray:
        h = z.T
        for k, w in enumerate(weights):
            h = h @ w.T
            if k < len(weights) - 1:
                h = np.tanh(h)
        return np.clip(h[:, 0], -U_MAX, U_MAX)

    def f(t, y):
        z = y.reshape(n, -1)
        u = u_of(z)
        torque = u if n == 2 else z[2]
        out = [z[1], (M * G * L * np.sin(z[0]) - MU * z[1] + torque) / (M * L**2)]
        if n >= 3:
            out.append((u - z[2]) / TAU)
        if n >= 4:
            out.append(z[0])
        return np.concatenate(out)

    return f


def linearisation(n: int) -> tuple[np.ndarray, np.ndarray]:
    c = 1.0 / (M * L**2)
    a = np.zeros((n, n))
    b = np.zeros((n, 1))
    a[0, 1] = 1.0
    a[1, 0], a[1, 1] = G / L, -MU * c
    if n == 2:
        b[1, 0] = c
    else:
        a[1, 2] = c
        a[2, 2] = -1.0 / TAU
        b[2, 0] = 1.0 / TAU
    if n >= 4:
        a[3, 0] = 1.0
    return a, b


def train(n: int, steps: int = 600, seed: int = 0) -> nn.Sequential:
    a, b = linearisation(n)
    k = b.T @ scipy.linalg.solve_continuous_are(a, b, np.eye(n), np.eye(1))
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(n, 16, bias=False), nn.Tanh(), nn.Linear(16, 16, bias=False),
                        nn.Tanh(), nn.Linear(16, 1, bias=False)).double()
    lo = torch.tensor([v[0] for v in BOXES[n].values()], dtype=torch.float64)
    hi = torch.tensor([v[1] for v in BOXES[n].values()], dtype=torch.float64)
    gen = torch.Generator().manual_seed(seed)
    z = lo + (hi - lo) * torch.rand(8192, n, dtype=torch.float64, generator=gen)
    target = (-(z @ torch.tensor(k).T)).clamp(-U_MAX, U_MAX)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(steps):
        opt.zero_grad()
        ((net(z) - target) ** 2).mean().backward()
        opt.step()
    return net


def weights(net: nn.Sequential) -> list[np.ndarray]:
    return [m.weight.detach().numpy().copy() for m in net if isinstance(m, nn.Linear)]


def simulate(n: int, net: nn.Sequential, z0: np.ndarray, horizon: float = 30.0
             ) -> np.ndarray:
    """Whether each initial state (rows of z0) converges without leaving the box."""
    lo = np.array([v[0] for v in BOXES[n].values()])
    hi = np.array([v[1] for v in BOXES[n].values()])
    out = np.zeros(len(z0), dtype=bool)
    for k in range(0, len(z0), 500):
        part = z0[k:k + 500]
        sol = solve_ivp(rhs(n, weights(net)), (0, horizon), part.T.ravel(), rtol=1e-6,
                        atol=1e-8, dense_output=False, t_eval=np.linspace(0, horizon, 301))
        y = sol.y.reshape(n, len(part), -1)
        inside = np.all((y >= lo[:, None, None] - 1e-9) & (y <= hi[:, None, None] + 1e-9),
                        axis=(0, 2))
        out[k:k + len(part)] = inside & (np.abs(y[:, :, -1]).max(axis=0) < 1e-2)
    return out


def truth(n: int, net: nn.Sequential, samples: int = 4000, seed: int = 1) -> float:
    lo = np.array([v[0] for v in BOXES[n].values()])
    hi = np.array([v[1] for v in BOXES[n].values()])
    z0 = np.random.default_rng(seed).uniform(lo, hi, (samples, n))
    return float(np.prod(hi - lo) * simulate(n, net, z0).mean())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--time-limit", type=float, default=None,
                    help="RefineOptions(time_limit=...) per candidate V (default: none)")
    args = ap.parse_args()
    for n in args.states:
        net = train(n)
        t0 = time.perf_counter()
        true = truth(n, net)
        t_truth = time.perf_counter() - t0
        opts = None
        if args.time_limit is not None:
            opts = certify.CertifyOptions(refine=certify.RefineOptions(
                time_limit=args.time_limit))
        t0 = time.perf_counter()
        c = certify.certify(net, plant(n), task="roa", region=BOXES[n], options=opts)
        wall = time.perf_counter() - t0
        size = c.area if n == 2 else c.volume
        cells = sum(v.get("cells", 0) for k, v in c.details.items() if k.startswith("round"))
        line = (f"{n} states: certified {c.certified}, {size if size else 0:.4g} of a simulated "
                f"{true:.4g} ({(size or 0) / true:.1%}), {wall:.0f} s, {cells} cells "
                f"(truth {t_truth:.0f} s)")
        print(line, flush=True)
        if c.certified:
            z = c.sample(200, seed=7)
            conv = simulate(n, net, z)
            print(f"  {conv.sum()} of {len(z)} samples of the certified set converge "
                  "(solve_ivp)", flush=True)
        else:
            print("  ", c.reason, flush=True)


if __name__ == "__main__":
    main()
