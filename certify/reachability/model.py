"""The pieces of a reach step that need no SOS program: the initial set and plant checks,
the saturated controller, the plant's polynomial model with pinned coefficients, sound
interval bounds and their rounding, and the controller's CROWN-style lines (the relaxation
of Reach-LP) with the bounds they give (docs/reach.md, "What one step proves")."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.interval import (
    as_numpy,
    batchnorm_affine,
    flatten,
    polynomial_bounds,
    widen,
)
from certify.bounds.linear import linear_bounds, relaxation, through_relaxation
from certify.errors import DimensionError, EmptySetError, PlantError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["as_initial_set", "bound_component", "check_plant", "controller_lines",
           "interval_bound", "lines_or_none", "lines_set", "pinned", "polynomial_model_on",
           "rounding_bound", "sample_initial", "saturated", "slope_margin", "support"]

EPS = np.finfo(np.float64).eps


def as_initial_set(initial_set: Any, states: tuple[str, ...]) -> SemialgebraicSet:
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


def check_plant(plant: Any) -> None:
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


def sample_initial(s: SemialgebraicSet, states: tuple[str, ...], n: int,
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


def polynomial_model_on(plant: Any, box: dict[str, tuple[float, float]]) -> Any:
    """The plant's polynomial model on ``box``: of two sound Taylor enclosures of its
    non-polynomial terms, the one with the smaller remainder bounds. One is the model of
    degree 2 about the equilibrium x*, on the hull of ``box`` and x* (its Lagrange point ξ
    lies between x* and x, so its remainder constants are taken over that hull); the other
    is of degree 1 about the midpoint of ``box``, on ``box``, whose remainder shrinks
    with the box (quadratically in its width) wherever the box lies. Both are affine in a
    state when the plant's terms are sin, cos or exp of it. (The network's own box stays
    ``box``.)"""
    eq = getattr(plant, "equilibrium", None) or {}
    hull = {v: (min(lo, float(eq.get(v, lo))), max(hi, float(eq.get(v, hi))))
            for v, (lo, hi) in box.items()}
    pm = plant.polynomial_model(hull)
    if pm.enclosures:
        mid = {v: lo + (hi - lo) / 2 for v, (lo, hi) in box.items()}
        near = plant.polynomial_model(box, taylor_degree=1, center=mid)
        if sum(e.bound for e in near.enclosures) < sum(e.bound for e in pm.enclosures):
            pm = near
    if tuple(pm.states) != tuple(plant.states):
        raise PlantError(
            f"the plant's polynomial model has the states {tuple(pm.states)} (recast from "
            f"{tuple(plant.states)}); reach needs a discrete-time model over the plant's own "
            "states (non-polynomial terms as Taylor polynomials with boxed remainders)")
    return pm


def pinned(pm: Any, sub: Mapping[str, Polynomial]) -> tuple[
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


def slope_margin(slopes: list[tuple[float, list[Polynomial]]], c: np.ndarray,
                  boxes: Mapping[str, tuple[float, float]]) -> float:
    """``Σ_κ w·max(0, sup cᵀ∂F/∂κ)`` over the boxes (rounded up)."""
    total = 0.0
    for w, d in slopes:
        g, _ = support(d, c)
        total += w * max(0.0, interval_bound(g, boxes))
    return float(np.nextafter(total * (1 + 4 * EPS), math.inf)) if total else 0.0


def support(F: Sequence[Polynomial], c: np.ndarray) -> tuple[Polynomial, Polynomial]:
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


def interval_bound(p: Polynomial, boxes: Mapping[str, tuple[float, float]]) -> float:
    """Sound upper bound of ``p`` over the boxes of its variables (inf if one is unboxed)."""
    if not p.n_terms:
        return 0.0
    p = p.with_vars([v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u])
    if not p.vars:  # a constant (e.g. ∂F/∂κ of a constant coefficient κ)
        c = math.fsum(np.asarray(p.coeffs, dtype=np.float64).ravel())
        return c if len(np.ravel(p.coeffs)) == 1 else float(np.nextafter(c, math.inf))
    if any(v not in boxes for v in p.vars):
        return math.inf
    lo = np.array([boxes[v][0] for v in p.vars])
    hi = np.array([boxes[v][1] for v in p.vars])
    return float(polynomial_bounds(p.coeffs, p.exponents, lo, hi)[1])


def rounding_bound(a: Polynomial, n: int, boxes: Mapping[str, tuple[float, float]]) -> float:
    """Bound on ``|cᵀF − fl(cᵀF)|`` (and on the rounding of pinning ``κ``) over the boxes:
    ``2(n + 2)ε · max Σ|c_i||F_i|``."""
    if not a.n_terms:
        return 0.0
    m = {v: (-max(abs(lo), abs(hi)), max(abs(lo), abs(hi))) for v, (lo, hi) in boxes.items()}
    return 2 * (n + 2) * EPS * interval_bound(a, m)


def lines_set(lines: Any, states: Sequence[str], outputs: Sequence[str]) -> SemialgebraicSet:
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


def lines_or_none(net: nn.Module, box: Mapping[str, tuple[float, float]]) -> Any:
    """:func:`controller_lines`, or ``None`` for a controller without linear relaxations."""
    try:
        return controller_lines(net, box)
    except DimensionError:
        return None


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


def bound_component(f: Polynomial, states: Sequence[str], inputs: Sequence[str],
                     boxes: Mapping[str, tuple[float, float]], lines: Any) -> tuple[float, float]:
    """Bounds of ``f(z, u, aux)``: with the lines, an affine ``f`` has ``u`` replaced by the
    upper or lower line (by the sign of its coefficient) and is bounded exactly over the
    boxes; otherwise (or without lines) interval arithmetic."""
    f = Polynomial.constant(0.0) + f
    names = list(dict.fromkeys(list(states) + list(inputs) + list(f.vars)))
    aff = _affine_max(f, names) if lines is not None else None
    if aff is None:
        lo_hi = [interval_bound(-f, boxes), interval_bound(f, boxes)]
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
    i_hi = interval_bound(f, boxes)
    i_lo = -interval_bound(-f, boxes)
    return max(float(low_w[0]), i_lo), min(float(high_w[0]), i_hi)
