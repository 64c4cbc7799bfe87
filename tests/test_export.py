"""certify.export: naming, options, errors, the registry, printing and JSON."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import sympy
import torch
from test_export_helpers import assert_satisfies, make_module, sample_box, trace
from torch import nn

import certify
from certify import encode
from certify.benchmarks import load_controller
from certify.bounds.interval import widen
from certify.encode import export
from certify.errors import (
    DimensionError,
    EmptySetError,
    InvalidParameterError,
    UnsupportedModuleError,
)
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet
from torch_ratnn import IReLU, RationalLayer, RefinedRationalController, Rsig, Rtanh

BOX = [(-1.0, 1.0), (-0.5, 2.0)]
DOCS = Path(__file__).resolve().parent.parent / "docs" / "export.md"


def rtanh_net(seed: int = 0) -> nn.Sequential:
    """Weights that are multiples of 1/256, so substituted products stay float64 numbers
    and ``linear="substitute"`` creates no ``.pre`` variables."""
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(2, 3), Rtanh(), nn.Linear(3, 3),
                        Rtanh(), nn.Linear(3, 1)).double()
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.round(p * 256) / 256)
    return net


def post(k: int, n: int) -> list[str]:
    return [f"layer{k}.neuron{i}.post" for i in range(n)]


def test_export_and_registry_are_reachable_from_certify():
    assert isinstance(export(nn.Sequential(nn.ReLU()), [(0, 1)]), SemialgebraicSet)
    assert certify.export is export
    assert certify.register_encoding is encode.register_encoding


def test_variables_are_named_after_their_place():
    s = export(rtanh_net(), BOX)
    assert s.variables == ("x0", "x1", *post(1, 3), *post(3, 3), "layer4.neuron0.post")
    assert s.input_vars == ("x0", "x1") and s.output_vars == ("layer4.neuron0.post",)
    assert s.layers == {"input": ("x0", "x1"), "layer1": tuple(post(1, 3)),
                        "layer3": tuple(post(3, 3)), "layer4": ("layer4.neuron0.post",)}
    assert s.size() == {"variables": 9, "boxed_variables": 9, "equalities": 7,
                        "inequalities": 0, "equality_degree": 3, "inequality_degree": 0}
    assert s.equality_labels[0] == "layer1.neuron0: Rtanh"
    assert s.equality_labels[-1] == "layer4.neuron0: output"


def test_linear_as_equalities_adds_pre_activation_variables():
    s = export(rtanh_net(), BOX, linear="equality")
    pre = [f"layer{k}.neuron{i}.pre" for k in (1, 3) for i in range(3)]
    assert set(pre) <= set(s.variables) and len(s.equalities) == 13
    assert max(p.degree for p in s.equalities) == 3
    assert "layer1.neuron0: pre-activation" in s.equality_labels
    (x,) = [p for p, lab in zip(s.equalities, s.equality_labels, strict=True)
            if lab == "layer1.neuron0: Rtanh"]
    assert set(x.vars) == {"layer1.neuron0.pre", "layer1.neuron0.post"}
    with pytest.raises(ValueError, match="linear must be one of"):
        export(rtanh_net(), BOX, linear="keep")


def test_boxes_are_the_interval_bounds_and_can_be_left_out():
    model = rtanh_net()
    s = export(model, BOX, linear="equality")
    recs = certify.bounds.interval.interval_bounds(model, BOX)
    assert s.boxes["layer1.neuron2.post"] == (recs[1].post[0][2], recs[1].post[1][2])
    assert s.boxes["layer3.neuron1.pre"] == (recs[3].pre[0][1], recs[3].pre[1][1])
    bare = export(model, BOX, bounds=False)
    assert set(bare.boxes) == {"x0", "x1"}


def test_batchnorm_is_enclosed_and_single_modules_and_empty_stacks_export():
    bn, _ = make_module("batchnorm", 2, 3)
    model = nn.Sequential(nn.Linear(2, 2), bn, nn.Identity(), Rsig()).double()
    s = export(model, BOX)  # √(σ² + ε) is irrational: the batchnorm outputs are enclosed
    assert s.variables == ("x0", "x1", *post(1, 2), *post(3, 2))
    assert s.inequality_labels[:2] == ["layer1.neuron0: batchnorm, lower",
                                       "layer1.neuron0: batchnorm, upper"]
    values, _ = trace(model, s.input_vars, sample_box(BOX, 50, 0))
    assert_satisfies(s, values)
    assert export(Rtanh(), [(0, 1)]).variables == ("x0", "layer0.neuron0.post")
    empty = export(nn.Sequential(), BOX)
    assert empty.output_vars == ("x0", "x1") and not empty.equalities


def test_outputs_that_repeat_or_are_inputs_get_variables():
    lin = nn.Linear(1, 2, bias=False).double()
    with torch.no_grad():
        lin.weight.fill_(1.0)
    s = export(nn.Sequential(lin), [(0, 1)])
    assert s.output_vars == ("layer0.neuron0.post", "layer0.neuron1.post")
    assert export(nn.Identity(), [(0, 1)]).output_vars == ("layer0.neuron0.post",)


def test_auxiliary_and_hidden_variable_names():
    s = export(nn.Sequential(IReLU(), nn.Hardtanh(-0.5, 0.5)), [(-2, 2)])
    assert {"layer0.neuron0.aux", "layer1.neuron0.aux0", "layer1.neuron0.aux1"} <= set(
        s.variables)
    ctrl, _ = make_module("refined", 2, 5)
    s = export(ctrl, BOX)
    n1 = ctrl.layer_sizes[1]
    assert {f"layer0.hidden1.neuron{i}.{v}" for i in range(n1) for v in "xy"} <= set(
        s.variables)
    assert s.output_vars == tuple(post(0, ctrl.layer_sizes[-1]))


def test_input_set_constraints_and_extra_variables_are_kept():
    x0, x1, p = (Polynomial.variable(v) for v in ("x0", "x1", "p"))
    region = SemialgebraicSet("x0 x1 p", inequalities=[1 - x0**2 - x1**2 - p],
                              boxes={"x0": (-1, 1), "x1": (-1, 1), "p": (0, 0.1)},
                              input_vars=["x0", "x1"], inequality_labels=["region"])
    s = export(rtanh_net(), region)
    assert s.variables[:3] == ("x0", "x1", "p") and s.inequality_labels == ["region"]
    assert s.input_vars == ("x0", "x1") and s.boxes["p"] == (0.0, 0.1)


def test_two_networks_with_prefixes_form_a_product():
    a = export(rtanh_net(0), BOX, name_prefix="ctrl")
    b = export(rtanh_net(1), {"z0": (0, 1), "z1": (0, 1)}, name_prefix="obs")
    s = a.product(b)
    assert "ctrl1.neuron0.post" in s.variables and "obs1.neuron0.post" in s.variables
    with pytest.raises(DimensionError, match="disjoint"):
        a.product(export(rtanh_net(1), {"z0": (0, 1), "z1": (0, 1)}, name_prefix="ctrl"))


def test_nan_and_inf_parameters_name_module_and_parameter():
    model = rtanh_net()
    with torch.no_grad():
        model[2].weight[0, 1] = float("nan")
    with pytest.raises(InvalidParameterError, match=r"model\[2\] \(nn.Linear\).*'weight'"):
        export(model, BOX)
    bn, _ = make_module("batchnorm", 2, 0)
    bn.running_var[1] = float("inf")
    with pytest.raises(InvalidParameterError, match=r"model\[0\]\[1\].*'running_var'"):
        export(nn.Sequential(nn.Sequential(nn.Identity(), bn)), BOX)


def test_mismatched_input_sets():
    with pytest.raises(DimensionError, match=r"3 input variables \(x0, x1, x2\).*expects 2"):
        export(rtanh_net(), BOX + [(0, 1)])
    with pytest.raises(EmptySetError, match="'x1'"):
        export(rtanh_net(), [(-1, 1), (0, np.inf)])
    with pytest.raises(EmptySetError, match="'b'"):
        export(rtanh_net(), SemialgebraicSet("a b", boxes={"a": (0, 1)}))


def test_unsupported_modules_name_position_and_registry():
    model = nn.Sequential(nn.Linear(2, 2), nn.ReLU(), nn.Linear(2, 2), nn.GELU())
    with pytest.raises(UnsupportedModuleError) as err:
        export(model.double(), BOX)
    assert "model[3] (nn.GELU)" in str(err.value)
    assert "certify.register_encoding" in str(err.value)
    with pytest.raises(UnsupportedModuleError, match=r"model\[1\]\[0\] \(nn.ELU\)"):
        export(nn.Sequential(nn.Identity(), nn.Sequential(nn.ELU())), BOX)

    class MyRtanh(Rtanh):  # a subclass is not silently its parent: its forward is traced
        def forward(self, x):
            return torch.sin(x)

    with pytest.raises(UnsupportedModuleError, match=r"MyRtanh.*node 'sin'"):
        export(MyRtanh(), BOX)

    class SameRtanh(Rtanh):  # the traced forward is the parent's computation
        pass

    assert export(SameRtanh(), BOX) == export(Rtanh(), BOX)


def free_layer(denominator: list[float]) -> RationalLayer:
    """A free-denominator layer p(x)/q(x) on 2 inputs, degree 1: p = x0 − x1 + 0.5."""
    layer = RationalLayer(2, 1, num_degree=1, den_degree=1, denominator="free").double()
    layer.load_coefficients([[0.5, 1.0, -1.0]], denominator=[denominator])
    return layer


def test_free_denominators_of_one_sign_are_exported_with_their_bound():
    x0, x1 = Polynomial.variable("x0"), Polynomial.variable("x1")
    for c, sign, delta in ((3.0, 1, 3 - 0.5 - 0.125), (-3.0, -1, 3 - 0.5 - 0.5)):
        s = export(free_layer([c, 0.5, 0.25]), BOX)
        (g,) = s.inequalities
        assert s.inequality_labels[0].startswith("layer0.neuron0: denominator")
        rest = g - sign * (c + 0.5 * x0 + 0.25 * x1)  # g = ±q − δ, δ = min |q| on the box
        assert rest.degree == 0 and -rest.coefficient([0, 0]) == pytest.approx(delta)
        values, _ = trace(free_layer([c, 0.5, 0.25]), s.input_vars, sample_box(BOX, 50, 0))
        assert_satisfies(s, values)


def test_free_controller_denominators_start_at_one():
    torch.manual_seed(0)
    ctrl = RefinedRationalController(2, 1, [2, 2], num_degree=1, den_degree=2,
                                     denominator="free").double()
    s = export(ctrl, BOX, linear="equality")
    assert len(s.inequalities) == 5 and all("q − δ" in lab for lab in s.inequality_labels)
    values, _ = trace(ctrl, s.input_vars, sample_box(BOX, 50, 0))
    assert_satisfies(s, values)


def test_free_denominator_that_may_vanish_is_refused():
    with pytest.raises(InvalidParameterError, match=r"RationalLayer\): denominator 0 .*vanish"):
        export(free_layer([0.0, 1.0, 0.0]), BOX)  # q = x0 vanishes on the box


class Square(nn.Module):
    def forward(self, v: torch.Tensor) -> torch.Tensor:
        return v * v


def square_bounds(m, lo, hi):
    sq = np.stack([lo * lo, hi * hi])
    low = np.where((lo <= 0) & (hi >= 0), 0.0, sq.min(axis=0))
    return widen(low, sq.max(axis=0))


def private_registries(monkeypatch) -> None:
    """Registrations in a test do not outlive it."""
    import copy

    from certify.bounds.rules import table

    monkeypatch.setattr(table, "_RULES", copy.deepcopy(table._RULES))


def test_user_registered_encoding(monkeypatch):
    private_registries(monkeypatch)

    @encode.register_encoding(Square, bounder=square_bounds)
    def encode_square(module, ctx):  # outputs as polynomials: no new variables
        return [v * v for v in ctx.pre()]

    assert encode.encoder_for("m", Square()) is encode_square
    model = nn.Sequential(nn.Linear(2, 2), Square(), nn.Linear(2, 1), Rtanh()).double()
    with torch.no_grad():  # dyadic weights: the substituted squares are float64 polynomials
        for p in model.parameters():
            p.copy_(torch.round(p * 64) / 64)
    s = export(model, BOX)
    assert s.variables == ("x0", "x1", "layer3.neuron0.post")
    values, _ = trace(model, s.input_vars, sample_box(BOX, 50, 0))
    assert_satisfies(s, values)
    with pytest.raises(TypeError, match="bounder"):
        encode.register_encoding(Square, encode_square, bounder=None)


def test_sympy_printing_and_json_round_trip(tmp_path):
    s = export(rtanh_net(), BOX)
    rel = s.to_sympy()
    phi, x0 = sympy.Symbol("layer1.neuron0.post"), sympy.Symbol("x0")
    assert isinstance(rel[0], sympy.Eq) and {phi, x0} <= rel[0].free_symbols
    text = str(s)
    assert "[layer1.neuron0: Rtanh]" in text and "layer4.neuron0.post" in text
    path = tmp_path / "net.json"
    s.save(path)
    back = SemialgebraicSet.load(path)
    assert back == s and back.layers == s.layers and back.output_vars == s.output_vars
    x = sample_box(BOX, 20, 1)
    values, _ = trace(rtanh_net(), s.input_vars, x)
    pts = {v: values[v] for v in s.variables}
    assert back.contains(pts).all() and s.contains(pts).all()


@pytest.mark.parametrize("name", ["yin2021-pendulum", "nfl-veripy-double-integrator"])
def test_published_controllers_export_soundly(name):
    model = load_controller(name)
    box = [(-1.0, 1.0), (-1.0, 1.0)]
    s = export(model, box)
    values, _ = trace(model, s.input_vars, sample_box(box, 200, 2))
    assert_satisfies(s, values)


def test_docs_examples_run_and_show_real_output(monkeypatch, capsys):
    text = DOCS.read_text()
    code = re.findall(r"```python\n(.*?)```", text, re.S)
    shown = re.findall(r"```text\n(.*?)```", text, re.S)
    ns: dict = {}
    exec(code[0], ns)
    assert capsys.readouterr().out.strip() == shown[0].strip()
    assert str(export(ns["model"], [(-1, 1), (-1, 1)], linear="equality")) == shown[1].strip()
    exec(code[1], ns)  # a traced controller
    assert capsys.readouterr().out.strip() == shown[2].strip()
    private_registries(monkeypatch)
    exec(code[2], ns)
    s = export(nn.Sequential(nn.Linear(2, 2), ns["Square"]()).double(), BOX)
    assert s.equality_labels == ["layer1.neuron0: square", "layer1.neuron1: square"]
