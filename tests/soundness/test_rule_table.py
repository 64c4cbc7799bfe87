"""The one operator table (certify.bounds.rules; docs/soundness.md): every module type
the library knows, in every mode, and every path (export, interval bounds, reach's linear
bounds, refinement's enclosure, the exact equilibrium evaluation, the controller's affine
piece) accepts exactly the
types the table gives a rule in its mode — so no path bounds a type another does not
know. Each rule is checked against the module's own forward pass at dense samples, and
the exact rule against exact arithmetic."""

from __future__ import annotations

from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from torch import nn

import certify
import certify.encode  # noqa: F401  (the encodings' rows)
from certify.bounds.batched import Enclosure, network_enclosure
from certify.bounds.interval import interval_bounds
from certify.bounds.linear import linear_bounds
from certify.bounds.rules import table
from certify.bounds.rules.exact import NotExact, pi_at
from certify.errors import InvalidParameterError, UnsupportedModuleError
from certify.roa.refine.affine_piece import affine_piece
from torch_ratnn import (
    IReLU,
    PadeActivation,
    RationalActivation,
    RationalLayer,
    RefinedRationalController,
    Rsig,
    Rtanh,
)

BOX = [(-0.7, 0.4), (0.1, 0.9)]


def _bn() -> nn.BatchNorm1d:
    m = nn.BatchNorm1d(2, dtype=torch.float64)
    with torch.no_grad():
        m.running_mean.copy_(torch.tensor([0.1, -0.2]))
        m.running_var.copy_(torch.tensor([0.5, 2.0]))
    return m.eval()


FACTORIES = {
    nn.Linear: lambda: nn.Linear(2, 2, dtype=torch.float64),
    nn.Identity: nn.Identity,
    nn.Dropout: lambda: nn.Dropout(0.3).eval(),
    nn.Flatten: nn.Flatten,
    nn.LeakyReLU: lambda: nn.LeakyReLU(-0.5),
    nn.BatchNorm1d: _bn,
    nn.ReLU: nn.ReLU,
    nn.Hardtanh: lambda: nn.Hardtanh(-0.5, 0.7),
    nn.ReLU6: nn.ReLU6,
    nn.Tanh: nn.Tanh,
    nn.Sigmoid: nn.Sigmoid,
    Rtanh: Rtanh,
    Rsig: Rsig,
    IReLU: IReLU,
    PadeActivation: lambda: PadeActivation(dtype=torch.float64),
    RationalActivation: lambda: RationalActivation(dtype=torch.float64),
    RationalLayer: lambda: RationalLayer(2, 2, 2, 2, dtype=torch.float64),
    RefinedRationalController: lambda: RefinedRationalController(2, 2, 3, 2, 2,
                                                                 dtype=torch.float64),
}
"""One instance of every type in the table (a new row needs a line here)."""

PATHS = {
    "encoding": lambda net: certify.export(net, BOX),
    "interval": lambda net: interval_bounds(net, BOX),
    "reach": lambda net: linear_bounds(net, BOX),
    "enclosure": lambda net: network_enclosure(
        net, Enclosure.boxes(np.array([[a for a, _ in BOX]]), np.array([[b for _, b in BOX]]))),
    "exact": lambda net: pi_at(net, [0, 0]),
    "piece": lambda net: affine_piece(net, SimpleNamespace(states=("a", "b"), inputs=("u", "v"),
                                                           input_saturation=None)),
}
MODE = {"encoding": "encoding", "interval": "interval", "reach": "interval",
        "enclosure": "enclosure", "exact": "exact", "piece": "piece"}


def _accepts(path: str, net: nn.Module) -> bool:
    try:
        PATHS[path](net)
    except UnsupportedModuleError:
        return False
    return True


def test_every_type_in_the_table_has_an_instance_here():
    """The library's own rules (a user's ``register_encoding``, e.g. by a docs example run in
    the same process, adds types of its own)."""
    ours = ("torch", "torch_ratnn", "certify")
    own = {t for t in table._RULES if t.__module__.split(".")[0] in ours}
    assert set(FACTORIES) == own


@pytest.mark.parametrize("path", sorted(PATHS))
@pytest.mark.parametrize("module_type", sorted(FACTORIES, key=lambda t: t.__qualname__),
                         ids=lambda t: t.__qualname__)
def test_each_path_knows_exactly_the_types_the_table_knows(path, module_type):
    net = nn.Sequential(nn.Identity(), FACTORIES[module_type]())
    has = getattr(table.rule(module_type), MODE[path]) is not None
    assert _accepts(path, net) == has, (path, module_type, has)


def test_the_modes_nest():
    """Export, interval bounds and reach know the same types; refinement's enclosure a
    subset of them; every type refinement bounds has an exact rule (its equilibrium check)
    and interval bounds; the affine piece's types are a subset of refinement's."""
    assert table.known("encoding") == table.known("interval")
    assert table.known("enclosure") <= table.known("interval")
    assert table.known("enclosure") <= table.known("exact")
    assert table.known("relaxation") <= table.known("interval")
    assert table.known("piece") <= table.known("enclosure")


class Square(nn.Module):
    def forward(self, x):
        return x * x


@pytest.mark.parametrize("path", sorted(PATHS))
@pytest.mark.parametrize("bad", [Square(), nn.GELU(), nn.Dropout(0.5),
                                 nn.BatchNorm1d(2, dtype=torch.float64)],
                         ids=["user module", "GELU", "Dropout (train)", "BatchNorm (train)"])
def test_unknown_or_training_modules_are_refused_everywhere_naming_them(path, bad):
    net = nn.Sequential(nn.Linear(2, 2, dtype=torch.float64), bad)
    with pytest.raises(UnsupportedModuleError, match=r"model\[1\]"):
        PATHS[path](net)


def test_odd_hardtanh_limits_are_refused_everywhere():
    m = nn.Hardtanh(0.0, 1.0)
    m.min_val = m.max_val = 0.5  # torch checks the limits only when constructing
    for path in PATHS:
        with pytest.raises(InvalidParameterError, match=r"model\[0\].*min_val < max_val"):
            PATHS[path](nn.Sequential(m))


# ---------------------------------------------------------------- each rule against samples


def _module(kind: str, p: float, q: float) -> nn.Module:
    if kind == "leaky":
        return nn.LeakyReLU(p)
    if kind == "hardtanh":
        return nn.Hardtanh(min(p, q), max(p, q) + 1e-3)
    return {"relu": nn.ReLU(), "relu6": nn.ReLU6(), "tanh": nn.Tanh(), "sigmoid": nn.Sigmoid(),
            "rtanh": Rtanh(), "identity": nn.Identity(), "dropout": nn.Dropout(0.4).eval()}[kind]


KINDS = ["leaky", "hardtanh", "relu", "relu6", "tanh", "sigmoid", "rtanh", "identity",
         "dropout"]


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(st.sampled_from(KINDS), st.floats(-3, 3), st.floats(-3, 3), st.floats(-4, 4),
       st.floats(0, 3))
@example("leaky", -1.0, 0.0, 0.5, 0.1)  # the inverted interval of issue 28
@example("hardtanh", 0.6, 1.0, -0.2, 0.4)
def test_enclosure_interval_and_exact_rules_hold_the_forward_pass(kind, p, q, c, w):
    m = _module(kind, p, q)
    lo, hi = c - w, c + w
    v = torch.linspace(lo, hi, 801, dtype=torch.float64)[:, None]
    f = m(v).detach().numpy()[:, 0]
    e = network_enclosure(nn.Sequential(m), Enclosure.boxes(np.array([[lo]]), np.array([[hi]])))
    assert e.lo[0, 0] <= f.min() and f.max() <= e.hi[0, 0]
    rec = interval_bounds(nn.Sequential(m), [(lo, hi)])[-1].post
    assert rec[0][0] <= f.min() and f.max() <= rec[1][0]
    if w > 1e-6:  # the derivative's interval holds every difference quotient
        dq = np.diff(f) / np.diff(v.numpy()[:, 0])
        assert np.all(dq >= e.glo[0, 0, 0] - 1e-9) and np.all(dq <= e.ghi[0, 0, 0] + 1e-9)
    for z in (Fraction(lo), Fraction(c), Fraction(hi)):
        try:
            exact = pi_at(nn.Sequential(m), [z])[0]
        except NotExact:
            assert kind in ("tanh", "sigmoid") and z != 0
            continue
        ref = float(m(torch.tensor([[float(z)]], dtype=torch.float64))[0, 0])
        assert abs(float(exact) - ref) <= 1e-12 * (1 + abs(ref))


RATIONAL = {
    "Pade": lambda: PadeActivation(dtype=torch.float64),
    "Pade per channel": lambda: PadeActivation(num_channels=2, dtype=torch.float64),
    "RationalActivation": lambda: RationalActivation(num_channels=2, dtype=torch.float64),
    "RationalLayer sos": lambda: RationalLayer(2, 2, 3, 2, dtype=torch.float64),
    "RationalLayer free": lambda: RationalLayer(2, 2, 2, 2, denominator="free",
                                                dtype=torch.float64),
    "refined sos": lambda: RefinedRationalController(2, 1, [3, 2], 2, 2, dtype=torch.float64),
    "refined free": lambda: RefinedRationalController(2, 2, 3, 1, 2, denominator="free",
                                                      dtype=torch.float64),
}


@pytest.mark.parametrize("name", sorted(RATIONAL))
def test_the_exact_rules_of_the_rational_modules_hold_their_forward_pass(name):
    """The exact value at rational points (the coefficients' float64 values as exact
    numbers) agrees with torch's float64 forward pass to rounding, and lies in the interval
    rule's bounds of a small box around the point."""
    torch.manual_seed(7)
    m = RATIONAL[name]()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.2 * torch.randn_like(p))
    rng = np.random.default_rng(3)
    for z in rng.uniform(-1.5, 1.5, (20, 2)):
        exact = [float(c) for c in pi_at(m, [Fraction(float(c)) for c in z])]
        ref = m(torch.tensor(z[None], dtype=torch.float64))[0].detach().numpy()
        assert np.allclose(exact, ref, rtol=1e-12, atol=1e-12), (z, exact, ref)
        post = interval_bounds(m, [(c - 1e-3, c + 1e-3) for c in z])[-1].post
        assert np.all(post[0] <= exact) and np.all(exact <= post[1])
