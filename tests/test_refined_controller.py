"""RefinedRationalController, eq. (modifitedrationalNNcont)."""

import copy
import pickle

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torch_ratnn import RefinedRationalController, monomial_exponents

pytestmark = pytest.mark.usefixtures("single_thread")


def test_hand_computed_free_controller():
    ctrl = RefinedRationalController(1, 1, 1, num_degree=1, den_degree=2, denominator="free")
    assert ctrl.layer_sizes == [1, 1, 1]
    ctrl.load_coefficients(
        [
            # p^0(y) = 1 + 2y over [1, y]; q^0(z) = 1 + z² over [1, z, z²]
            {"numerator": [[[1.0, 2.0]]], "denominator": [[1.0, 0.0, 1.0]]},
            # p^1(y) = 0.5 + y; q^1(z) = 2 + z
            {"numerator": [[[0.5, 1.0]]], "denominator": [[2.0, 1.0, 0.0]]},
        ]
    )
    # z = 2:  x¹ = p⁰(2)·2 / q⁰(2) = 5·2/5 = 2, y¹ = 3,
    #         u = p¹(3)·3 / q¹(2) · 2² = 3.5·3/4 · 4 = 10.5
    # z = -1: x¹ = (-1)(-1)/2 = 0.5, y¹ = 1.5, u = 2·1.5/1 · 1 = 3
    u = ctrl(torch.tensor([[2.0], [-1.0]]))
    torch.testing.assert_close(u, torch.tensor([[10.5], [3.0]]))


def test_hand_computed_sos_controller():
    ctrl = RefinedRationalController(2, 1, [1], num_degree=0, den_degree=0)
    # constant p's; q = ε + g with the 1×1 Gram g: q⁰ = 0.01 + 0.99 = 1, q¹ = 0.01 + 1.99 = 2
    ctrl.load_coefficients(
        [
            {"numerator": [[[1.0], [-2.0]]], "denominator_gram": [[[0.99]]]},
            {"numerator": [[[3.0]]], "denominator_gram": [[[1.99]]]},
        ]
    )
    # z = (3, 1):      x¹ = (3 - 2)/1 = 1,    y¹ = 2,   u = 3·2/2 · (9 + 1) = 30
    # z = (0.5, -0.5): x¹ = (0.5 + 1)/1 = 1.5, y¹ = 2.5, u = 3·2.5/2 · 0.5 = 1.875
    u = ctrl(torch.tensor([[3.0, 1.0], [0.5, -0.5]]))
    torch.testing.assert_close(u, torch.tensor([[30.0], [1.875]]))


def test_layer_sizes_and_coefficient_shapes():
    ctrl = RefinedRationalController(3, 2, [4, 5], num_degree=2, den_degree=2)
    assert ctrl.layer_sizes == [3, 4, 5, 2]
    blocks = ctrl.coefficients()
    assert [b["numerator"].shape for b in blocks] == [(4, 3, 10), (5, 4, 15), (2, 5, 21)]
    assert [b["denominator"].shape for b in blocks] == [(4, 10), (5, 10), (2, 10)]
    assert [b["denominator_gram"].shape for b in blocks] == [(4, 4, 4), (5, 4, 4), (2, 4, 4)]
    assert RefinedRationalController(2, 1, 3, 1, 2).layer_sizes == [2, 3, 1]
    assert ctrl(torch.randn(7, 6, 3)).shape == (7, 6, 2)


def _perturbed(ctrl, seed=0, scale=0.3):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in ctrl.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return ctrl


def test_output_vanishes_at_the_origin():
    ctrl = _perturbed(RefinedRationalController(3, 2, [3, 3], 2, 2))
    assert torch.equal(ctrl(torch.zeros(3)), torch.zeros(2))
    assert ctrl(torch.full((3,), 0.5)).abs().sum() > 0


@pytest.mark.parametrize("mode", ["sos", "free"])
def test_load_then_read_is_the_identity(mode):
    source = _perturbed(RefinedRationalController(2, 2, [3], 2, 2, mode, dtype=torch.float64))
    blocks = [{k: v.detach() for k, v in b.items()} for b in source.coefficients()]
    target = RefinedRationalController(2, 2, [3], 2, 2, mode, dtype=torch.float64)
    target.load_coefficients(blocks)  # sos: Gram and expanded denominator, checked
    for got, want in zip(target.coefficients(), blocks, strict=True):
        assert set(got) == set(want)
        for key in want:
            torch.testing.assert_close(got[key], want[key], rtol=1e-10, atol=1e-12)
    z = torch.randn(20, 2, dtype=torch.float64)
    torch.testing.assert_close(target(z), source(z))


def test_load_errors_leave_the_controller_unchanged():
    ctrl = RefinedRationalController(2, 1, [2], 1, 2)
    before = copy.deepcopy(ctrl.state_dict())
    good = [{k: v.detach() for k, v in b.items()} for b in ctrl.coefficients()]
    not_psd = np.tile(np.diag([1.0, -1.0, 1.0]), (1, 1, 1))
    cases = {
        "expected 2 layers": good[:1],
        "unknown keys": [good[0], {**good[1], "bias": 1.0}],
        "missing 'numerator'": [good[0], {"denominator_gram": good[1]["denominator_gram"]}],
        "layer 1.*needs denominator_gram": [
            good[0],
            {"numerator": good[1]["numerator"], "denominator": good[1]["denominator"]},
        ],
        "layer 1.*not positive semidefinite": [
            good[0],
            {"numerator": good[1]["numerator"], "denominator_gram": not_psd},
        ],
    }
    for message, blocks in cases.items():
        with pytest.raises(ValueError, match=message):
            ctrl.load_coefficients(blocks)
    for key, value in ctrl.state_dict().items():
        assert torch.equal(value, before[key])


def _q_min(ctrl, z):
    basis = np.stack(
        [
            np.prod(z ** np.array(e), axis=-1)
            for e in monomial_exponents(z.shape[1], ctrl.den_degree)
        ],
        axis=-1,
    )
    return min(
        (basis @ b["denominator"].detach().double().numpy().T).min() for b in ctrl.coefficients()
    )


def _teacher_data(seed=1):
    torch.manual_seed(seed)
    teacher = _perturbed(RefinedRationalController(2, 1, [3], 1, 2), seed=seed, scale=0.5)
    z = 2 * torch.rand(512, 2) - 1
    return z, teacher(z).detach()


def test_trains_and_denominators_stay_positive():
    z_test = np.random.default_rng(0).normal(0.0, 3.0, (100_000, 2))
    torch.manual_seed(0)
    ctrl = RefinedRationalController(2, 1, [3], 1, 2)
    eps = ctrl.denominator_lower_bound
    assert _q_min(ctrl, z_test) >= eps * (1 - 1e-9)
    z, u = _teacher_data()
    initial = ((ctrl(z) - u) ** 2).mean().item()
    opt = torch.optim.Adam(ctrl.parameters(), lr=2e-2)
    for _ in range(300):
        opt.zero_grad()
        loss = ((ctrl(z) - u) ** 2).mean()
        loss.backward()
        opt.step()
    assert loss.item() < 0.05 * initial
    assert _q_min(ctrl, z_test) >= eps * (1 - 1e-6)


@pytest.mark.parametrize("mode", ["sos", "free"])
def test_gradients(mode):
    ctrl = _perturbed(RefinedRationalController(2, 2, [2, 2], 1, 2, mode, dtype=torch.float64))
    names = [n for n, _ in ctrl.named_parameters()]
    values = [p.detach().clone().requires_grad_() for p in ctrl.parameters()]
    z = (0.7 * torch.randn(4, 2, dtype=torch.float64)).requires_grad_()

    def fn(z, *params):
        return torch.func.functional_call(ctrl, dict(zip(names, params, strict=True)), (z,))

    assert gradcheck(fn, (z, *values))


def test_argument_errors():
    with pytest.raises(
        ValueError, match=r"RefinedRationalController: expected input of shape \(\.\.\., 3\)"
    ):
        RefinedRationalController(3, 1, 2, 1, 2)(torch.randn(5, 2))
    with pytest.raises(ValueError, match="positive ints"):
        RefinedRationalController(3, 1, [2, 0], 1, 2)
    with pytest.raises(ValueError, match="real root"):
        RefinedRationalController(3, 1, 2, 1, 3)
    assert RefinedRationalController(3, 1, 2, 1, 3, denominator="free").den_degree == 3


def test_state_dict_pickle_deepcopy_repr():
    ctrl = _perturbed(RefinedRationalController(2, 1, [2], 1, 2))
    z = torch.randn(5, 2)
    u = ctrl(z)
    other = RefinedRationalController(2, 1, [2], 1, 2)
    assert not torch.equal(other(z), u)
    other.load_state_dict(ctrl.state_dict())
    for copied in (other, copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
        assert torch.equal(copied(z), u)
    assert "layer_sizes=[2, 2, 1], num_degree=1, den_degree=2, denominator='sos'" in repr(ctrl)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_low_precision(dtype):
    ctrl = _perturbed(RefinedRationalController(2, 1, [3], 2, 2)).to(dtype)
    z = torch.randn(16, 2).to(dtype).requires_grad_()
    u = ctrl(z)
    assert u.dtype == dtype
    u.sum().backward()
    assert z.grad.dtype == dtype and torch.isfinite(z.grad).all()
    reference = copy.deepcopy(ctrl).float()(z.detach().float())
    tol = 1e-3 if dtype == torch.float16 else 8e-3
    torch.testing.assert_close(u.float(), reference, rtol=tol, atol=tol)
