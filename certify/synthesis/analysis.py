"""Post-hoc analysis of a synthesised controller: what it does on the region, whatever the
certificate says. Denominator sign and zeros, ``|u|`` against the saturation, and closed-loop
simulation (paper, Figs. OneDSymsStates, 3DSymsStates, IPrationalSymsStates)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from certify.synthesis.problem import SynthesisProblem
from torch_ratnn import RationalLayer, RefinedRationalController
from torch_ratnn.monomials import evaluate_monomials, exponent_tensor

__all__ = ["Analysis", "analyse", "denominators", "sample_region"]


@dataclass
class Analysis:
    """Sampled facts: ``samples`` region points; the smallest denominator (over every
    layer), whether a denominator changes sign, its smallest ``|value|`` at the
    equilibrium; the largest ``|u|`` and the fraction of points where ``|u| > u_max``;
    ``converged`` of ``simulated`` closed-loop trajectories, ``escaped`` of them left the
    certified set (when one was given) — a contradiction of the certificate, whereas a
    trajectory that has not converged yet after the simulated time is not."""

    samples: int
    min_denominator: float
    denominator_sign_change: bool
    denominator_at_equilibrium: float
    max_abs_u: float
    saturation_exceeded: float
    simulated: int
    converged: int
    final_distance: float
    escaped: int = 0

    def problems(self, u_max: float | None) -> list[str]:
        """What is wrong, in words (empty when nothing sampled is)."""
        out = []
        if abs(self.denominator_at_equilibrium) < 1e-6:
            out.append("the denominator vanishes at the equilibrium")
        if self.denominator_sign_change:
            out.append("the denominator changes sign on the region (u has poles there)")
        elif self.min_denominator <= 0:
            out.append("the denominator is not positive on the region")
        if u_max is not None and self.saturation_exceeded > 0:
            out.append(f"|u| > u_max = {u_max:g} on {100 * self.saturation_exceeded:.3g}% of "
                       f"region samples (max |u| = {self.max_abs_u:.3g})")
        if self.escaped:
            out.append(f"{self.escaped} of {self.simulated} simulated trajectories leave the "
                       "certified set")
        if self.simulated and self.converged < self.simulated:
            out.append(f"{self.simulated - self.converged} of {self.simulated} simulated "
                       "trajectories do not converge in the simulated time")
        return out

    def contradictions(self) -> list[str]:
        """The sampled facts a valid certificate excludes (denominator ≤ 0, |u| > u_max,
        a trajectory leaving the certified set)."""
        out = []
        if self.min_denominator <= 0:
            out.append(f"a denominator reaches {self.min_denominator:.3g} on the region")
        if self.saturation_exceeded > 0:
            out.append(f"|u| exceeds the saturation on {100 * self.saturation_exceeded:.3g}% "
                       "of region samples")
        if self.escaped:
            out.append(f"{self.escaped} of {self.simulated} simulated trajectories leave the "
                       "certified set")
        return out


def sample_region(problem: SynthesisProblem, n: int, seed: int = 0) -> np.ndarray:
    """``n`` plant states uniformly in the region (rejection from its box; states without
    a box range over ``center ± 2·scale``)."""
    plant = problem.plant
    region = problem.user_region
    names = tuple(plant.states)
    lo, hi = np.empty(len(names)), np.empty(len(names))
    model = problem.states
    for k, v in enumerate(names):
        i = model.index(v) if v in model else None
        c, s = (problem.center[i], problem.scale[i]) if i is not None else (0.0, 1.0)
        lo[k], hi[k] = (region.boxes[v] if region is not None and v in region.boxes
                        else (c - 2 * s, c + 2 * s))
    rng = np.random.default_rng(seed)
    out = np.empty((0, len(names)))
    while len(out) < n:
        z = lo + (hi - lo) * rng.random((2 * n, len(names)))
        if region is not None:
            z = z[region.contains(z, tol=0.0)]
        out = np.vstack([out, z])
    return out[:n]


def denominators(controller: nn.Module, z: torch.Tensor) -> torch.Tensor:
    """Every denominator of ``controller`` at the plant states ``z``: ``(B, k)``."""
    if isinstance(controller, nn.Sequential) and len(controller) == 3 \
            and isinstance(controller[1], RationalLayer):
        return denominators(controller[1], controller[0](z))
    if isinstance(controller, RationalLayer):
        q = controller.denominator_coefficients().detach().to(z.dtype)
        e = exponent_tensor(controller.in_features, controller.den_degree)
        return evaluate_monomials(z, e) @ q.T
    if isinstance(controller, RefinedRationalController):
        e = exponent_tensor(controller.layer_sizes[0], controller.den_degree)
        m = evaluate_monomials(z, e)
        return torch.cat([m @ b["denominator"].detach().to(z.dtype).T
                          for b in controller.coefficients()], dim=-1)
    raise TypeError(f"no denominators known for {type(controller).__name__}")


def analyse(controller: nn.Module, problem: SynthesisProblem, points: np.ndarray,
            start: np.ndarray, seconds: float = 10.0, dt: float = 0.01,
            tol: float = 1e-2, parameters=None, disturbance=None,
            converged_if=None, inside=None) -> Analysis:
    """Evaluate on ``points`` (plant states), simulate from ``start`` for ``seconds``
    (``parameters``, ``disturbance`` as :meth:`Plant.simulate` takes them); a trajectory
    converges if it ends within ``tol`` (scaled units) of the equilibrium, or where
    ``converged_if(final_states)`` holds; ``inside(states) -> bool`` is the certified set,
    which no trajectory may leave."""
    plant = problem.plant
    z = torch.as_tensor(points, dtype=torch.float64)
    with torch.no_grad():
        q = denominators(controller, z).numpy()
        u = controller(z).reshape(len(z), -1).numpy()
        eq = torch.as_tensor(_user_equilibrium(problem), dtype=torch.float64)[None]
        q0 = denominators(controller, eq).numpy()
    sign_change = bool(((q > 0).any(axis=0) & (q < 0).any(axis=0)).any())
    sat = plant.input_saturation
    exceeded = 0.0
    if sat is not None:
        lo, hi = np.array([s[0] for s in sat]), np.array([s[1] for s in sat])
        exceeded = float(((u < lo - 1e-9) | (u > hi + 1e-9)).any(axis=1).mean())
    converged, final, escaped = 0, 0.0, 0
    if len(start):
        traj = plant.simulate(controller, start, int(round(seconds / dt)), dt=dt,
                              parameters=parameters, disturbance=disturbance).numpy()
        eqz = _user_equilibrium(problem)
        scale = _user_scale(problem)
        dist = np.abs((traj[:, -1] - eqz) / scale).max(axis=1)
        dist = np.where(np.isfinite(dist), dist, np.inf)
        ok = dist <= tol if converged_if is None else np.isfinite(dist) & converged_if(
            traj[:, -1])
        converged, final = int(ok.sum()), float(dist.max())
        if inside is not None:
            flat = traj.reshape(-1, traj.shape[-1])
            stays = inside(flat).reshape(traj.shape[:2]).all(axis=1)
            escaped = int((~stays).sum())
    return Analysis(len(points), float(q.min()), sign_change, float(np.abs(q0).min()),
                    float(np.abs(u).max()), exceeded, len(start), converged, final, escaped)


def _user_equilibrium(problem: SynthesisProblem) -> np.ndarray:
    return np.array([problem.center[problem.states.index(v)] if v in problem.states else 0.0
                     for v in problem.plant.states])


def _user_scale(problem: SynthesisProblem) -> np.ndarray:
    return np.array([problem.scale[problem.states.index(v)] if v in problem.states else 1.0
                     for v in problem.plant.states])
