"""Models as users write them (issue 12, item 2): nn.Module subclasses traced by torch.fx,
Dropout/Identity/Flatten in eval mode, LeakyReLU, Hardtanh with any limits and
torch.compile'd modules."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_export_helpers import assert_satisfies, sample_box, trace
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.encode import export
from certify.errors import UnsupportedModuleError
from torch_ratnn import Rtanh
from torch_ratnn import functional as RF

BOX = [(-1.0, 1.0), (-0.5, 2.0)]


class Controller(nn.Module):
    """A controller as people write it: layers as attributes, functional activations."""

    def __init__(self) -> None:
        super().__init__()
        self.fc1, self.fc2, self.out = nn.Linear(2, 4), nn.Linear(4, 3), nn.Linear(3, 1)
        self.act = Rtanh()
        self.drop = nn.Dropout(0.2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.tanh(self.fc1(x))
        x = self.drop(F.relu(self.fc2(x)))
        return F.hardtanh(self.act(self.out(x)), -0.7, 0.7)


def as_sequential(c: Controller) -> nn.Sequential:
    return nn.Sequential(c.fc1, nn.Tanh(), c.fc2, nn.ReLU(), nn.Identity(), c.out, Rtanh(),
                         nn.Hardtanh(-0.7, 0.7))


def check(model: nn.Module, reference: nn.Sequential, box=BOX) -> None:
    s = export(model, box)
    assert s == export(reference, box)
    values, _ = trace(reference, s.input_vars, sample_box(box, 60, 0))
    assert_satisfies(s, values)


def test_traced_module_exports_like_its_sequential():
    torch.manual_seed(0)
    c = Controller().double().eval()
    check(c, as_sequential(c))


def test_methods_flatten_and_torch_ratnn_functions_are_traced():
    class Net(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.a, self.b = nn.Linear(2, 3), nn.Linear(3, 2)

        def forward(self, x):
            return RF.rsig(self.b(torch.flatten(self.a(x).tanh(), 1)))

    torch.manual_seed(1)
    net = Net().double()
    from torch_ratnn import Rsig

    check(net, nn.Sequential(net.a, nn.Tanh(), nn.Flatten(), net.b, Rsig()))


def test_custom_blocks_inside_a_sequential():
    torch.manual_seed(2)
    c = Controller().double().eval()
    outer = nn.Sequential(nn.Identity(), c)
    check(outer, nn.Sequential(nn.Identity(), as_sequential(c)))


@pytest.mark.slow  # importing torch._dynamo takes ~30 s on a shared 2-core machine
def test_compiled_modules_export_through_their_original_module():
    torch.manual_seed(2)
    c = Controller().double().eval()
    check(torch.compile(c), as_sequential(c))


def test_unsupported_nodes_are_named():
    class Residual(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.fc = nn.Linear(2, 2)

        def forward(self, x):
            return x + torch.tanh(self.fc(x))

    class Sine(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.fc = nn.Linear(2, 2)

        def forward(self, x):
            return torch.sin(self.fc(x))

    with pytest.raises(UnsupportedModuleError, match=r"node 'add'.*not a step of a chain"):
        export(Residual().double(), BOX)
    with pytest.raises(UnsupportedModuleError, match=r"node 'sin'.*no semi-algebraic encoding"):
        export(Sine().double(), BOX)
    with pytest.raises(UnsupportedModuleError, match="training mode"):
        export(nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5)).double(), BOX)
    export(nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5)).double().eval(), BOX)


@pytest.mark.parametrize("slope", [0.01, 0.2, 0.5, 1.0, -0.3, 2.5])
def test_leaky_relu_is_exact(slope):
    torch.manual_seed(3)
    model = nn.Sequential(nn.Linear(2, 3), nn.LeakyReLU(slope), nn.Linear(3, 1)).double()
    s = export(model, BOX)
    values, io = trace(model, s.input_vars, sample_box(BOX, 80, 1))
    assert_satisfies(s, values)
    lo, hi = s.boxes[s.output_vars[0]]
    assert lo <= io[-1][1].min() and io[-1][1].max() <= hi
    # the fibre is the forward pass: φ is pinned by the complementarity (or the parts)
    labels = " ".join(s.equality_labels)
    assert "LeakyReLU" in labels


@pytest.mark.parametrize("limits", [(-0.7, 0.7), (0.5, 3.0), (-3.0, -1.0), (-1e-3, 2.0)])
def test_hardtanh_with_any_limits(limits):
    torch.manual_seed(4)
    model = nn.Sequential(nn.Linear(2, 2), nn.Hardtanh(*limits)).double()
    s = export(model, BOX)
    values, io = trace(model, s.input_vars, sample_box(BOX, 80, 2))
    assert_satisfies(s, values)
    (_, rec) = interval_bounds(model, BOX)
    assert np.all(rec.post[0] >= limits[0]) and np.all(rec.post[1] <= limits[1])
    assert np.all(rec.post[0] <= io[-1][1].min(axis=0))
    assert np.all(io[-1][1].max(axis=0) <= rec.post[1])
