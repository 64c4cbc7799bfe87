"""Local sector inequalities derived from the exact encodings on the exported box (the
paper's sector constraints, tightened by interval bounds): Rtanh and tanh sectors, the
saturation's sector and its generalised sectors (v − sat v)(sat v − Gz) ≥ 0, which let
quadratic Lyapunov programs use constraints whose exact form enters only from degree 4."""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.model import flatten
from certify.loops.centring import (
    affine_range,
    constant_term,
    exact_product,
    exact_rounded,
    used_vars,
)
from certify.loops.enclosure import lp_bound
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["derived_sectors", "exact_sector", "replaced_by_sector", "saturation_gains"]


def exact_sector(phi: Polynomial, v: Polynomial, a: float, b: float
                  ) -> tuple[Polynomial, Polynomial]:
    """(φ − a v)(b v − φ) expanded in exact rationals and rounded to float64, with the
    rounding error's coefficient bounds (charged to the certificate's margin)."""
    vars_ = tuple(dict.fromkeys(phi.vars + v.vars))

    def exact(p: Polynomial, scale: Fraction) -> dict[tuple[int, ...], Fraction]:
        q = p.with_vars(vars_)
        return {tuple(r): Fraction(c) * scale
                for r, c in zip(q.exponents.tolist(), q.coeffs.tolist(), strict=True)}

    def combine(x: dict, y: dict) -> dict:
        out = dict(x)
        for k, c in y.items():
            out[k] = out.get(k, Fraction(0)) + c
        return out

    # φ − a v and b v − φ with exact coefficients (a float product a·c_k would round)
    p1 = combine(exact(phi, Fraction(1)), exact(v, -Fraction(a)))
    p2 = combine(exact(v, Fraction(b)), exact(phi, Fraction(-1)))
    acc: dict[tuple[int, ...], Fraction] = {}
    for r1, c1 in p1.items():
        for r2, c2 in p2.items():
            key = tuple(x + y for x, y in zip(r1, r2, strict=True))
            acc[key] = acc.get(key, Fraction(0)) + c1 * c2
    return exact_rounded(vars_, acc)


def derived_sectors(S: SemialgebraicSet, ws: list[tuple[Polynomial, float, float]] = ()
                     ) -> list[tuple[Polynomial, Polynomial, str]]:
    """Local sector inequalities implied by the exact Rtanh and saturation encodings on the
    exported box: tanh(v)/v ∈ [tanh(m)/m, 1] (when v is a ``.pre`` variable, i.e.
    ``linear="equality"``), Rtanh(v)/v ∈ [4/(m² + 4), 1], sat(v)/v ∈ [α, 1], and for each
    saturation the generalised sectors (v − sat v)(sat v − w) ≥ 0 of the gains ``ws``
    (:func:`saturation_gains`) that stay inside its limits; each expanded in exact
    rationals, its rounding charged to the margin."""
    out = []
    for label in S.inequality_labels:
        if label.endswith(": tanh sector") and label.split(":")[0] + ".pre" in S.boxes:
            stem = label.split(":")[0]
            lo, hi = S.boxes[stem + ".pre"]
            m = math.nextafter(max(abs(lo), abs(hi)), math.inf)
            a = math.nextafter(math.tanh(m) / m * (1 - 1e-12), 0.0) if m > 0 else 1.0
            out.append((*exact_sector(Polynomial.variable(stem + ".post"),
                                       Polynomial.variable(stem + ".pre"), a, 1.0),
                        f"{stem}: tanh sector [{a:.4g}, 1] (derived)"))
    for h, label in zip(S.equalities, S.equality_labels, strict=True):
        if label.endswith(": Rtanh"):
            phi_name = label.removesuffix(": Rtanh") + ".post"
            if phi_name not in h.vars:
                continue
            phi = Polynomial.variable(phi_name)
            v = h.subs({phi_name: 0.0}) * (-0.25)
            if v.degree > 1:
                continue
            lo, hi = affine_range(v, S.boxes)
            m = max(abs(lo), abs(hi))
            a = math.nextafter(4.0 / (m * m + 4.0), 0.0) * (1 - 1e-12)
            out.append((*exact_sector(phi, v, a, 1.0), f"{label} sector [{a:.3g}, 1] (derived)"))
        elif ": saturation" in label:
            stem = label.split(":")[0]
            aux0, post = f"{stem}.aux0", f"{stem}.post"
            g0 = _labelled(S, f"{stem}.aux0: ReLU φ − v ≥ 0")
            g1 = _labelled(S, f"{stem}.aux1: ReLU φ − v ≥ 0")
            if g0 is None or g1 is None or post not in S.variables:
                continue
            a = -constant_term(h)  # h = φ − a − aux0 + aux1
            b = a + constant_term(g1) - constant_term(g0)  # g0 = aux0 − v + a, g1 = aux1 − v + b
            v = Polynomial.variable(aux0) - g0 + a
            if v.degree > 1 or aux0 in used_vars(v) or not a < 0 < b:
                continue
            lo_v, hi_v = affine_range(v, S.boxes)
            alpha = 1.0
            if hi_v > b:
                alpha = min(alpha, b / hi_v)
            if lo_v < a:
                alpha = min(alpha, a / lo_v)
            alpha = math.nextafter(alpha, 0.0) * (1 - 1e-12)
            recovered = Fraction(constant_term(Polynomial.variable(aux0) - g0)) + Fraction(a)
            if Fraction(constant_term(v)) != recovered:
                continue  # the pre-activation is not recovered exactly
            out.append((*exact_sector(Polynomial.variable(post), v, alpha, 1.0),
                        f"{stem}: saturation sector [{alpha:.3g}, 1] (derived)"))
            u = Polynomial.variable(post)
            for k, (w, lo_w, hi_w) in enumerate(ws):
                if a <= lo_w and hi_w <= b:  # the generalised sector of sat, w ∈ [a, b]
                    out.append((*exact_product(v - u, u - w),
                                f"{stem}: generalised saturation sector #{k} (derived)"))
    return out


def saturation_gains(net: nn.Module, plant: Any, box: dict[str, tuple[float, float]],
                      polytope: list[Polynomial]) -> list[tuple[Polynomial, float, float]]:
    """Linear functions w = G z of the states with a ≤ w ≤ b on the box ∩ polytope (LP
    bounds, rigorous by duality, checked on w's float coefficients), for the generalised
    sector of every saturation (``nn.Hardtanh`` or the plant's) with limits [a, b] ⊇ that
    range: (v − sat v)(sat v − w) ≥ 0 (Tarbouriech et al.: zero where
    a ≤ v ≤ b; for v > b both factors are ≥ 0 because w ≤ b, for v < a both ≤ 0). G runs
    over ± each state axis and ± the network's gradient at the equilibrium, each scaled to
    reach the limits; the program's multipliers pick a G in their convex hull."""
    hard = [m for _, m in flatten(net) if isinstance(m, nn.Hardtanh)]
    if plant.input_saturation is not None and len(set(plant.input_saturation)) == 1:
        a, b = plant.input_saturation[0]
    elif hard:
        a, b = hard[-1].min_val, hard[-1].max_val
    else:
        return []
    if any(plant.equilibrium[s] != 0.0 for s in plant.states):
        return []
    z = torch.zeros(1, plant.n_states, dtype=torch.float64, requires_grad=True)
    grad = torch.autograd.grad(net(z).sum(), z)[0][0].numpy()
    dirs = [np.eye(plant.n_states)[i] for i in range(plant.n_states)] + [grad]
    rows = [g for g in polytope if g.n_terms and g.degree <= 1]

    def rng(c: np.ndarray) -> tuple[float, float]:  # to nearest: w is checked below
        lin = {s: Fraction(float(ci)) for s, ci in zip(plant.states, c, strict=True) if ci}
        return (float(-lp_bound({k: -v for k, v in lin.items()}, box, rows)),
                float(lp_bound(lin, box, rows)))

    out = []
    for d in dirs:
        if not np.any(d):
            continue
        lo, hi = rng(d)
        if not lo < 0 < hi:
            continue
        for k in (min(b / hi, a / lo), -min(b / -lo, a / -hi)):  # w = k d, both signs
            c = d * (k * (1 - 1e-9))
            lin = {s: Fraction(float(ci)) for s, ci in zip(plant.states, c, strict=True)
                   if ci}
            hi_w = lp_bound(lin, box, rows)
            lo_w = -lp_bound({kk: -v for kk, v in lin.items()}, box, rows)
            if Fraction(a) <= lo_w and hi_w <= Fraction(b):  # exact: w ∈ [a, b] there
                w = Polynomial.from_terms(tuple(lin), np.eye(len(lin), dtype=np.int64),
                                          [float(v) for v in lin.values()])
                out.append((w, a, b))
    return out


def replaced_by_sector(label: str, saturations: set[str]) -> bool:
    """Whether ``label`` is an exact saturation constraint (or the box of one of its
    auxiliaries) of a neuron that has a derived sector."""
    if label.endswith("(derived)"):
        return False
    stem = label.removeprefix("box of ").split(":")[0]
    return any(stem == s or stem.startswith(s + ".") for s in saturations)


def _labelled(S: SemialgebraicSet, label: str) -> Polynomial | None:
    return next((g for g, lab in zip(S.inequalities, S.inequality_labels, strict=True)
                 if lab == label), None)
