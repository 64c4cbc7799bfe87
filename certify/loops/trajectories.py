"""Where closed-loop trajectories go, decided by the trajectories themselves.

:func:`settle` runs each trajectory, in batches of doubling length, until it has left the
box (or is no longer finite), has *settled* — stayed within :data:`SETTLED` of the
equilibrium over the whole second half of a batch — or has come to rest elsewhere (another
equilibrium) or onto a cycle, or has run :data:`CAP` steps (undecided). No horizon is
guessed from the plant's ``dt``: a discrete-time plant whose ``dt`` was left at its default
1 converges in as many steps as with its true Δt. Float64 simulation: evidence for fits
and diagnoses (docs/certify.md, "Refinement"), never a proof.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["CAP", "SETTLED", "STEP", "periodic", "settle"]

CAP = 20_000  # steps a trajectory may run (discrete steps, or RK4 steps of STEP time units)
SETTLED = 1e-2  # ‖z − z*‖∞ below which, over a whole batch, a trajectory has converged
REST = 1e-5  # ‖z_t − z_{t−p}‖∞ over the second half of a batch below which it has come to
PERIODS = 16  # rest (p = 1) or into a cycle of period p ≤ PERIODS (steps of the batch)
STEP = 0.02  # the RK4 step of continuous-time plants


def settle(model, plant, z0: np.ndarray, lo: np.ndarray, hi: np.ndarray, first: int,
           cap: int = CAP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first ``first`` steps of the trajectories from ``z0`` (·, first + 1, states),
    whether each converged to the equilibrium without leaving the box [lo, hi], and which
    are undecided after ``cap`` steps (module docstring)."""
    eq = np.array([plant.equilibrium[s] for s in plant.states])
    dt = None if plant.time == "discrete" else STEP

    def run(z: np.ndarray, k: int) -> np.ndarray:
        return plant.simulate(model, torch.as_tensor(z), k, dt=dt).numpy()

    tr = run(z0, first)
    conv = np.zeros(len(z0), dtype=bool)
    active = np.arange(len(z0))
    seg, done, k = tr, first, first
    while True:
        finite = np.isfinite(seg).all(axis=(1, 2))
        inside = finite & np.all((seg >= lo) & (seg <= hi), axis=(1, 2))
        tail = np.nan_to_num(seg[:, seg.shape[1] // 2:], nan=1e9)
        settled = inside & (np.abs(tail - eq).max(axis=(1, 2)) < SETTLED)
        still = periodic(tail)
        conv[active[settled]] = True
        going = inside & ~settled & ~still
        active, last = active[going], seg[going, -1]
        if not len(active) or done >= cap:
            break
        k = min(2 * k, cap - done)
        seg = run(last, k)
        done += k
    undecided = np.zeros(len(z0), dtype=bool)
    undecided[active] = True
    return tr, conv, undecided


def periodic(tail: np.ndarray) -> np.ndarray:
    """Which trajectories repeat with a period p ≤ :data:`PERIODS` over ``tail`` (within
    :data:`REST`): at rest (p = 1) or on a cycle, so they never converge if not at z*."""
    out = np.zeros(len(tail), dtype=bool)
    for p in range(1, min(PERIODS, tail.shape[1] - 1) + 1):
        out |= np.abs(tail[:, p:] - tail[:, :-p]).max(axis=(1, 2)) < REST
    return out
