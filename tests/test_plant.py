"""certify.Plant and certify.loops.plants (issue 8, item 1): recast, sound enclosures, rigorous
coefficient brackets, simulation, linearisation, errors that name the offending piece."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import sympy
import torch

from certify import Plant, plants
from certify.errors import DimensionError, EmptySetError, NotPolynomialError


def _model_values(model, z_user, u, extra=None):
    """f of the polynomial model at lifted user states, inputs ``u`` and coefficient
    parameters at their midpoints."""
    zs = model.lift(z_user)
    cols = {v: zs[:, i] for i, v in enumerate(model.states)}
    cols.update({v: u[:, j] for j, v in enumerate(model.inputs)})
    cols.update({k: np.full(len(zs), v) for k, v in model.nominal().items()})
    cols.update(extra or {})
    return np.stack([p.evaluate({v: cols[v] for v in p.vars}) for p in model.f], axis=1)


def test_pendulum_recast_is_exact_in_continuous_time():
    p = plants.pendulum(time="continuous")
    m = p.polynomial_model()
    assert m.states == ("theta", "omega", "sin_theta", "cos_theta") and m.exact
    assert m.equilibrium == {"theta": 0.0, "omega": 0.0, "sin_theta": 0.0, "cos_theta": 1.0}
    rng = np.random.default_rng(0)
    z, u = rng.uniform(-2, 2, (50, 2)), rng.uniform(-1, 1, (50, 1))
    lifted = m.lift(z)
    assert np.all(m.constraints.contains(np.column_stack(
        [lifted] + [np.full(50, v) for v in m.nominal().values()])))
    got = _model_values(m, z, u)
    th, om = z[:, 0], z[:, 1]
    acc = 20 * np.sin(th) - 40 / 3 * om + 80 / 3 * u[:, 0]
    want = np.column_stack([om, acc, np.cos(th) * om, -np.sin(th) * om])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_inexact_coefficients_are_bracketed_by_floats():
    m = plants.pendulum(time="continuous").polynomial_model()
    assert len(m.coefficients) == 2
    exact = {sympy.Rational(-40, 3), sympy.Rational(80, 3)}
    for lo, hi in m.coefficients.values():
        assert lo < hi and any(sympy.Rational(lo) < c < sympy.Rational(hi) for c in exact)
    assert set(m.coefficients) <= set(m.aux)
    assert all(m.constraints.boxes[k] == v for k, v in m.coefficients.items())


def test_float_coefficients_stay_floats():
    x, u = sympy.symbols("x u")
    m = Plant((x,), (u,), [-x + 0.5 * u + 0.25 * x**3]).polynomial_model()
    assert not m.coefficients and m.aux == ()


@pytest.mark.parametrize("fname", ["sin", "cos", "exp"])
def test_enclosures_hold_on_their_box(fname):
    x, u = sympy.symbols("x u")
    fn = getattr(sympy, fname)
    dyn = [x + u + fn(x) - fn(0)]
    plant = Plant((x,), (u,), dyn, time="discrete", equilibrium={"x": 0.0})
    box = (-1.3, 0.9)
    m = plant.polynomial_model(box={"x": box})
    assert not m.exact and len(m.enclosures) == 1
    enc = m.enclosures[0]
    xs = np.concatenate([np.linspace(*box, 2001), [0.0, 1e-9, -1e-9]])
    taylor = sympy.lambdify(sympy.Symbol("x"), enc.taylor)(xs)
    r = getattr(np, fname)(xs) - taylor
    pts = {"x": xs, enc.remainder: r}
    assert np.all(m.constraints.contains(pts, tol=0.0))
    # the enclosure is tight enough to matter: the sector is at most 4x the true range
    ratio = r[np.abs(xs) > 1e-3] / xs[np.abs(xs) > 1e-3]
    a, b = enc.sector
    assert a <= ratio.min() and ratio.max() <= b and (b - a) <= 4 * np.ptp(ratio) + 1e-12


def test_yin_pendulum_model_matches_the_euler_step():
    p = plants.yin_pendulum()
    box = {"theta": (-1.0, 1.0), "omega": (-3.0, 3.0)}
    m = p.polynomial_model(box=box)
    rng = np.random.default_rng(1)
    z, u = rng.uniform(-1, 1, (40, 2)), rng.uniform(-0.7, 0.7, (40, 1))
    r = np.sin(z[:, 0]) - z[:, 0]
    got = _model_values(m, z, u, {"r_sin_theta": r})
    th, om = z[:, 0], z[:, 1]
    want = np.column_stack([th + 0.02 * om,
                            om + 0.02 * (20 * np.sin(th) - 0.05 / 0.0375 * om + u[:, 0] / 0.0375)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    tr = p.simulate(lambda s: torch.zeros(s.shape[0], 1), torch.tensor(z), 1)
    np.testing.assert_allclose(tr[:, 1].numpy(), want - np.column_stack(
        [0 * th, 0.02 * u[:, 0] / 0.0375]), rtol=1e-12, atol=1e-12)


def test_simulate_rk4_and_saturation():
    x, u = sympy.symbols("x u")
    plant = Plant((x,), (u,), [x + u], input_saturation=(-0.5, 0.5))
    tr = plant.simulate(lambda z: -3 * z, torch.tensor([[0.1], [10.0]]), 100, dt=0.01)
    assert tr.shape == (2, 101, 1) and tr.dtype == torch.float64
    np.testing.assert_allclose(tr[0, -1, 0].item(), 0.1 * np.exp(-2.0), rtol=1e-7)
    assert tr[1, -1, 0].item() > 10.0  # saturated at 0.5 the input cannot hold x = 10
    a, b = plants.pendulum(time="continuous").linearize()
    np.testing.assert_allclose(a, [[0, 1], [20, -40 / 3]])
    np.testing.assert_allclose(b, [[0], [80 / 3]])
    lin = Plant((x,), (u,), [-2 * x])
    tr = lin.simulate(lambda z: 0 * z, torch.ones(1, 1), 10, dt=0.1)
    np.testing.assert_allclose(tr[0, -1, 0].item(), scipy.linalg.expm([[-2.0]])[0, 0], rtol=1e-4)


def test_paper_plants():
    one = plants.one_dimensional()
    assert one.region.boxes == {"z": (-10.0, 10.0)} and one.input_saturation == ((-10.0, 10.0),)
    three = plants.three_dimensional()
    assert three.n_states == 3 and len(three.region.inequalities) == 1
    syn = plants.pendulum_synthesis()
    m = syn.polynomial_model()
    assert {"delta", "w"} <= set(m.aux) and m.constraints.boxes["w"] == (-0.1, 0.1)
    lo, hi = m.constraints.boxes["delta"]
    assert lo == pytest.approx(1 / 0.6) and hi == pytest.approx(1 / 0.4)
    an = plants.pendulum()
    assert an.time == "discrete" and float(an.dt) == pytest.approx(0.2)


def test_errors_name_the_offending_piece():
    x, y, u = sympy.symbols("x y u")
    with pytest.raises(NotPolynomialError, match="tanh"):
        Plant((x,), (u,), [sympy.tanh(x) + u]).polynomial_model(box={"x": (-1, 1)})
    with pytest.raises(NotPolynomialError, match="sin"):
        Plant((x, y), (u,), [sympy.sin(x * y), u]).polynomial_model(box={"x": (-1, 1)})
    with pytest.raises(NotPolynomialError, match="power"):
        Plant((x,), (u,), [u * sympy.sqrt(1 + x**2)]).polynomial_model()
    with pytest.raises(EmptySetError, match=r"denominator x\*\*2 \+ 1 needs bounded boxes"):
        Plant((x,), (u,), [u / (1 + x**2)]).polynomial_model()
    with pytest.raises(EmptySetError, match="box"):
        Plant((x,), (u,), [sympy.sin(x) + u], time="discrete").polynomial_model()
    with pytest.raises(DimensionError, match="2 dynamics"):
        Plant((x,), (u,), [x, u])
    with pytest.raises(DimensionError, match="'y'"):
        Plant((x,), (u,), [x + y])
    with pytest.raises(ValueError, match="not an equilibrium"):
        Plant((x,), (u,), [x + u + 1])
    with pytest.raises(DimensionError, match="columns"):
        plants.one_dimensional().simulate(lambda z: z, torch.zeros(2, 3), 1)


@pytest.mark.parametrize("kind", ["tanh", "rtanh", "rtanh-swap"])
def test_paper_pendulum_controllers_stabilise(kind):
    from certify.benchmarks import load_controller

    net = load_controller(f"paper-pendulum-{kind}")
    assert all(p.dtype == torch.float64 for p in net.parameters())
    assert net(torch.zeros(1, 2, dtype=torch.float64)).item() == 0.0
    z0 = torch.tensor(np.random.default_rng(0).uniform(-1, 1, (64, 2)))
    tr = plants.pendulum().simulate(net, z0, 200)
    assert tr[:, -1].abs().max() < 1e-6


@pytest.mark.parametrize("fname, box, center", [
    ("sin", (0.4, 0.5), 0.0), ("sin", (-0.9, -0.2), 0.0), ("cos", (0.3, 1.2), 0.0),
    ("sin", (-1.0, 2.0), 0.0), ("exp", (0.5, 1.5), 0.0), ("sin", (2.0, 3.0), 1.0)])
def test_enclosure_holds_on_boxes_without_the_equilibrium(fname, box, center) -> None:
    """The Taylor remainder's ξ lies between the equilibrium and x: on a box that does not
    contain the equilibrium its derivative must be bounded over the hull of both."""
    from certify.loops.enclosure import enclose

    x = sympy.Symbol("x")
    for degree in (1, 2, 3):
        enc = enclose(fname, x, center, box, degree, "r")
        t = np.linspace(*box, 2001)
        taylor = sympy.lambdify(x, enc.taylor, "numpy")(t) * np.ones_like(t)
        r = getattr(np, fname)(t) - taylor
        assert np.all(np.abs(r) <= enc.bound), (fname, box, degree)
        keep = np.abs(t - center) > 1e-9
        ratio = r[keep] / (t[keep] - center)
        lo, hi = enc.sector
        assert np.all(ratio >= lo - 1e-15) and np.all(ratio <= hi + 1e-15), (fname, box, degree)
