"""Rounded constraints of an exported network keep vanishing at its equilibrium: a constant
slack, however small, would put a kernel on every Lyapunov program's Gram matrices there
(docs/export.md, "Composed data")."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import certify
import torch_ratnn


def _at_zero(p: certify.Polynomial) -> float:
    return float(np.asarray(p(np.zeros((1, len(p.vars))))).ravel()[0]) if p.vars else \
        float(p.coeffs.sum())


@pytest.mark.parametrize("act", [nn.Tanh, torch_ratnn.Rtanh])
def test_constraints_vanish_at_the_equilibrium(act) -> None:
    """Bias-free weights that are not dyadic: every product of them is rounded. Sector and
    rounded constraints (all but tanh's bands, which do not vanish anywhere) are 0 at 0."""
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 4, bias=False), act(), nn.Linear(4, 3, bias=False), act(),
                        nn.Linear(3, 1, bias=False)).double()
    S = certify.export(net, [(-1, 1), (-1, 2)])
    checked = 0
    for g, label in zip(S.inequalities, S.inequality_labels, strict=True):
        if "band" not in label:
            assert _at_zero(g) == 0.0, label
            checked += 1
    for h, label in zip(S.equalities, S.equality_labels, strict=True):
        assert _at_zero(h) == 0.0, label
        checked += 1
    assert checked >= 7
