"""The controller's affine piece at the equilibrium (certify.roa.refine.affine_piece):
u = K z + c on the polytope of the phases at z* = 0, checked against torch's forward."""

import numpy as np
import pytest
import torch
from torch import nn

from certify.benchmarks import load_published
from certify.errors import UnsupportedModuleError
from certify.loops.plant import Plant
from certify.roa.refine.affine_piece import affine_piece, piece_or_reason


def _plant(n: int, m: int, saturation=None) -> Plant:
    import sympy

    z = sympy.symbols(" ".join(f"z{i}" for i in range(n)))
    u = sympy.symbols(" ".join(f"u{j}" for j in range(m)))
    z, u = (z if n > 1 else (z,)), (u if m > 1 else (u,))
    dyn = [z[i] + u[i % m] / 10 for i in range(n)]
    return Plant(z, u, dyn, time="discrete", region={str(v): (-1.0, 1.0) for v in z},
                 input_saturation=saturation)


def _net(seed: int, act: nn.Module, sizes=(3, 8, 8, 2)) -> nn.Sequential:
    torch.manual_seed(seed)
    mods: list[nn.Module] = []
    for a, b in zip(sizes, sizes[1:], strict=False):
        mods += [nn.Linear(a, b, dtype=torch.float64), act]
    return nn.Sequential(*mods[:-1]).eval()


def _inside(piece, z: np.ndarray) -> np.ndarray:
    W = np.array([[float(v) for v in w] for w, _, _ in piece.faces])
    b = np.array([float(v) for _, v, _ in piece.faces])
    return np.all(z @ W.T + b >= 0, axis=1)


def _check(model, piece, saturation=None) -> float:
    z = np.random.default_rng(0).uniform(-1, 1, (20_000, len(piece.K[0])))
    inside = _inside(piece, z)
    assert inside.sum() > 100  # the polytope has interior around the origin
    with torch.no_grad():
        u = model(torch.from_numpy(z)).numpy()
    if saturation is not None:
        u = np.clip(u, *np.array(saturation).T)
    K = np.array([[float(v) for v in row] for row in piece.K])
    c = np.array([float(v) for v in piece.c])
    err = np.abs(u[inside] - (z[inside] @ K.T + c)).max()
    assert err < 1e-12
    return float(np.abs(u[~inside] - (z[~inside] @ K.T + c)).max())


def test_relu_network_is_its_affine_piece_inside_the_polytope_only():
    model = _net(1, nn.ReLU())
    piece = affine_piece(model, _plant(3, 2))
    assert not isinstance(piece, str)
    assert _check(model, piece) > 1e-3  # outside, another piece of the network


def test_leaky_relu_and_hardtanh_and_saturation():
    model = nn.Sequential(*_net(2, nn.LeakyReLU(0.1)), nn.Hardtanh(-0.3, 0.3))
    sat = ((-0.2, 0.2), (-0.25, 0.25))
    piece = affine_piece(model, _plant(3, 2, sat))
    assert not isinstance(piece, str)
    _check(model, piece, sat)


def test_a_unit_past_a_clamp_at_the_equilibrium_is_constant():
    lin = nn.Linear(2, 1, dtype=torch.float64)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0, -2.0]]))
        lin.bias.fill_(0.5)
    model = nn.Sequential(lin, nn.Hardtanh(-0.25, 0.25))
    piece = affine_piece(model, _plant(2, 1))
    assert piece.K == ((0, 0),) and piece.c == (0.25,)
    _check(model, piece)


def test_refusals_name_the_module():
    model = nn.Sequential(nn.Linear(2, 4, dtype=torch.float64), nn.Tanh(),
                          nn.Linear(4, 1, dtype=torch.float64))
    with pytest.raises(UnsupportedModuleError, match=r"model\[1\] \(nn.Tanh\) has no affine"):
        affine_piece(model, _plant(2, 1))
    assert "model[1] (nn.Tanh) has no affine piece" in piece_or_reason(model, _plant(2, 1))
    kink = nn.Sequential(nn.Linear(2, 2, bias=False, dtype=torch.float64), nn.ReLU(),
                         nn.Linear(2, 1, dtype=torch.float64))
    assert "model[1] (nn.ReLU) unit 0 is at its kink" in affine_piece(kink, _plant(2, 1))
    assert "2 outputs for the plant's 1 inputs" in affine_piece(_net(3, nn.ReLU(), (2, 4, 2)),
                                                               _plant(2, 1))


def test_published_pvtol_controller():
    pub = load_published("yang2024-pvtol")
    piece = affine_piece(pub.model, pub.plant)
    assert not isinstance(piece, str)
    assert piece.c == (0, 0)  # u(0) = net(0) − fl(net(0)) = 0 exactly
    assert len(piece.faces) == 8 + 2 * 2  # eight ReLU units, two thrust clamps
    _check(pub.model, piece, pub.plant.input_saturation)


def test_rules_come_from_the_operator_table_by_exact_type():
    """A subclass that changes forward is never taken for its parent (it has no rule in the
    table's "piece" mode), and a training-mode Dropout is refused by the table's check."""

    class DoubledReLU(nn.ReLU):
        def forward(self, x):
            return 2 * super().forward(x)

    model = _net(4, DoubledReLU(), (2, 4, 1))
    with pytest.raises(UnsupportedModuleError, match="DoubledReLU\\) has no affine piece"):
        affine_piece(model, _plant(2, 1))
    drop = nn.Sequential(*_net(4, nn.ReLU(), (2, 4, 1)), nn.Dropout(0.5)).train()
    assert "training mode" in piece_or_reason(drop, _plant(2, 1))
