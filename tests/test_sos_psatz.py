"""add_nonneg (eq. (psatz)): degrees, box shortcuts, cliques="auto", vanishing multipliers,
size guards, short reprs; the chordal cliques and the LP Newton test on their own."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch
from torch import nn

import certify
import certify.poly.hull as hull
import torch_ratnn
from certify import Polynomial, SemialgebraicSet, SOSProgram, variables
from certify.errors import DegreeError, DimensionError, ProgramTooLargeError
from certify.sos.sparsity import chordal_cliques


def _net(widths, act, seed=0, scale=1.0, bias=True):
    torch.manual_seed(seed)
    layers = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b, bias=bias), act()]
    net = nn.Sequential(*layers[:-1]).double()
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(scale)
    return net


def _used(p):
    return {v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u}


# ------------------------------------------------------------------ degrees


def test_degree_is_checked_and_never_exceeded():
    x, y = variables("x y")
    S = SemialgebraicSet("x y", equalities=[x**3 - y], boxes={"x": (-1, 1)},
                         equality_labels=["cubic"])
    for bad in (2.5, -2, 3, True, "4"):
        with pytest.raises(DegreeError):
            SOSProgram().add_nonneg(1 - y, on=S, degree=bad)
    with pytest.raises(DegreeError, match="'cubic'.*degree >= 4"):
        SOSProgram().add_nonneg(1 - y, on=S, degree=2)  # cubic equality: vacuous multiplier
    with pytest.raises(DegreeError, match="expression has degree 6"):
        SOSProgram().add_nonneg(x**6, on=S, degree=4)
    for d in (None, 4, 6):
        prog = SOSProgram()
        m = prog.add_nonneg(1 - y, on=S, degree=d)
        top = 4 if d is None else d  # None picks 4: the cubic rounded up to even
        assert m.constraint.expr.degree <= top
        assert all((s * g).degree <= top for s, g in zip(m.sos, m.inequalities, strict=True))
        assert all((t * h).degree <= top for t, h in zip(m.free, m.equalities, strict=True))
        assert m.free[0].degree == top - 3
    with pytest.raises(DegreeError, match="even degree <= 2"):
        SOSProgram().add_nonneg(1 - y, on=S, degree=4, multiplier_degrees={"boxes": 4})
    with pytest.raises(DegreeError, match="neither constraint labels"):
        SOSProgram().add_nonneg(1 - y, on=S, degree=4, multiplier_degrees={"nope": 0})
    m = SOSProgram().add_nonneg(1 - y, on=S, degree=4,
                                multiplier_degrees={"boxes": 0, "cubic": 0})
    assert m.sos[0].degree == 0 and m.free[0].degree == 0


# ------------------------------------------------------------------ box shortcuts


def test_box_shortcuts_work_or_raise():
    x0, x = variables("x0 x")
    for on, p in (([(-1, 1)], 1 - x0**2), ({"x": (-1, 1)}, 1 - x**2)):
        prog = SOSProgram()
        m = prog.add_nonneg(p + 0.1, on=on, degree=2)
        assert len(m.sos) == 1  # the box is used, not ignored
        assert prog.solve().validated
        prog = SOSProgram()
        prog.add_nonneg(p - 0.1, on=on, degree=2)  # false at the box's ends
        assert not prog.solve().validated
    with pytest.raises(DimensionError, match="boxes x0.*uses \\['x'\\]"):
        SOSProgram().add_nonneg(1 - x**2, on=[(-1, 1)])
    with pytest.raises(DimensionError, match="pair"):
        SOSProgram().add_nonneg(1 - x**2, on={"x": (-1, 0, 1)})
    with pytest.raises(DimensionError, match="SemialgebraicSet or a box"):
        SOSProgram().add_nonneg(1 - x**2, on=object())
    with pytest.raises(certify.errors.CertifyError):
        SOSProgram().add_nonneg(1 - x**2, on={"x": (float("nan"), 1)})


# ------------------------------------------------------------------ cliques


def test_chordal_cliques_are_the_maximal_cliques_of_a_chordal_extension():
    nx = pytest.importorskip("networkx")
    from networkx.algorithms.chordal import chordal_graph_cliques, is_chordal

    rng = random.Random(0)
    for _ in range(200):
        nodes = [f"v{i}" for i in range(rng.randint(1, 12))]
        groups = [rng.sample(nodes, rng.randint(1, min(3, len(nodes))))
                  for _ in range(rng.randint(0, 10))]
        cliques = chordal_cliques(nodes, groups)
        h = nx.Graph()
        h.add_nodes_from(nodes)
        for c in cliques:
            h.add_edges_from((a, b) for a in c for b in c if a != b)
        assert is_chordal(h)
        assert all(any(set(g) <= set(c) for c in cliques) for g in groups)
        assert sorted(map(sorted, cliques)) == sorted(map(sorted, chordal_graph_cliques(h)))


def test_auto_cliques_follow_the_layers_and_hold_every_constraint():
    net = _net([1, 2, 2, 1], torch_ratnn.Rtanh, seed=1)
    S = certify.export(net, [(-1, 1)])
    out = Polynomial.variable(S.output_vars[0])
    bounds = {}
    for mode in (None, "auto", "dense"):
        prog = SOSProgram()
        g = prog.scalar("gamma")
        m = prog.add_nonneg(g - out, on=S, degree=4, cliques=mode)
        assert len(repr(m)) < 300
        if mode != "dense":
            assert m.mode == "auto" and len(m.cliques) > 1
            for h in S.equalities:  # no layer clique holds a neuron's equality; these do
                assert any(_used(h) <= set(c) for c in m.cliques)
            for s, c_vars in zip(m.free, S.equalities, strict=True):
                best = min((c for c in m.cliques if _used(c_vars) <= set(c)), key=len)
                assert set(s.vars) == set(best)
        else:
            assert m.mode == "dense" and m.cliques is None
        prog.minimize(g)
        sol = prog.solve()
        assert sol.status == "optimal"
        bounds[mode] = sol.value(g)
    x = torch.rand(20000, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        sampled = float(net(2 * x - 1).max())
    assert bounds[None] == bounds["auto"]
    assert bounds["dense"] <= bounds["auto"] + 1e-6  # the dense relaxation is never weaker
    assert min(bounds.values()) >= sampled - 1e-6


def test_layer_cliques_by_hand_raise_instead_of_misplacing_multipliers():
    net = _net([1, 2, 1], torch_ratnn.Rtanh)
    S = certify.export(net, [(-1, 1)])
    out = Polynomial.variable(S.output_vars[0])
    with pytest.raises(DimensionError, match="no clique holds.*cliques='auto'"):
        SOSProgram().add_nonneg(1 - out, on=S, degree=4, cliques=list(S.layers.values()))


# ------------------------------------------------------------------ vanishing multipliers


def test_decrease_condition_of_a_closed_loop_validates_with_vanishing_multipliers():
    """ẋ = −x + u(x), u a small bias-free Rtanh network, V = x²: −V̇ − 0.1x² ≥ 0 on the
    network's set. It vanishes at the equilibrium x = 0 (every neuron 0 there)."""
    net = _net([1, 3, 1], torch_ratnn.Rtanh, scale=0.5, bias=False)
    S = certify.export(net, {"x": (-1, 1)})
    x, u = Polynomial.variable("x"), Polynomial.variable(S.output_vars[0])
    decrease = -(2 * x * (-x + u)) - 0.1 * x**2
    prog = SOSProgram()
    m = prog.add_nonneg(decrease, on=S, degree=4, vanish_at="origin")
    for s in m.sos:  # each SOS multiplier vanishes at the origin: no constant term
        assert not (s.exponents.sum(axis=1) == 0).any()
    sol = prog.solve()
    assert sol.status == "optimal" and sol.validated
    prog = SOSProgram()  # a false decrease (x grows: ẋ = x + u) is refused
    prog.add_nonneg(-(2 * x * (x + u)) - 0.1 * x**2, on=S, degree=4, vanish_at={"x": 0.0})
    assert not prog.solve().validated


def test_vanish_at_keeps_multipliers_of_constraints_active_at_the_point():
    x, y = variables("x y")
    S = SemialgebraicSet("x y", inequalities=[x, 1 - y], boxes={"y": (-1, 1)})
    prog = SOSProgram()
    m = prog.add_nonneg(x * y, on=S, degree=4, vanish_at={"x": 0.0, "y": 0.0})
    assert m.sos[0].exponents.sum(axis=1).min() == 0  # x = 0 there: nothing forced
    assert m.sos[1].exponents.sum(axis=1).min() == 2  # 1 − y > 0 there: s vanishes
    with pytest.raises(certify.errors.UndeclaredVariableError):
        SOSProgram().add_nonneg(x, on=S, vanish_at={"z": 0.0})


def test_vanish_at_warns_when_it_leaves_a_multiplier_out(caplog):
    x, = variables("x")
    prog = SOSProgram()
    m = prog.add_nonneg(x**2, on={"x": (-1, 1)}, degree=2, vanish_at="origin")
    assert m.sos == [None] and "left out" in caplog.text


# ------------------------------------------------------------------ guards and reprs


def test_size_guard_raises_before_allocation():
    """A 2-8-8-1 tanh network at degree 4 with one dense block: Gram block 210, which
    Clarabel's KKT system would hold as a dense 22 155² matrix (11 GiB)."""
    net = _net([2, 8, 8, 1], nn.Tanh)
    S = certify.export(net, [(-1, 1), (-1, 1)])
    out = Polynomial.variable(S.output_vars[0])
    prog = SOSProgram()
    prog.max_block_size = 100
    with pytest.raises(ProgramTooLargeError, match="Gram block of size 210 .*cliques='auto'"):
        prog.add_nonneg(1 - out, on=S, degree=4, cliques="dense")
    prog = SOSProgram()
    prog.add_nonneg(1 - out, on=S, degree=4, cliques="dense")
    info = prog.size()
    assert info["largest_block"] == 210 and info["memory"]["clarabel"] > 10 * 2**30
    with pytest.raises(ProgramTooLargeError, match="GiB with solver 'clarabel'"):
        prog.solve(solver="clarabel", max_memory=2**30)
    with pytest.raises(ProgramTooLargeError, match="GiB with solver 'auto'"):
        prog.solve(max_memory=min(info["memory"]["clarabel"], info["memory"]["qics"]) / 2)


def test_reprs_stay_short():
    import certify.benchmarks

    S = certify.export(certify.benchmarks.load_controller("yin2021-pendulum"),
                       [(-0.1, 0.1), (-0.2, 0.2)])
    prog = SOSProgram()
    g = prog.scalar()
    m = prog.add_nonneg(g - Polynomial.variable(S.output_vars[0]), on=S, degree=2)
    for obj in (m, m.sos[0], m.free[0], m.constraint, m.constraint.expr, prog.blocks[-1]):
        assert len(repr(obj)) < 300, repr(obj)[:400]


# ------------------------------------------------------------------ Newton polytope by LP


def test_lp_hull_test_agrees_with_qhull_and_keeps_hull_points(monkeypatch):
    rng = np.random.default_rng(0)
    for _ in range(10):
        pts = rng.integers(0, 4, size=(25, 7))
        q = np.vstack([rng.integers(0, 4, size=(150, 7)), pts, (pts[:10] + pts[10:20]) / 2])
        by_lp = hull.in_hull(q, pts)
        monkeypatch.setattr(hull, "EXACT_DIM", 20)
        by_qhull = hull.in_hull(q, pts)
        monkeypatch.setattr(hull, "EXACT_DIM", 6)
        assert (by_lp == by_qhull).all()
        assert by_lp[150:].all()  # the points and their midpoints are kept


def test_newton_polytope_prunes_above_six_dimensions():
    """x0⁴ + Σ_{i≥1} xᵢ² + 1 in 8 variables: half its Newton polytope holds 1, the xᵢ and
    x0² only (x0·xᵢ and xᵢ·xⱼ pass every coordinate and degree bound, not the LP)."""
    xs = variables(" ".join(f"x{i}" for i in range(8)))
    p = xs[0]**4 + sum(v**2 for v in xs[1:]) + 1
    prog = SOSProgram()
    prog.add_sos(p, diagonal=False)
    assert prog.block_sizes == [10]
    assert prog.solve().validated


def test_newton_lp_skips_midpoints_and_still_drops_outside_points():
    from certify.poly import hull

    d = 8  # above hull.EXACT_DIM: membership by LP
    pts = np.vstack([np.zeros(d), 2 * np.eye(d), 4 * np.eye(d)[:1]]).astype(np.int64)
    inside = np.vstack([np.eye(d)[0] + np.eye(d)[1], 3 * np.eye(d)[:1]])  # both midpoints
    outside = np.vstack([np.eye(d)[0] * 2 + np.eye(d)[1] * 2])  # degree 4, off the simplex
    assert hull._midpoints(inside, pts.astype(float)).all()
    assert not hull._midpoints(outside, pts.astype(float)).any()
    mask = hull.in_hull(np.vstack([inside, outside]), pts.astype(float))
    assert mask.tolist() == [True, True, False]


def test_vanish_at_with_a_chosen_multiplier_degree_only_informs(caplog):
    x, = variables("x")
    prog = SOSProgram()
    with caplog.at_level("INFO", logger="certify.sos.nonneg"):
        m = prog.add_nonneg(x**2, on={"x": (-1, 1)}, degree=2, vanish_at="origin",
                            multiplier_degrees={"boxes": 0})
    assert m.sos == [None]
    assert "chosen degree left out" in caplog.text
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


@pytest.mark.parametrize("fallback", [True, False])
def test_auto_retries_a_failed_qics_solve_with_clarabel_unless_told_not_to(monkeypatch,
                                                                           fallback):
    import certify.sos.solve as solve
    from certify.sos.backends import Raw

    tried = []

    def run(conic, solver, verbose, **options):
        tried.append(solver)
        return Raw("failed", "stub", None, 0.0)

    monkeypatch.setattr(solve, "choose", lambda conic: "qics")
    monkeypatch.setattr(solve, "first_order_first", lambda *a: False)
    monkeypatch.setattr(solve, "shift_first", lambda *a: False)
    monkeypatch.setattr(solve, "run", run)
    x, = variables("x")
    prog = SOSProgram()
    prog.add_sos(x**2 + 1)
    sol = prog.solve(fallback=fallback)
    assert tried == (["qics", "clarabel"] if fallback else ["qics"])
    assert not sol.validated
