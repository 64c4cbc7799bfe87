"""Train the paper's pendulum controllers (section "Rational Approximation of Tanh"):
5 hidden layers × 5 neurons, tanh and its Rtanh twin, by imitation of the LQR law of the
linearised Euler pendulum (Δt = 0.2, μ = 0.5, u_max = 1; ``certify.loops.plants.pendulum()``).

    python -m examples.train_pendulum [--out certify/data/paper-pendulum]

Both networks are trained the same way (same seed, data and optimiser) on the saturated
LQR law sat(−K z) over θ ∈ [−π, π], ω ∈ [−6, 6]. The layers have **no biases**, so
π(0) = 0 exactly and the origin stays the closed loop's equilibrium (Prop. nflstability
needs an equilibrium). The state dicts are saved in float64. A run takes well under two
minutes on one core.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.linalg
import torch
from torch import nn

from certify import plants
from torch_ratnn import Rtanh

SEED = 0
BOX = ((-np.pi, np.pi), (-6.0, 6.0))
HIDDEN, LAYERS = 5, 5
STEPS, SAMPLES, LR = 3000, 4096, 3e-3


def architecture(activation: type[nn.Module]) -> nn.Sequential:
    """2 → 5 × (Linear(5) + activation) → 1, no biases, float64."""
    mods: list[nn.Module] = []
    width = 2
    for _ in range(LAYERS):
        mods += [nn.Linear(width, HIDDEN, bias=False, dtype=torch.float64), activation()]
        width = HIDDEN
    mods.append(nn.Linear(width, 1, bias=False, dtype=torch.float64))
    return nn.Sequential(*mods)


def lqr_gain(q: float = 1.0, r: float = 1.0) -> np.ndarray:
    """The discrete LQR gain K (u = −K z) of the linearised Euler pendulum."""
    a, b = plants.pendulum().linearize()
    p = scipy.linalg.solve_discrete_are(a, b, q * np.eye(2), r * np.eye(1))
    return np.linalg.solve(r * np.eye(1) + b.T @ p @ b, b.T @ p @ a)


def train(activation: type[nn.Module], seed: int = SEED, steps: int = STEPS) -> nn.Sequential:
    """Imitation of sat(−K z) by mean-squared error with Adam (full batch)."""
    torch.manual_seed(seed)
    net = architecture(activation)
    gen = torch.Generator().manual_seed(seed)
    lo = torch.tensor([b[0] for b in BOX], dtype=torch.float64)
    hi = torch.tensor([b[1] for b in BOX], dtype=torch.float64)
    z = lo + (hi - lo) * torch.rand(SAMPLES, 2, generator=gen, dtype=torch.float64)
    k = torch.tensor(lqr_gain())
    target = (-(z @ k.T)).clamp(-1.0, 1.0)
    opt = torch.optim.Adam(net.parameters(), lr=LR)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.mean((net(z) - target) ** 2)
        loss.backward()
        opt.step()
        sched.step()
    net.eval()
    return net


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("certify/data/paper-pendulum"))
    parser.add_argument("--steps", type=int, default=STEPS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    log = {}
    for name, act in (("tanh", nn.Tanh), ("rtanh", Rtanh)):
        t0 = time.perf_counter()
        net = train(act, steps=args.steps)
        torch.save(net.state_dict(), args.out / f"{name}.pt")
        k = torch.tensor(lqr_gain())
        z = torch.cartesian_prod(torch.linspace(*BOX[0], 41, dtype=torch.float64),
                                 torch.linspace(*BOX[1], 41, dtype=torch.float64))
        with torch.no_grad():
            err = (net(z) - (-(z @ k.T)).clamp(-1, 1)).abs().max().item()
        log[name] = {"seconds": round(time.perf_counter() - t0, 1), "max_error": err}
        print(f"{name}: trained in {log[name]['seconds']} s, max |π − sat(−Kz)| = {err:.3g}")
    print(json.dumps(log))


if __name__ == "__main__":
    main()
