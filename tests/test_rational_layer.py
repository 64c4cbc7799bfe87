"""RationalLayer, eq. (newrationalnn): exact values, loading, positivity, training, dtypes."""

import copy
import pickle

import numpy as np
import pytest
import torch
from torch import nn
from torch.autograd import gradcheck

from torch_ratnn import RationalLayer, monomial_exponents

pytestmark = pytest.mark.usefixtures("single_thread")

# q_0 = 0.01 + m(x)ᵀ G_0 m(x), m = (1, x1, x2): 1.01 + x1² + 2·0.5·x1x2 + 2x2²
G0 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.5], [0.0, 0.5, 2.0]]
# q_1 = 0.01 + (2 + x1)² = 4.01 + 4x1 + x1² (rank one)
G1 = [[4.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 0.0]]
NUMERATOR = [[1.0, 2.0, 3.0], [-1.0, 0.0, 1.0]]  # p_0 = 1 + 2x1 + 3x2, p_1 = -1 + x2


def _evaluate(coefficients, exponents, x):
    """Σ_β c_β x^β with numpy, for coefficient rows (out, M) and points x (N, n)."""
    basis = np.stack([np.prod(x ** np.array(e), axis=-1) for e in exponents], axis=-1)
    return basis @ np.asarray(coefficients).T


def test_hand_computed_free_layer():
    layer = RationalLayer(2, 1, num_degree=1, den_degree=2, denominator="free")
    # basis order (graded lex): p over [1, x1, x2], q over [1, x1, x2, x1², x1x2, x2²]
    layer.load_coefficients([[1.0, 2.0, 3.0]], denominator=[[2.0, 0.0, 0.0, 1.0, 0.5, 1.0]])
    x = torch.tensor([[1.0, 2.0], [-1.0, 0.5]])
    # (1, 2):    p = 1 + 2 + 6 = 9,        q = 2 + 1 + 0.5·2 + 4 = 8       → 9/8
    # (-1, 0.5): p = 1 - 2 + 1.5 = 0.5,    q = 2 + 1 - 0.25 + 0.25 = 3     → 1/6
    torch.testing.assert_close(layer(x), torch.tensor([[9 / 8], [1 / 6]]))


def test_hand_computed_sos_layer():
    layer = RationalLayer(2, 2, num_degree=1, den_degree=2)
    assert layer.denominator_lower_bound == 0.01
    layer.load_coefficients(NUMERATOR, denominator_gram=[G0, G1])
    expected_q = [[1.01, 0.0, 0.0, 1.0, 1.0, 2.0], [4.01, 4.0, 0.0, 1.0, 0.0, 0.0]]
    torch.testing.assert_close(layer.denominator_coefficients(), torch.tensor(expected_q))
    # at (1, 2): q_0 = 1.01 + 1 + 2 + 8 = 12.01, p_0 = 9; q_1 = 0.01 + 9 = 9.01, p_1 = 1
    y = layer(torch.tensor([1.0, 2.0]))
    torch.testing.assert_close(y, torch.tensor([9 / 12.01, 1 / 9.01]))


@pytest.mark.parametrize("mode", ["sos", "free"])
def test_forward_matches_expanded_coefficients(mode):
    torch.manual_seed(0)
    layer = RationalLayer(3, 4, 2, 4 if mode == "sos" else 3, denominator=mode, dtype=torch.float64)
    with torch.no_grad():
        for p in layer.parameters():
            p.add_(0.3 * torch.randn_like(p))
        if mode == "free":
            layer.denominator[:, 0] += 5.0  # keep q away from 0 on the sample
    x = torch.rand(500, 3, dtype=torch.float64) - 0.5
    p = _evaluate(layer.numerator_coefficients().detach(), monomial_exponents(3, 2), x.numpy())
    q = _evaluate(
        layer.denominator_coefficients().detach(),
        monomial_exponents(3, layer.den_degree),
        x.numpy(),
    )
    with torch.no_grad():
        np.testing.assert_allclose(layer(x).numpy(), p / q, rtol=1e-10)


def test_load_then_read_is_the_identity():
    rng = np.random.default_rng(0)
    sos = RationalLayer(3, 2, 2, 4, dtype=torch.float64)
    numerator = rng.normal(size=(2, 10))
    a = rng.normal(size=(2, 10, 4))
    gram = a @ a.transpose(0, 2, 1)  # rank 4 of 10: PSD, singular
    sos.load_coefficients(numerator, denominator_gram=gram)
    np.testing.assert_array_equal(sos.numerator_coefficients().detach().numpy(), numerator)
    np.testing.assert_allclose(sos.denominator_gram().detach().numpy(), gram, atol=1e-12)
    # loading what was read back changes nothing
    read = sos.denominator_coefficients().detach()
    sos.load_coefficients(numerator, denominator=read, denominator_gram=gram)
    torch.testing.assert_close(sos.denominator_coefficients(), read)

    free = RationalLayer(3, 2, 2, 3, denominator="free", dtype=torch.float64)
    den = rng.normal(size=(2, 20))
    free.load_coefficients(torch.from_numpy(numerator), denominator=den)
    np.testing.assert_array_equal(free.denominator_coefficients().detach().numpy(), den)
    assert free.denominator_lower_bound is None


def test_load_errors_leave_the_layer_unchanged():
    layer = RationalLayer(2, 2, 1, 2)
    before = copy.deepcopy(layer.state_dict())
    bad = {
        "not positive semidefinite": {"denominator_gram": [np.diag([1.0, -1.0, 1.0])] * 2},
        "not symmetric": {"denominator_gram": [np.triu(np.ones((3, 3)))] * 2},
        "needs denominator_gram": {"denominator": np.ones((2, 6))},
        r"must have shape \(2, 3, 3\)": {"denominator_gram": np.eye(3)},
        "does not equal": {"denominator_gram": [G0, G1], "denominator": np.ones((2, 6))},
    }
    for message, kwargs in bad.items():
        with pytest.raises(ValueError, match=message):
            layer.load_coefficients(NUMERATOR, **kwargs)
    with pytest.raises(ValueError, match="NaN or inf"):
        layer.load_coefficients([[np.nan] * 3] * 2, denominator_gram=[G0, G1])
    with pytest.raises(ValueError, match=r"numerator must have shape \(2, 3\)"):
        layer.load_coefficients([[1.0, 2.0]], denominator_gram=[G0, G1])
    for key, value in layer.state_dict().items():
        assert torch.equal(value, before[key])
    free = RationalLayer(2, 2, 1, 2, denominator="free")
    with pytest.raises(ValueError, match="not denominator_gram"):
        free.load_coefficients(NUMERATOR, denominator_gram=[G0, G1])
    with pytest.raises(ValueError, match="give the denominator coefficients"):
        free.load_coefficients(NUMERATOR)
    with pytest.raises(ValueError, match="needs denominator='sos'"):
        free.denominator_gram()


def test_sos_denominator_needs_an_even_degree():
    with pytest.raises(ValueError, match="odd-degree real polynomial always has a real root"):
        RationalLayer(2, 2, 2, 3)
    assert RationalLayer(2, 2, 2, 3, denominator="free").den_degree == 3
    with pytest.raises(ValueError, match="denominator must be one of"):
        RationalLayer(2, 2, 2, 2, denominator="positive")


def _q_min(layer, x):
    q = _evaluate(
        layer.denominator_coefficients().detach().double(),
        monomial_exponents(layer.in_features, layer.den_degree),
        x,
    )
    return q.min()


def test_sos_denominators_stay_positive_while_training():
    torch.manual_seed(0)
    layer = RationalLayer(2, 3, 2, 4)
    z = np.random.default_rng(1).normal(0.0, 3.0, (100_000, 2))
    assert _q_min(layer, z) >= layer.denominator_lower_bound * (1 - 1e-9)
    opt = torch.optim.SGD(layer.parameters(), lr=0.3)
    for _ in range(30):  # large steps that would drive a free denominator through zero
        opt.zero_grad()
        x = 2 * torch.randn(128, 2)
        target = torch.stack([x[:, 0] / (0.05 + x[:, 1] ** 2)] * 3, dim=-1)
        ((layer(x) - target) ** 2).mean().backward()
        opt.step()
    assert torch.isfinite(layer(torch.from_numpy(z).float())).all()
    assert _q_min(layer, z) >= layer.denominator_lower_bound * (1 - 1e-6)


def test_trains_in_a_sequential():
    torch.manual_seed(0)
    model = nn.Sequential(RationalLayer(2, 3, 1, 2), RationalLayer(3, 1, 1, 2))
    x = 3 * torch.rand(512, 2) - 1.5
    y = x[:, :1] / (1 + x[:, 1:] ** 2)
    initial = ((model(x) - y) ** 2).mean().item()
    opt = torch.optim.Adam(model.parameters(), lr=3e-2)
    for _ in range(400):
        opt.zero_grad()
        loss = ((model(x) - y) ** 2).mean()
        loss.backward()
        opt.step()
    assert loss.item() < 2e-3 < initial


@pytest.mark.parametrize("mode", ["sos", "free"])
def test_gradients(mode):
    layer = RationalLayer(2, 2, 2, 2, denominator=mode, dtype=torch.float64)
    names = [n for n, _ in layer.named_parameters()]
    values = [p.detach().clone().requires_grad_() for p in layer.parameters()]
    x = (0.5 * torch.randn(5, 2, dtype=torch.float64)).requires_grad_()

    def fn(x, *params):
        return torch.func.functional_call(layer, dict(zip(names, params, strict=True)), (x,))

    assert gradcheck(fn, (x, *values))


def test_shapes_and_errors():
    layer = RationalLayer(3, 2, 2, 2)
    assert layer(torch.randn(4, 5, 3)).shape == (4, 5, 2)
    assert layer(torch.randn(0, 3)).shape == (0, 2)
    assert layer.numerator_coefficients().shape == (2, 10)
    assert layer.denominator_coefficients().shape == (2, 10)
    assert layer.denominator_gram().shape == (2, 4, 4)
    with pytest.raises(
        ValueError, match=r"RationalLayer: expected input of shape \(\.\.\., 3\).*\(4, 2\)"
    ):
        layer(torch.randn(4, 2))
    with pytest.raises(ValueError, match="in_features must be an int >= 1"):
        RationalLayer(0, 2, 1, 2)


def test_state_dict_pickle_deepcopy_repr():
    torch.manual_seed(0)
    layer = RationalLayer(2, 3, 2, 2)
    x = torch.randn(6, 2)
    y = layer(x)
    other = RationalLayer(2, 3, 2, 2)
    assert not torch.equal(other(x), y)
    other.load_state_dict(layer.state_dict())
    for copied in (other, copy.deepcopy(layer), pickle.loads(pickle.dumps(layer))):
        assert torch.equal(copied(x), y)
    assert set(layer.state_dict()) == {"numerator", "denominator_factor"}
    assert repr(layer) == (
        "RationalLayer(in_features=2, out_features=3, num_degree=2, den_degree=2, "
        "denominator='sos', denominator_lower_bound=0.01)"
    )


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float64])
def test_dtypes(dtype):
    torch.manual_seed(0)
    layer = RationalLayer(3, 2, 3, 2).to(dtype)
    x = (3 * torch.randn(64, 3)).to(dtype).requires_grad_()  # x³ ~ 700 is coarse in half
    y = layer(x)
    assert y.dtype == dtype
    y.sum().backward()
    assert x.grad.dtype == dtype and torch.isfinite(x.grad).all()
    assert all(p.grad.dtype == dtype for p in layer.parameters())
    # computed in float32 (float64 stays float64): equal to the float32 evaluation of the
    # same (rounded) numbers, up to the rounding of the result
    reference = copy.deepcopy(layer).float()(x.detach().float())
    tol = {torch.float16: 1e-3, torch.bfloat16: 8e-3, torch.float64: 1e-4}[dtype]
    torch.testing.assert_close(y.float(), reference, rtol=tol, atol=tol)


def test_autocast_keeps_full_precision():
    torch.manual_seed(0)
    layer = RationalLayer(3, 2, 3, 2)
    x = 2 * torch.randn(64, 3)
    reference = layer(x)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = layer(x)
    assert y.dtype == torch.float32
    torch.testing.assert_close(y, reference)
