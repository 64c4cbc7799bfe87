"""torch_ratnn.functional: values against independent closed forms, gradients, dtypes."""

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck, gradgradcheck

from torch_ratnn import functional as F
from torch_ratnn._autograd import ratio_plain

# closed forms written independently of the library, in numpy
CLOSED_FORMS = {
    "rtanh": lambda x: 4 * x / (x**2 + 4),
    "rsig": lambda x: (x + 4) ** 2 / (2 * (x**2 + 16)),
    "irelu": lambda x: np.sqrt(x**2 + 1) + x - 1,
}


def _points(n=100_000, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0.0, 3.0, n - 6), [0.0, 1e-8, -1e-8, 2.0, 4.0, -40.0]])


def _poly(coefficients, x):
    """Σ c_k x^k with numpy; coefficients ascending, (K,) or (C, K) against x (..., C)."""
    c = np.asarray(coefficients)
    return sum(c[..., k] * x**k for k in range(c.shape[-1]))


@pytest.mark.parametrize("name", sorted(CLOSED_FORMS))
def test_activation_matches_closed_form(name):
    x = _points()
    got = getattr(F, name)(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, CLOSED_FORMS[name](x), rtol=1e-6, atol=1e-12)


def test_activation_landmarks():
    # Rtanh peaks at 1 at x = 2, Rsig at 1 at x = 4, IReLU(0) = 0 (paper, Section 3)
    x = torch.tensor([2.0, 4.0, 0.0], dtype=torch.float64)
    assert F.rtanh(x)[0] == pytest.approx(1.0)
    assert F.rsig(x)[1] == pytest.approx(1.0)
    assert F.irelu(x)[2] == 0.0


@pytest.mark.parametrize("per_channel", [False, True])
def test_pade_and_rational_match_closed_form(per_channel):
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 2.0, (25_000, 4))
    shape = (4,) if per_channel else ()
    a, b = rng.normal(size=(*shape, 6)), rng.normal(size=(*shape, 5))
    pade = F.pade(torch.from_numpy(x), torch.from_numpy(a), torch.from_numpy(b)).numpy()
    np.testing.assert_allclose(pade, _poly(a, x) / (1 + np.abs(_poly(b, x))), rtol=1e-6)
    b_pos = np.abs(b) + np.array([3.0, 0, 0, 0, 0])  # any Q, the raw ratio is P / Q
    rat = F.rational(torch.from_numpy(x), torch.from_numpy(a), torch.from_numpy(b_pos)).numpy()
    np.testing.assert_allclose(rat, _poly(a, x) / _poly(b_pos, x), rtol=1e-6)


def test_rational_floor_clamps_the_denominator():
    x = torch.linspace(-2, 2, 101, dtype=torch.float64)
    a = torch.tensor([1.0], dtype=torch.float64)
    b = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)  # Q = x², zero at 0
    y = F.rational(x, a, b, denominator_floor=0.5)
    np.testing.assert_allclose(y.numpy(), 1 / np.maximum(x.numpy() ** 2, 0.5))


def test_pade_denominator_is_at_least_one():
    x = torch.linspace(-10, 10, 1001, dtype=torch.float64)
    a, b = torch.tensor([1.0], dtype=torch.float64), torch.randn(7, dtype=torch.float64)
    assert (F.pade(x, a, b) <= 1.0 + 1e-15).all()  # P ≡ 1 over 1 + |Q| ≥ 1


def _dd(*shape, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return (scale * torch.randn(*shape, generator=g, dtype=torch.float64)).requires_grad_()


@pytest.mark.parametrize("fn", [F.rtanh, F.rsig, F.irelu])
def test_activation_gradients(fn):
    x = _dd(40, scale=3.0)
    assert gradcheck(fn, (x,))
    assert gradgradcheck(fn, (x,))


def _pade_inputs(a_shape, b_shape, seed=0):
    """x, a, b with Q bounded away from 0 at every x (no kink of |Q| nearby)."""
    x = _dd(9, 3, seed=seed)
    a = _dd(*a_shape, seed=seed + 1)
    b = _dd(*b_shape, seed=seed + 2, scale=0.3)
    with torch.no_grad():
        b[..., 0] = torch.where(torch.rand(b[..., 0].shape) < 0.5, -2.0, 2.0)  # either sign
    return x, a, b


@pytest.mark.parametrize(
    "a_shape, b_shape",
    [((6,), (5,)), ((3, 6), (3, 5)), ((6,), (3, 5)), ((1,), (1,)), ((2,), (3,)), ((4,), (2,))],
)
def test_pade_gradients(a_shape, b_shape):
    x, a, b = _pade_inputs(a_shape, b_shape)
    assert gradcheck(F.pade, (x, a, b))
    assert gradgradcheck(F.pade, (x, a, b))


@pytest.mark.parametrize("floor", [None, 1.5])
@pytest.mark.parametrize("per_channel", [False, True])
def test_rational_gradients(floor, per_channel):
    shape = (3,) if per_channel else ()
    x = _dd(9, 3)
    a = _dd(*shape, 4, seed=1)
    b = torch.tensor([2.0, 0.3, 0.5], dtype=torch.float64).expand(*shape, 3).clone()
    b.requires_grad_()

    def fn(x, a, b):
        return F.rational(x, a, b, denominator_floor=floor)

    assert gradcheck(fn, (x, a, b))
    assert gradgradcheck(fn, (x, a, b))


def test_fast_and_differentiable_backward_agree():
    x, a, b = _pade_inputs((3, 6), (5,), seed=3)
    g = torch.randn_like(x)
    fast = torch.autograd.grad(F.pade(x, a, b), (x, a, b), g)
    plain = torch.autograd.grad(F.pade(x, a, b), (x, a, b), g, create_graph=True)
    for u, v in zip(fast, plain, strict=True):
        torch.testing.assert_close(u, v.detach())


def test_pade_zero_denominator_polynomial_stays_trainable():
    # d|Q|/dQ is taken as +1 at Q = 0: with b = 0 the gradient is -Σ g P x^j / (1 + 0)²
    x = torch.linspace(-1, 1, 11, dtype=torch.float64)
    a = torch.tensor([0.0, 1.0], dtype=torch.float64)
    b = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    F.pade(x, a, b).sum().backward()
    expected = -torch.stack([(x * x**j).sum() for j in range(3)])
    torch.testing.assert_close(b.grad, expected)
    assert b.grad.abs().sum() > 0


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_low_precision_is_computed_in_float32(dtype):
    x32 = torch.tensor([-300.0, -20.0, -3.0, -0.5, 0.0, 0.7, 2.0, 15.0, 300.0])
    a, b = torch.randn(6), torch.randn(5)
    for fn in (F.rtanh, F.rsig, F.irelu, lambda t: F.pade(t, a, b)):
        x = x32.to(dtype).requires_grad_()
        y = fn(x)
        assert y.dtype == dtype
        ref = fn(x.detach().float())
        assert torch.isfinite(y).all()  # x⁵ = 3e12 would overflow float16
        torch.testing.assert_close(y.float(), ref, rtol=1e-2, atol=1e-2)
        y.sum().backward()
        assert x.grad.dtype == dtype and torch.isfinite(x.grad).all()


def test_low_precision_coefficient_gradients_keep_their_dtype():
    x = torch.randn(50, dtype=torch.bfloat16)
    a = torch.randn(6, dtype=torch.bfloat16, requires_grad=True)
    b = torch.randn(5, requires_grad=True)
    F.pade(x, a, b).sum().backward()
    assert a.grad.dtype == torch.bfloat16 and b.grad.dtype == torch.float32


def test_integer_input_gives_float32():
    y = F.rtanh(torch.arange(-3, 4))
    assert y.dtype == torch.float32
    torch.testing.assert_close(y, 4 * torch.arange(-3.0, 4) / (torch.arange(-3.0, 4) ** 2 + 4))


def test_vmap_and_jacrev_match_plain_formulas():
    x = torch.randn(4, 3, dtype=torch.float64)
    a, b = torch.randn(3, 6, dtype=torch.float64), torch.randn(3, 5, dtype=torch.float64)
    plain = {
        F.rtanh: lambda t: 4 * t / (t * t + 4),
        F.rsig: lambda t: (t + 4) ** 2 / (2 * (t * t + 16)),
        F.irelu: lambda t: torch.sqrt(t * t + 1) + t - 1,
    }
    for fn, ref in plain.items():
        torch.testing.assert_close(torch.func.jacrev(fn)(x[0]), torch.func.jacrev(ref)(x[0]))
        torch.testing.assert_close(torch.vmap(fn)(x), ref(x))

    def pade_ref(t, a, b):
        return ratio_plain(t, a, b, True, None)

    got = torch.func.jacrev(F.pade, argnums=(0, 1, 2))(x[0], a, b)
    ref = torch.func.jacrev(pade_ref, argnums=(0, 1, 2))(x[0], a, b)
    for u, v in zip(got, ref, strict=True):
        torch.testing.assert_close(u, v)
    ensemble = torch.randn(5, 6, dtype=torch.float64)  # vmap over coefficient sets
    torch.testing.assert_close(
        torch.vmap(F.pade, in_dims=(None, 0, None))(x[:, 0], ensemble, b[0]),
        torch.stack([F.pade(x[:, 0], c, b[0]) for c in ensemble]),
    )


def test_coefficient_shape_errors():
    x = torch.randn(5, 4)
    with pytest.raises(ValueError, match="per-channel numerator coefficients for 3 channels"):
        F.pade(x, torch.randn(3, 6), torch.randn(5))
    with pytest.raises(ValueError, match="shape \\(K,\\) or \\(channels, K\\)"):
        F.rational(x, torch.randn(2, 2, 2), torch.randn(3))
    with pytest.raises(ValueError, match="K >= 1"):
        F.pade(x, torch.randn(0), torch.randn(3))
