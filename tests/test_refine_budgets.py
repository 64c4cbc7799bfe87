"""Refinement's budgets and honest outcomes (docs/certify.md, "Refinement"): the root grid,
the cell budget, memory and time checked before or during work, no claim of a set of volume
0, and failure messages that name what capped the level; claimed sets checked by solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
import torch
from lag_pendulum import lag_loop
from scipy.integrate import solve_ivp
from torch import nn

from certify.errors import InvalidParameterError
from certify.loops.plant import Plant
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.annulus import depth_limit, memory_estimate, root_grid


def _zero() -> nn.Module:
    net = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    nn.init.zeros_(net.weight)
    return net


def _vdp() -> Plant:
    x1, x2, u = sp.symbols("x1 x2 u")
    return Plant((x1, x2), (u,), [-x2, x1 + (x1**2 - 1) * x2 + 0 * u])


def _rhs(t, x):
    return [-x[1], x[0] + (x[0] ** 2 - 1) * x[1]]


def _box(b: float) -> dict[str, tuple[float, float]]:
    return {"x1": (-b, b), "x2": (-b, b)}


LOCAL = {"candidate": "local", "lyapunov_degree": 2, "level_set": False}  # cells only


def test_the_default_root_grid_shrinks_with_the_dimension():
    opts = RefineOptions()
    assert [root_grid(n, opts) for n in (1, 2, 3, 4, 6)] == [32, 32, 16, 8, 4]
    assert root_grid(3, RefineOptions(grid=5)) == 5
    assert [depth_limit(n, opts) for n in (2, 3)] == [20, 30]
    # a 6-state default fits in well under a GiB; the rows grow with max_cells
    assert memory_estimate(6, 64, opts) < 2**30
    assert memory_estimate(6, 64, RefineOptions(max_cells=10**8)) > 2**34


def test_budgets_are_checked_before_any_work():
    with pytest.raises(InvalidParameterError, match=r"grid=64.*4,096 root cells.*max_cells"):
        refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, grid=64,
                                                              max_cells=1000))
    with pytest.raises(InvalidParameterError, match="max_memory"):
        refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, max_memory=1e6))
    for bad in ({"time_limit": 0}, {"time_limit": float("inf")}, {"max_memory": -1.0},
                {"grid": 0}):
        with pytest.raises(InvalidParameterError, match=next(iter(bad))):
            RefineOptions(**bad)


def test_a_shortfall_names_the_limit_that_was_reached_and_only_its_hint():
    """The local V needs no cells for γ₀ = γ_loc: a spent budget leaves the local
    certificate's level, claimed as such, with the limit that stopped the cells."""
    c = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, grid=4, max_cells=100))
    assert c.certified and c.gamma == c.proof.gamma0 == c.proof.gamma_loc
    assert "only the level γ₀" in c.reason
    assert "cell budget (max_cells=100" in c.reason and "raise max_cells" in c.reason
    assert "max_depth" not in c.reason and "local certificate (Lemma L) holds on" in c.reason
    c = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, grid=4, max_depth=4))
    assert c.certified and "only the level γ₀" in c.reason
    assert "smallest size (max_depth=4)" in c.reason and "max_cells" not in c.reason


def test_shallow_cells_keep_the_level_of_the_local_certificate_and_say_so():
    """At max_depth=6 the cells next to {V = γ₀} are too large to prove the decrease: the
    claim is {V ≤ γ₀} (inside the local certificate), said so, and re-checked."""
    c = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, grid=4, max_depth=6))
    assert c.certified, c.reason
    assert c.gamma == c.proof.gamma0 > 0 and "only the level γ₀" in c.reason
    assert "smallest size (max_depth=6)" in c.reason and "max_cells" not in c.reason
    deeper = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, grid=4,
                                                                   max_depth=10))
    assert deeper.gamma > 5 * c.gamma and "only the level" not in deeper.reason
    ok, why = c.proof.verify(_zero(), _vdp())
    assert ok, why
    for z in c.sample(10, seed=3):
        sol = solve_ivp(_rhs, (0, 40), z, rtol=1e-9, atol=1e-11)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_a_time_limit_caps_the_level_and_is_named():
    c = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**LOCAL, time_limit=1e-9))
    assert c.certified and c.gamma == c.proof.gamma_loc and "only the level γ₀" in c.reason
    assert "time limit (time_limit=1e-09 s)" in c.reason
    assert "max_cells" not in c.reason and "max_depth" not in c.reason


def test_a_small_set_in_a_large_box_is_measured_where_the_cells_are():
    """On x ±1000 the proved ellipse has an area of a few units in a box of 4·10⁶ (no
    uniform sample of the box would land in it): the area is sampled in the cells that can
    meet {V ≤ γ} and matches the ellipse's exact area πγ/√det, below the 6.475 of the best
    quadratic V (Drake's level set)."""
    c = refined_roa(_zero(), _vdp(), _box(1000.0), RefineOptions(**LOCAL, grid=4,
                                                                 max_depth=24))
    assert c.certified, c.reason
    q = {k: float(v) for k, v in c.proof.V.as_dict().items()}
    a, b, d = q[(2, 0)], q.get((1, 1), 0.0), q[(0, 2)]
    exact = np.pi * c.gamma / np.sqrt(a * d - b * b / 4)
    assert 0.01 < exact < 6.475 and abs(c.area - exact) < 0.02 * exact


def test_three_states_with_the_local_v_certify_and_converge():
    """A continuous pendulum with an actuator lag (θ, ω, a; ȧ = (sat(u) − a)/τ, |u| ≤ 2)
    under a linear LQR controller, box θ ±1, ω ±2, a ±2: the default partition (16³ roots,
    depth 30) proves the local V's level; solve_ivp from the certified set converges."""
    net, plant, rhs = lag_loop()
    box = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0), "a": (-2.0, 2.0)}
    c = refined_roa(net, plant, box, RefineOptions(candidate="local"))
    assert c.certified, c.reason
    assert c.details["cells"]["roots"] == 16**3 and 0.05 < c.volume < 16.0
    for z in c.sample(10, seed=2):
        sol = solve_ivp(rhs, (0, 30), z, rtol=1e-8, atol=1e-10)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_a_process_pool_gives_the_serial_proof():
    """Cells in tasks of one per worker on a 2-process pool (the bounds shipped once per
    worker): the same levels and leaves as in this process."""
    opts = {**LOCAL, "grid": 4, "max_depth": 10}
    serial = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**opts))
    pool = refined_roa(_zero(), _vdp(), _box(3.0), RefineOptions(**opts, executor=2))
    assert serial.certified and pool.certified
    assert pool.proof.gamma == serial.proof.gamma and pool.proof.codes == serial.proof.codes
