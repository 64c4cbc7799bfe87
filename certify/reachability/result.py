"""What :func:`certify.reach` returns: one :class:`FacetRecord` per support-function bound
and the :class:`ReachResult` with the sets, their timings, sampling against true
trajectories, areas and plots (docs/reach.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.reachability.model import sample_initial
from certify.reachability.polytope import Polytope, projected_vertices
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["FacetRecord", "ReachResult"]


@dataclass
class FacetRecord:
    """One support-function bound ``b = max cᵀ z⁺``: ``bound`` is what the polytope uses,
    ``source`` ``"sos"`` (a validated SOS bound) or ``"interval"`` (the fallback, when the
    certificate did not validate or the interval bound was tighter); ``sos_bound`` the
    validated bound (``None`` if none), ``interval_bound`` the fallback, ``objective`` the
    solver's unvalidated value (for information only)."""

    step: int
    direction: np.ndarray
    bound: float
    source: str
    status: str
    validated: bool
    sos_bound: float | None
    interval_bound: float
    objective: float | None
    seconds: float
    blocks: int = 0
    max_block: int = 0
    validation: Any = None
    unrolled: bool = False
    cell: int = 0


@dataclass
class ReachResult:
    """Reachable-set over-approximations ``polytopes[t] ⊇ X_t`` (``polytopes[0]``: the
    initial set's box), ``timings[t − 1]`` the seconds of step ``t`` (with a partition:
    summed over the cells), ``records`` one :class:`FacetRecord` per facet, step and cell.
    ``method`` is ``"sos"``, ``"linear"`` or ``"interval"``. ``cells``: the partition's
    cells (``(lo, hi)`` per state; empty without a partition); ``wall``: the call's wall
    seconds."""

    polytopes: list[Polytope]
    timings: list[float]
    records: list[FacetRecord]
    plant: Any
    controller: nn.Module
    initial_set: SemialgebraicSet
    method: str = "sos"
    options: dict[str, Any] = field(default_factory=dict)
    cells: list[tuple[tuple[float, float], ...]] = field(default_factory=list)
    wall: float = 0.0

    @property
    def steps(self) -> int:
        return len(self.polytopes) - 1

    @property
    def validated(self) -> bool:
        """Every facet's SOS certificate validated (its bound, or a tighter interval bound,
        is used)."""
        return bool(self.records) and all(r.validated for r in self.records)

    @property
    def fallbacks(self) -> list[FacetRecord]:
        """The facets whose SOS certificate did not validate (the interval bound is used)."""
        return [r for r in self.records if not r.validated]

    def sample(self, n: int = 10_000, seed: int = 0) -> np.ndarray:
        """True trajectories ``(n, steps + 1, n_states)`` from ``n`` initial states sampled
        uniformly in the initial set (its box corners included)."""
        z0 = sample_initial(self.initial_set, self.plant.states, n, seed)
        out = self.plant.simulate(self.controller, torch.from_numpy(z0), self.steps)
        return np.asarray(out.detach().cpu().numpy() if hasattr(out, "detach") else out,
                          dtype=np.float64)

    def check(self, n: int = 10_000, seed: int = 0) -> np.ndarray:
        """The sampled initial states (an array ``(k, n_states)``, empty when none) whose
        trajectories leave some step's set."""
        traj = self.sample(n, seed)
        bad = np.zeros(len(traj), dtype=bool)
        for t, p in enumerate(self.polytopes):
            bad |= ~p.contains(traj[:, t])
        return traj[bad, 0]

    def sampled_boxes(self, n: int = 100_000, seed: int = 0) -> list[tuple[np.ndarray,
                                                                           np.ndarray]]:
        """Bounding boxes ``(lo, hi)`` of the sampled true states of every step."""
        traj = self.sample(n, seed)
        return [(traj[:, t].min(axis=0), traj[:, t].max(axis=0)) for t in range(traj.shape[1])]

    def areas(self) -> list[float]:
        """Area of every step's set (2 states)."""
        return [p.area() for p in self.polytopes]

    def plot(self, ax: Any = None, samples: int = 2000, dims: tuple[int, int] = (0, 1),
             seed: int = 0) -> Any:
        """Sampled true reachable states (blue) and the sets (black) of every step, in the
        plane of states ``dims``, the partition's cells (grey) on the initial set; returns
        the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        traj = self.sample(samples, seed)
        i, j = dims
        for k, c in enumerate(self.cells):
            (a0, b0), (a1, b1) = c[i], c[j]
            ax.fill([a0, b0, b0, a0], [a1, a1, b1, b1], fill=False, edgecolor="grey",
                    linewidth=0.5, label=f"{len(self.cells)} cells" if k == 0 else None)
        for t, p in enumerate(self.polytopes):
            ax.scatter(traj[:, t, i], traj[:, t, j], s=1, color="tab:blue", alpha=0.3,
                       label="true states" if t == 0 else None)
            v = projected_vertices(p, dims)
            ax.fill(v[:, 0], v[:, 1], fill=False, edgecolor="black", linewidth=1,
                    label=f"{self.method} sets" if t == 0 else None)
        ax.set_xlabel(self.plant.states[i])
        ax.set_ylabel(self.plant.states[j])
        ax.legend(loc="best", fontsize="small")
        return ax

    def summary(self) -> str:
        """One line per step: its box and seconds."""
        lines = []
        for t, p in enumerate(self.polytopes):
            box = ", ".join(f"{s} ∈ [{lo:.4g}, {hi:.4g}]" for s, (lo, hi) in p.box().items())
            secs = f"  ({self.timings[t - 1]:.2f} s)" if t else ""
            lines.append(f"step {t}: {box}{secs}")
        return "\n".join(lines)
