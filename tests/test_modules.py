"""Activation modules: drop-in use, training, fits, serialisation, dtypes, compile, export."""

import copy
import pickle

import numpy as np
import pytest
import torch
from torch import nn
from torch.autograd import gradcheck

import torch_ratnn as R
from torch_ratnn import init as fits

pytestmark = pytest.mark.usefixtures("single_thread")

ACTIVATIONS = {
    "Rtanh": R.Rtanh,
    "Rsig": R.Rsig,
    "IReLU": R.IReLU,
    "PadeActivation": R.PadeActivation,
    "RationalActivation": R.RationalActivation,
}


def _reference(name, x):
    """The targets of the fits, written independently with numpy."""
    return {
        "relu": np.maximum(x, 0.0),
        "leaky_relu": np.where(x > 0, x, 0.01 * x),
        "tanh": np.tanh(x),
        "sigmoid": 1.0 / (1.0 + np.exp(-x)),
        "identity": x,
    }[name]


# max |fit - target| on (-3, 3), as documented in the class docstrings (with ~10% slack)
PADE_ERRORS = {"relu": 3e-2, "leaky_relu": 3e-2, "tanh": 4e-6, "sigmoid": 1e-8, "identity": 1e-12}
RATIONAL_ERRORS = {
    "relu": 0.14,
    "leaky_relu": 0.14,
    "tanh": 4e-3,
    "sigmoid": 8.5e-5,
    "identity": 1e-12,
}


@pytest.mark.parametrize("init", sorted(PADE_ERRORS))
def test_initial_fits_reach_the_documented_accuracy(init):
    x = np.linspace(-3.0, 3.0, 4001)
    xt = torch.from_numpy(x)
    pade = R.PadeActivation(init=init, dtype=torch.float64)
    rational = R.RationalActivation(init=init, dtype=torch.float64)
    with torch.no_grad():
        err_p = np.abs(pade(xt).numpy() - _reference(init, x)).max()
        err_r = np.abs(rational(xt).numpy() - _reference(init, x)).max()
    assert err_p <= PADE_ERRORS[init]
    assert err_r <= RATIONAL_ERRORS[init]


def test_fits_are_deterministic_cached_and_accept_callables():
    a1 = R.PadeActivation(init="tanh").numerator_coefficients()
    hits = fits._pade_named.cache_info().hits
    a2 = R.PadeActivation(init="tanh").numerator_coefficients()
    assert torch.equal(a1, a2) and fits._pade_named.cache_info().hits == hits + 1
    silu = R.RationalActivation(init=nn.functional.silu, dtype=torch.float64)
    x = torch.linspace(-3, 3, 601, dtype=torch.float64)
    with torch.no_grad():
        assert (silu(x) - nn.functional.silu(x)).abs().max() < 2e-2
    assert "init='silu'" in repr(silu)
    with pytest.raises(ValueError, match="unknown init 'gelu'"):
        R.PadeActivation(init="gelu")
    with pytest.raises(ValueError, match="interval"):
        R.PadeActivation(interval=(1.0, -1.0))


def test_rational_activation_denominator_is_positive_by_construction():
    with pytest.raises(ValueError, match="odd-degree real polynomial always has a real root"):
        R.RationalActivation(den_degree=3)
    torch.manual_seed(0)
    act = R.RationalActivation(num_degree=4, den_degree=4, num_channels=3, init="tanh")
    # push the denominator around with large steps, then check Q ≥ ε everywhere
    opt = torch.optim.SGD(act.parameters(), lr=0.5)
    for _ in range(20):
        opt.zero_grad()
        x = 4 * torch.randn(256, 3)
        ((act(x) - torch.sin(3 * x)) ** 2).mean().backward()
        opt.step()
    eps = act.denominator_lower_bound
    q = act.denominator_coefficients().detach().double().numpy()  # (3, 5)
    x = np.random.default_rng(0).normal(0, 10, (100_000, 1))
    values = sum(q[:, k] * x**k for k in range(5))
    assert values.min() >= eps * (1 - 1e-6)
    # the module's output is P/Q with these coefficients
    p = act.numerator_coefficients().detach().double().numpy()
    xt = torch.randn(1000, 3, dtype=torch.float64)
    with torch.no_grad():
        got = act.double()(xt).numpy()
    xn = xt.numpy()
    np.testing.assert_allclose(
        got, sum(p[:, k] * xn**k for k in range(5)) / sum(q[:, k] * xn**k for k in range(5))
    )


def test_coefficient_accessors_shapes():
    pade = R.PadeActivation(3, 2, num_channels=4)
    assert pade.numerator_coefficients().shape == (4, 4)
    assert pade.denominator_coefficients().shape == (4, 3)
    assert pade.denominator_lower_bound == 1.0
    rat = R.RationalActivation(3, 4)
    assert rat.numerator_coefficients().shape == (4,)
    assert rat.denominator_coefficients().shape == (5,)
    assert rat.denominator_factor.shape == (3, 3)
    assert rat.denominator_coefficients()[0] >= rat.denominator_lower_bound


def _modules():
    return {
        "Rtanh": R.Rtanh(),
        "Rsig": R.Rsig(),
        "IReLU": R.IReLU(),
        "PadeActivation": R.PadeActivation(),
        "PadeActivation/channels": R.PadeActivation(init="tanh", num_channels=16),
        "RationalActivation": R.RationalActivation(),
        "RationalActivation/channels": R.RationalActivation(init="tanh", num_channels=16),
    }


@pytest.mark.parametrize("name", sorted(_modules()))
def test_trains_in_a_sequential(name):
    # regression of sin(2x) on [-2, 2]: the mean of the target gives loss ≈ 0.5
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(1, 16), _modules()[name], nn.Linear(16, 1))
    x = torch.linspace(-2, 2, 256).unsqueeze(-1)
    y = torch.sin(2 * x)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(300):
        opt.zero_grad()
        loss = ((model(x) - y) ** 2).mean()
        loss.backward()
        opt.step()
    assert loss.item() < 0.02


@pytest.mark.parametrize("name", ["PadeActivation", "RationalActivation"])
@pytest.mark.parametrize("channels", [None, 3])
def test_module_gradients_wrt_input_and_coefficients(name, channels):
    act = ACTIVATIONS[name](num_channels=channels, dtype=torch.float64)
    params = dict(act.named_parameters())
    x = (0.5 * torch.randn(6, 3, dtype=torch.float64)).requires_grad_()
    leaves = [p.detach().clone().requires_grad_() for p in params.values()]

    def fn(x, *values):
        return torch.func.functional_call(act, dict(zip(params, values, strict=True)), (x,))

    assert gradcheck(fn, (x, *leaves))


def test_shape_errors_name_the_module():
    x = torch.randn(2, 5)
    with pytest.raises(ValueError, match=r"PadeActivation: expected input of shape \(\.\.\., 4\)"):
        R.PadeActivation(num_channels=4)(x)
    with pytest.raises(ValueError, match=r"RationalActivation: .*got shape \(2, 5\)"):
        R.RationalActivation(num_channels=4)(x)
    with pytest.raises(ValueError, match="num_degree must be a non-negative int"):
        R.PadeActivation(num_degree=-1)


@pytest.mark.parametrize("name", sorted(_modules()))
def test_state_dict_pickle_deepcopy(name):
    torch.manual_seed(0)
    module = _modules()[name]
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.01 * torch.randn_like(p))
    x = torch.randn(7, 16)
    expected = module(x)
    fresh = _modules()[name]
    fresh.load_state_dict(module.state_dict())
    for other in (fresh, copy.deepcopy(module), pickle.loads(pickle.dumps(module))):
        torch.testing.assert_close(other(x), expected, rtol=0, atol=0)
    if list(module.parameters()):
        assert not torch.equal(_modules()[name](x), expected)  # the round trip mattered


def test_extra_repr():
    assert repr(R.Rtanh()) == "Rtanh()"
    assert repr(R.PadeActivation(3, 2, num_channels=2)) == (
        "PadeActivation(num_degree=3, den_degree=2, init='leaky_relu', interval=(-3.0, 3.0), "
        "num_channels=2)"
    )
    assert "denominator_lower_bound=0.01" in repr(R.RationalActivation())


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float64])
@pytest.mark.parametrize("name", sorted(_modules()))
def test_dtypes_forward_backward(name, dtype):
    torch.manual_seed(0)
    module = _modules()[name].to(dtype)
    x = (2 * torch.randn(32, 16)).to(dtype).requires_grad_()
    y = module(x)
    assert y.dtype == dtype
    y.sum().backward()
    grads = [x.grad] + [p.grad for p in module.parameters()]
    assert all(g is not None and g.dtype == dtype and torch.isfinite(g).all() for g in grads)
    # computed in float32: the float32 evaluation of the same numbers, up to final rounding
    reference = copy.deepcopy(module).float()(x.detach().float())
    tol = {torch.float16: 1e-3, torch.bfloat16: 8e-3, torch.float64: 1e-4}[dtype]
    torch.testing.assert_close(y.float(), reference, rtol=tol, atol=tol)


def _everything():
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Linear(3, 4),
        R.Rtanh(),
        R.Rsig(),
        R.IReLU(),
        R.PadeActivation(),
        R.PadeActivation(init="tanh", num_channels=4),
        R.RationalActivation(),
        R.RationalActivation(init="sigmoid", num_channels=4),
        R.RationalLayer(4, 3, 2, 2),
        R.RationalLayer(3, 3, 1, 1, denominator="free"),
        R.RefinedRationalController(3, 2, [2, 3], 1, 2),
    )


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # raised inside torch._dynamo
@pytest.mark.parametrize("backend", ["aot_eager", pytest.param("inductor", marks=pytest.mark.slow)])
def test_torch_compile_fullgraph(backend):
    """One compiled graph with every module: no graph break, same values and gradients."""
    model = _everything()
    x = torch.randn(16, 3)
    compiled = torch.compile(copy.deepcopy(model), fullgraph=True, backend=backend)
    y, yc = model(x), compiled(x)
    torch.testing.assert_close(yc, y, rtol=1e-4, atol=1e-5)
    y.square().sum().backward()
    yc.square().sum().backward()
    for p, pc in zip(model.parameters(), compiled.parameters(), strict=True):
        torch.testing.assert_close(pc.grad, p.grad, rtol=1e-3, atol=1e-5)


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning", "ignore::DeprecationWarning")
def test_torch_export_and_jit_trace():
    model = _everything().eval()
    x = torch.randn(8, 3)
    exported = torch.export.export(model, (x,))
    torch.testing.assert_close(exported.module()(x), model(x))
    traced = torch.jit.trace(model, x)
    x2 = torch.randn(5, 3)
    torch.testing.assert_close(traced(x2), model(x2))


@pytest.mark.filterwarnings(
    "ignore::DeprecationWarning", "ignore::FutureWarning", "ignore::torch.jit.TracerWarning"
)
@pytest.mark.parametrize("dynamo", [False, True], ids=["torchscript", "dynamo"])
def test_onnx_export_checks_and_runs(tmp_path, dynamo):
    onnx = pytest.importorskip("onnx")
    from onnx.reference import ReferenceEvaluator

    torch.manual_seed(0)
    model = nn.Sequential(
        nn.Linear(3, 4),
        R.Rtanh(),
        R.Rsig(),
        R.IReLU(),
        R.PadeActivation(),
        R.RationalActivation(num_channels=4),
        R.PadeActivation(num_channels=4),
    ).eval()
    x = torch.randn(8, 3)
    path = tmp_path / "activations.onnx"
    torch.onnx.export(model, (x,), str(path), dynamo=dynamo)
    graph = onnx.load(str(path))
    onnx.checker.check_model(graph, full_check=True)
    (out,) = ReferenceEvaluator(graph).run(None, {graph.graph.input[0].name: x.numpy()})
    np.testing.assert_allclose(out, model(x).detach().numpy(), rtol=1e-5, atol=1e-6)
