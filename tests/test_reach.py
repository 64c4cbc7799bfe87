"""certify.reach: validated multi-step reachable sets (paper, figures ReachTanhAF and
ReachRationalAF), the closed-loop baselines, and bad input."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction

import numpy as np
import pytest
import torch
from torch import nn

import certify
from certify import SemialgebraicSet
from certify.benchmarks import load_controller
from certify.errors import DimensionError, EmptySetError, PlantError
from certify.reachability.reach import Polytope, propagate, reach, saturated, template_directions
from torch_ratnn import Rtanh

X0 = [(2.5, 3.0), (-0.25, 0.25)]


def LinearPlant(A, B, saturation=None, time="discrete"):  # noqa: N802
    """``z⁺ = A z + B sat(u)`` as a :class:`certify.Plant` (exact coefficients)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    states = [f"x{i}" for i in range(A.shape[0])]
    inputs = [f"u{j}" for j in range(B.shape[1])]
    dyn = [" + ".join(f"({Fraction(float(c)).limit_denominator(1000)})*{v}"
                      for c, v in zip(row, states + inputs, strict=True) if c)
           for row in np.hstack([A, B])]
    return certify.Plant(states, inputs, dyn, time=time, input_saturation=saturation)


@pytest.fixture(scope="module")
def double_integrator():
    """nfl_veripy's double integrator with its published ReLU controller."""
    return (load_controller("nfl-veripy-double-integrator"),
            LinearPlant([[1, 1], [0, 1]], [[0.5], [1]], saturation=((-1.0, 1.0),)))


@pytest.fixture(scope="module")
def di_result(double_integrator):
    net, plant = double_integrator
    return reach(net, plant, X0, 5, sparse=False, executor="serial", progress=False)


def test_double_integrator_sets_are_validated_and_contain_every_trajectory(di_result):
    assert di_result.validated and not di_result.fallbacks
    assert len(di_result.polytopes) == 6 and len(di_result.timings) == 5
    assert di_result.check(10_000).shape == (0, 2)
    # the sets are not vacuous: within 5 % of the sampled boxes' widths after one step
    lo, hi = di_result.sampled_boxes(10_000)[1]
    box = np.array(list(di_result.polytopes[1].box().values()))
    assert np.all(box[:, 1] - box[:, 0] <= 1.05 * (hi - lo) + 1e-3)


def test_double_integrator_tighter_than_linear_bounds_at_every_step(double_integrator,
                                                                    di_result):
    net, plant = double_integrator
    lin = propagate(net, plant, X0, 5, method="linear")
    box = propagate(net, plant, X0, 5, method="interval")
    ours, theirs, ibp = di_result.areas(), lin.areas(), box.areas()
    assert all(o < t for o, t in zip(ours[1:], theirs[1:], strict=True)), (ours, theirs)
    assert all(t <= i for t, i in zip(theirs[1:], ibp[1:], strict=True)), (theirs, ibp)
    assert lin.check(10_000).size == 0 and box.check(10_000).size == 0


def test_a_false_set_is_caught_by_check(di_result):
    shrunk = Polytope(di_result.polytopes[2].A, di_result.polytopes[2].b - 0.05,
                      di_result.polytopes[2].states)
    bad = type(di_result)(di_result.polytopes[:2] + [shrunk], di_result.timings[:2],
                          [], di_result.plant, di_result.controller, di_result.initial_set)
    assert len(bad.check(2_000)) > 0


def test_unvalidated_facets_fall_back_to_interval_bounds(double_integrator, monkeypatch):
    """A solver answer whose certificate does not validate never enters the polytope."""
    from certify.sos import SOSProgram

    real = SOSProgram.solve

    def unvalidated(self, *args, **kwargs):
        sol = real(self, *args, **kwargs)
        sol.objective, sol.validated_bound, sol.validation = -1e9, None, None
        return sol

    monkeypatch.setattr(SOSProgram, "solve", unvalidated)
    net, plant = double_integrator
    r = reach(net, plant, X0, 1, executor="serial", progress=False)
    lin = propagate(net, plant, X0, 1, method="linear")
    assert not r.validated and len(r.fallbacks) == 4
    assert all(f.source == "interval" and f.sos_bound is None for f in r.fallbacks)
    assert np.all(r.polytopes[1].b >= lin.polytopes[1].b - 1e-9)  # the Reach-LP bound
    assert r.check(10_000).size == 0


def _rtanh_loop():
    torch.manual_seed(3)
    net = nn.Sequential(nn.Linear(2, 3, dtype=torch.float64), Rtanh(),
                        nn.Linear(3, 1, dtype=torch.float64))
    with torch.no_grad():
        net[2].weight.mul_(0.3)
    plant = LinearPlant([[1, 0.1], [0, 0.9]], [[0.0], [0.1]], saturation=((-1.0, 1.0),))
    return net, plant


def test_rtanh_loop_sound_sparse_and_in_parallel():
    net, plant = _rtanh_loop()
    x0 = [(0.4, 0.6), (-0.1, 0.1)]
    with ThreadPoolExecutor(2) as pool:
        r = reach(net, plant, x0, 2, template=6, degree=4, executor=pool, progress=False)
    assert r.validated
    assert r.check(10_000).size == 0
    assert r.polytopes[1].A.shape == (8, 2)  # the 4 axis directions and 4 more of the 6
    lin = propagate(net, plant, x0, 2)
    assert all(o <= t + 1e-9 for o, t in zip(r.areas()[1:], lin.areas()[1:], strict=True))


def test_degree_four_rtanh_steps_use_the_exact_equality_and_term_sparsity():
    """From degree 4 the cubic Rtanh equality stays in the Psatz set and ``terms="auto"``
    is term sparsity; below, the equality is left out and the bases are full."""
    from certify.reachability.step import facet_program, facet_tasks, one_step

    net, plant = _rtanh_loop()
    prev = Polytope(np.vstack([np.eye(2), -np.eye(2)]), np.array([0.6, 0.1, -0.4, 0.1]),
                    ("x0", "x1"))
    step = one_step(saturated(net, plant), plant, prev, None, True, True)
    md = {"boxes": 0, "inequalities": 0}
    four = facet_tasks(1, step, np.eye(2), 4, md, "clarabel")
    two = facet_tasks(1, step, np.eye(2), 2, md, "clarabel")
    assert [t.terms for t in four] == ["sparse"] * 2 and [t.terms for t in two] == ["full"] * 2
    cubic = [h for h in four[0].region.equalities if h.degree == 3]
    assert len(cubic) == 3 and not [h for h in two[0].region.equalities if h.degree == 3]
    assert facet_tasks(1, step, np.eye(2), 4, md, "clarabel", terms="full")[0].terms == "full"
    sparse, full = (facet_program(t) for t in (four[0], facet_tasks(
        1, step, np.eye(2), 4, md, "clarabel", terms="full")[0]))
    assert sum(b * b for b in sparse.block_sizes) <= sum(b * b for b in full.block_sizes)


def test_lean_multipliers_keep_degree_four_small_and_sound():
    """The default multipliers (:func:`lean_multipliers`): at degree 2 the program is the
    full Psatz's; at degree 4 every equality multiplier is at most affine, the program is
    smaller, it validates, and its bound on x1⁺ (through the network) is never below the
    full degree-4 one (a subset of its certificates) nor below a sampled true successor."""
    from certify.reachability.step import facet_program, facet_tasks, lean_multipliers, one_step

    net, plant = _rtanh_loop()
    prev = Polytope(np.vstack([np.eye(2), -np.eye(2)]), np.array([0.6, 0.1, -0.4, 0.1]),
                    ("x0", "x1"))
    step = one_step(saturated(net, plant), plant, prev, None, True, True)
    md = {"boxes": 0, "inequalities": 0}
    two, two_md = (facet_tasks(1, step, np.eye(2), 2, m, "clarabel")[0] for m in (None, md))
    assert facet_program(two).block_sizes == facet_program(two_md).block_sizes
    lean, full = (facet_tasks(1, step, np.eye(2), 4, m, "clarabel")[1] for m in (None, md))
    assert lean.multiplier_degrees == lean_multipliers(lean.region, 4)
    eqs = {lab: h.degree for h, lab in zip(lean.region.equalities,
                                           lean.region.equality_labels, strict=True)}
    assert {lean.multiplier_degrees[lab] for lab in eqs} == {1}  # cubic Rtanh and linear
    p_lean, p_full = facet_program(lean), facet_program(full)
    assert p_lean.space.n < p_full.space.n
    s_lean, s_full = p_lean.solve(), p_full.solve()
    assert s_lean.validated and s_full.validated, (s_lean.attempts, s_full.attempts)
    assert s_lean.validated_bound >= s_full.validated_bound - 1e-9
    rng = np.random.default_rng(0)
    x = rng.uniform([0.4, -0.1], [0.6, 0.1], size=(20_000, 2))
    with torch.no_grad():
        u = np.clip(net(torch.as_tensor(x)).numpy(), -1.0, 1.0)
    succ = x @ np.array([[1, 0.1], [0, 0.9]]).T + u @ np.array([[0.0, 0.1]])
    assert succ[:, 1].max() <= s_lean.validated_bound  # x1⁺ = 0.9 x1 + 0.1 u: the network's


def test_paper_pendulum_degree_four_rtanh_steps_hold_the_true_states():
    """Two degree-4 steps of the paper's Rtanh twin (exact equality, term sparsity, lean
    multipliers), 8 directions: validated, and every state of the Euler map written out in
    numpy (tests/paper_pendulum.py, not the library's) from 10⁴ initial states lies in the
    sets, which are within 2× of the sampled states' box and tighter than Reach-LP."""
    import paper_pendulum

    net = load_controller("paper-pendulum-rtanh")
    x0 = [(0.4, 0.5), (0.4, 0.5)]
    r = reach(net, certify.loops.plants.pendulum(), x0, 2, template=8, degree=4,
              executor="serial", progress=False)
    assert r.validated and not r.fallbacks
    assert any(f.source == "sos" for f in r.records if f.step == 2)
    z = np.random.default_rng(5).uniform(0.4, 0.5, size=(10_000, 2))
    lin = propagate(net, certify.loops.plants.pendulum(), x0, 2)
    for t in (1, 2):
        z, _ = paper_pendulum.euler(net, z, 1, (np.inf, np.inf))
        p = r.polytopes[t]
        assert np.all(z @ p.A.T <= p.b + 1e-12), f"a true state leaves the step-{t} set"
        box = float(np.prod(z.max(axis=0) - z.min(axis=0)))
        assert p.area() <= 2 * box and p.area() < lin.areas()[t]


@pytest.mark.slow
def test_unrolling_is_sound_and_never_looser(double_integrator, di_result):
    """Never looser than step by step beyond the certificates' back-off (step 1 is the same
    program: 0.3518018 vs 0.3517983), and it does not accumulate the wrapping."""
    net, plant = double_integrator
    r = reach(net, plant, X0, 3, unroll=3, executor="serial", progress=False)
    assert r.validated and r.check(10_000).size == 0
    assert any(f.unrolled for f in r.records)
    one_step = di_result.areas()[1:4]
    assert all(u <= o * (1 + 1e-4) for u, o in zip(r.areas()[1:], one_step, strict=True))
    assert r.areas()[3] < 0.9 * one_step[2]


def test_bad_input_gives_specific_errors(double_integrator):
    net, plant = double_integrator
    continuous = LinearPlant([[1, 1], [0, 1]], [[0.5], [1]], time="continuous")
    with pytest.raises(PlantError, match="discrete-time"):
        reach(net, continuous, X0, 2)
    with pytest.raises(DimensionError, match="3 intervals"):
        reach(net, plant, X0 + [(0, 1)], 2)
    with pytest.raises(DimensionError, match="not the plant's states"):
        reach(net, plant, SemialgebraicSet.box({"a": (0, 1), "b": (0, 1)}), 2)
    with pytest.raises(EmptySetError, match="unbounded in 'x1'"):
        reach(net, plant, [(2.5, 3.0), (-np.inf, 0.25)], 2)
    with pytest.raises(EmptySetError, match="unbounded in 'x1'"):
        reach(net, plant, SemialgebraicSet("x0 x1", boxes={"x0": (0, 1)}), 2)
    with pytest.raises(DimensionError, match="2 states"):
        template_directions(3, 8)
    with pytest.raises(PlantError):
        propagate(net, continuous, X0, 2)


def test_saturation_is_appended_unless_present(double_integrator):
    net, plant = double_integrator
    assert saturated(net, plant) is net  # nfl's loader ends in Hardtanh(−1, 1)
    wide = LinearPlant([[1, 1], [0, 1]], [[0.5], [1]], saturation=((-0.5, 0.5),))
    assert isinstance(saturated(net, wide)[-1], nn.Hardtanh)
    two = LinearPlant(np.eye(2), np.eye(2), saturation=((-1.0, 1.0), (0.0, 2.0)))
    lin = nn.Linear(2, 2, dtype=torch.float64)
    z = torch.randn(50, 2, dtype=torch.float64) * 3
    out = saturated(lin, two)(z).detach()
    ref = torch.stack([lin(z)[:, 0].clamp(-1, 1), lin(z)[:, 1].clamp(0, 2)], 1).detach()
    assert torch.allclose(out, ref, atol=1e-12)


def test_polytope_geometry_and_plot(di_result):
    square = Polytope(np.vstack([np.eye(2), -np.eye(2), [[1, 1]]]),
                      np.array([1, 1, 0, 0, 1.0]), ("a", "b"))
    assert square.area() == pytest.approx(0.5)
    assert square.box() == {"a": (0.0, 1.0), "b": (0.0, 1.0)}
    assert list(square.contains(np.array([[0.2, 0.2], [0.9, 0.9]]))) == [True, False]
    import matplotlib

    matplotlib.use("Agg")
    ax = di_result.plot(samples=200)
    assert ax.get_xlabel() == "x0"
    assert "step 5" in di_result.summary()


def test_pendulum_with_sin_enclosure_is_sound():
    """The paper's discretised pendulum (sin θ as a Taylor polynomial with a boxed remainder)
    with its 5×5 tanh controller: the Reach-LP propagation over six steps and one validated
    SOS step contain every sampled trajectory (the enclosure is the tighter of degree 2
    about θ = 0 over the hull of the box and 0, and degree 1 about the box's midpoint)."""
    plant = certify.loops.plants.pendulum()
    net = load_controller("paper-pendulum-tanh")
    x0 = [(0.4, 0.5), (0.4, 0.5)]
    assert propagate(net, plant, x0, 6).check(10_000).size == 0
    r = reach(net, plant, x0, 1, executor="serial", progress=False)
    assert r.validated and r.check(10_000).size == 0
    lin = propagate(net, plant, x0, 1)
    assert r.areas()[1] < lin.areas()[1]


@pytest.mark.parametrize("box", [(0.4375, 0.4625), (0.4, 0.5), (-0.1, 0.1), (-0.5, -0.3)])
def test_the_sin_enclosure_of_a_step_shrinks_with_its_box_and_holds(box):
    """``polynomial_model_on`` (one reach step's plant model): on a box away from the
    equilibrium θ = 0 the midpoint enclosure (degree 1) is chosen, its remainder bound
    shrinks with the box's width squared, not with |θ|³ as about 0 (0.0165 on
    [0.4, 0.4625]), and on a box around 0 the degree-2 one about 0 stays. Either way the
    true sin θ − T(θ) satisfies the remainder's box and sector at sampled θ, and ω⁺ stays
    affine in the states (the Reach-LP lines apply)."""
    import sympy

    from certify.reachability.model import pinned, polynomial_model_on

    plant = certify.loops.plants.pendulum()
    pm = polynomial_model_on(plant, {"theta": box, "omega": (0.4, 0.5)})
    (enc,) = pm.enclosures
    w = box[1] - box[0]
    lo, hi = box
    if lo > 0 or hi < 0:
        assert enc.center == pytest.approx(lo + w / 2)
        assert enc.bound <= max(abs(lo), abs(hi)) * w * w / 8 * (1 + 1e-9)
    else:
        assert enc.center == 0.0
    assert all(f.degree <= 1 for f in pinned(pm, {})[0])  # coefficients κ pinned
    th = np.linspace(lo, hi, 2001)
    taylor = sympy.lambdify(sympy.Symbol("theta"), enc.taylor, "numpy")(th)
    r = np.sin(th) - taylor
    assert np.all(np.abs(r) <= enc.bound)
    a, b = enc.sector
    d = th - enc.center
    assert np.all((r - a * d) * (b * d - r) >= -1e-15)
