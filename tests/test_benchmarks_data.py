"""The published controllers load with the shapes their sources state."""

import pytest
import torch

from certify.benchmarks import CONTROLLERS, load_controller


def test_yin2021_pendulum_shapes_and_saturation() -> None:
    model = load_controller("yin2021-pendulum")
    assert [m.weight.shape for m in model if isinstance(m, torch.nn.Linear)] == [
        (32, 2), (32, 32), (1, 32)
    ]
    u = model(torch.randn(1000, 2, dtype=torch.float64) * 10)
    assert u.abs().max() <= 0.7 + 1e-12
    assert model(torch.zeros(1, 2, dtype=torch.float64)).item() == 0.0  # no biases


def test_double_integrator_shapes() -> None:
    model = load_controller("nfl-veripy-double-integrator")
    linears = [m for m in model if isinstance(m, torch.nn.Linear)]
    assert [m.weight.shape for m in linears] == [(10, 2), (5, 10), (1, 5)]
    assert all(m.bias is not None for m in linears)
    assert model(torch.randn(100, 2, dtype=torch.float64) * 5).abs().max() <= 1.0


def test_unknown_name_lists_choices() -> None:
    with pytest.raises(KeyError, match=CONTROLLERS[0]):
        load_controller("nope")
