"""Multi-step reachable sets of discrete-time neural feedback loops ("ReachSparsePsatz", the
paper's section "Rational Approximation of Tanh Activation Function", after Newton &
Papachristodoulou, ref. mnew3).

For a plant ``z⁺ = F(z, u)``, a controller ``u = sat(π(z))`` and an initial set ``X₀``,
step ``t`` bounds the support function of ``X_t`` in every template direction ``c``:

    b_c = min γ   s.t.   γ − cᵀF(z, u) ≥ 0   on   {z ∈ X_{t−1}} × {network set of π over
                                                     the bounding box of X_{t−1}},

a Positivstellensatz program (eq. (psatz), :meth:`SOSProgram.add_nonneg`) over the set
:func:`certify.export` gives for the network. Only *validated* bounds
(``Solution.validated_bound``) enter ``b``; a facet whose certificate does not validate
falls back to a sound interval bound and is recorded as such. ``X_t = {x : C x ≤ b}``
starts step ``t + 1``. :func:`propagate` is the closed-loop propagation with interval or
CROWN-style linear bounds (the method of Reach-LP) for comparison.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.interval import (
    as_numpy,
    batchnorm_affine,
    flatten,
    interval_bounds,
    polynomial_bounds,
    widen,
)
from certify.bounds.linear import linear_bounds
from certify.bounds.neuron_cuts import rtanh_cuts, without_cut_equalities
from certify.encode import export
from certify.errors import DimensionError, EmptySetError, PlantError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["FacetRecord", "Polytope", "ReachResult", "propagate", "reach", "template_directions"]

log = logging.getLogger(__name__)
_EPS = np.finfo(np.float64).eps


# --------------------------------------------------------------------------- polytopes


@dataclass(frozen=True)
class Polytope:
    """``{x : A x ≤ b}`` over the named states; the first ``2n`` rows are ``±e_i`` (so
    :meth:`box` is the bounding box)."""

    A: np.ndarray
    b: np.ndarray
    states: tuple[str, ...]

    def box(self) -> dict[str, tuple[float, float]]:
        """The bounding box ``{state: (lo, hi)}`` (rows ``e_i`` and ``−e_i``)."""
        n = len(self.states)
        return {s: (-float(self.b[n + i]), float(self.b[i])) for i, s in enumerate(self.states)}

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Boolean ``(N,)``: ``A x ≤ b + tol·(1 + |b|)`` for each row of ``x`` ``(N, n)``."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        return np.all(x @ self.A.T <= self.b + tol * (1 + np.abs(self.b)), axis=1)

    def inequalities(self) -> list[Polynomial]:
        """The non-axis rows as ``b_j − a_jᵀ z ≥ 0`` (the axis rows are the box)."""
        z = [Polynomial.variable(s) for s in self.states]
        return [float(bj) - sum((float(a) * zi for a, zi in zip(row, z, strict=True) if a),
                                Polynomial.constant(0.0))
                for row, bj in zip(self.A[2 * len(self.states):], self.b[2 * len(self.states):],
                                   strict=True)]

    def vertices(self, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
        """Vertices (counter-clockwise) of the polygon of a 2-state polytope, by clipping its
        box with each half-plane (plotting and areas; not used for soundness)."""
        if len(self.states) != 2:
            raise DimensionError(f"vertices need 2 states, this polytope has {self.states}")
        (a0, b0), (a1, b1) = self.box().values()
        poly = np.array([[a0, a1], [b0, a1], [b0, b1], [a0, b1]])
        for row, bj in zip(self.A, self.b, strict=True):
            poly = _clip(poly, row, bj)
            if not len(poly):
                break
        return poly

    def area(self) -> float:
        """Area of a 2-state polytope."""
        v = self.vertices()
        if len(v) < 3:
            return 0.0
        x, y = v[:, 0], v[:, 1]
        return float(0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def _clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Sutherland–Hodgman: the part of the polygon ``poly`` with ``a·x ≤ b``."""
    out = []
    s = poly @ a - b
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if s[i] <= 0:
            out.append(poly[i])
        if (s[i] < 0 < s[j]) or (s[j] < 0 < s[i]):
            out.append(poly[i] + (poly[j] - poly[i]) * s[i] / (s[i] - s[j]))
    return np.array(out).reshape(-1, 2)


def template_directions(n: int, template: str | int | Any) -> np.ndarray:
    """The template's directions, axis directions first: ``"box"`` (``±e_i``), an integer
    ``k`` (2 states: ``k`` directions at angles ``2πj/k``, the axes added), or an array
    ``(m, n)`` of directions (the axes added)."""
    axes = np.vstack([np.eye(n), -np.eye(n)])
    if isinstance(template, str):
        if template != "box":
            raise ValueError(f"template must be 'box', an integer or directions, got {template!r}")
        return axes
    if isinstance(template, (int, np.integer)):
        if n != 2 or template < 3:
            raise DimensionError(
                f"an integer template (k = {template}) needs 2 states and k ≥ 3; this plant has "
                f"{n} states: pass 'box' or an array of directions")
        t = 2 * np.pi * np.arange(int(template)) / int(template)
        extra = np.stack([np.cos(t), np.sin(t)], axis=1)
    else:
        extra = np.atleast_2d(np.asarray(template, dtype=np.float64))
        if extra.ndim != 2 or extra.shape[1] != n:
            raise DimensionError(f"template directions must have shape (m, {n}), got "
                                 f"{extra.shape}")
        if not np.all(np.isfinite(extra)) or np.any(np.abs(extra).sum(axis=1) == 0):
            raise DimensionError("template directions must be finite and non-zero")
    keep = [d for d in extra if not any(np.allclose(d / np.linalg.norm(d), a) for a in axes)]
    return np.vstack([axes] + keep) if keep else axes


# --------------------------------------------------------------------------- records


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


@dataclass
class ReachResult:
    """Reachable-set over-approximations ``polytopes[t] ⊇ X_t`` (``polytopes[0]``: the
    initial set's box), ``timings[t − 1]`` the seconds of step ``t``, ``records`` one
    :class:`FacetRecord` per facet and step. ``method`` is ``"sos"``, ``"linear"`` or
    ``"interval"``."""

    polytopes: list[Polytope]
    timings: list[float]
    records: list[FacetRecord]
    plant: Any
    controller: nn.Module
    initial_set: SemialgebraicSet
    method: str = "sos"
    options: dict[str, Any] = field(default_factory=dict)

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
        z0 = _sample_initial(self.initial_set, self.plant.states, n, seed)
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
        plane of states ``dims``; returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        traj = self.sample(samples, seed)
        i, j = dims
        for t, p in enumerate(self.polytopes):
            ax.scatter(traj[:, t, i], traj[:, t, j], s=1, color="tab:blue", alpha=0.3,
                       label="true states" if t == 0 else None)
            v = _projected_vertices(p, dims)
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


def _projected_vertices(p: Polytope, dims: tuple[int, int]) -> np.ndarray:
    if len(p.states) == 2 and tuple(dims) == (0, 1):
        return p.vertices()
    box = list(p.box().values())
    (a0, b0), (a1, b1) = box[dims[0]], box[dims[1]]
    return np.array([[a0, a1], [b0, a1], [b0, b1], [a0, b1]])


# --------------------------------------------------------------------------- inputs


def _initial_set(initial_set: Any, states: tuple[str, ...]) -> SemialgebraicSet:
    """The initial set over the plant's states, with a finite box on each."""
    if isinstance(initial_set, SemialgebraicSet):
        s = initial_set
        names = s.input_vars or s.variables
        if len(names) != len(states):
            raise DimensionError(f"the initial set has {len(names)} variables {names}, the "
                                 f"plant has {len(states)} states {states}")
        if set(names) != set(states):
            raise DimensionError(f"the initial set's variables {names} are not the plant's "
                                 f"states {states}")
    else:
        pairs = dict(initial_set) if isinstance(initial_set, Mapping) else None
        if pairs is None:
            seq = list(initial_set)
            if len(seq) != len(states):
                raise DimensionError(f"the initial box has {len(seq)} intervals, the plant has "
                                     f"{len(states)} states {states}")
            pairs = dict(zip(states, seq, strict=True))
        if set(pairs) != set(states):
            raise DimensionError(f"the initial box names {tuple(pairs)}, the plant's states "
                                 f"are {states}")
        for name, box in pairs.items():
            if len(box) != 2:
                raise DimensionError(f"the interval of {name!r} must be (lo, hi), got {box!r}")
        s = SemialgebraicSet.box({v: pairs[v] for v in states})
    for v in states:
        lo, hi = s.boxes.get(v, (-math.inf, math.inf))
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise EmptySetError(f"the initial set is unbounded in {v!r} (box [{lo}, {hi}]); "
                                "reach needs a finite box on every state")
    return s


def _check_plant(plant: Any) -> None:
    if getattr(plant, "time", None) != "discrete":
        raise PlantError(
            f"certify.reach needs a discrete-time plant (z⁺ = F(z, u)); this one has "
            f"time={getattr(plant, 'time', None)!r}: discretise it first with "
            "plant.euler(dt), e.g. certify.reach(model, plant.euler(0.05), ...)")


def saturated(model: nn.Module, plant: Any) -> nn.Module:
    """``model`` followed by the plant's input saturation (``nn.Hardtanh``), unless it ends in
    one within the limits already."""
    sat = getattr(plant, "input_saturation", None)
    if not sat:
        return model
    lo = np.array([float(a) for a, _ in sat])
    hi = np.array([float(b) for _, b in sat])
    last = flatten(model)[-1][1]
    if isinstance(last, nn.Hardtanh) and np.all(float(last.min_val) >= lo) and \
            np.all(float(last.max_val) <= hi):
        return model
    if np.all(lo == lo[0]) and np.all(hi == hi[0]):
        return nn.Sequential(model, nn.Hardtanh(float(lo[0]), float(hi[0])))
    mid, rad = (lo + hi) / 2, (hi - lo) / 2
    pre = nn.Linear(len(lo), len(lo), dtype=torch.float64)
    post = nn.Linear(len(lo), len(lo), dtype=torch.float64)
    with torch.no_grad():
        pre.weight.copy_(torch.diag(torch.from_numpy(1 / rad)))
        pre.bias.copy_(torch.from_numpy(-mid / rad))
        post.weight.copy_(torch.diag(torch.from_numpy(rad)))
        post.bias.copy_(torch.from_numpy(mid))
    return nn.Sequential(model, pre, nn.Hardtanh(-1.0, 1.0), post)


def _sample_initial(s: SemialgebraicSet, states: tuple[str, ...], n: int,
                    seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([s.boxes[v][0] for v in states])
    hi = np.array([s.boxes[v][1] for v in states])
    corners = lo + (hi - lo) * np.array(np.meshgrid(*[[0, 1]] * len(states))).reshape(
        len(states), -1).T
    z = rng.uniform(lo, hi, size=(max(n, 1), len(states)))
    z = np.vstack([corners, z])[:n] if n >= len(corners) else z[:n]
    if s.equalities or s.inequalities:
        order = [states.index(v) for v in s.variables if v in states]
        if len(order) == s.n_vars:
            keep = s.contains(z[:, order])
            z = z[keep]
    return z


# --------------------------------------------------------------------------- one step


@dataclass
class _Step:
    """What every facet program of one step shares."""

    F: list[Polynomial]          # z⁺ as polynomials over states, network variables, aux
    region: SemialgebraicSet     # the Psatz set
    cliques: str                 # "auto" (correlative sparsity) or "dense"
    states: tuple[str, ...] = ()  # the variables the controller lines are affine in
    outputs: tuple[str, ...] = ()
    lines: Any = None             # controller_lines over the step's box (None: none)
    slopes: list[tuple[float, list[Polynomial]]] = field(default_factory=list)
    # (w, ∂F/∂κ) per coefficient parameter κ ∈ [κ⁻, κ⁻ + w]: F holds κ = κ⁻, and
    # cᵀF(κ) ≤ cᵀF(κ⁻) + w·max(0, cᵀ∂F/∂κ) bounds the rest (F is affine in κ)


def _model(plant: Any, box: dict[str, tuple[float, float]]) -> Any:
    """The plant's polynomial model on the hull of ``box`` and the equilibrium: a Taylor
    enclosure about the equilibrium x* has its Lagrange point ξ between x* and x, so its
    remainder constants are taken over that hull (the network's own box stays ``box``)."""
    eq = getattr(plant, "equilibrium", None) or {}
    hull = {v: (min(lo, float(eq.get(v, lo))), max(hi, float(eq.get(v, hi))))
            for v, (lo, hi) in box.items()}
    pm = plant.polynomial_model(hull)
    if tuple(pm.states) != tuple(plant.states):
        raise PlantError(
            f"the plant's polynomial model has the states {tuple(pm.states)} (recast from "
            f"{tuple(plant.states)}); reach needs a discrete-time model over the plant's own "
            "states (non-polynomial terms as Taylor polynomials with boxed remainders)")
    return pm


def _pinned(pm: Any, sub: Mapping[str, Polynomial]) -> tuple[
        list[Polynomial], list[tuple[float, list[Polynomial]]], SemialgebraicSet]:
    """``F`` with every coefficient parameter ``κ`` (an exact coefficient bracketed by two
    floats, ``pm.coefficients``) pinned to its lower end and the inputs replaced by ``sub``;
    the slopes ``(w, ∂F/∂κ)`` that bound the rest; the constraints without the ``κ``."""
    coeffs = dict(getattr(pm, "coefficients", {}) or {})
    F = [Polynomial.constant(0.0) + f.subs(sub) for f in pm.f]
    slopes = []
    for k, (lo, hi) in coeffs.items():
        d = [Polynomial.constant(0.0) + f.diff(k) if k in f.vars else Polynomial.constant(0.0)
             for f in F]
        w = float(np.nextafter(hi - lo, math.inf))
        slopes.append((w, d))
    if coeffs:
        F = [f.subs({k: lo for k, (lo, _) in coeffs.items()}) for f in F]
    c = pm.constraints
    keep = [v for v in c.variables if v not in coeffs]
    cons = SemialgebraicSet(keep, c.equalities, c.inequalities,
                            {v: b for v, b in c.boxes.items() if v not in coeffs},
                            equality_labels=c.equality_labels,
                            inequality_labels=c.inequality_labels)
    return F, slopes, cons


def _slope_margin(slopes: list[tuple[float, list[Polynomial]]], c: np.ndarray,
                  boxes: Mapping[str, tuple[float, float]]) -> float:
    """``Σ_κ w·max(0, sup cᵀ∂F/∂κ)`` over the boxes (rounded up)."""
    total = 0.0
    for w, d in slopes:
        g, _ = _support(d, c)
        total += w * max(0.0, _interval_bound(g, boxes))
    return float(np.nextafter(total * (1 + 4 * _EPS), math.inf)) if total else 0.0


def _lines_set(lines: Any, states: Sequence[str], outputs: Sequence[str]) -> SemialgebraicSet:
    """The controller lines as inequalities ``u − (Λ_lo z + c_lo) ≥ 0``,
    ``Λ_hi z + c_hi − u ≥ 0`` (valid cuts on the network's set over the box)."""
    lam_lo, c_lo, lam_hi, c_hi = lines
    z = [Polynomial.variable(v) for v in states]
    ineq, labels = [], []
    for k, o in enumerate(outputs):
        u = Polynomial.variable(o)
        low = sum((float(a) * zi for a, zi in zip(lam_lo[k], z, strict=True) if a),
                  Polynomial.constant(float(c_lo[k])))
        high = sum((float(a) * zi for a, zi in zip(lam_hi[k], z, strict=True) if a),
                   Polynomial.constant(float(c_hi[k])))
        ineq += [u - low, high - u]
        labels += [f"{o}: CROWN line, lower", f"{o}: CROWN line, upper"]
    return SemialgebraicSet(tuple(states) + tuple(outputs), inequalities=ineq,
                            inequality_labels=labels)


def _step(net: nn.Module, plant: Any, prev: Polytope, extra: SemialgebraicSet | None,
          sparse: bool, cuts: bool) -> _Step:
    box = prev.box()
    pm = _model(plant, box)
    network = export(net, box, bounds="linear")
    outs = network.output_vars
    if len(outs) != len(plant.inputs):
        raise DimensionError(f"the controller has {len(outs)} outputs, the plant "
                             f"{len(plant.inputs)} inputs {tuple(plant.inputs)}")
    F, slopes, cons = _pinned(pm, {u: Polynomial.variable(o)
                                   for u, o in zip(plant.inputs, outs, strict=True)})
    region = network.intersect(cons)
    if cuts:
        region = _with_neuron_cuts(region, network)
    if extra is not None:
        region = region.intersect(extra)
    facets = prev.inequalities()
    if facets:
        region = region.intersect(SemialgebraicSet(prev.states, inequalities=facets,
                                                   inequality_labels=["template facet"] *
                                                   len(facets)))
    lines = _lines(net, box)
    if cuts and lines is not None:
        region = region.intersect(_lines_set(lines, prev.states, outs))
    return _Step(F, region, _cliques(sparse), prev.states, tuple(outs), lines, slopes)


def _with_neuron_cuts(region: SemialgebraicSet, network: SemialgebraicSet) -> SemialgebraicSet:
    """``region`` with the Rtanh neurons' lines and local sectors
    (:func:`certify.bounds.neuron_cuts.rtanh_cuts`), valid on the exported network's set."""
    extra = rtanh_cuts(network)
    return region if extra is None else region.intersect(extra)


def _cliques(sparse: bool) -> str:
    """``"auto"``: one Gram block per clique of the chordal extension of the constraints'
    variable graph, which for a network is its layered structure (ref. mnew3); ``"dense"``:
    one block over all variables."""
    return "auto" if sparse else "dense"


def _lines(net: nn.Module, box: Mapping[str, tuple[float, float]]) -> Any:
    """:func:`controller_lines`, or ``None`` for a controller without linear relaxations."""
    try:
        return controller_lines(net, box)
    except DimensionError:
        return None


def _support(F: Sequence[Polynomial], c: np.ndarray) -> tuple[Polynomial, Polynomial]:
    """``cᵀF`` in float64 and ``Σ|c_i||F_i|`` (coefficients' absolute values), which bounds
    its rounding."""
    g = Polynomial.constant(0.0)
    a = Polynomial.constant(0.0)
    for ci, fi in zip(c, F, strict=True):
        if ci:
            g = g + float(ci) * fi
            a = a + abs(float(ci)) * Polynomial.from_terms(fi.vars, fi.exponents,
                                                           np.abs(fi.coeffs))
    return g, a


def _interval_bound(p: Polynomial, boxes: Mapping[str, tuple[float, float]]) -> float:
    """Sound upper bound of ``p`` over the boxes of its variables (inf if one is unboxed)."""
    if not p.n_terms:
        return 0.0
    p = p.with_vars([v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u])
    if any(v not in boxes for v in p.vars):
        return math.inf
    lo = np.array([boxes[v][0] for v in p.vars])
    hi = np.array([boxes[v][1] for v in p.vars])
    return float(polynomial_bounds(p.coeffs, p.exponents, lo, hi)[1])


def _rounding(a: Polynomial, n: int, boxes: Mapping[str, tuple[float, float]]) -> float:
    """Bound on ``|cᵀF − fl(cᵀF)|`` (and on the rounding of pinning ``κ``) over the boxes:
    ``2(n + 2)ε · max Σ|c_i||F_i|``."""
    if not a.n_terms:
        return 0.0
    m = {v: (-max(abs(lo), abs(hi)), max(abs(lo), abs(hi))) for v, (lo, hi) in boxes.items()}
    return 2 * (n + 2) * _EPS * _interval_bound(a, m)


@dataclass
class _FacetTask:
    step: int
    direction: np.ndarray
    objective: Polynomial
    region: SemialgebraicSet
    cliques: str
    degree: int
    multiplier_degrees: dict[str, int] | None
    solver: str
    margin: float
    interval: float
    unrolled: bool = False


def _program(task: _FacetTask) -> Any:
    """``min γ s.t. γ − cᵀF ≥ 0 on the region`` (eq. (psatz) via ``add_nonneg``)."""
    from certify.sos import SOSProgram

    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_nonneg(gamma - task.objective, on=task.region, degree=task.degree,
                    cliques=task.cliques, multiplier_degrees=task.multiplier_degrees)
    prog.minimize(gamma)
    return prog


def _record(task: _FacetTask, prog: Any, sol: Any) -> FacetRecord:
    """The facet's bound: the validated one (plus the rounding margin of ``cᵀF``), or the
    fallback when there is none (``sol`` may be the exception a failed solve raised) or the
    fallback is tighter. An unvalidated solver value is recorded, never used."""
    status, objective, validated, sos, validation, secs = "failed", None, False, None, None, 0.0
    if isinstance(sol, BaseException):
        status = f"failed: {type(sol).__name__}: {sol}"
    else:
        status, objective, validation = sol.status, sol.objective, sol.validation
        secs = float(sum(sol.timings.values()))
        validated = bool(sol.validated) and sol.validated_bound is not None and \
            math.isfinite(sol.validated_bound)
        if validated:
            sos = float(sol.validated_bound) + task.margin
            sos = float(np.nextafter(sos, math.inf)) if task.margin else sos
    use_sos = sos is not None and sos <= task.interval
    return FacetRecord(
        task.step, task.direction, sos if use_sos else task.interval,
        "sos" if use_sos else "interval", status, validated, sos, task.interval, objective,
        secs, len(prog.blocks), max(prog.block_sizes, default=0), validation, task.unrolled)


def _solve(programs: list, executor: Any, solver: str) -> list:
    """Solutions (or the exception of a failed solve) of the facet programs of a step, in
    parallel by :func:`certify.sos.solve_many` unless ``executor == "serial"``."""
    from certify.sos import solve_many

    if executor != "serial" and len(programs) > 1:
        try:
            return solve_many(programs, executor=executor, solver=solver)
        except Exception as err:  # one failed solve: redo them one by one, keep the others
            log.warning("solve_many failed (%s: %s); solving the facets one by one",
                        type(err).__name__, err)
    out = []
    for prog in programs:
        try:
            out.append(prog.solve(solver=solver))
        except Exception as err:  # recorded; the facet falls back to a sound bound
            out.append(err)
    return out


def _tasks(step: int, s: _Step, directions: np.ndarray, degree: int,
           multiplier_degrees: dict[str, int] | None, solver: str,
           unrolled: bool = False) -> list[_FacetTask]:
    n = len(s.F)
    out = []
    for c in directions:
        g, a = _support(s.F, c)
        d = max(int(degree), g.degree + g.degree % 2)
        region = without_cut_equalities(s.region, d)
        fallback = _interval_bound(g, s.region.boxes)
        if s.lines is not None:
            fallback = min(fallback, _bound_component(g, s.states, s.outputs, s.region.boxes,
                                                      s.lines)[1])
        margin = _rounding(a, n, s.region.boxes) + _slope_margin(s.slopes, c, s.region.boxes)
        if margin:
            fallback = float(np.nextafter(fallback + margin, math.inf))
        out.append(_FacetTask(step, c, g, region, s.cliques, d, multiplier_degrees, solver,
                              margin, fallback, unrolled))
    return out


# --------------------------------------------------------------------------- unrolling


def _renamed(p: Polynomial, names: Mapping[str, str]) -> Polynomial:
    return p.subs({k: Polynomial.variable(v) for k, v in names.items() if k in p.vars})


def _unrolled(net: nn.Module, plant: Any, polytopes: list[Polytope], initial: SemialgebraicSet,
              t: int, sparse: bool, cuts: bool) -> _Step:
    """The exact ``t``-step unrolling: ``z_s = F(z_{s−1}, π(z_{s−1}))`` as equalities (or,
    with pinned coefficient parameters, as the two inequalities of their sound slack), one
    exported network per step over the step's (already sound) bounding box, ``z_0`` in the
    initial set; ``F`` of the returned step is ``z_t`` as polynomials in the last step's
    variables."""
    states = tuple(plant.states)
    names = {v: f"{v}@0" for v in states}
    region = _renamed_set(initial, names)
    F: list[Polynomial] = []
    slopes: list[tuple[float, list[Polynomial]]] = []
    outs: tuple[str, ...] = ()
    for s in range(t):
        box = polytopes[s].box()
        names = {v: f"{v}@{s}" for v in states}
        pm = _model(plant, box)
        network = export(net, {names[v]: box[v] for v in states}, bounds="linear",
                         name_prefix=f"step{s}.layer")
        outs = tuple(network.output_vars)
        coeffs = getattr(pm, "coefficients", {}) or {}
        ren = {**names, **{a: f"{a}@{s}" for a in pm.aux if a not in coeffs}}
        Fs, slopes_s, cons = _pinned(pm, {u: Polynomial.variable(o)
                                          for u, o in zip(plant.inputs, outs, strict=True)})
        Fs = [_renamed(f, ren) for f in Fs]
        slopes_s = [(w, [_renamed(d, ren) for d in ds]) for w, ds in slopes_s]
        region = region.intersect(network).intersect(_renamed_set(cons, ren))
        if cuts:
            region = _with_neuron_cuts(region, network)
        lines = _lines(net, box) if cuts else None
        if lines is not None:
            region = region.intersect(_lines_set(lines, list(names.values()), outs))
        if s:  # z_s = F(z_{s−1}, u_{s−1})
            region = region.intersect(_link(names, states, F, slopes, region.boxes))
        F, slopes = Fs, slopes_s
    last = tuple(f"{v}@{t - 1}" for v in states)
    return _Step(F, region, _cliques(sparse), last, outs, None, slopes)


def _renamed_set(c: SemialgebraicSet, ren: Mapping[str, str]) -> SemialgebraicSet:
    return SemialgebraicSet([ren.get(v, v) for v in c.variables],
                            [_renamed(h, ren) for h in c.equalities],
                            [_renamed(g, ren) for g in c.inequalities],
                            {ren.get(v, v): b for v, b in c.boxes.items()},
                            equality_labels=c.equality_labels,
                            inequality_labels=c.inequality_labels)


def _link(names: Mapping[str, str], states: Sequence[str], F: list[Polynomial],
          slopes: list[tuple[float, list[Polynomial]]],
          boxes: Mapping[str, tuple[float, float]]) -> SemialgebraicSet:
    """``z_s − F = 0``, or ``−lo ≤ z_s − F ≤ hi`` with the slack of pinned coefficients
    (``Σ w·max(0, ±∂F/∂κ)`` plus the rounding of the pinning)."""
    eqs, ineqs = [], []
    for i, v in enumerate(states):
        diff = Polynomial.variable(names[v]) - F[i]
        if not slopes:
            eqs.append(diff)
            continue
        a = Polynomial.from_terms(F[i].vars, F[i].exponents, np.abs(F[i].coeffs))
        r = _rounding(a, 1, boxes)
        hi = r + sum(w * max(0.0, _interval_bound(d[i], boxes)) for w, d in slopes)
        lo = r + sum(w * max(0.0, _interval_bound(-d[i], boxes)) for w, d in slopes)
        hi, lo = (float(np.nextafter(x * (1 + 4 * _EPS), math.inf)) for x in (hi, lo))
        ineqs += [hi - diff, diff + lo]
    used = list(names.values()) + list(dict.fromkeys(x for f in F for x in f.vars))
    return SemialgebraicSet(list(dict.fromkeys(used)), eqs, ineqs,
                            equality_labels=["dynamics"] * len(eqs),
                            inequality_labels=["dynamics (pinned coefficients)"] * len(ineqs))


# --------------------------------------------------------------------------- the driver


def _solver(solver: str) -> str:
    """``"auto"`` where the engine does not know it yet means Clarabel."""
    import inspect

    from certify.sos.solve import solve_program

    default = inspect.signature(solve_program).parameters["solver"].default
    return "clarabel" if solver == "auto" and default != "auto" else solver


def reach(model: nn.Module, plant: Any, initial_set: SemialgebraicSet | Any, steps: int,
          template: str | int | Any = "box", degree: int = 2, sparse: bool = True,
          executor: Any = None, solver: str = "auto", unroll: int = 0, cuts: bool = True,
          multiplier_degrees: dict[str, int] | None = None,
          progress: bool = True) -> ReachResult:
    """Over-approximate the reachable sets ``X_1 … X_steps`` of ``z⁺ = F(z, sat(model(z)))``
    from ``initial_set`` (a :class:`SemialgebraicSet` over the plant's states or a box of
    ``(lo, hi)`` pairs / a mapping state → ``(lo, hi)``) by template polytopes whose facets
    are validated SOS bounds (see the module docstring).

    ``template``: ``"box"``, ``k`` directions (2 states) or an array of directions; the axis
    directions are always included. ``degree``: the Psatz degree (raised to the degree the
    objective needs). Rtanh's exact cubic equality enters from degree 4; below that (with
    ``cuts``) it is left out and its neuron is bounded by the lines and local sector of
    :func:`certify.bounds.neuron_cuts.rtanh_cuts`. ``sparse``: correlative sparsity
    (``add_nonneg(..., cliques="auto")``: one Gram block per clique of the network's
    layered variable graph); ``False`` for the dense program. ``executor``: ``None`` (a
    local process pool when there is more than one core), ``"serial"``, or any executor
    with ``.map`` (e.g. Dask's ``client.get_executor()``); the facet programs of a step run
    in parallel. ``unroll``: steps ``2 … unroll`` are also bounded by the exact multi-step
    unrolling from the initial set (:func:`_unrolled`), and the tighter bound of each facet
    is kept (recorded as ``FacetRecord.unrolled``). ``cuts``: add the controller's CROWN
    lines (:func:`controller_lines`) to the Psatz set as valid inequalities, so that every
    facet is at least as tight as the Reach-LP bound up to the certificate's back-off, and
    every Rtanh neuron's lines and local sector (:mod:`certify.bounds.neuron_cuts`). A
    facet whose certificate does not validate uses the better of the interval and Reach-LP
    bounds. ``multiplier_degrees`` (as :meth:`SOSProgram.add_nonneg` takes it; default
    constant multipliers for the boxes and inequalities, ``{"boxes": 0, "inequalities":
    0}``, which changes nothing at degree 2 and keeps degree 4 affordable).

    Raises :class:`PlantError` (continuous-time plant), :class:`DimensionError` (initial set
    of the wrong dimension), :class:`EmptySetError` (an unbounded initial set).
    """
    from tqdm.auto import tqdm

    _check_plant(plant)
    states = tuple(plant.states)
    init = _initial_set(initial_set, states)
    if int(steps) < 1:
        raise ValueError(f"steps must be ≥ 1, got {steps!r}")
    directions = template_directions(len(states), template)
    if multiplier_degrees is None:
        multiplier_degrees = {"boxes": 0, "inequalities": 0}
    net = saturated(model, plant)
    n = len(states)
    box0 = init.boxes
    b0 = np.array([box0[v][1] for v in states] + [-box0[v][0] for v in states])
    A0 = np.vstack([np.eye(n), -np.eye(n)])
    polytopes = [Polytope(A0, b0, states)]
    is_box = not (init.equalities or init.inequalities)
    solver = _solver(solver)
    if not (executor is None or executor == "serial" or hasattr(executor, "map")
            or hasattr(executor, "submit")):
        raise TypeError(f"executor must be None, 'serial' or have .map/.submit (a "
                        f"concurrent.futures executor, Dask's or Ray's), got {executor!r}")
    records: list[FacetRecord] = []
    timings: list[float] = []
    for t in tqdm(range(1, int(steps) + 1), desc="reach steps", disable=not progress):
        t0 = time.perf_counter()
        s = _step(net, plant, polytopes[-1], None if (t > 1 or is_box) else init, sparse, cuts)
        tasks = _tasks(t, s, directions, degree, multiplier_degrees, solver)
        if 2 <= t <= unroll:
            u = _unrolled(net, plant, polytopes, init, t, sparse, cuts)
            tasks += _tasks(t, u, directions, degree, multiplier_degrees, solver,
                            unrolled=True)
        programs = [_program(task) for task in tqdm(tasks, desc=f"step {t}: facet programs",
                                                     leave=False, disable=not progress)]
        sols = _solve(programs, executor, solver)
        step_records = [_record(*x) for x in zip(tasks, programs, sols, strict=True)]
        records += step_records
        polytopes.append(Polytope(directions, _combine(step_records, len(directions)), states))
        timings.append(time.perf_counter() - t0)
        log.info("step %d: %d facets, %d without a validated bound, %.2f s", t,
                 len(step_records), sum(not r.validated for r in step_records), timings[-1])
    return ReachResult(polytopes, timings, records, plant, model, init, "sos",
                       {"template": template, "degree": degree, "sparse": sparse,
                        "solver": solver, "unroll": unroll, "cuts": cuts,
                        "multiplier_degrees": multiplier_degrees})


def _combine(records: list[FacetRecord], m: int) -> np.ndarray:
    """Per direction, the least of its bounds (one-step and, if any, unrolled)."""
    b = np.full(m, math.inf)
    for k, r in enumerate(records):
        b[k % m] = min(b[k % m], r.bound)
    return b


# --------------------------------------------------------------------------- baselines


def _affine(module: nn.Module) -> tuple[np.ndarray, np.ndarray] | None:
    if type(module) is nn.Linear:
        w = as_numpy(module.weight)
        return w, (np.zeros(w.shape[0]) if module.bias is None else as_numpy(module.bias))
    if type(module) is nn.BatchNorm1d:
        s, t = batchnorm_affine(module)
        return np.diag(s), t
    return None


def controller_lines(net: nn.Module, box: Mapping[str, tuple[float, float]]) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CROWN-style lines ``Λ_lo z + c_lo ≤ net(z) ≤ Λ_hi z + c_hi`` on the box (Zhang et al.
    2018; the controller relaxation of Reach-LP), by back-substituting the activations'
    linear relaxations (:func:`certify.bounds.linear.relaxation`) from the output to the
    input. Raises :class:`DimensionError` for a module without a relaxation."""
    from certify.bounds.linear import relaxation, through_relaxation

    records = linear_bounds(net, box)
    mods = flatten(net)
    m = records[-1].post[0].size
    lam_lo, lam_hi = np.eye(m), np.eye(m)
    c_lo, c_hi = np.zeros(m), np.zeros(m)
    mag, cmag = np.eye(m), np.zeros(m)  # bounds on |Λ| and on the constants' terms
    dims = 1
    for (position, module), rec in zip(reversed(mods), reversed(records), strict=True):
        if type(module) is nn.Identity:
            continue
        aff = _affine(module)
        if aff is not None:
            w, bias = aff
            c_lo, c_hi = c_lo + lam_lo @ bias, c_hi + lam_hi @ bias
            lam_lo, lam_hi = lam_lo @ w, lam_hi @ w
            cmag = cmag + mag @ np.abs(bias)
            mag = mag @ np.abs(w)
            dims += w.shape[1] + 1
            continue
        r = relaxation(module, *rec.pre, rec.post)
        if r is None:
            raise DimensionError(f"{position} has no linear relaxation for the Reach-LP lines")
        lam_lo, c_lo, lam_hi, c_hi, cmag, mag = through_relaxation(
            r, lam_lo, c_lo, lam_hi, c_hi, cmag, mag)
        dims += 2
    zmax = np.array([max(abs(lo), abs(hi)) for lo, hi in box.values()])
    slack = 1e-12 * (cmag + mag @ zmax) * dims + np.finfo(np.float64).tiny  # outward rounding
    return lam_lo, c_lo - slack, lam_hi, c_hi + slack


def _affine_max(p: Polynomial, names: Sequence[str]) -> tuple[np.ndarray, float] | None:
    """``p = aᵀ(names) + e`` as ``(a, e)``, or ``None`` if ``p`` is not affine in ``names``."""
    if p.degree > 1 or any(v not in names for v in p.vars if p.degree_in(v)):
        return None
    a = np.array([p.coefficient([1 if w == v else 0 for w in p.vars]) if v in p.vars else 0.0
                  for v in names])
    e = p.coefficient([0] * len(p.vars)) if p.vars else float(p.coeffs.sum())
    return a, e


def propagate(model: nn.Module, plant: Any, initial_set: SemialgebraicSet | Any, steps: int,
              method: str = "linear") -> ReachResult:
    """Box-by-box closed-loop propagation, for comparison with :func:`reach`: each step
    bounds every ``z⁺_i`` over the previous box with the controller replaced by CROWN-style
    lines (``method="linear"``, the method of Reach-LP: ``F`` affine in ``z, u, aux`` keeps
    the lines' dependence on ``z``) or by its interval box (``"interval"``). Sound, in
    float64 with outward widening."""
    if method not in ("linear", "interval"):
        raise ValueError(f"method must be 'linear' or 'interval', got {method!r}")
    _check_plant(plant)
    states = tuple(plant.states)
    init = _initial_set(initial_set, states)
    net = saturated(model, plant)
    n = len(states)
    A0 = np.vstack([np.eye(n), -np.eye(n)])
    polytopes = [Polytope(A0, np.array([init.boxes[v][1] for v in states] +
                                       [-init.boxes[v][0] for v in states]), states)]
    timings = []
    for _ in range(int(steps)):
        t0 = time.perf_counter()
        box = polytopes[-1].box()
        pm = _model(plant, box)
        u_box = interval_bounds(net, box)[-1].post if method == "interval" else \
            linear_bounds(net, box)[-1].post
        F, slopes, cons = _pinned(pm, {})
        boxes = {**cons.boxes, **box,
                 **{u: (float(u_box[0][k]), float(u_box[1][k]))
                    for k, u in enumerate(plant.inputs)}}
        lines = controller_lines(net, box) if method == "linear" else None
        lo, hi = np.empty(n), np.empty(n)
        for i, f in enumerate(F):
            lo[i], hi[i] = _bound_component(f, states, plant.inputs, boxes, lines)
            if slopes:
                e = np.eye(n)[i]
                r = _rounding(Polynomial.from_terms(f.vars, f.exponents, np.abs(f.coeffs)), 1,
                              boxes)
                hi[i] = np.nextafter(hi[i] + r + _slope_margin(slopes, e, boxes), math.inf)
                lo[i] = np.nextafter(lo[i] - r - _slope_margin(slopes, -e, boxes), -math.inf)
        polytopes.append(Polytope(A0, np.concatenate([hi, -lo]), states))
        timings.append(time.perf_counter() - t0)
    return ReachResult(polytopes, timings, [], plant, model, init, method)


def _bound_component(f: Polynomial, states: Sequence[str], inputs: Sequence[str],
                     boxes: Mapping[str, tuple[float, float]], lines: Any) -> tuple[float, float]:
    """Bounds of ``f(z, u, aux)``: with the lines, an affine ``f`` has ``u`` replaced by the
    upper or lower line (by the sign of its coefficient) and is bounded exactly over the
    boxes; otherwise (or without lines) interval arithmetic."""
    f = Polynomial.constant(0.0) + f
    names = list(dict.fromkeys(list(states) + list(inputs) + list(f.vars)))
    aff = _affine_max(f, names) if lines is not None else None
    if aff is None:
        lo_hi = [_interval_bound(-f, boxes), _interval_bound(f, boxes)]
        return -lo_hi[0], lo_hi[1]
    a, e = aff
    lam_lo, c_lo, lam_hi, c_hi = lines
    zi = [names.index(s) for s in states]
    ui = [names.index(u) for u in inputs]
    rest = [k for k in range(len(names)) if k not in zi and k not in ui]
    au = a[ui]
    # upper: z-part a_z + Σ_j au_j (Λ_hi or Λ_lo)_j ; constants likewise
    up_z = a[zi] + np.where(au > 0, au, 0) @ lam_hi + np.where(au < 0, au, 0) @ lam_lo
    up_c = e + np.where(au > 0, au, 0) @ c_hi + np.where(au < 0, au, 0) @ c_lo
    dn_z = a[zi] + np.where(au > 0, au, 0) @ lam_lo + np.where(au < 0, au, 0) @ lam_hi
    dn_c = e + np.where(au > 0, au, 0) @ c_lo + np.where(au < 0, au, 0) @ c_hi
    zlo = np.array([boxes[s][0] for s in states])
    zhi = np.array([boxes[s][1] for s in states])
    rlo = np.array([boxes[names[k]][0] for k in rest])
    rhi = np.array([boxes[names[k]][1] for k in rest])
    ar = a[rest]
    high = up_c + np.maximum(up_z * zlo, up_z * zhi).sum() + np.maximum(ar * rlo, ar * rhi).sum()
    low = dn_c + np.minimum(dn_z * zlo, dn_z * zhi).sum() + np.minimum(ar * rlo, ar * rhi).sum()
    scale = (np.abs(a).sum() + 1) * (1 + np.abs(lam_hi).sum() + np.abs(lam_lo).sum()) * \
        (1 + np.abs(np.concatenate([zlo, zhi, rlo, rhi, c_lo, c_hi])).max(initial=0))
    low_w, high_w = widen(np.array([low]), np.array([high]), scale * (len(names) + 1))
    # never looser than interval arithmetic
    i_hi = _interval_bound(f, boxes)
    i_lo = -_interval_bound(-f, boxes)
    return max(float(low_w[0]), i_lo), min(float(high_w[0]), i_hi)
