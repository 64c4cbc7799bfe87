"""Published neural-network controllers for head-to-head comparisons.

The weights live in ``certify/data/<name>/`` with their MIT licences and sources
(``certify/data/README.md``). Each loader rebuilds the controller as an
``nn.Sequential`` in float64 that :func:`certify.export` understands.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

__all__ = ["CONTROLLERS", "PUBLISHED", "NeuralLyapunov", "Published", "Quadratic",
           "load_controller", "load_published"]

CONTROLLERS = ("yin2021-pendulum", "nfl-veripy-double-integrator", "paper-pendulum-tanh",
               "paper-pendulum-rtanh", "paper-pendulum-rtanh-swap", "yang2024-pendulum",
               "nlc-cartpole", "yang2024-pvtol")
PUBLISHED = ("yang2024-pendulum", "nlc-cartpole", "yang2024-pvtol")
_DATA = Path(__file__).parent.parent / "data"


def _csv(name: str, file: str) -> torch.Tensor:
    arr = np.loadtxt(_DATA / name / file, delimiter=",", dtype=np.float64, ndmin=2)
    return torch.from_numpy(arr)


def _linear(weight: torch.Tensor, bias: torch.Tensor | None) -> nn.Linear:
    layer = nn.Linear(weight.shape[1], weight.shape[0], bias=bias is not None, dtype=torch.float64)
    with torch.no_grad():
        layer.weight.copy_(weight)
        if bias is not None:
            layer.bias.copy_(bias.reshape(-1))
    return layer


def load_controller(name: str) -> nn.Sequential:
    """The controller ``name`` (one of :data:`CONTROLLERS`) as an ``nn.Sequential``.

    - ``"yin2021-pendulum"``: u = sat₀.₇(W3 tanh(W2 tanh(W1 x))), no biases (Yin et al. 2022).
    - ``"nfl-veripy-double-integrator"``: u = clip(W3 relu(W2 relu(W1 x + b1) + b2) + b3, −1, 1)
      (Everett et al. 2021).
    - ``"yang2024-pendulum"``: u = net(x) − net(0), net a ReLU 2-8-8-8-1 network with
      biases (Yang et al. 2024); net(0) is the float64 value, subtracted by a last
      ``nn.Linear(1, 1)`` of weight 1 (so the forward is their float64 forward bit for
      bit; π(0) is 0 up to that rounding). The plant clamps u to ±6
      (:func:`load_published`).
    - ``"yang2024-pvtol"``: u = net(x) − net(0), net a ReLU 6-8-2 network with biases
      (Yang et al. 2024, the planar quadrotor), subtracted as for the pendulum; u is the
      thrusts' deviation from the hover m g/2 = 19.6, which the plant adds and clamps to
      ±19.6 (their clamp(net(x) − net(0) + 19.6, 0, 39.2); :func:`certify.loops.plants.pvtol`).
    - ``"nlc-cartpole"``: F = K z, no bias (the earlier method's cart-pole baseline in Yang
      et al.'s repository); the plant clamps F to ±30.
    - ``"paper-pendulum-tanh"`` / ``"paper-pendulum-rtanh"``: the 5-layer × 5-neuron tanh
      controller of the paper's pendulum and its Rtanh twin, trained the same way by
      ``examples/train_pendulum.py``; ``"paper-pendulum-rtanh-swap"``: the tanh weights with
      tanh replaced by Rtanh. No biases; the plant saturates u at ±1
      (``certify.loops.plants.pendulum()``).
    """
    if name == "yin2021-pendulum":
        w = [_csv(name, f"W{i}.csv") for i in (1, 2, 3)]
        return nn.Sequential(
            _linear(w[0], None), nn.Tanh(), _linear(w[1], None), nn.Tanh(),
            _linear(w[2], None), nn.Hardtanh(-0.7, 0.7),
        )
    if name == "nfl-veripy-double-integrator":
        w = [_csv(name, f"W{i}.csv") for i in (1, 2, 3)]
        b = [_csv(name, f"b{i}.csv") for i in (1, 2, 3)]
        return nn.Sequential(
            _linear(w[0], b[0]), nn.ReLU(), _linear(w[1], b[1]), nn.ReLU(),
            _linear(w[2], b[2]), nn.Hardtanh(-1.0, 1.0),
        )
    if name.startswith("paper-pendulum-"):
        return _paper_pendulum(name.removeprefix("paper-pendulum-"))
    if name == "yang2024-pendulum":
        return _centred(_relu_net(name, "ctrl", 4, nn.ReLU))
    if name == "yang2024-pvtol":
        return _centred(_relu_net(name, "ctrl", 2, nn.ReLU))
    if name == "nlc-cartpole":
        return nn.Sequential(_linear(_csv(name, "K.csv"), None)).eval()
    raise KeyError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")


def _paper_pendulum(kind: str) -> nn.Sequential:
    from torch_ratnn import Rtanh

    if kind not in ("tanh", "rtanh", "rtanh-swap"):
        raise KeyError(f"unknown controller 'paper-pendulum-{kind}'; available: "
                       f"{', '.join(CONTROLLERS)}")
    act = nn.Tanh if kind == "tanh" else Rtanh
    mods: list[nn.Module] = []
    for i in range(5):
        mods += [nn.Linear(2 if i == 0 else 5, 5, bias=False, dtype=torch.float64), act()]
    mods.append(nn.Linear(5, 1, bias=False, dtype=torch.float64))
    net = nn.Sequential(*mods)
    file = "tanh.pt" if kind != "rtanh" else "rtanh.pt"
    net.load_state_dict(torch.load(_DATA / "paper-pendulum" / file, weights_only=True))
    return net.eval()


def _relu_net(name: str, prefix: str, layers: int, act: type[nn.Module],
              **kw: float) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i in range(1, layers + 1):
        mods.append(_linear(_csv(name, f"{prefix}_W{i}.csv"), _csv(name, f"{prefix}_b{i}.csv")))
        if i < layers:
            mods.append(act(**kw))
    return nn.Sequential(*mods).eval()


def _centred(net: nn.Sequential) -> nn.Sequential:
    """net(x) − net(0) as one ``nn.Sequential``: net, then x ↦ 1·x − fl(net(0))."""
    with torch.no_grad():
        c = net(torch.zeros(1, net[0].in_features, dtype=torch.float64))[0]
    k = len(c)
    shift = _linear(torch.eye(k, dtype=torch.float64), -c)
    return nn.Sequential(*net, shift).eval()


class NeuralLyapunov(nn.Module):
    """V(x) = |φ(x) − φ(0)| + ‖M x‖₁ with M = εI + RᵀR (Yang et al. 2024, their
    ``NeuralNetworkLyapunov`` with ``absolute_output`` and ``V_psd_form="L1"``). M is
    formed once in float64 (``psd.weight`` = Mᵀ); V is this function of the float64
    weights, which :meth:`enclosure` bounds on boxes (``RefineOptions(candidate=V)``)."""

    def __init__(self, phi: nn.Sequential, R: torch.Tensor, eps: float):
        super().__init__()
        self.phi = phi
        n = R.shape[1]
        M = eps * torch.eye(n, dtype=torch.float64) + R.transpose(0, 1) @ R
        self.psd = _linear(M.T.contiguous(), None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = self.phi(x) - self.phi(torch.zeros_like(x[:1]))
        return t.abs() + self.psd(x).abs().sum(dim=-1, keepdim=True)

    def enclosure(self, x):
        """The enclosure of V on the boxes of ``x`` (:class:`certify.bounds.batched.
        Enclosure`, values (N, n)), one value per box."""
        from certify.bounds.batched import Enclosure, network_enclosure

        zero = np.zeros((1, x.lo.shape[-1]))
        c = network_enclosure(self.phi, Enclosure.boxes(zero, zero, gradient=False))
        phi = network_enclosure(self.phi, x)[0]
        v = (phi - phi.constant_like(float(c.lo[0, 0]), float(c.hi[0, 0]))).abs()
        a = network_enclosure(self.psd, x)
        for k in range(a.lo.shape[-1]):
            v = v + a[k].abs()
        return v


class Quadratic(nn.Module):
    """V(x) = xᵀ M x with M = εI + RᵀR (Yang et al. 2024, their
    ``NeuralNetworkQuadraticLyapunov``), M formed once in float64; :meth:`polynomial` is
    the same V with the float64 entries of M read exactly."""

    def __init__(self, R: torch.Tensor, eps: float):
        super().__init__()
        n = R.shape[1]
        self.register_buffer("M", eps * torch.eye(n, dtype=torch.float64)
                             + R.transpose(0, 1) @ R)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sum(x * (x @ self.M), dim=-1, keepdim=True)

    def polynomial(self, states: tuple[str, ...]):
        """V as a :class:`certify.poly.polynomial.Polynomial` over ``states``."""
        from certify.poly.polynomial import variables

        M = self.M.numpy()
        z = variables(states)
        return sum((z[i] * z[j] * float(M[i, j]) for i in range(len(z)) for j in range(len(z))),
                   z[0] * 0.0)


@dataclass
class Published:
    """A published closed loop: the controller, the plant, the authors' Lyapunov function and
    level (their verified set is {V ≤ level} ∩ box), and the box."""

    model: nn.Sequential
    plant: object
    lyapunov: nn.Module
    level: float
    box: dict[str, tuple[float, float]]


def load_published(name: str) -> Published:
    """The published loop ``name`` (one of :data:`PUBLISHED`; ``certify/data/README.md``).

    - ``"yang2024-pendulum"``: Yang, Dai, Shi, Hsieh, Tedrake & Zhang (ICML 2024), state
      feedback: their controller (:func:`load_controller`), ``plants.yang_pendulum()``,
      their V (LeakyReLU(0.01) 2-16-16-8-1 φ, R 3×2, ε = 0.01) with level 672 on
      [−12, 12]².
    - ``"nlc-cartpole"``: ``plants.cartpole()`` with F = K z, their V a ReLU 4-32-32-1
      ``nn.Sequential`` without biases, level 4.915 on [−1, 1]⁴ (their verification leaves
      out the hole |zᵢ| < 0.1).
    - ``"yang2024-pvtol"``: their controller (:func:`load_controller`), ``plants.pvtol()``,
      their V = xᵀ(0.01 I + RᵀR)x (R 6×6) as a :class:`Quadratic` module, level 0.64410400390625
      (their verification's value) on [−1, 1]⁶.
    """
    from certify.loops import plants

    if name == "yang2024-pendulum":
        phi = _relu_net(name, "lyap", 4, nn.LeakyReLU, negative_slope=0.01)
        V = NeuralLyapunov(phi, _csv(name, "lyap_R.csv"), 0.01).eval()
        return Published(load_controller(name), plants.yang_pendulum(), V, 672.0,
                         {"theta": (-12.0, 12.0), "omega": (-12.0, 12.0)})
    if name == "nlc-cartpole":
        mods: list[nn.Module] = []
        for i in (1, 2, 3):
            mods += [_linear(_csv(name, f"lyap_W{i}.csv"), None)] + [nn.ReLU()] * (i < 3)
        box = {s: (-1.0, 1.0) for s in ("x", "x_dot", "theta", "theta_dot")}
        return Published(load_controller(name), plants.cartpole(), nn.Sequential(*mods).eval(),
                         4.915, box)
    if name == "yang2024-pvtol":
        V = Quadratic(_csv(name, "lyap_R.csv"), 0.01).eval()
        box = {s: (-1.0, 1.0) for s in ("x", "y", "theta", "x_dot", "y_dot", "theta_dot")}
        return Published(load_controller(name), plants.pvtol(), V, 0.64410400390625, box)
    raise KeyError(f"unknown published loop {name!r}; available: {', '.join(PUBLISHED)}")
