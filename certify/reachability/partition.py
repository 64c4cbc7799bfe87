"""Partitions of the initial set for :func:`certify.reach` (docs/reach.md, "Partitioned
initial sets"), after the uniform and greedy simulation-guided partitioners of Everett et
al., "Reachability analysis of neural feedback loops" (IEEE Access 2021).

Each cell's reachable sets are computed on their own; the sets of the whole initial set are
the template hulls of the cells' sets: in every direction the largest of the cells' bounds.
That is sound because every true trajectory starts in some cell. :class:`Greedy` refines
where the hull is loosest against sampled true states: it bisects the cell that defines the
facet with the largest gap between its bound and the sampled extreme, until a cell budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from certify.errors import InvalidParameterError

__all__ = ["Greedy", "Uniform", "as_partition", "bisect", "facet_gaps", "hull", "uniform_cells"]

Box = tuple[tuple[float, float], ...]
"""A cell: ``(lo, hi)`` per state, in the plant's state order."""


@dataclass(frozen=True)
class Uniform:
    """``k`` equal intervals per state (``kⁿ`` cells)."""

    k: int


@dataclass(frozen=True)
class Greedy:
    """Start from :class:`Uniform` ``(start)``; while fewer than ``cells`` cells, bisect the
    ``per_round`` cells that define the loosest facets of the hull (the gap between a
    facet's bound and the largest ``cᵀx`` over ``samples`` sampled true states of that step,
    over the sampled width in ``c``) along their longest side relative to the initial box.
    ``per_round`` fixes the refinement order, so the sets do not depend on the executor."""

    cells: int
    start: int = 1
    per_round: int = 2
    samples: int = 10_000
    seed: int = 0


def as_partition(partition: int | Uniform | Greedy | None) -> Uniform | Greedy | None:
    """``None`` (one cell), an integer ``k`` (:class:`Uniform`), or a partition; checked."""
    if partition is None:
        return None
    if isinstance(partition, (int, np.integer)) and not isinstance(partition, bool):
        partition = Uniform(int(partition))
    if isinstance(partition, Uniform):
        if partition.k < 1:
            raise InvalidParameterError(f"partition=Uniform({partition.k}): k must be ≥ 1")
        return partition
    if isinstance(partition, Greedy):
        if partition.start < 1 or partition.per_round < 1 or partition.samples < 1:
            raise InvalidParameterError(f"partition={partition}: start, per_round and samples "
                                        "must be ≥ 1")
        return partition
    raise InvalidParameterError(f"partition must be None, an integer k (k×…×k cells), "
                                f"Uniform(k) or Greedy(cells), got {partition!r}")


def uniform_cells(box: Box, k: int) -> list[Box]:
    """The ``kⁿ`` cells of ``box``, the last state varying fastest."""
    edges = [np.linspace(lo, hi, k + 1) for lo, hi in box]
    for e, (lo, hi) in zip(edges, box, strict=True):  # exact end points
        e[0], e[-1] = lo, hi
    idx = np.stack(np.meshgrid(*[np.arange(k)] * len(box), indexing="ij"), -1).reshape(
        -1, len(box))
    return [tuple((float(edges[d][i]), float(edges[d][i + 1])) for d, i in enumerate(row))
            for row in idx]


def bisect(cell: Box, scale: Sequence[float]) -> tuple[Box, Box]:
    """The two halves of ``cell`` across its longest side, lengths over ``scale``."""
    d = int(np.argmax([(hi - lo) / s for (lo, hi), s in zip(cell, scale, strict=True)]))
    lo, hi = cell[d]
    mid = lo + (hi - lo) / 2
    return (cell[:d] + ((lo, mid),) + cell[d + 1:], cell[:d] + ((mid, hi),) + cell[d + 1:])


def hull(bounds: Sequence[np.ndarray]) -> np.ndarray:
    """Per step and direction, the largest of the cells' bounds ``(steps, m)``."""
    return np.max(np.stack(bounds), axis=0)


def facet_gaps(H: np.ndarray, directions: np.ndarray, traj: np.ndarray) -> np.ndarray:
    """``(steps, m)``: ``(H[t, c] − max cᵀx_t) / width_c(x_t)`` over the sampled states
    ``traj`` ``(N, steps, n)`` (steps 1 …); the width is that of the samples along ``c``."""
    proj = np.einsum("ntd,md->ntm", traj, directions)
    top, low = proj.max(axis=0), proj.min(axis=0)
    width = np.maximum(top - low, 1e-12 * (1 + np.abs(top)))
    return (H - top) / width


def to_split(gaps: np.ndarray, bounds: Sequence[np.ndarray], count: int) -> list[int]:
    """The cells (indices, at most ``count``) that define the facets of largest gap, the
    loosest first (ties: the lowest cell index)."""
    B = np.stack(bounds)  # (cells, steps, m)
    chosen: list[int] = []
    for flat in np.argsort(-gaps, axis=None, kind="stable"):
        if len(chosen) == count:
            break
        t, c = np.unravel_index(flat, gaps.shape)
        if not np.isfinite(gaps[t, c]):
            continue
        k = int(np.argmax(B[:, t, c]))
        if k not in chosen:
            chosen.append(k)
    return chosen
