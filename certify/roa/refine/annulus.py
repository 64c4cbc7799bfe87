"""The annulus argument and its driver: a region of attraction {V ≤ γ} as large as the cells
allow (docs/certify.md, "Refinement").

**Theorem A.** Let L be a region of attraction (the local certificate), R the region's box,
V continuous, ε > 0, γ₀ < γ, and S = {z ∈ R : V(z) ≤ γ}. Suppose (a) every z ∈ R with
V(z) ≤ γ₀ lies in L; (b) every z ∈ S with V(z) > γ₀ has ΔV(z) ≤ −ε and F(z) ∈ R
(discrete time), or ∇V·f(z) ≤ −ε (continuous time) with V > γ on the boundary of R but its
closed faces (:mod:`certify.loops.faces`: faces the flow cannot cross outwards). Then S
is a region of attraction. (Proof in docs/certify.md: V drops by ε per step, or at rate ε,
while in S ∖ {V ≤ γ₀}, S cannot be left, so {V ≤ γ₀} ∩ R ⊂ L is reached in finite time.)
With γ ≤ γ₀, (a) alone makes S ⊂ L a region of attraction, so γ is never below γ₀.

The driver covers R by the cells of a :class:`CellTree` and checks (a) and (b) on each cell
by :class:`LoopBounds`: first γ₀, the largest level whose cells all satisfy (a) (cells in
increasing order of their least V, split where (a) fails; a failing cell at the smallest
size puts γ₀ below its least V), then γ in the same way for (a) and (b). A cell budget or
a time limit that runs out puts γ below the least V of the cells still open.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from certify.bounds.batched import Enclosure
from certify.errors import InvalidParameterError
from certify.loops.executor import Cells
from certify.loops.faces import on_open_face
from certify.loops.progress import note
from certify.roa.refine.cell_bounds import CellBounds, LoopBounds, evaluate_cells
from certify.roa.refine.cells import CellTree
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["RefineOptions", "Refinement", "refine_levels", "leaf_labels", "leaf_holds",
           "memory_estimate", "root_grid"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefineOptions:
    """Options of refinement (docs/certify.md, "Refinement"), passed as
    ``certify.CertifyOptions(refine=RefineOptions(...))``.

    ``lyapunov_degree``: degree of the fitted candidate V (2, 4, 6, ...); ``candidate``:
    "auto" (the local certificate's quadratic V first, then V fitted to simulations unless
    the first is already ``enough`` of the simulated region of attraction; the larger
    certified region is kept), "fit" (:mod:`certify.roa.refine.candidate`; in continuous
    time from three states :mod:`certify.roa.refine.envelope`), "local", or a user's V, a
    Polynomial or a torch module (:mod:`certify.roa.refine.user_candidate`), which is then
    the only candidate; ``level_set``: for a quadratic candidate ("local" or a
    user's) on a polynomial loop, the level-set form (:mod:`certify.roa.refine.s_procedure`)
    is tried first and cells only if it proves nothing, and the local certificate on the
    controller's affine piece (:mod:`certify.roa.refine.piece_level`) is tried after
    Lemma L (False: neither, Lemma L and cells only);
    ``grid``: root cells per side (None: :func:`root_grid`, at most 32 per side and
    4096 roots, so 32 in two states, 16 in three, 8 in four, 4 in six); ``max_depth``:
    halvings of a root cell (None: 10 per state, so 20 in two states)
    (the smallest cell is 2^(−max_depth/n) of a root cell per side; deep cells are needed
    next to {V ≤ γ₀}, where the decrease is of the order of V itself, and near tangencies of
    {V ≤ γ} with {ΔV = 0}; only cells that fail are split, so depth costs only where it is
    used); ``max_cells``: the
    budget of cells bounded (checked against the root grid before any work);
    ``time_limit``: seconds of cell work per candidate V (None: no limit; like the cell
    budget, a limit that is reached caps γ below the cells still open), and of the level
    search on the controller's affine piece (no program started after it); ``max_memory``:
    bytes the cell tree and the cell batches may take, estimated before any work
    (:func:`memory_estimate`; more is refused); ``epsilon``: the decrease margin ε;
    ``executor``/``workers``: where cells run (:mod:`certify.loops.executor`); ``batch``:
    cells split per round;
    ``samples``: simulated initial states for the fit; ``cegis_rounds``: refits on failed
    cells; ``enough``: the fraction of the simulated region of attraction (in the box) at
    which no further fit weight or counterexample round is tried; ``progress``: a progress
    bar over cells (its total: the cells bounded plus those the open cells still need at
    least, never more than the budget); ``seed``: of the samples."""

    lyapunov_degree: int = 6
    candidate: Any = "auto"
    level_set: bool = True
    grid: int | None = None
    max_depth: int | None = None
    max_cells: int = 400_000
    time_limit: float | None = None
    max_memory: float = 4e9
    epsilon: float = 1e-9
    executor: object = "serial"
    workers: int | None = None
    batch: int = 1024
    samples: int = 3000
    cegis_rounds: int = 1
    enough: float = 0.9
    progress: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.lyapunov_degree, bool) or not isinstance(self.lyapunov_degree, int) \
                or self.lyapunov_degree < 2 or self.lyapunov_degree % 2:
            raise InvalidParameterError(f"RefineOptions(lyapunov_degree={self.lyapunov_degree!r})"
                                        ": an even int ≥ 2")
        if isinstance(self.candidate, str) and self.candidate not in ("auto", "fit", "local"):
            raise InvalidParameterError(f"RefineOptions(candidate={self.candidate!r}): 'auto', "
                                        "'fit' or 'local'")
        if not isinstance(self.level_set, bool):
            raise InvalidParameterError(f"RefineOptions(level_set={self.level_set!r}): a bool")
        for name in ("grid", "max_depth", "max_cells", "batch", "samples"):
            v = getattr(self, name)
            if v is None and name in ("grid", "max_depth"):
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidParameterError(f"RefineOptions({name}={v!r}): a positive int")
        for name in ("time_limit", "max_memory"):
            v = getattr(self, name)
            if v is None and name == "time_limit":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < np.inf:
                raise InvalidParameterError(f"RefineOptions({name}={v!r}): a positive finite "
                                            "number" + (" of seconds, or None" if name ==
                                                        "time_limit" else " of bytes"))
        if not (isinstance(self.cegis_rounds, int) and self.cegis_rounds >= 0):
            raise InvalidParameterError(f"RefineOptions(cegis_rounds={self.cegis_rounds!r}): "
                                        "an int ≥ 0")
        if not 0 < float(self.enough) <= 1:
            raise InvalidParameterError(f"RefineOptions(enough={self.enough!r}): a fraction "
                                        "in (0, 1]")
        if not (float(self.epsilon) > 0 and np.isfinite(float(self.epsilon))):
            raise InvalidParameterError(f"RefineOptions(epsilon={self.epsilon!r}): the decrease "
                                        "margin of Theorem A is a finite ε > 0")


@dataclass
class Refinement:
    """The outcome of :func:`refine_levels`: the tree, γ₀, γ, counts of cells, the cells that
    failed at the smallest size, and what capped γ (``limit``: "depth", "budget", "time",
    "sample" or "face" (:func:`sampled_levels`), "" when nothing did; ``limit_row``: the
    cell whose least V set the cap, ``limit_point`` the sampled state)."""

    tree: CellTree
    gamma0: float
    gamma: float
    epsilon: float
    counts: dict[str, int] = field(default_factory=dict)
    failed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    limit: str = ""
    limit_row: int = -1
    limit_point: np.ndarray | None = None


def depth_limit(n: int, options: RefineOptions) -> int:
    """Halvings of a root cell: ``options.max_depth``, else 10 per state."""
    return options.max_depth if options.max_depth is not None else 10 * n


def root_grid(n: int, options: RefineOptions) -> int:
    """Root cells per side: ``options.grid``, else the largest k ≤ 32 with kⁿ ≤ 4096."""
    if options.grid is not None:
        return options.grid
    k = 32
    while k > 2 and k ** n > 4096:
        k -= 1
    return k


def memory_estimate(n: int, width: int, options: RefineOptions, chunk: int = 4096) -> float:
    """Bytes a refinement of ``n`` states may hold at its peak: the tree's rows (box, links,
    bounds; twice, as the buffers grow by doubling) for every cell the budget allows, and
    one chunk of cells enclosed with gradients through a network of ``width`` neurons (all
    layers together; value and gradient bounds of every intermediate)."""
    rows = options.max_cells + 2 * options.batch
    per_row = 2 * (16 * n + 32 + 34)
    per_cell = 8 * 2 * (1 + n) * (2 * width + 16 * n + 64) * 2
    return float(rows * per_row + min(chunk, rows) * per_cell)


def leaf_holds(b: CellBounds, gamma0: float, gamma: float, eps: float,
               boundary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Conditions (a) and (b) of Theorem A on cells with bounds ``b`` (``boundary``: cells
    touching a face of the region's box where V > γ is needed: continuous time, not a closed
    face)."""
    a = b.loc_ok | (b.v_lo > gamma0)
    decrease = (b.dv_hi <= -eps) & b.plus_ok & ~boundary
    # γ ≤ γ₀: S ⊂ {V ≤ γ₀} ∩ R ⊂ L by (a), nothing to decrease
    cond_b = (b.v_hi <= gamma0) | (b.v_lo > gamma) | decrease | (gamma <= gamma0)
    return a, cond_b


def leaf_labels(b: CellBounds, gamma0: float, gamma: float, eps: float, boundary: np.ndarray
                ) -> np.ndarray:
    """How each leaf satisfies Theorem A: "o" outside {V ≤ γ}, "i" inside {V ≤ γ₀} and the
    local certificate, "b" the decrease proved by bounds, "x" not proved."""
    a, cond_b = leaf_holds(b, gamma0, gamma, eps, boundary)
    inner = (b.v_hi <= gamma0) | (gamma <= gamma0)
    out = np.where(b.v_lo > gamma, "o", np.where(inner, "i", "b"))
    return np.where(a & cond_b, out, "x")


def _below(x: float) -> float:
    return float(np.nextafter(x, -np.inf))


class _Runner:
    def __init__(self, bounds: LoopBounds, options: RefineOptions):
        self.cells = Cells(options.executor, options.workers)
        self.fn = functools.partial(evaluate_cells, bounds)
        self.V = bounds.V
        self.count = 0
        self.bar = None
        self.start = time.perf_counter()
        self.deadline = np.inf if options.time_limit is None else \
            self.start + float(options.time_limit)
        if options.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=0, desc="cells", unit="cell")

    def __call__(self, parts: list) -> list[CellBounds]:
        out = self.cells.map(self.fn, parts)
        n = sum(len(p[0]) for p in parts)
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
        return out

    def points(self, cells: tuple[np.ndarray, np.ndarray]) -> CellBounds:
        """Bounds of cells that are not the tree's (sampled points), on the executor and not
        counted against the budget."""
        lo, hi = cells
        k = self.chunk(len(lo))
        return CellBounds.concat(self.cells.map(self.fn, [(lo[i:i + k], hi[i:i + k])
                                                          for i in range(0, len(lo), k)]))

    def chunk(self, cells: int) -> int:
        """Cells per task: one task per worker (at least 256 cells, at most 4096), so that a
        round's cells run on every worker; the results do not depend on it."""
        w = self.cells.workers
        return 4096 if w <= 1 else int(min(4096, max(256, -(-cells // w))))

    def left(self, open_cells: int, budget: int) -> None:
        """Show the work left: each open cell needs at least its two halves bounded."""
        if self.bar is not None:
            self.bar.total = min(budget, self.count + 2 * open_cells)
            self.bar.refresh()

    def close(self) -> None:
        self.cells.close()
        if self.bar is not None:
            self.bar.close()


@dataclass
class _Cap:
    """The level below which every open cell is settled, and what set it."""

    level: float = np.inf
    limit: str = ""
    row: int = -1
    point: np.ndarray | None = None

    def lower(self, tree: CellTree, rows: np.ndarray, limit: str) -> None:
        v = tree.bounds.v_lo[rows]
        k = int(np.argmin(v))
        if v[k] < self.level:
            self.level, self.limit, self.row = float(v[k]), limit, int(rows[k])


def _v_axis(V: ExactPolynomial, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per cell, the side whose width contributes most to the range of V (x = z: refinement
    needs the equilibrium at the origin)."""
    z = Enclosure.boxes(lo, hi)
    v = V.enclose([z[i] for i in range(lo.shape[1])])
    return np.argmax(np.maximum(np.abs(v.glo), np.abs(v.ghi)) * (hi - lo), axis=1)


def sampled_levels(bounds: LoopBounds, lo: np.ndarray, hi: np.ndarray, eps: float,
                   n: int = 20_000, seed: int = 0,
                   evaluate: Callable[[tuple[np.ndarray, np.ndarray]], CellBounds] | None = None
                   ) -> tuple[_Cap, _Cap]:
    """Caps that no proof can pass, from the bounds at sampled states (points as cells): for
    γ₀, 0.9× the least V at a sampled state outside the local certificate (near it and in
    the box); for γ, the least V at a sampled state where V does not decrease by ε (or the
    step leaves the box; in continuous time, on the box's faces). The cells then refine
    only below these levels; every level they prove is proved by cells. ``evaluate``: how
    the points are bounded (default ``bounds`` itself; :func:`refine_levels` spreads them over
    its executor, with the same results)."""
    bounds_at = bounds if evaluate is None else evaluate
    rng = np.random.default_rng(seed)
    d = len(lo)
    scale = 2.0 ** -np.repeat(np.arange(6), -(-n // 6))[:n, None]  # boxes 1 … 1/32 of R
    z = np.clip(rng.uniform(lo, hi, (n, d)) * scale, lo, hi)  # R contains the equilibrium 0
    face = rng.uniform(lo, hi, (n // 4, d))
    side = rng.integers(0, d, n // 4)
    face[np.arange(n // 4), side] = np.where(rng.random(n // 4) < 0.5, lo[side], hi[side])
    b = bounds_at((z, z))
    settled = b.loc_ok & (b.v_hi <= bounds.inner) if bounds.inner is not None else b.loc_ok
    fails = ((b.dv_hi > -eps) | ~b.plus_ok) & ~settled  # L needs no decrease
    cap = _Cap()
    if fails.any():
        k = int(np.argmin(np.where(fails, b.v_lo, np.inf)))
        cap = _Cap(float(b.v_lo[k]), "sample", -1, z[k])
    face = face[on_open_face(face, face, lo, hi, bounds.sides)]  # closed faces need nothing
    if len(face):
        bf = bounds_at((face, face))
        k = int(np.argmin(bf.v_lo))
        if bf.v_lo[k] < cap.level:
            cap = _Cap(float(bf.v_lo[k]), "face", -1, face[k])
    cap0 = _Cap(cap.level, cap.limit, -1, cap.point)
    cube = bounds.inner_lo is not None
    if bounds.local_lo is not None and (bounds.inner is None or cube):
        c_lo, c_hi = (bounds.inner_lo, bounds.inner_hi) if cube else \
            (bounds.local_lo, bounds.local_hi)
        near = rng.uniform(np.maximum(2 * c_lo, lo), np.minimum(2 * c_hi, hi), (n, d))
        bn = bounds_at((near, near))
        out = np.concatenate([~bn.loc_ok, ~b.loc_ok])
        v = np.concatenate([bn.v_lo, b.v_lo])
        if out.any() and 0.9 * float(v[out].min()) < cap0.level:
            cap0 = _Cap(0.9 * float(v[out].min()))
    if cube and cap0.level > bounds.inner:  # γ₀ ≤ inner: below(cap) is at most inner
        cap0 = _Cap(float(np.nextafter(bounds.inner, np.inf)))
    return cap0, cap


def _phase(tree: CellTree, run: _Runner, ok: Callable[[CellBounds, float], np.ndarray],
           options: RefineOptions, counts: dict[str, int], name: str, failed: list,
           by_v: Callable[[CellBounds], np.ndarray], start: _Cap) -> _Cap:
    """Refine until every leaf with least V ≤ the cap satisfies ``ok``; returns the cap (a
    level strictly below the least V of every leaf that does not). A cell is split along
    the side that contributes most to the bound that fails: V's range where ``by_v`` (the
    cell must leave {V ≤ γ₀} or enter the local certificate), else the decrease. ``start``:
    the first cap (a level no proof can exceed, from samples)."""
    cap = start
    max_depth = depth_limit(tree.lo.shape[1], options)
    while True:
        leaves = tree.leaves()
        b = tree.bounds.take(leaves)
        bad = ~ok(b, _below(cap.level)) & (b.v_lo <= _below(cap.level))
        open_ = leaves[bad]
        if not len(open_):
            return cap
        deep = tree.depth[open_] >= max_depth
        if deep.any():
            cap.lower(tree, open_[deep], "depth")
            failed.append(open_[deep])
            counts["failed"] = counts.get("failed", 0) + int(deep.sum())
            continue
        spent = "budget" if run.count >= options.max_cells else \
            "time" if time.perf_counter() >= run.deadline else ""
        if spent:
            cap.lower(tree, open_, spent)
            counts[spent] = 1
            log.info("%s: %s spent with %d cells open; level capped at %.6g", name,
                     "cell budget" if spent == "budget" else "time limit", len(open_),
                     cap.level)
            return cap
        run.left(len(open_), options.max_cells)
        order = np.argsort(tree.bounds.v_lo[open_], kind="stable")
        take = open_[order[: options.batch]]
        axes = tree.bounds.axis[take].copy()
        v_side = by_v(tree.bounds.take(take))
        if v_side.any():
            axes[v_side] = _v_axis(run.V, tree.lo[take[v_side]], tree.hi[take[v_side]])
        new = tree.halve(take, axes)
        tree.evaluate(new, run, chunk=run.chunk(len(new)))
        counts["split"] = counts.get("split", 0) + len(take)
        note(f"proving cells for {name} (Theorem A)", cells=run.count,
             failing=counts.get("failed", 0),
             level_below=cap.level if np.isfinite(cap.level) else None)
        if run.bar is not None:
            run.bar.set_postfix(open=len(open_), failed=counts.get("failed", 0),
                                level=f"{cap.level:.4g}", refresh=False)
        log.debug("%s: split %d cells (%d cells bounded, %d open, cap %.6g)", name, len(take),
                  run.count, len(open_), cap.level)


def _width(model) -> int:
    """Neurons of the controller: the outputs of its parametrised layers, all together."""
    return int(sum(p.shape[0] for name, p in model.named_parameters()
                   if name.endswith("weight") and p.dim() >= 1))


def refine_levels(bounds: LoopBounds, region_lo: np.ndarray, region_hi: np.ndarray,
                  options: RefineOptions) -> Refinement:
    """γ₀ then γ of Theorem A on a tree over the region's box (module docstring); the root
    grid, the cell budget and the memory they take are checked before any work."""
    n = len(region_lo)
    k = root_grid(n, options)
    if k ** n > options.max_cells:
        raise InvalidParameterError(
            f"RefineOptions(grid={k}) makes {k}^{n} = {k ** n:,} root cells in {n} states, "
            f"beyond max_cells={options.max_cells:,}: lower grid or raise max_cells")
    width = _width(bounds.model)
    need = memory_estimate(n, width, options)
    if need > options.max_memory:
        raise InvalidParameterError(
            f"refinement of {n} states with max_cells={options.max_cells:,} needs about "
            f"{need / 2**30:.1f} GiB (cells and their bounds through {width} neurons), "
            f"beyond RefineOptions(max_memory={options.max_memory:.3g}) bytes: lower "
            "max_cells or raise max_memory")
    tree = CellTree.grid(region_lo, region_hi, [k] * n)
    run = _Runner(bounds, options)
    counts: dict[str, int] = {}
    eps = float(options.epsilon)

    def boundary(rows_b: CellBounds, rows: np.ndarray | None = None) -> np.ndarray:
        return leaf_boundary(tree, rows, region_lo, region_hi, bounds.sides)

    failed: list = []
    try:
        start0, start = sampled_levels(bounds, region_lo, region_hi, eps, seed=options.seed,
                                       evaluate=run.points)
        log.info("refine: sampled caps γ₀ ≤ %.6g, γ ≤ %.6g", start0.level, start.level)
        tree.evaluate(np.arange(tree.size), run, chunk=run.chunk(tree.size))
        if bounds.inner is not None and bounds.inner_lo is None:
            gamma0 = bounds.inner  # {V ≤ inner} ⊂ L: (a) holds with γ₀ = inner, no cells
        else:
            cap0 = _phase(tree, run, lambda b, c: b.loc_ok | (b.v_lo > c), options, counts,
                          "γ₀", [], lambda b: np.ones(len(b.v_lo), dtype=bool), start0)
            gamma0 = _below(cap0.level) if np.isfinite(cap0.level) else \
                float(tree.bounds.v_hi.max())
        counts["cells_gamma0"] = run.count
        log.info("refine: γ₀ = %.6g after %d cells", gamma0, run.count)

        def ok(b: CellBounds, c: float) -> np.ndarray:
            rows = tree.leaves()
            a, cond_b = leaf_holds(b, gamma0, c, eps, boundary(b, rows))
            return a & cond_b

        cap = _phase(tree, run, ok, options, counts, "γ", failed,
                     lambda b: ~(b.loc_ok | (b.v_lo > gamma0)), start)
        gamma = _below(cap.level) if np.isfinite(cap.level) else float(tree.bounds.v_hi.max())
        gamma = max(gamma, gamma0)  # {V ≤ γ₀} ∩ R lies in L: Theorem A with γ = γ₀
    finally:
        run.close()
    counts["cells"] = run.count
    counts["roots"] = tree.n_roots
    log.info("refine: γ = %.6g (γ₀ = %.6g), %d cells bounded", gamma, gamma0, run.count)
    rows = np.concatenate(failed) if failed else np.zeros(0, dtype=int)
    return Refinement(tree, gamma0, gamma, eps, counts, rows, cap.limit, cap.row, cap.point)


def leaf_boundary(tree: CellTree, rows: np.ndarray, region_lo: np.ndarray,
                  region_hi: np.ndarray, sides: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The cells of ``rows`` touching a face where Theorem A needs V > γ (``sides``:
    :func:`certify.loops.faces.open_sides`)."""
    return on_open_face(tree.lo[rows], tree.hi[rows], region_lo, region_hi, sides)
