"""Partitioned initial sets in ``certify.reach`` (docs/reach.md, "Partitioned initial sets"):
the template hull of the cells' sets contains every true state of the exact discrete map
(numpy, not the library's simulation), the greedy refinement bisects the cell behind the
loosest facet, and the executor does not change the sets."""

from __future__ import annotations

import numpy as np
import pytest
from torch import nn

import certify
from certify.benchmarks import load_controller
from certify.errors import InvalidParameterError
from certify.reachability.partition import bisect, facet_gaps, to_split, uniform_cells
from certify.reachability.reach import Greedy, Uniform, reach

X0 = [(2.5, 3.0), (-0.25, 0.25)]


def numpy_map(net: nn.Sequential):
    """nfl_veripy's double integrator x⁺ = [[1, 1], [0, 1]] x + [[0.5], [1]] clip(π(x), ±1),
    with the ReLU controller π evaluated from its weights in numpy."""
    layers = []
    for m in net:
        if isinstance(m, nn.Linear):
            layers.append((m.weight.detach().double().numpy(), m.bias.detach().double().numpy()))
        elif isinstance(m, nn.ReLU):
            layers.append("relu")
        elif isinstance(m, nn.Hardtanh):
            layers.append((float(m.min_val), float(m.max_val)))
        else:
            raise AssertionError(f"unexpected module {m}")

    def step(x: np.ndarray) -> np.ndarray:
        u = x
        for layer in layers:
            if layer == "relu":
                u = np.maximum(u, 0.0)
            elif isinstance(layer[0], float):
                u = np.clip(u, *layer)
            else:
                u = u @ layer[0].T + layer[1]
        u = np.clip(u[:, 0], -1.0, 1.0)
        return np.stack([x[:, 0] + x[:, 1] + 0.5 * u, x[:, 1] + u], axis=1)

    return step


def true_states(net: nn.Sequential, steps: int, n: int = 100_000, seed: int = 7) -> np.ndarray:
    """``(n + 4, steps + 1, 2)``: trajectories from uniform samples and the corners of X0."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(X0).T
    x = np.vstack([rng.uniform(lo, hi, size=(n, 2)),
                   [[a, b] for a in X0[0] for b in X0[1]]])
    step, out = numpy_map(net), [x]
    for _ in range(steps):
        out.append(step(out[-1]))
    return np.stack(out, axis=1)


def ratios(result, traj: np.ndarray) -> list[float]:
    """Per step ≥ 1: the set's area over that of the sampled true states' bounding box."""
    return [p.area() / float(np.prod(traj[:, t].max(0) - traj[:, t].min(0)))
            for t, p in enumerate(result.polytopes) if t]


def inside(result, traj: np.ndarray) -> bool:
    return all(p.contains(traj[:, t], tol=0.0).all() for t, p in enumerate(result.polytopes))


@pytest.fixture(scope="module")
def loop():
    plant = certify.Plant(("x0", "x1"), ("u",), ["x0 + x1 + u/2", "x1 + u"], time="discrete",
                          input_saturation=(-1.0, 1.0))
    return load_controller("nfl-veripy-double-integrator"), plant


@pytest.fixture(scope="module")
def uniform(loop):
    net, plant = loop
    return reach(net, plant, X0, 2, partition=2, executor="serial", progress=False)


def test_uniform_cells_tile_the_box_and_their_hull_holds_every_true_state(loop, uniform):
    net, plant = loop
    assert len(uniform.cells) == 4 and uniform.validated
    assert sum(np.prod([hi - lo for lo, hi in c]) for c in uniform.cells) == pytest.approx(0.25)
    traj = true_states(net, 2)
    assert inside(uniform, traj)
    # the step's set is the hull: per direction, the largest of the cells' (least) bounds
    for t in (1, 2):
        for k in range(4):
            per_cell = [min(r.bound for r in uniform.records
                            if r.step == t and r.cell == c and np.allclose(
                                r.direction, uniform.polytopes[t].A[k]))
                        for c in range(4)]
            assert uniform.polytopes[t].b[k] == max(per_cell)
    one = reach(net, plant, X0, 2, executor="serial", progress=False)
    assert all(a <= b * (1 + 1e-6) for a, b in zip(uniform.areas(), one.areas(), strict=True))
    assert uniform.areas()[2] < 0.9 * one.areas()[2]  # the partition is not vacuous


def test_greedy_refines_until_the_budget_and_stays_sound(loop):
    net, plant = loop
    r = reach(net, plant, X0, 1, partition=Greedy(cells=3, per_round=1, samples=2000),
              executor="serial", progress=False)
    assert len(r.cells) == 3 and r.validated
    assert sum(np.prod([hi - lo for lo, hi in c]) for c in r.cells) == pytest.approx(0.25)
    assert inside(r, true_states(net, 1))


def test_the_loosest_facet_picks_its_cell_and_cells_bisect_along_the_longest_side():
    directions = np.vstack([np.eye(2), -np.eye(2)])
    traj = np.zeros((3, 1, 2))
    traj[:, 0] = [[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]  # widths 1 (x) and 2 (y)
    cells = [np.array([[1.5, 2.0, 0.0, 0.0]]), np.array([[1.0, 3.0, 0.0, 0.0]])]
    gaps = facet_gaps(np.maximum(*cells), directions, traj)
    assert np.allclose(gaps, [[0.5, 0.5, 0.0, 0.0]])
    assert to_split(gaps, cells, 2) == [0, 1]  # x: cell 0 defines it, y: cell 1
    assert to_split(gaps, cells, 1) == [0]
    assert bisect(((0.0, 1.0), (0.0, 1.0)), [1.0, 4.0]) == (((0.0, 0.5), (0.0, 1.0)),
                                                           ((0.5, 1.0), (0.0, 1.0)))
    assert uniform_cells(((0.0, 1.0), (2.0, 3.0)), 2)[1] == ((0.0, 0.5), (2.5, 3.0))


@pytest.mark.slow
def test_a_two_worker_dask_cluster_gives_the_same_sets_as_serial(loop, uniform):
    distributed = pytest.importorskip("distributed")
    net, plant = loop
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        r = reach(net, plant, X0, 2, partition=Uniform(2), executor=client, progress=False)
    assert r.options["executor"] == "dask"
    assert r.cells == uniform.cells
    for p, q in zip(r.polytopes, uniform.polytopes, strict=True):
        # the same programs; a worker's BLAS/torch thread count may reassociate a sum, so
        # the validated bounds agree to rounding, not always to the bit
        np.testing.assert_allclose(p.b, q.b, rtol=1e-9, atol=1e-12)


def test_bad_partition_and_terms_are_specific_errors(loop):
    net, plant = loop
    for bad in (0, "fine", Greedy(cells=4, per_round=0), 2.5):
        with pytest.raises(InvalidParameterError, match="partition"):
            reach(net, plant, X0, 1, partition=bad, progress=False)
    with pytest.raises(InvalidParameterError, match="terms"):
        reach(net, plant, X0, 1, terms="dense", progress=False)


@pytest.mark.slow
def test_double_integrator_five_steps_hug_the_true_sets(loop):
    """Greedy cells from 2×2 to 5, one a round, each unrolled over the five steps: every
    step's set is within 1.5 × the area of the bounding box of 10⁵ exact true states, all
    of them inside (docs/reach.md, "Partitioned initial sets"; measured 1.06 at most, 1.6
    with one cell)."""
    net, plant = loop
    r = reach(net, plant, X0, 5, unroll=5, partition=Greedy(5, start=2, per_round=1),
              executor="serial", progress=False)
    traj = true_states(net, 5)
    assert len(r.cells) == 5 and r.validated
    assert inside(r, traj)
    assert max(ratios(r, traj)) <= 1.5
