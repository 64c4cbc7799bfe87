"""The annulus argument and its driver: a region of attraction {V ≤ γ} as large as the cells
allow (docs/certify.md, "Refinement").

**Theorem A.** Let L be a region of attraction (the local certificate), R the region's box,
V continuous, ε > 0, γ₀ < γ, and S = {z ∈ R : V(z) ≤ γ}. Suppose (a) every z ∈ R with
V(z) ≤ γ₀ lies in L; (b) every z ∈ S with V(z) > γ₀ has ΔV(z) ≤ −ε and F(z) ∈ R
(discrete time), or ∇V·f(z) ≤ −ε (continuous time) with V > γ on the boundary of R. Then S
is a region of attraction. (Proof in docs/certify.md: V drops by ε per step, or at rate ε,
while in S ∖ {V ≤ γ₀}, S cannot be left, so {V ≤ γ₀} ∩ R ⊂ L is reached in finite time.)

The driver covers R by the cells of a :class:`CellTree` and checks (a) and (b) on each cell
by :class:`LoopBounds`: first γ₀, the largest level whose cells all satisfy (a) (cells in
increasing order of their least V, split where (a) fails; a failing cell at the smallest
size puts γ₀ below its least V), then γ in the same way for (a) and (b). A cell budget that
runs out puts γ below the least V of the cells still open.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from certify.errors import InvalidParameterError
from certify.loops.executor import Cells
from certify.loops.progress import note
from certify.roa.refine.cell_bounds import CellBounds, LoopBounds, evaluate_cells
from certify.roa.refine.cells import CellTree

__all__ = ["RefineOptions", "Refinement", "refine_levels", "leaf_labels", "leaf_holds"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefineOptions:
    """Options of refinement (docs/certify.md, "Refinement"), passed as
    ``certify.CertifyOptions(refine=RefineOptions(...))``.

    ``lyapunov_degree``: degree of the fitted candidate V (2, 4, 6, ...); ``candidate``:
    "auto" (the local certificate's quadratic V first, then V fitted to simulations unless
    the first is already ``enough`` of the simulated region of attraction; the larger
    certified region is kept), "fit" (:mod:`certify.roa.refine.candidate`), "local", or a
    user's V, a Polynomial or a torch module (:mod:`certify.roa.refine.user_candidate`), which
    is then the only candidate;
    ``grid``: root cells per side; ``max_depth``: halvings of a root cell
    (the smallest cell is 2^(−max_depth/n) of a root cell per side; deep cells are needed
    next to {V ≤ γ₀}, where the decrease is of the order of V itself, and near tangencies of
    {V ≤ γ} with {ΔV = 0}; only cells that fail are split, so depth costs only where it is
    used); ``max_cells``: the
    budget of cells bounded; ``epsilon``: the decrease margin ε; ``executor``/``workers``:
    where cells run (:mod:`certify.loops.executor`); ``batch``: cells split per round;
    ``samples``: simulated initial states for the fit; ``cegis_rounds``: refits on failed
    cells; ``enough``: the fraction of the simulated region of attraction (in the box) at
    which no further fit weight or counterexample round is tried; ``progress``: a progress
    bar over cells; ``seed``: of the samples."""

    lyapunov_degree: int = 6
    candidate: Any = "auto"
    grid: int = 32
    max_depth: int = 20
    max_cells: int = 400_000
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
        for name in ("grid", "max_depth", "max_cells", "batch", "samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidParameterError(f"RefineOptions({name}={v!r}): a positive int")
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
    """The outcome of :func:`refine_levels`: the tree, γ₀, γ and counts of cells."""

    tree: CellTree
    gamma0: float
    gamma: float
    epsilon: float
    counts: dict[str, int] = field(default_factory=dict)
    failed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def leaf_holds(b: CellBounds, gamma0: float, gamma: float, eps: float,
               boundary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Conditions (a) and (b) of Theorem A on cells with bounds ``b`` (``boundary``: cells
    touching the region's boundary in continuous time, where V > γ is needed)."""
    a = b.loc_ok | (b.v_lo > gamma0)
    decrease = (b.dv_hi <= -eps) & b.plus_ok & ~boundary
    cond_b = (b.v_hi <= gamma0) | (b.v_lo > gamma) | decrease
    return a, cond_b


def leaf_labels(b: CellBounds, gamma0: float, gamma: float, eps: float, boundary: np.ndarray
                ) -> np.ndarray:
    """How each leaf satisfies Theorem A: "o" outside {V ≤ γ}, "i" inside {V ≤ γ₀} and the
    local certificate, "b" the decrease proved by bounds, "x" not proved."""
    a, cond_b = leaf_holds(b, gamma0, gamma, eps, boundary)
    out = np.where(b.v_lo > gamma, "o", np.where(b.v_hi <= gamma0, "i", "b"))
    return np.where(a & cond_b, out, "x")


def _below(x: float) -> float:
    return float(np.nextafter(x, -np.inf))


class _Runner:
    def __init__(self, bounds: LoopBounds, options: RefineOptions):
        self.cells = Cells(options.executor, options.workers)
        self.fn = functools.partial(evaluate_cells, bounds)
        self.count = 0
        self.bar = None
        if options.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=options.max_cells, desc="cells", unit="cell")

    def __call__(self, parts: list) -> list[CellBounds]:
        out = self.cells.map(self.fn, parts)
        n = sum(len(p[0]) for p in parts)
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
        return out

    def close(self) -> None:
        self.cells.close()
        if self.bar is not None:
            self.bar.close()


def _phase(tree: CellTree, run: _Runner, ok: Callable[[CellBounds, float], np.ndarray],
           options: RefineOptions, counts: dict[str, int], name: str, failed: list) -> float:
    """Refine until every leaf with least V ≤ the cap satisfies ``ok``; returns the cap (a
    level strictly below the least V of every leaf that does not)."""
    cap = np.inf
    max_depth = options.max_depth
    while True:
        leaves = tree.leaves()
        b = tree.bounds.take(leaves)
        bad = ~ok(b, _below(cap)) & (b.v_lo <= _below(cap))
        open_ = leaves[bad]
        if not len(open_):
            return cap
        deep = tree.depth[open_] >= max_depth
        if deep.any():
            cap = min(cap, float(tree.bounds.v_lo[open_[deep]].min()))
            failed.append(open_[deep])
            counts["failed"] = counts.get("failed", 0) + int(deep.sum())
            continue
        if run.count >= options.max_cells:
            cap = min(cap, float(tree.bounds.v_lo[open_].min()))
            counts["budget"] = 1
            log.info("%s: cell budget %d spent; level capped at %.6g", name, options.max_cells,
                     cap)
            return cap
        order = np.argsort(tree.bounds.v_lo[open_], kind="stable")
        take = open_[order[: options.batch]]
        new = tree.halve(take, tree.bounds.axis[take])
        tree.evaluate(new, run)
        counts["split"] = counts.get("split", 0) + len(take)
        note(f"proving cells for {name} (Theorem A)", cells=run.count,
             failing=counts.get("failed", 0), level_below=cap if np.isfinite(cap) else None)
        if run.bar is not None:
            run.bar.set_postfix(split=counts["split"], failed=counts.get("failed", 0),
                                level=f"{cap:.4g}", refresh=False)
        log.debug("%s: split %d cells (%d cells bounded, cap %.6g)", name, len(take),
                  run.count, cap)


def refine_levels(bounds: LoopBounds, region_lo: np.ndarray, region_hi: np.ndarray,
                  options: RefineOptions) -> Refinement:
    """γ₀ then γ of Theorem A on a tree over the region's box (module docstring)."""
    n = len(region_lo)
    tree = CellTree.grid(region_lo, region_hi, [options.grid] * n)
    run = _Runner(bounds, options)
    counts: dict[str, int] = {}
    eps = float(options.epsilon)
    continuous = bounds.time == "continuous"

    def boundary(rows_b: CellBounds, rows: np.ndarray | None = None) -> np.ndarray:
        if not continuous:
            return np.zeros(len(rows_b.v_lo), dtype=bool)
        lo, hi = tree.lo[rows], tree.hi[rows]
        return np.any((lo <= region_lo) | (hi >= region_hi), axis=1)

    failed: list = []
    try:
        tree.evaluate(np.arange(tree.size), run)
        cap0 = _phase(tree, run, lambda b, c: b.loc_ok | (b.v_lo > c), options, counts, "γ₀", [])
        gamma0 = _below(cap0) if np.isfinite(cap0) else float(tree.bounds.v_hi.max())
        log.info("refine: γ₀ = %.6g after %d cells", gamma0, run.count)

        def ok(b: CellBounds, c: float) -> np.ndarray:
            rows = tree.leaves()
            a, cond_b = leaf_holds(b, gamma0, c, eps, boundary(b, rows))
            return a & cond_b

        cap = _phase(tree, run, ok, options, counts, "γ", failed)
        gamma = _below(cap) if np.isfinite(cap) else float(tree.bounds.v_hi.max())
    finally:
        run.close()
    counts["cells"] = run.count
    log.info("refine: γ = %.6g (γ₀ = %.6g), %d cells bounded", gamma, gamma0, run.count)
    rows = np.concatenate(failed) if failed else np.zeros(0, dtype=int)
    return Refinement(tree, gamma0, gamma, eps, counts, rows)


def leaf_boundary(tree: CellTree, rows: np.ndarray, region_lo: np.ndarray,
                  region_hi: np.ndarray, continuous: bool) -> np.ndarray:
    if not continuous:
        return np.zeros(len(rows), dtype=bool)
    return np.any((tree.lo[rows] <= region_lo) | (tree.hi[rows] >= region_hi), axis=1)
