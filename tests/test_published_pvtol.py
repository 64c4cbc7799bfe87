"""The Yang et al. (ICML 2024) planar quadrotor (PVTOL) rebuilt from the shipped CSVs agrees
with their own classes (``neural_lyapunov_training``: ``PvtolDynamics``,
``NeuralNetworkController`` with ``clip_output="clamp"``, u_lo 0, u_up 39.2 and u* = m g/2,
``NeuralNetworkQuadraticLyapunov`` with ε = 0.01), re-implemented here in float64 line by
line."""

import numpy as np
import sympy as sp
import torch
import torch.nn.functional as F

from certify.benchmarks import load_controller, load_published
from tests.published_maps import pvtol_step

_DATA = "certify/data/yang2024-pvtol/"


def _csv(f: str) -> torch.Tensor:
    return torch.from_numpy(np.loadtxt(_DATA + f, delimiter=",", ndmin=2))


def _their_controller(x: torch.Tensor) -> torch.Tensor:
    """NeuralNetworkController.forward: net(x) − net(x*) + u*, clamped by two ReLUs."""
    W1, W2 = _csv("ctrl_W1.csv"), _csv("ctrl_W2.csv")
    b1, b2 = _csv("ctrl_b1.csv").reshape(-1), _csv("ctrl_b2.csv").reshape(-1)

    def net(v: torch.Tensor) -> torch.Tensor:
        return F.linear(F.relu(F.linear(v, W1, b1)), W2, b2)

    u_eq = torch.full((2,), 4.0 * 9.8 / 2, dtype=torch.float64)
    lo = torch.zeros(2, dtype=torch.float64)
    up = torch.full((2,), 39.2, dtype=torch.float64)
    y = net(x) - net(torch.zeros(6, dtype=torch.float64)) + u_eq
    f1 = F.relu(y - lo) + lo
    return -(F.relu(up - f1) - up)


def _their_dynamics(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """PvtolDynamics.forward (length 0.25, mass 4, inertia 0.0475, gravity 9.8, dist 0.25,
    dt 0.05): the Euler step itself."""
    mass, inertia, gravity, dist, dt = 4.0, 0.0475, 9.8, 0.25, 0.05
    x, y, theta, x_d, y_d, theta_d = (state[:, i:i + 1] for i in range(6))
    u_1, u_2 = u[:, 0:1], u[:, 1:2]
    sin_theta, cos_theta = torch.sin(theta), torch.cos(theta)
    x_change = x_d * cos_theta - y_d * sin_theta
    y_change = x_d * sin_theta + y_d * cos_theta
    x_d_change = y_d * theta_d - gravity * sin_theta
    y_d_change = -x_d * theta_d - gravity * cos_theta + (u_1 + u_2) / mass
    theta_d_change = (u_1 - u_2) * dist / inertia
    return torch.concat([x + dt * x_change, y + dt * y_change, theta + dt * theta_d,
                         x_d + dt * x_d_change, y_d + dt * y_d_change,
                         theta_d + dt * theta_d_change], dim=-1)


def _their_lyapunov(x: torch.Tensor) -> torch.Tensor:
    R = _csv("lyap_R.csv")
    Q = 0.01 * torch.eye(6, dtype=torch.float64) + R.transpose(0, 1) @ R
    return torch.sum(x * (x @ Q), axis=1, keepdim=True)


def _samples() -> torch.Tensor:
    z = torch.from_numpy(np.random.default_rng(5).uniform(-1, 1, (4000, 6)))
    return torch.cat([z, 30 * z, 1e-3 * z, torch.zeros(1, 6, dtype=torch.float64)])


def test_pvtol_matches_their_classes() -> None:
    pub = load_published("yang2024-pvtol")
    z = _samples()  # 30z: far beyond the box, where the thrust clamps
    with torch.no_grad():
        u = pub.plant.saturate(pub.model(z))  # the deviation from the hover
        thrust = _their_controller(z)
        assert torch.max(torch.abs(u + 19.6 - thrust)) <= 1e-12
        assert bool(((thrust == 0) | (thrust == 39.2)).any())  # the clamp is exercised
        step = pub.plant.step(z, u, [], [])
        theirs = _their_dynamics(z, thrust)
        assert torch.max(torch.abs(step - theirs)) <= 1e-12
        assert np.max(np.abs(pvtol_step(z.numpy(), thrust.numpy()) - theirs.numpy())) <= 1e-12
        V = _their_lyapunov(z)
        assert torch.max(torch.abs(pub.lyapunov(z) - V) / (1 + V)) <= 1e-12
        poly = pub.lyapunov.polynomial(tuple(pub.plant.states))
        assert np.max(np.abs(poly.evaluate(z.numpy()) - V.numpy()[:, 0]) / (1 + V.numpy()[:, 0])
                      ) <= 1e-12
    assert pub.level == 0.64410400390625
    assert pub.box == {s: (-1.0, 1.0) for s in pub.plant.states}


def test_pvtol_plant_is_their_map_exactly() -> None:
    """The plant's exact map is their step with m g/2 added to each input: at the hover
    (u = 0) the origin is an exact fixed point."""
    plant = load_published("yang2024-pvtol").plant
    x, y, th, xd, yd, thd, u1, u2 = sp.symbols("x y theta x_dot y_dot theta_dot u1 u2")
    m, inertia, g, arm, dt = (sp.Rational(v) for v in ("4", "0.0475", "9.8", "0.25", "0.05"))
    t1, t2 = u1 + m * g / 2, u2 + m * g / 2
    theirs = [x + dt * (xd * sp.cos(th) - yd * sp.sin(th)),
              y + dt * (xd * sp.sin(th) + yd * sp.cos(th)), th + dt * thd,
              xd + dt * (yd * thd - g * sp.sin(th)),
              yd + dt * (-xd * thd - g * sp.cos(th) + (t1 + t2) / m),
              thd + dt * (t1 - t2) * arm / inertia]
    assert all(sp.simplify(a - b) == 0 for a, b in zip(plant.dynamics, theirs, strict=True))
    zero = {s: 0 for s in (x, y, th, xd, yd, thd, u1, u2)}
    assert [e.subs(zero) for e in plant.dynamics] == [0] * 6
    assert plant.input_saturation == ((-19.6, 19.6), (-19.6, 19.6))


def test_pvtol_controller_has_biases_and_is_centred() -> None:
    model = load_controller("yang2024-pvtol")
    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    assert [tuple(m.weight.shape) for m in lin] == [(8, 6), (2, 8), (2, 2)]
    assert all(bool((m.bias != 0).any()) for m in lin)
    with torch.no_grad():
        assert torch.max(torch.abs(model(torch.zeros(1, 6, dtype=torch.float64)))) <= 1e-15
