"""The Yang et al. (ICML 2024) pendulum rebuilt from the shipped CSVs agrees with their own
classes (``neural_lyapunov_training``: ``NeuralNetworkController`` with ``clip_output="clamp"``,
``NeuralNetworkLyapunov`` with ``absolute_output``/``"L1"``, ``PendulumDynamics`` under
``SecondOrderDiscreteTimeSystem`` explicit Euler), re-implemented here in float64 line by line."""

from fractions import Fraction

import numpy as np
import sympy as sp
import torch
import torch.nn.functional as F

from certify.benchmarks import load_controller, load_published

_DATA = "certify/data/yang2024-pendulum/"


def _csv(f: str) -> torch.Tensor:
    return torch.from_numpy(np.loadtxt(_DATA + f, delimiter=",", ndmin=2))


def _their_net(prefix: str, act) -> callable:
    W = [_csv(f"{prefix}_W{i}.csv") for i in range(1, 5)]
    b = [_csv(f"{prefix}_b{i}.csv").reshape(-1) for i in range(1, 5)]

    def net(x: torch.Tensor) -> torch.Tensor:
        for i in range(4):
            x = F.linear(x, W[i], b[i])
            if i < 3:
                x = act(x)
        return x
    return net


def _their_controller(x: torch.Tensor) -> torch.Tensor:
    net = _their_net("ctrl", F.relu)
    lo, up = torch.tensor([-6.0], dtype=torch.float64), torch.tensor([6.0], dtype=torch.float64)
    y = net(x) - net(torch.zeros(2, dtype=torch.float64)) + torch.zeros(1, dtype=torch.float64)
    f1 = F.relu(y - lo) + lo
    return -(F.relu(up - f1) - up)


def _their_lyapunov(x: torch.Tensor) -> torch.Tensor:
    phi = _their_net("lyap", lambda v: F.leaky_relu(v, 0.01))
    R = _csv("lyap_R.csv")
    t = phi(x) - phi(torch.zeros(2, dtype=torch.float64))
    M = 0.01 * torch.eye(2, dtype=torch.float64) + R.transpose(0, 1) @ R
    Rx = x @ M
    return F.relu(t) + F.relu(-t) + (F.relu(Rx) + F.relu(-Rx)).sum(dim=-1, keepdim=True)


def _their_step(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    m, l, beta, g, dt = 0.15, 0.5, 0.1, 9.81, 0.05  # noqa: E741
    theta, theta_dot = x[:, :1], x[:, 1:]
    ml2 = m * l * l
    qddot = (-beta / ml2) * theta_dot + (g / l) * torch.sin(theta) + u / ml2
    return torch.cat((theta + theta_dot * dt, theta_dot + qddot * dt), dim=1)


def _samples() -> torch.Tensor:
    z = torch.from_numpy(np.random.default_rng(1).uniform(-12, 12, (4000, 2)))
    return torch.cat([z, 1e-3 * z, torch.zeros(1, 2, dtype=torch.float64)])


def test_controller_and_lyapunov_match_their_classes() -> None:
    pub = load_published("yang2024-pendulum")
    z = _samples()
    with torch.no_grad():
        u = pub.plant.saturate(pub.model(z))
        assert torch.max(torch.abs(u - _their_controller(z))) <= 1e-15
        assert torch.max(torch.abs(pub.lyapunov(z) - _their_lyapunov(z))
                         / (1 + _their_lyapunov(z))) <= 1e-15
        step = pub.plant.step(z, u, [], [])
        # the same map, summed in another order: the error is relative to its terms' sizes
        terms = 1 + z.abs().sum(1, keepdim=True) + 0.05 * (19.62 + u.abs() / 0.0375)
        assert torch.max(torch.abs(step - _their_step(z, u)) / terms) <= 1e-15
    th, om, uu = sp.symbols("theta omega u")
    m, l, beta, g, dt = (sp.Rational(v) for v in ("0.15", "0.5", "0.1", "9.81", "0.05"))  # noqa: E741
    ml2 = m * l * l
    theirs = [th + om * dt, om + dt * ((-beta / ml2) * om + (g / l) * sp.sin(th) + uu / ml2)]
    assert all(sp.simplify(a - b) == 0 for a, b in zip(pub.plant.dynamics, theirs, strict=True))
    assert pub.level == 672.0 and pub.box == {"theta": (-12.0, 12.0), "omega": (-12.0, 12.0)}


def test_controller_has_biases_and_is_zero_at_zero_up_to_rounding() -> None:
    model = load_controller("yang2024-pendulum")
    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    assert [tuple(m.weight.shape) for m in lin] == [(8, 2), (8, 8), (8, 8), (1, 8), (1, 1)]
    assert all(bool((m.bias != 0).any()) for m in lin)
    h = [Fraction(0), Fraction(0)]  # π(0) in exact rationals of the float64 weights
    for k, m in enumerate(lin):
        W, b = m.weight.detach().tolist(), m.bias.detach().tolist()
        h = [sum((Fraction(w) * v for w, v in zip(row, h, strict=True)), Fraction(bi))
             for row, bi in zip(W, b, strict=True)]
        if k < 3:
            h = [max(v, Fraction(0)) for v in h]
    assert abs(h[0]) < 1e-13


def _their_cartpole(state: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """baselines/nlc_discrete/cartpole.py's Cartpole.forward (state_next), in float64."""
    force = F.linear(state, K)
    force = (-30.0) + F.relu(force - (-30.0))
    force = 30.0 - F.relu(30.0 - force)
    x, x_dot, theta, theta_dot = (state[:, i:i + 1] for i in range(4))
    c, s = torch.cos(theta), torch.sin(theta)
    temp = 1.0 + 0.1 * s**2
    thetaacc = (-force * c - 0.1 * 1.0 * theta_dot**2 * c * s + 1.1 * 9.8 * s) / (1.0 * temp)
    xacc = (force + 0.1 * s * (1.0 * theta_dot**2 - 9.8 * c)) / temp
    return torch.cat([x + 0.05 * x_dot, x_dot + 0.05 * xacc, theta + 0.05 * theta_dot,
                      theta_dot + 0.05 * thetaacc], dim=-1)


def test_cartpole_matches_their_baseline():
    pub = load_published("nlc-cartpole")
    K = torch.from_numpy(np.loadtxt("certify/data/nlc-cartpole/K.csv", delimiter=",",
                                    ndmin=2))
    z = torch.from_numpy(np.random.default_rng(2).uniform(-1, 1, (4000, 4)))
    with torch.no_grad():
        u = pub.plant.saturate(pub.model(z))
        step = pub.plant.step(z, u, [], [])
        theirs = _their_cartpole(z, K)
        terms = 1 + z.abs().sum(1, keepdim=True) + 0.05 * (u.abs() + 12)
        assert torch.max(torch.abs(step - theirs) / terms) <= 1e-15
        W = [torch.from_numpy(np.loadtxt(f"certify/data/nlc-cartpole/lyap_W{i}.csv",
                                         delimiter=",", ndmin=2)) for i in (1, 2, 3)]
        V = F.linear(F.relu(F.linear(F.relu(F.linear(z, W[0])), W[1])), W[2])
        assert torch.equal(pub.lyapunov(z), V)
    assert pub.level == 4.915 and pub.plant.n_states == 4
