"""Forward-mode autodiff of every activation and layer: ``torch.autograd.forward_ad``,
``torch.func.jvp``, ``jacfwd`` and ``hessian``, against central finite differences in
float64 (and against reverse mode)."""

from __future__ import annotations

import pytest
import torch
import torch.autograd.forward_ad as fwAD
from torch.func import functional_call, hessian, jacfwd, jacrev, jvp

import torch_ratnn as tr

MODULES = {
    "Rtanh": lambda: tr.Rtanh(),
    "Rsig": lambda: tr.Rsig(),
    "IReLU": lambda: tr.IReLU(),
    "PadeActivation": lambda: tr.PadeActivation(init="tanh"),
    "PadeActivation-channels": lambda: tr.PadeActivation(num_channels=3),
    "RationalActivation": lambda: tr.RationalActivation(),
    "RationalActivation-channels": lambda: tr.RationalActivation(num_channels=3),
    "RationalLayer": lambda: tr.RationalLayer(3, 2, 2, 2),
    "RationalLayer-free": lambda: tr.RationalLayer(3, 2, 2, 2, denominator="free"),
    "RefinedRationalController": lambda: tr.RefinedRationalController(3, 1, 2, 2, 2),
}
PARAMETRISED = [n for n in MODULES if n not in ("Rtanh", "Rsig", "IReLU")]
"""The modules with trainable coefficients (Rtanh, Rsig and IReLU have none)."""
EPS = 1e-6


def make(name: str) -> torch.nn.Module:
    torch.manual_seed(0)
    module = MODULES[name]().double()
    with torch.no_grad():  # move the coefficients off their symmetric initialisation
        for p in module.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return module


def point() -> torch.Tensor:
    return torch.tensor([[0.3, -1.2, 2.1], [-0.7, 0.4, 1.5]], dtype=torch.float64)


def central(f, x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return (f(x + EPS * v) - f(x - EPS * v)) / (2 * EPS)


@pytest.mark.parametrize("name", MODULES)
def test_forward_ad_dual_numbers_match_finite_differences(name: str) -> None:
    m, x = make(name), point()
    v = torch.randn_like(x, generator=torch.Generator().manual_seed(1))
    with fwAD.dual_level():
        out = m(fwAD.make_dual(x, v))
        tangent = fwAD.unpack_dual(out).tangent
    with torch.no_grad():
        expected = central(m, x, v)
    torch.testing.assert_close(tangent, expected, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", PARAMETRISED)
def test_jvp_in_the_parameters_matches_finite_differences(name: str) -> None:
    m, x = make(name), point()
    params = {k: p.detach() for k, p in m.named_parameters()}
    assert params
    gen = torch.Generator().manual_seed(2)
    tangents = {k: torch.randn(p.shape, dtype=p.dtype, generator=gen) for k, p in params.items()}
    _, tangent = jvp(lambda p: functional_call(m, p, (x,)), (params,), (tangents,))
    with torch.no_grad():
        plus = functional_call(m, {k: p + EPS * tangents[k] for k, p in params.items()}, (x,))
        minus = functional_call(m, {k: p - EPS * tangents[k] for k, p in params.items()}, (x,))
    torch.testing.assert_close(tangent, (plus - minus) / (2 * EPS), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", MODULES)
def test_jacfwd_and_hessian_agree_with_reverse_mode(name: str) -> None:
    m, x = make(name), point()[0]
    torch.testing.assert_close(jacfwd(m)(x), jacrev(m)(x))

    def f(z: torch.Tensor) -> torch.Tensor:
        return m(z).sum()

    h = hessian(f)(x)
    torch.testing.assert_close(h, jacrev(jacrev(f))(x))
    g = torch.func.grad(f)
    v = torch.tensor([1.0, -0.5, 0.25], dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(h @ v, central(g, x, v), rtol=1e-5, atol=1e-7)
