"""Generated closed loops judged by independent simulation (docs/soundness.md): small
discrete and continuous plants with controllers drawn over the module configurations the
operator table knows — biases (cancelling or not), Hardtanh with limits that may exclude
0, LeakyReLU of any slope (negative, > 1), Dropout and BatchNorm in both modes, plant
saturations that may not contain π(0). Every certificate :func:`certify.certify` returns
is judged by iterating the exact map in float64 (discrete) or by
``scipy.integrate.solve_ivp`` (continuous) from states it claims, never by ``.check()``;
a false claim is a claimed state whose trajectory does not converge to the origin. A
refusal (``certified=False`` or an error naming the module) is never false. Fixed seeds:
the same loops on every run; ``make soundness`` runs 520 more (marker ``exhaustive``),
``make test`` the fixed subset of 30."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify import CertifyOptions, Plant
from certify.errors import CertifyError
from certify.roa.refine import RefineOptions

x, y, u = sympy.symbols("x y u")
OPTIONS = CertifyOptions(method="refine", refine=RefineOptions(max_cells=5_000, samples=300,
                                                               lyapunov_degree=4))
"""Refinement, the default path of ``task="roa"`` on a box (``method="auto"`` hands the
loops it does not apply to to the single program, whose claims tests/soundness/
test_loops_hypothesis.py and test_sos_adversarial.py judge; here they are refused)."""


@dataclass
class Loop:
    plant: Plant
    net: nn.Sequential
    step: object  # z (N, n) -> z⁺ (discrete) or ż (continuous), numpy, with the real net
    box: np.ndarray  # (n, 2)


def _dyadic(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A number in [lo, hi] on the grid 1/16: products and sums of such are exact."""
    return float(np.round(rng.uniform(lo, hi) * 16) / 16)


def _controller(rng: np.random.Generator, n: int) -> nn.Sequential:
    """Linear(n, h) → activation → [Dropout/BatchNorm] → Linear(h, 1), float64, dyadic."""
    h = int(rng.integers(1, 4))
    first = nn.Linear(n, h, dtype=torch.float64)
    last = nn.Linear(h, 1, dtype=torch.float64)
    kind = rng.choice(["hardtanh", "leaky", "relu", "tanh", "rtanh", "identity"])
    if kind == "hardtanh":
        a = _dyadic(rng, -1.5, 0.5)
        act = nn.Hardtanh(a, a + _dyadic(rng, 0.125, 2.0))  # may exclude 0
    elif kind == "leaky":
        act = nn.LeakyReLU(_dyadic(rng, -2.0, 2.5))  # negative, 0..1 or > 1
    else:
        act = {"relu": nn.ReLU(), "tanh": nn.Tanh(), "rtanh": certify_rtanh(),
               "identity": nn.Identity()}[kind]
    mods: list[nn.Module] = [first, act]
    extra = rng.choice(["none"] * 6 + ["dropout", "batchnorm"])
    if extra == "dropout":
        mods.append(nn.Dropout(0.5))
    elif extra == "batchnorm":
        bn = nn.BatchNorm1d(h, dtype=torch.float64)
        with torch.no_grad():
            bn.running_mean.copy_(torch.tensor([_dyadic(rng, -0.25, 0.25) * int(rng.integers(2))
                                                for _ in range(h)]))
            bn.running_var.fill_(1.0)
        mods.append(bn)
    mods.append(last)
    net = nn.Sequential(*mods)
    with torch.no_grad():
        first.weight.copy_(torch.tensor([[_dyadic(rng, -1, 1) for _ in range(n)]
                                         for _ in range(h)]))
        last.weight.copy_(torch.tensor([[_dyadic(rng, -1, 1) for _ in range(h)]]))
        first.bias.copy_(torch.tensor([_dyadic(rng, -0.5, 0.5) * int(rng.integers(2))
                                       for _ in range(h)]))
        last.bias.zero_()
        net.eval()
        if rng.random() < 0.7:  # cancel π(0) exactly (dyadic arithmetic) ...
            last.bias.copy_(-net(torch.zeros(1, n, dtype=torch.float64))[0])
    if extra != "none" and rng.random() < 0.5:
        net.train()  # ... and leave some modules in training mode
    return net


def certify_rtanh() -> nn.Module:
    from torch_ratnn import Rtanh

    return Rtanh()


def _loop(seed: int) -> Loop:
    rng = np.random.default_rng(seed)
    continuous = rng.random() < 0.15
    two = rng.random() < 0.2
    n = 2 if two else 1
    net = _controller(rng, n)
    sat = None
    if rng.random() < 0.3:
        lo = _dyadic(rng, -1.0, 0.25)
        sat = [(lo, lo + _dyadic(rng, 0.25, 1.5))]  # may not contain π(0)
    a, c, k = _dyadic(rng, -0.9, 1.1), _dyadic(rng, -1, 1), _dyadic(rng, -1, 1)
    if continuous:
        a = _dyadic(rng, -1.5, 0.5)
    r = _dyadic(rng, 0.5, 1.5)
    box = np.array([[-r, r]] * n)
    region = {s: (-r, r) for s in ("x", "y")[:n]}
    d, e = _dyadic(rng, -0.5, 0.5), _dyadic(rng, -0.9, 0.9)

    if n == 1:
        dyn = [a * x + c * x**3 + k * u]
    else:
        dyn = [a * x + c * x**3 + d * y + k * u, e * y + c * x * y]

    def step(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            uu = net(torch.as_tensor(z, dtype=torch.float64)).numpy()[:, 0]
        if sat is not None:
            uu = np.clip(uu, *sat[0])
        xx = z[:, 0]
        if n == 1:
            return (a * xx + c * xx**3 + k * uu)[:, None]
        yy = z[:, 1]
        return np.stack([a * xx + c * xx**3 + d * yy + k * uu, e * yy + c * xx * yy], axis=1)

    plant = Plant(("x", "y")[:n], (u,), dyn, time="continuous" if continuous else "discrete",
                  region=region, input_saturation=sat)
    return Loop(plant, net, step, box)


def _claimed(cert, box: np.ndarray, rng: np.random.Generator, m: int = 60) -> np.ndarray:
    z = rng.uniform(box[:, 0], box[:, 1], (4000, len(box)))
    z = np.vstack([np.zeros((1, len(box))), z])
    return z[cert.contains(z)][:m]


def _false_claims(loop: Loop, z0: np.ndarray) -> int:
    """Claimed states whose trajectories do not reach the origin: the exact map iterated
    5000 times (discrete) or solve_ivp to t = 3000 (continuous; a decay as slow as
    e^{−t/16} is drawn, so a short horizon would misjudge a true claim)."""
    if not len(z0):
        return 0
    if loop.plant.time == "discrete":
        z = z0.copy()
        with np.errstate(all="ignore"):
            for _ in range(5000):
                z = loop.step(z)
                z[~np.isfinite(z)] = 1e9
                z = np.clip(z, -1e9, 1e9)
        return int(np.sum(np.abs(z).max(axis=1) > 1e-4))
    bad = 0
    for p in z0:
        sol = solve_ivp(lambda t, s: loop.step(s[None])[0], (0, 3000), p, rtol=1e-8, atol=1e-11,
                        events=lambda t, s: np.abs(s).max() - 1e6)
        bad += int(sol.status != 0 or np.abs(sol.y[:, -1]).max() > 1e-3)
    return bad


def _judge(seed: int) -> tuple[str, int]:
    loop = _loop(seed)
    try:
        cert = certify.certify(loop.net, loop.plant, task="roa", options=OPTIONS)
    except CertifyError as err:  # a refusal naming the piece (training mode, ...)
        return f"error: {type(err).__name__}", 0
    if not cert.certified:
        return "refused", 0
    claimed = _claimed(cert, loop.box, np.random.default_rng(seed))
    return "certified", _false_claims(loop, claimed)


def _run(seeds: range) -> dict[str, int]:
    counts: dict[str, int] = {}
    false = []
    for s in seeds:
        verdict, bad = _judge(s)
        counts[verdict] = counts.get(verdict, 0) + 1
        if bad:
            false.append((s, bad))
    assert false == [], f"false claims (seed, states): {false}; verdicts {counts}"
    return counts


def test_generated_loops_fast_subset():
    counts = _run(range(30))
    assert counts.get("certified", 0) >= 3 and sum(counts.values()) == 30, counts


CHUNK = 40  # loops per test, so that pytest-xdist spreads the 520 over its workers


@pytest.mark.slow
@pytest.mark.exhaustive  # `make soundness`; `make test` runs the fixed subset above
@pytest.mark.parametrize("first", range(30, 550, CHUNK))
def test_generated_loops_give_no_false_claim(first):
    counts = _run(range(first, first + CHUNK))
    assert counts.get("certified", 0) >= 1, counts
