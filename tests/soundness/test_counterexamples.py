"""The seven false claims of issue 28, each judged by an independent simulation (the exact
map iterated in rationals or floats, or ``scipy.integrate.solve_ivp``), never by the
library's own ``check()``: a non-equilibrium certified (three ways), an inverted interval
of LeakyReLU with a negative slope, a Dropout in training mode, and three edited saved
files (docs/certify.md, "Soundness")."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
import sympy
import torch
from scipy.integrate import solve_ivp
from torch import nn

import certify
from certify import Plant
from certify.bounds.batched import Enclosure, network_enclosure
from certify.errors import InvalidParameterError, UnsupportedModuleError

x, y, u = sympy.symbols("x y u")


def linear(weight, bias=None) -> nn.Linear:
    w = torch.tensor(weight, dtype=torch.float64)
    m = nn.Linear(w.shape[1], w.shape[0], bias=bias is not None, dtype=torch.float64)
    with torch.no_grad():
        m.weight.copy_(w)
        if bias is not None:
            m.bias.copy_(torch.tensor(bias, dtype=torch.float64))
    return m


def refused(cert, *words: str) -> bool:
    return not cert.certified and cert.gamma is None and all(w in cert.reason for w in words)


# ---------------------------------------------------------------- 1: a non-equilibrium


def test_hardtanh_with_limits_excluding_zero_is_not_an_equilibrium():
    """x⁺ = x/2 + u, u = Hardtanh(0.6, 1)(0·x) = 0.6: the exact map from 0 goes to 0.6,
    0.9, … → 1.2, so 0 is no equilibrium and no set around it is attracted to it."""
    plant = Plant((x,), (u,), [x / 2 + u], time="discrete", region={"x": (-1, 1)})
    net = nn.Sequential(linear([[0.0]]), nn.Hardtanh(0.6, 1.0))
    z = Fraction(0)
    for _ in range(60):
        z = z / 2 + min(max(Fraction(0), Fraction(6, 10)), Fraction(1))
    assert abs(z - Fraction(12, 10)) < Fraction(1, 10**12)  # the loop's fixed point is 1.2
    c = certify.certify(net, plant, task="roa")
    assert refused(c, "equilibrium", "model[1]"), c.reason
    assert "0.6" in c.reason  # the residual is named


def test_plant_saturation_must_contain_the_controllers_output_at_the_equilibrium():
    """``input_saturation=(0.6, 1)``: u = sat(−0.25·x) = 0.6 at x = 0; the map x ↦ x/2 +
    sat(−x/4) has its fixed point at 1.2 as well."""
    plant = Plant((x,), (u,), [x / 2 + u], time="discrete", region={"x": (-1, 1)},
                  input_saturation=[(0.6, 1.0)])
    z = 0.0
    for _ in range(80):
        z = z / 2 + min(max(-z / 4, 0.6), 1.0)
    assert abs(z - 1.2) < 1e-9
    c = certify.certify(nn.Sequential(linear([[-0.25]])), plant, task="roa")
    assert refused(c, "equilibrium", "saturation"), c.reason


def test_continuous_loop_with_a_non_equilibrium_is_refused():
    """ẋ = −x + Hardtanh(0.6, 1)(0·x): solve_ivp from 0 goes to 0.6, not 0."""
    plant = Plant((x,), (u,), [-x + u], region={"x": (-1, 1)})
    net = nn.Sequential(linear([[0.0]]), nn.Hardtanh(0.6, 1.0))
    sol = solve_ivp(lambda t, z: -z + 0.6, (0, 30), [0.0], rtol=1e-10, atol=1e-12)
    assert abs(sol.y[0, -1] - 0.6) < 1e-6
    c = certify.certify(net, plant, task="roa")
    assert refused(c, "equilibrium"), c.reason


# ---------------------------------------------------------------- 2: an inverted interval


@pytest.mark.parametrize("slope", [-1.0, -0.3, 1.5, 3.0, 0.0, 0.2])
def test_leaky_relu_enclosure_of_any_slope_holds_its_samples(slope):
    """The batched enclosure of LeakyReLU(slope) on boxes across 0 and on either side holds
    the module's own values at dense samples, and its gradient interval the slopes."""
    net = nn.Sequential(nn.LeakyReLU(slope))
    lo = np.array([[-1.0], [0.5], [-0.6], [-2.0]])
    hi = np.array([[0.5], [0.6], [-0.5], [3.0]])
    e = network_enclosure(net, Enclosure.boxes(lo, hi))
    for i in range(len(lo)):
        v = torch.linspace(float(lo[i, 0]), float(hi[i, 0]), 2001, dtype=torch.float64)
        f = net(v[:, None]).detach().numpy()
        assert e.lo[i, 0] <= e.hi[i, 0]
        assert e.lo[i, 0] <= f.min() and f.max() <= e.hi[i, 0], (i, e.lo[i], e.hi[i])
        d = np.where(v.numpy() >= 0, 1.0, slope)
        inside = (v.numpy() > lo[i, 0]) & (v.numpy() < hi[i, 0])
        assert np.all(e.glo[i, 0, 0] <= d[inside]) and np.all(d[inside] <= e.ghi[i, 0, 0])


def _abs_loop(a: float) -> tuple[Plant, nn.Sequential]:
    """x⁺ = x/2 + x⁵/10 + 3y²(1 − u), y⁺ = y/2 with u = tanh(10⁶·|x − a·y|), the absolute
    value written as LeakyReLU(−1): on the line x = a·y, u = 0 and x⁺ ≈ x/2 + 3y²."""
    plant = Plant((x, y), (u,), [x / 2 + x**5 / 10 + 3 * y**2 * (1 - u), y / 2],
                  time="discrete", region={"x": (-1, 1), "y": (-1, 1)})
    net = nn.Sequential(linear([[1.0, -a]]), nn.LeakyReLU(-1.0), linear([[1e6]]), nn.Tanh())
    return plant, net


@pytest.mark.slow
def test_leaky_relu_with_negative_slope_loop_claims_no_diverging_state():
    """The loop of :func:`_abs_loop` with a = 0.9: every state the certificate claims, on
    the line x = a·y, is iterated with the exact map in floats; none may diverge."""
    a = 0.9
    plant, net = _abs_loop(a)
    c = certify.certify(net, plant, task="roa")
    ys = np.linspace(-1, 1, 201)
    pts = np.column_stack([a * ys, ys])
    claimed = pts[c.contains(pts)] if c.certified else pts[:0]
    bad = 0
    for z0 in claimed:
        z = torch.tensor(z0[None], dtype=torch.float64)
        for _ in range(200):
            uu = net(z)[:, 0]
            xx, yy = z[:, 0], z[:, 1]
            z = torch.stack([xx / 2 + xx**5 / 10 + 3 * yy**2 * (1 - uu), yy / 2], dim=1)
            if not torch.isfinite(z).all() or z.abs().max() > 1e6:
                break
        bad += int(not (torch.isfinite(z).all() and z.abs().max() < 1e-3))
    assert bad == 0, f"{bad} of {len(claimed)} claimed states do not converge"


# ---------------------------------------------------------------- 3: training mode


def test_dropout_in_training_mode_is_refused_naming_the_module():
    """x⁺ = 1.2x + Dropout(0.5)(−1.1x) in training mode: the loop is random; with the
    output kept it is x⁺ = −x (the map from 0.5 never converges), dropped x⁺ = 1.2x."""
    plant = Plant((x,), (u,), [sympy.Rational(6, 5) * x + u], time="discrete",
                  region={"x": (-1, 1)})
    net = nn.Sequential(linear([[-1.1]]), nn.Dropout(0.5))
    assert net.training
    z = Fraction(1, 2)
    for _ in range(100):
        z = Fraction(6, 5) * z + 2 * Fraction(-11, 10) * z  # the kept output, scaled by 2
    assert abs(z) == Fraction(1, 2)
    with pytest.raises(UnsupportedModuleError, match=r"model\[1\].*training"):
        certify.certify(net, plant, task="roa")


# ---------------------------------------------------------------- 4: saved files


def _discrete_pair() -> tuple[Plant, nn.Sequential]:
    """x⁺ = x/2 + x³, y⁺ = y/2 on x ∈ [−0.5, 0.5], y ∈ [−2, 2]: x diverges from
    |x| > 1/√2 (x⁺ > x there)."""
    plant = Plant((x, y), (u,), [x / 2 + x**3 + 0 * u, y / 2], time="discrete",
                  region={"x": (-0.5, 0.5), "y": (-2, 2)})
    return plant, nn.Sequential(linear([[0.0, 0.0]]))


def _diverges(z0: np.ndarray) -> bool:
    z = np.array(z0, float)
    for _ in range(100):
        z = np.array([z[0] / 2 + z[0] ** 3, z[1] / 2])
        if abs(z[0]) > 1e6:
            return True
    return bool(abs(z[0]) > 1e-3)


@pytest.fixture(scope="module")
def refined_file(tmp_path_factory):
    plant, net = _discrete_pair()
    c = certify.certify(net, plant, task="roa")
    assert c.certified, c.reason
    path = tmp_path_factory.mktemp("saved") / "refined.json"
    c.save(path)
    return plant, net, c, path


def _edit(path, tmp_path, fn) -> str:
    d = json.loads(path.read_text())
    fn(d)
    out = tmp_path / "edited.json"
    out.write_text(json.dumps(d))
    return out


def test_reordered_states_and_box_are_matched_by_name(refined_file, tmp_path):
    """The "states" and "box" keys re-ordered: the loaded certificate claims no state outside
    the proved box, and none that diverges (states drawn over the box and its transpose)."""
    plant, net, c, path = refined_file

    def swap(d):
        d["states"] = d["states"][::-1]
        d["box"] = dict(reversed(list(d["box"].items())))
    edited = certify.load(_edit(path, tmp_path, swap), plant=plant, controller=net)
    z = np.random.default_rng(0).uniform([-2, -2], [2, 2], (20_000, 2))
    claimed = z[edited.contains(z)] if edited.certified else z[:0]
    assert np.all(np.abs(claimed[:, 0]) <= 0.5) and np.all(np.abs(claimed[:, 1]) <= 2)
    assert not any(_diverges(p) for p in claimed[:500])
    if edited.certified:
        assert edited.verify()
        assert np.array_equal(edited.contains(z), c.contains(z))


def test_edited_area_is_recomputed_or_refused(refined_file, tmp_path):
    plant, net, c, path = refined_file

    def inflate(d):
        d["area"] = 10 * d["area"]
    edited = certify.load(_edit(path, tmp_path, inflate), plant=plant, controller=net)
    box_area = 1.0 * 4.0
    assert not edited.certified or edited.area <= box_area
    assert not edited.certified and "area" in edited.reason


def test_a_small_edit_of_the_area_is_refused_and_the_saved_area_reloads_exactly(
        refined_file, tmp_path):
    """The reported area is a function of the proof's cells (the same samples of the same
    cells on load): the file's own number reloads as it is, one made 0.1 % larger does not."""
    plant, net, c, path = refined_file
    again = certify.load(path, plant=plant, controller=net)
    assert again.certified and again.area == c.area

    def nudge(d):
        d["area"] = 1.001 * d["area"]
    edited = certify.load(_edit(path, tmp_path, nudge), plant=plant, controller=net)
    assert not edited.certified and '"area"' in edited.reason


def test_single_certificate_with_only_V_edited_is_refused(tmp_path):
    """A ``method="single"`` certificate whose "V" is divided by 4 ("V_centered" kept): the
    claimed set would be {V/4 ≤ γ}, twice as wide as the proved one."""
    plant = Plant((x, y), (u,), [-x + u, -y + x**2 / 4], region={"x": (-1, 1), "y": (-1, 1)})
    net = nn.Sequential(linear([[0.0, 0.0]]))
    c = certify.certify(net, plant, task="roa", options=certify.CertifyOptions(method="single"))
    assert c.certified, c.reason
    path = c.save(tmp_path / "single.json")

    def quarter(d):
        d["V"]["coefficients"] = [str(Fraction(v) / 4) for v in d["V"]["coefficients"]]
    edited = certify.load(_edit(path, tmp_path, quarter), plant=plant, controller=net)
    z = np.random.default_rng(1).uniform(-1, 1, (20_000, 2))
    if edited.certified:
        assert np.array_equal(edited.contains(z), c.contains(z))
    else:
        assert '"V"' in edited.reason or "V " in edited.reason


def test_verify_without_plant_and_controller_names_what_is_needed(refined_file):
    _, _, _, path = refined_file
    bare = certify.load(path)
    with pytest.raises(InvalidParameterError, match=r"certify\.load\(path, plant=.*controller="):
        bare.verify()


# ---------------------------------------------------------------- 5: clean refusals


def test_marginal_discrete_loop_is_refused_cleanly():
    """x⁺ = x − x³: the linearisation x⁺ = x is marginal (the discrete Lyapunov equation is
    singular); the exact map from 0.5 creeps to 0 only like 1/√(2k), so no exponential
    certificate exists at the origin — a refusal, not a LinAlgError."""
    plant = Plant((x,), (u,), [x - x**3 + u], time="discrete", region={"x": (-1, 1)})
    z = 0.5
    for _ in range(1000):
        z = z - z**3
    assert 0.02 < z < 0.03  # ~1/√(2·1000): the convergence is not exponential
    c = certify.certify(nn.Sequential(linear([[0.0]])), plant, task="roa")
    assert refused(c, "marginally stable"), c.reason


@pytest.mark.parametrize("w", [float("nan"), float("inf"), 1e200])
def test_non_finite_or_huge_weights_are_refused_naming_the_module(w):
    plant = Plant((x,), (u,), [x / 2 + u], time="discrete", region={"x": (-1, 1)})
    with pytest.raises(InvalidParameterError, match=r"model\[0\].*weight"):
        certify.certify(nn.Sequential(linear([[w]])), plant, task="roa")


@pytest.mark.parametrize("box", [(-1, float("inf")), (float("-inf"), 1)])
def test_an_infinite_region_bound_is_refused(box):
    from certify.errors import EmptySetError

    plant = Plant((x,), (u,), [x / 2 + u], time="discrete")
    with pytest.raises(EmptySetError, match="'x'"):
        certify.certify(nn.Sequential(linear([[0.0]])), plant, task="roa", region={"x": box})
