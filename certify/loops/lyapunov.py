"""``certify(model, plant)``: Lyapunov stability and regions of attraction of a neural
feedback loop by SOS (paper, section "Stability of Neural Feedback Loops using Sum of
Squares": Proposition nflstability and eq. (sosroa)).

The loop. The network (with ``nn.Hardtanh`` appended for the plant's input saturation,
unless interval bounds show the saturation is inactive on the box) is exported on a box
B of states (:func:`certify.export`); its constraints and neuron boxes hold only there.
The plant becomes polynomials (:meth:`certify.Plant.polynomial_model`); its inputs are
the network's outputs. All variables X = (states, neurons, remainders) are centred at the
equilibrium X* (the forward pass at z*); the shift is done in exact rationals and must be
exact in float64, otherwise the loop is refused.

The programs (d = ``lyapunov_degree``, D = the Psatz degree):

1. V = Σ_{2≤|β|≤d} c_β z^β with V − (z_i/h_i)² SOS for every state (h_i: distance from z*
   to the box's faces), so V is positive definite and {V ≤ 1} ⊆ B; for every affine region
   inequality b − ℓ(z) ≥ 0 (centred, b > 0) also V − (ℓ/b)² SOS, so {V ≤ 1} ⊆ region. The
   objective (``task="roa"``) is the mean of V over a sample of B ∩ region;
2. decrease: −V̇(X) − ε‖z‖² (continuous; V̇ = ∇V·f) or −(V(F(X)) − V(z)) − ε‖z‖²
   (discrete) minus Σ s_i g_i + Σ t_j h_j over the network's, the plant's and the region's
   constraints is SOS. Every multiplier *vanishes at the equilibrium* where its constraint
   does not: a multiplier's basis starts at the degree that makes each product's lowest
   term quadratic (constraints with g(X*) > 0, e.g. boxes, get multipliers without a
   constant term). Rtanh neurons and the saturation also get derived local sector
   inequalities (φ − a v)(b v − φ) ≥ 0 valid on the box, so that quadratic programs can
   use them (the exact equalities enter from D = 4), and every saturation generalised
   sectors (v − sat v)(sat v − Gz) ≥ 0 for gains G with Gz inside its limits on the box ∩
   region (:func:`_saturation_gains`). ``network_degree``: constraints over a
   network-internal variable get Psatz degree min(D, network_degree), the others
   (states, network outputs, remainders) D;
   ``expand=k`` (``task="roa"``): k more solves of program 1 whose objective is the mean
   of V over the last set {V_k ≤ 1} — for quadratic V the linearisation of log det, so
   the area grows (:func:`_expand`);
3. ``task="roa"``: eq. (sosroa) with V fixed, γ maximised:
   |z|²(V − γ) + p_k d_k SOS for each face (z_i − lo_i)(hi_i − z_i) of B and each region
   inequality d_k. Then {V ≤ γ} ⊆ B ∩ region, V decreases there, so it is invariant and
   a region of attraction. γ = 1 is already proved by program 1 when the region is a box.

Regions with affine inequalities. A region given as B ∩ {g_k(z) ≥ 0} with affine g_k
(e.g. a slab |θ| ≤ θ̄ on top of the box) tightens the plant's Taylor enclosures: their
arguments range over B ∩ polytope (an LP bound made rigorous by duality,
:meth:`certify.Plant.polynomial_model`), so the remainder sectors hold only there. That
is sound because the decrease is only used on the certified set, and program 3 (and
program 1's V − (ℓ/b)²) keep {V ≤ γ} inside B ∩ region. The network is still exported
on B (its bounds do not use the inequalities: sound, maybe looser).

Coefficient parameters (inexact plant coefficients, see :mod:`certify.loops.plant`) are set to
their nearest float κ̃; afterwards the certificate is checked to cover every κ in the
bracket: the change of the decrease polynomial, Δ(X, e) = D(X, κ̃ + e) − D(X, κ̃) with
|e_k| ≤ η_k, is bounded on the box by Σ|c|η^γ W^{|β|−2}‖X‖², which must not exceed the
validated smallest-eigenvalue margin of the decrease certificate's Gram blocks.
Uncertain parameters enter by their box vertices (continuous time, affine dependence).
"""

from __future__ import annotations

import logging
import math
import time
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.bounds.model import flatten, in_features
from certify.encode import export
from certify.errors import (
    DimensionError,
    EmptySetError,
    InvalidParameterError,
    SolverError,
)
from certify.loops.certificate import Certificate
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities
from certify.sos import SOSProgram
from certify.sos.gram import all_monomials

__all__ = ["certify"]

log = logging.getLogger(__name__)
_TASKS = ("stability", "roa")


class _Refused(Exception):
    """The loop cannot be certified for a stated reason (not a bad input)."""


# ---------------------------------------------------------------- small helpers


def _used(p: Polynomial) -> tuple[str, ...]:
    if not p.n_terms:
        return ()
    return tuple(v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u)


def _lowdeg(p: Any) -> int:
    return int(p.exponents.sum(axis=1).min()) if p.n_terms else 10**6


def _solve(prog: SOSProgram, solver: str, verbose: bool, validate: bool = True):
    try:
        return prog.solve(solver=solver, verbose=verbose, validate=validate)
    except SolverError as e:
        if solver == "auto" and "unknown solver" in str(e):
            return prog.solve(solver="clarabel", verbose=verbose, validate=validate)
        raise


def _solve_interior(prog: SOSProgram, solver: str, verbose: bool, slack: float = 0.05):
    """Solve a program with an objective in two steps: the optimum J* (not validated; an
    ``inaccurate`` one is good enough), then a feasibility solve with the objective relaxed
    to J* + slack·|J*| and no objective, whose interior-point solution is strictly feasible
    and so validates at once (instead of back-off re-solves on the boundary of the PSD
    cone). If that relaxed program is not validated, plain feasibility (no objective)."""
    from certify.poly.polynomial import PolyExpr

    first = _solve(prog, solver, verbose, validate=False)
    row, sense = prog.objective, prog.sense
    prog.objective = None
    note = f"optimum: {first.status}"
    if first.status in ("optimal", "inaccurate") and first.objective is not None and \
            math.isfinite(first.objective):
        obj = PolyExpr._raw((), np.zeros((1, 0), dtype=np.int64), row.tocsr(), prog.space)
        width = slack * abs(first.objective)
        bound = first.objective + (width if sense == "min" else -width)
        prog.add(obj <= bound if sense == "min" else obj >= bound)
        sol = _solve(prog, solver, verbose)
        note = f"optimum {first.objective:.6g} ({first.status}), relaxed to {bound:.6g}"
        if sol.validated:
            sol.attempts.insert(0, note)
            return sol
        prog.ineq_rows.rows.pop()
    sol = _solve(prog, solver, verbose)
    sol.attempts.insert(0, note + "; then plain feasibility")
    return sol


def _shift_err(p: Polynomial, center: dict[str, float]) -> tuple[Polynomial, Polynomial]:
    """p(x + x*) computed in exact rationals and rounded to float64, with a polynomial whose
    coefficients bound the rounding error |exact − float| from above (zero when exact)."""
    idx = [i for i, v in enumerate(p.vars) if center.get(v, 0.0) != 0.0]
    if not idx or not p.n_terms:
        return p, Polynomial.zero(p.vars)
    acc: dict[tuple[int, ...], Fraction] = {}
    shifts = [Fraction(center[p.vars[i]]) for i in idx]
    for row, c in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=True):
        terms = {tuple(row): Fraction(c)}
        for k, i in enumerate(idx):
            e = row[i]
            if not e:
                continue
            new: dict[tuple[int, ...], Fraction] = {}
            for mono, val in terms.items():
                for j in range(e + 1):
                    m = list(mono)
                    m[i] = j
                    key = tuple(m)
                    new[key] = new.get(key, Fraction(0)) + val * math.comb(e, j) * \
                        shifts[k] ** (e - j)
            terms = new
        for mono, val in terms.items():
            acc[mono] = acc.get(mono, Fraction(0)) + val
    return _rounded(p.vars, acc)


def _rounded(vars_: tuple[str, ...], acc: dict[tuple[int, ...], Fraction]
             ) -> tuple[Polynomial, Polynomial]:
    """Exact terms (exponent row → rational) as the nearest float64 polynomial and a
    polynomial of upper bounds on each coefficient's rounding error."""
    rows, coeffs, errs = [], [], []
    for key, val in acc.items():
        if val == 0:
            continue
        f = float(val)
        rows.append(key)
        coeffs.append(f)
        errs.append(math.nextafter(float(abs(val - Fraction(f))), math.inf)
                    if Fraction(f) != val else 0.0)
    if not rows:
        return Polynomial.zero(vars_), Polynomial.zero(vars_)
    exps = np.array(rows, dtype=np.int64)
    return (Polynomial.from_terms(vars_, exps, coeffs),
            Polynomial.from_terms(vars_, exps, errs))


def _shift(p: Polynomial, center: dict[str, float]) -> Polynomial:
    """:func:`_shift_err` that must be exact; raises :class:`_Refused` otherwise."""
    q, e = _shift_err(p, center)
    if e.n_terms and np.any(e.coeffs != 0):
        raise _Refused(
            "centring the plant at its equilibrium is not exact in float64 (an equilibrium "
            "value makes a shifted coefficient of the dynamics inexact)")
    return q


def _trace(net: nn.Module, z: np.ndarray, prefix: str = "layer") -> dict[str, float]:
    """The exported variables' values at the input ``z`` (post of every module, Hardtanh
    auxiliaries); other auxiliaries are left out (not centred: sound, maybe weaker)."""
    vals: dict[str, float] = {}
    a = torch.tensor(z, dtype=torch.float64).reshape(1, -1)
    with torch.no_grad():
        for k, (_, m) in enumerate(flatten(net)):
            b = m(a)
            an, bn = a.numpy()[0], b.numpy()[0]
            for i, v in enumerate(bn):
                vals[f"{prefix}{k}.neuron{i}.post"] = float(v)
                vals[f"{prefix}{k}.neuron{i}.pre"] = float(an[i]) if i < len(an) else 0.0
            if isinstance(m, nn.Hardtanh):
                for i, v in enumerate(an):
                    vals[f"{prefix}{k}.neuron{i}.aux0"] = float(max(v - m.min_val, 0.0))
                    vals[f"{prefix}{k}.neuron{i}.aux1"] = float(max(v - m.max_val, 0.0))
            a = b
    return vals


def _affine_range(p: Polynomial, boxes: dict[str, tuple[float, float]]) -> tuple[float, float]:
    """Outward interval of an affine polynomial over boxes."""
    lo = hi = 0.0
    for row, c in zip(p.exponents, p.coeffs, strict=True):
        if row.sum() == 0:
            lo, hi = lo + c, hi + c
            continue
        v = p.vars[int(np.flatnonzero(row)[0])]
        a, b = boxes.get(v, (-math.inf, math.inf))
        lo += min(c * a, c * b)
        hi += max(c * a, c * b)
    s = 1e-12 * (abs(lo) + abs(hi)) + 1e-300
    return lo - s, hi + s


def _exact_sector(phi: Polynomial, v: Polynomial, a: float, b: float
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
    return _rounded(vars_, acc)


def _derived_sectors(S: SemialgebraicSet, ws: list[tuple[Polynomial, float, float]] = ()
                     ) -> list[tuple[Polynomial, Polynomial, str]]:
    """Local sector inequalities implied by the exact Rtanh and saturation encodings on the
    exported box: tanh(v)/v ∈ [tanh(m)/m, 1] (when v is a ``.pre`` variable, i.e.
    ``linear="equality"``), Rtanh(v)/v ∈ [4/(m² + 4), 1], sat(v)/v ∈ [α, 1], and for each
    saturation the generalised sectors (v − sat v)(sat v − w) ≥ 0 of the gains ``ws``
    (:func:`_saturation_gains`) that stay inside its limits; each expanded in exact
    rationals, its rounding charged to the margin."""
    out = []
    for label in S.inequality_labels:
        if label.endswith(": tanh sector") and label.split(":")[0] + ".pre" in S.boxes:
            stem = label.split(":")[0]
            lo, hi = S.boxes[stem + ".pre"]
            m = math.nextafter(max(abs(lo), abs(hi)), math.inf)
            a = math.nextafter(math.tanh(m) / m * (1 - 1e-12), 0.0) if m > 0 else 1.0
            out.append((*_exact_sector(Polynomial.variable(stem + ".post"),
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
            lo, hi = _affine_range(v, S.boxes)
            m = max(abs(lo), abs(hi))
            a = math.nextafter(4.0 / (m * m + 4.0), 0.0) * (1 - 1e-12)
            out.append((*_exact_sector(phi, v, a, 1.0), f"{label} sector [{a:.3g}, 1] (derived)"))
        elif ": saturation" in label:
            stem = label.split(":")[0]
            aux0, post = f"{stem}.aux0", f"{stem}.post"
            g0 = _labelled(S, f"{stem}.aux0: ReLU φ − v ≥ 0")
            g1 = _labelled(S, f"{stem}.aux1: ReLU φ − v ≥ 0")
            if g0 is None or g1 is None or post not in S.variables:
                continue
            a = -_const(h)  # h = φ − a − aux0 + aux1
            b = a + _const(g1) - _const(g0)  # g0 = aux0 − v + a, g1 = aux1 − v + b
            v = Polynomial.variable(aux0) - g0 + a
            if v.degree > 1 or aux0 in _used(v) or not a < 0 < b:
                continue
            lo_v, hi_v = _affine_range(v, S.boxes)
            alpha = 1.0
            if hi_v > b:
                alpha = min(alpha, b / hi_v)
            if lo_v < a:
                alpha = min(alpha, a / lo_v)
            alpha = math.nextafter(alpha, 0.0) * (1 - 1e-12)
            if Fraction(_const(v)) != Fraction(_const(Polynomial.variable(aux0) - g0)) + \
                    Fraction(a):
                continue  # the pre-activation is not recovered exactly
            out.append((*_exact_sector(Polynomial.variable(post), v, alpha, 1.0),
                        f"{stem}: saturation sector [{alpha:.3g}, 1] (derived)"))
            u = Polynomial.variable(post)
            for k, (w, lo_w, hi_w) in enumerate(ws):
                if a <= lo_w and hi_w <= b:  # the generalised sector of sat, w ∈ [a, b]
                    out.append((*_exact_product(v - u, u - w),
                                f"{stem}: generalised saturation sector #{k} (derived)"))
    return out


def _exact_product(p: Polynomial, q: Polynomial) -> tuple[Polynomial, Polynomial]:
    """p·q expanded in exact rationals, rounded as :func:`_rounded`."""
    vars_ = tuple(dict.fromkeys(p.vars + q.vars))
    p, q = p.with_vars(vars_), q.with_vars(vars_)
    acc: dict[tuple[int, ...], Fraction] = {}
    for r1, c1 in zip(p.exponents.tolist(), p.coeffs.tolist(), strict=True):
        for r2, c2 in zip(q.exponents.tolist(), q.coeffs.tolist(), strict=True):
            key = tuple(x + y for x, y in zip(r1, r2, strict=True))
            acc[key] = acc.get(key, Fraction(0)) + Fraction(c1) * Fraction(c2)
    return _rounded(vars_, acc)


def _saturation_gains(net: nn.Module, plant: Any, box: dict[str, tuple[float, float]],
                      polytope: list[Polynomial]) -> list[tuple[Polynomial, float, float]]:
    """Linear functions w = G z of the states with a ≤ w ≤ b on the box ∩ polytope (LP
    bounds, rigorous by duality, checked on w's float coefficients), for the generalised
    sector of every saturation (``nn.Hardtanh`` or the plant's) with limits [a, b] ⊇ that
    range: (v − sat v)(sat v − w) ≥ 0 (Tarbouriech et al.: zero where
    a ≤ v ≤ b; for v > b both factors are ≥ 0 because w ≤ b, for v < a both ≤ 0). G runs
    over ± each state axis and ± the network's gradient at the equilibrium, each scaled to
    reach the limits; the program's multipliers pick a G in their convex hull."""
    from certify.loops.plant import _lp_bound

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
        return (float(-_lp_bound({k: -v for k, v in lin.items()}, box, rows)),
                float(_lp_bound(lin, box, rows)))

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
            hi_w = _lp_bound(lin, box, rows)
            lo_w = -_lp_bound({kk: -v for kk, v in lin.items()}, box, rows)
            if Fraction(a) <= lo_w and hi_w <= Fraction(b):  # exact: w ∈ [a, b] there
                w = Polynomial.from_terms(tuple(lin), np.eye(len(lin), dtype=np.int64),
                                          [float(v) for v in lin.values()])
                out.append((w, a, b))
    return out


def _replaced(label: str, saturations: set[str]) -> bool:
    """Whether ``label`` is an exact saturation constraint (or the box of one of its
    auxiliaries) of a neuron that has a derived sector."""
    if label.endswith("(derived)"):
        return False
    stem = label.removeprefix("box of ").split(":")[0]
    return any(stem == s or stem.startswith(s + ".") for s in saturations)


def _labelled(S: SemialgebraicSet, label: str) -> Polynomial | None:
    return next((g for g, lab in zip(S.inequalities, S.inequality_labels, strict=True)
                 if lab == label), None)


def _const(p: Polynomial) -> float:
    return p.coefficient([0] * len(p.vars)) if p.vars else float(p.coeffs.sum())


# ---------------------------------------------------------------- the loop


class _Loop:
    """The closed loop in centred coordinates."""

    def __init__(self, net: nn.Module, plant: Any, region: SemialgebraicSet,
                 box: dict[str, tuple[float, float]], taylor_degree: int, bounds: str,
                 linear: str = "substitute") -> None:
        self.plant = plant
        self.box = box
        self.region = region
        self.net = _with_saturation(net, plant, box)
        self.S = export(self.net, SemialgebraicSet.box(box), bounds=bounds, linear=linear)
        polytope = [g for g in region.inequalities if g.n_terms and g.degree <= 1]
        pm = plant.polynomial_model(box=box, taylor_degree=taylor_degree, polytope=polytope)
        self.model = pm
        self.states = pm.states
        u_map = {u: Polynomial.variable(o) for u, o in zip(pm.inputs, self.S.output_vars,
                                                           strict=True)}
        kappa = {k: 0.5 * (lo + hi) for k, (lo, hi) in pm.coefficients.items()}
        self.eta = {k: max(hi - kappa[k], kappa[k] - lo) for k, (lo, hi)
                    in pm.coefficients.items()}
        self.kappa = kappa
        f_kappa = [p.subs(u_map) for p in pm.f]  # still with κ variables
        self.f_kappa = f_kappa
        # equilibrium of every variable
        z_user = np.array([plant.equilibrium[s] for s in plant.states])
        center = {s: pm.equilibrium[s] for s in pm.states}
        traced = _trace(self.net, z_user)
        for v in self.S.variables:
            if v not in center:
                center[v] = traced.get(v, 0.0)
        self.center = {k: float(v) for k, v in center.items()}
        self.z_star = np.array([self.center[s] for s in self.states])
        net_vars = tuple(v for v in self.S.variables if v not in plant.states)
        self.remainders = tuple(e.remainder for e in pm.enclosures)
        self.interface = set(self.states) | set(self.S.output_vars) | set(self.remainders)
        self.network_degree: int | None = None
        self.terms = "full"
        self.vars = tuple(self.states) + net_vars + self.remainders
        # constraints (data polynomials, centred)
        eqs: list[tuple[Polynomial, str]] = list(zip(self.S.equalities, self.S.equality_labels,
                                                     strict=True))
        ineqs: list[tuple[Polynomial, str]] = list(zip(self.S.inequalities,
                                                       self.S.inequality_labels, strict=True))
        ws = _saturation_gains(net, plant, box, polytope)
        derived = _derived_sectors(self.S, ws)
        self.sectors = {lab.split(":")[0] for _, _, lab in derived if "saturation" in lab}
        boxes = dict(self.S.boxes)
        mc = pm.constraints
        eqs += list(zip(mc.equalities, mc.equality_labels, strict=True))
        ineqs += list(zip(mc.inequalities, mc.inequality_labels, strict=True))
        for r in self.remainders:
            boxes[r] = mc.boxes[r]
        ineqs += [(g, f"region: {lab or 'inequality'}") for g, lab in
                  zip(region.inequalities, region.inequality_labels, strict=True)]
        eqs += [(h, f"region: {lab or 'equality'}") for h, lab in
                zip(region.equalities, region.equality_labels, strict=True)]
        self.box_ineqs = [(g, f"box of {v}") for v, g in
                          zip(boxes, box_inequalities(boxes), strict=True)]
        self.state_equalities = [(_shift(h, self.center), lab) for h, lab in
                                 zip(mc.equalities, mc.equality_labels, strict=True)]
        self.equalities = [(*_shift_err(h, self.center), lab) for h, lab in eqs]
        self.inequalities = [(*_shift_err(g, self.center), lab) for g, lab in ineqs]
        for g, err, lab in derived:  # their variables are centred at 0 (checked)
            if any(self.center.get(v, 0.0) for v in _used(g)):
                continue
            self.inequalities.append((g, err, lab))
        self.box_ineqs = [(*_shift_err(g, self.center), lab) for g, lab in self.box_ineqs]
        self.region_ineqs = [(_shift(g, self.center), lab) for g, lab in
                             zip(region.inequalities, region.inequality_labels, strict=True)]

    def dynamics(self, kappa: dict[str, float] | None = None,
                 params: dict[str, float] | None = None) -> list[Polynomial]:
        """The centred f (continuous) or F − z* (discrete) at coefficient values ``kappa``."""
        subs = dict(self.kappa if kappa is None else kappa)
        subs.update(params or {})
        out = []
        for i, p in enumerate(self.f_kappa):
            q = p.subs(subs) if subs else p
            q = _shift(q, self.center)
            if self.model.time == "discrete":
                q = q - float(self.z_star[i])
            out.append(q)
        return out


def _with_saturation(net: nn.Module, plant: Any, box: dict[str, tuple[float, float]]
                     ) -> nn.Module:
    sat = plant.input_saturation
    if sat is None:
        return net
    recs = interval_bounds(net, SemialgebraicSet.box(box))
    lo, hi = recs[-1].post
    if all(s[0] <= a and b <= s[1] for s, a, b in zip(sat, lo, hi, strict=True)):
        return net  # the saturation is inactive on the box
    if len(set(sat)) != 1:
        raise DimensionError(
            f"inputs with different saturation limits {sat} are not supported; saturate "
            "inside the network (an nn.Hardtanh per output is not expressible in a Sequential)")
    a, b = sat[0]
    return nn.Sequential(*[m for _, m in flatten(net)], nn.Hardtanh(a, b))


def _check_inputs(model: nn.Module, plant: Any) -> None:
    for name, p in model.named_parameters():
        if p.dtype != torch.float64:
            raise InvalidParameterError(
                f"parameter {name!r} of the model is {p.dtype}; certify a float64 model "
                "(model.double(): the float32 weights are exact in float64, but the "
                "certificate is about real arithmetic, not float32 rounding)")
    mods = flatten(model)
    if not mods:
        raise DimensionError("the model has no modules")
    need = in_features(mods[0][1])
    if need is not None and need != plant.n_states:
        raise DimensionError(
            f"the network takes {need} inputs but the plant {plant.name!r} has "
            f"{plant.n_states} states {plant.states}")
    with torch.no_grad():
        try:
            out = model(torch.zeros(1, plant.n_states, dtype=torch.float64))
        except RuntimeError as e:
            raise DimensionError(f"the network cannot take the plant's {plant.n_states} "
                                 f"states: {e}") from e
    if out.reshape(1, -1).shape[1] != plant.n_inputs:
        raise DimensionError(
            f"the network has {out.reshape(1, -1).shape[1]} outputs but the plant "
            f"{plant.name!r} has {plant.n_inputs} inputs {plant.inputs}")


def _region_and_box(region: Any, plant: Any) -> tuple[SemialgebraicSet,
                                                        dict[str, tuple[float, float]]]:
    reg = region if region is not None else plant.region
    if reg is None:
        raise EmptySetError(
            f"certify needs a bounded region of the states {plant.states} (the network's "
            "constraints hold only on the box it is exported on): pass region=")
    if not isinstance(reg, SemialgebraicSet):
        from certify.loops.plant import _box_pairs

        reg = SemialgebraicSet.box(_box_pairs(reg, plant.states, "region"))
    bad = [v for v in reg.variables if v not in plant.states]
    if bad:
        raise DimensionError(f"the region uses {bad}, which are not states {plant.states}")
    box = {}
    for s in plant.states:
        lo, hi = reg.boxes.get(s, (-math.inf, math.inf))
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise EmptySetError(f"the region gives no finite box for the state {s!r}")
        if not lo < hi:
            raise EmptySetError(f"the region's box of {s!r} is [{lo}, {hi}]: no interior")
        z = plant.equilibrium[s]
        if not lo < z < hi:
            raise EmptySetError(
                f"the equilibrium {s} = {z} is not inside the region's box [{lo}, {hi}]")
        box[s] = (lo, hi)
    return reg, box


# ---------------------------------------------------------------- programs


def _multiplier(prog: SOSProgram, g: Polynomial, D: int, equality: bool):
    """A multiplier of ``g`` whose product with ``g`` starts at degree 2 and ends at D, or
    None when none fits (see the module docstring)."""
    vars_g = _used(g)
    if not vars_g:
        return None
    lo, dg = _lowdeg(g), g.degree
    if equality:
        t_lo, t_hi = max(0, 2 - lo), D - dg
        if t_lo > t_hi:
            return None
        return prog.poly(vars_g, degree=t_hi, min_degree=t_lo)
    k_lo, k_hi = max(0, (3 - lo) // 2), (D - dg) // 2
    if k_lo > k_hi:
        return None
    if k_hi == 0:
        return prog.scalar(nonneg=True)
    return prog.sos_poly(vars_g, monomials=all_monomials(len(vars_g), k_hi, k_lo))


def _multiplied(prog: SOSProgram, g: Polynomial, D: int, equality: bool):
    m = _multiplier(prog, g, D, equality)
    return None if m is None else m * g


def _on_state_equalities(prog: SOSProgram, loop: Any, expr: Any, degree: int) -> Any:
    """``expr`` minus a free multiplier times each of the plant model's state equalities
    (e.g. sin² + cos² − 1 of a recast), so that its SOS condition need only hold on them."""
    for hpoly, _ in loop.state_equalities:
        t = _multiplied(prog, hpoly, degree, equality=True)
        if t is not None:
            expr = expr - t
    return expr


def _cliques(cliques: Any, total: Any, groups: list[tuple[str, ...]]):
    """``"auto"``: correlative sparsity (:mod:`certify.sos.sparsity`) of the decrease
    polynomial and the constraints whose multipliers it carries; None: one dense block."""
    if cliques is None or cliques == "dense":
        return None
    if cliques != "auto":
        return cliques
    from certify.sos.sparsity import chordal_cliques, constraint_groups

    used = constraint_groups(total.vars, total.exponents, []) + groups
    nodes = tuple(v for v in total.vars if any(v in g for g in used))
    found = chordal_cliques(nodes, used)
    log.info("cliques: %d, sizes %s", len(found), [len(c) for c in found[:6]])
    return found


def _decrease(loop: _Loop, V, dyn: list[Polynomial]):
    if loop.model.time == "continuous":
        vdot = sum((V.diff(s) * f for s, f in zip(loop.states, dyn, strict=True)),
                   start=Polynomial.zero())
        return -vdot
    nxt = V.subs(dict(zip(loop.states, dyn, strict=True)))  # dyn: the centred map z ↦ z⁺
    return -(nxt - V)


def _sample_objective(loop: _Loop, basis: np.ndarray, n: int = 400,
                      within: Polynomial | None = None) -> np.ndarray:
    """Mean of each V monomial over a fixed sample of the box ∩ region (centred, lifted);
    ``within`` (a centred V): of its set {V ≤ 1} ∩ box ∩ region instead."""
    rng = np.random.default_rng(0)
    lo = np.array([loop.box[s][0] for s in loop.plant.states])
    hi = np.array([loop.box[s][1] for s in loop.plant.states])
    z = rng.uniform(lo, hi, (40 * n, len(lo)))
    keep = np.ones(len(z), dtype=bool)
    for g in loop.region.inequalities:  # a sample of the box ∩ region
        if g.vars:
            cols = {v: z[:, loop.plant.states.index(v)] for v in g.vars}
            keep &= np.asarray(g.evaluate(cols), dtype=float) >= 0
    zl = loop.model.lift(z) - loop.z_star
    if within is not None:
        w = within.with_vars(tuple(loop.states))
        cols = {v: zl[:, i] for i, v in enumerate(loop.states)}
        inside = keep & (np.asarray(w.evaluate(cols), dtype=float) <= 1.0)
        keep = inside if inside.sum() >= 10 else keep
    zl = zl[keep][:n] if keep.sum() >= 10 else zl[:n]
    mon = np.prod(zl[:, None, :] ** basis[None], axis=2)
    return mon.mean(axis=0)


def _lyapunov_program(loop: _Loop, degree: int, D: int | None, eps: float, task: str,
                      cliques: Any, vertices: list[dict[str, float]],
                      within: Polynomial | None = None):
    """Program 1 (module docstring). ``within`` (``expand``): the objective is the mean of
    V over that V's set {V ≤ 1} ∩ box ∩ region instead of the box ∩ region."""
    prog = SOSProgram()
    basis = all_monomials(len(loop.states), degree, 2)
    V = prog.poly(loop.states, monomials=basis)
    _containment(prog, loop, V, degree)
    D_used, ledger = _decrease_constraints(prog, loop, V, D, eps, cliques, vertices)
    if task == "roa":
        w = _sample_objective(loop, basis, within=within)
        prog.minimize(_weighted(V, basis, w))
    return prog, V, D_used, ledger


def _containment(prog: SOSProgram, loop: _Loop, V: Any, degree: int) -> None:
    """V − (z_i/h_i)² SOS for every state (h_i: distance from z* to the box's faces), so V
    is positive definite and {V ≤ 1} ⊆ B."""
    zc = {s: Polynomial.variable(s) for s in loop.states}
    for s in loop.plant.states:
        lo, hi = loop.box[s]
        c = loop.center[s]
        h = min(hi - c, c - lo)
        pos = V - zc[s] * zc[s] * (1.0 / (h * h))
        prog.add_sos(_on_state_equalities(prog, loop, pos, degree),
                     label=f"positivity/normalisation {s}")
    for g, lab in loop.region_ineqs:  # g = b − ℓ(z), affine, b > 0: V ≥ (ℓ/b)² ⇒ ℓ ≤ b
        b = _const(g)
        if g.degree != 1 or not b > 0:
            continue
        ell = (g - b) * (-1.0 / b)
        pos = V - ell * ell
        prog.add_sos(_on_state_equalities(prog, loop, pos, degree),
                     label=f"normalisation in region {lab}")


def _decrease_constraints(prog: SOSProgram, loop: _Loop, V: Any, D: int | None, eps: float,
                          cliques: Any, vertices: list[dict[str, float]]
                          ) -> tuple[int, dict[str, list]]:
    """The decrease condition at every parameter vertex: −ΔV − ε‖z‖² − Σ multipliers ·
    constraints SOS (module docstring, program 2). ``loop.network_degree``: the Psatz
    degree of the constraints that involve a network-internal variable (the others — over
    the states, the network's outputs and the plant's remainders — keep D)."""
    zc = {s: Polynomial.variable(s) for s in loop.states}
    norm = sum((zc[s] * zc[s] for s in loop.states), start=Polynomial.zero())
    degrees = []
    ledger: dict[str, list] = {}
    for k, vert in enumerate(vertices):
        dyn = loop.dynamics(params=vert)
        total = _decrease(loop, V, dyn) - eps * norm
        d_need = max(2, total.degree)
        Dk = D if D is not None else d_need + d_need % 2
        degrees.append(Dk)
        entries: list = []
        groups: list[tuple[str, ...]] = []
        for (g, err, lab), eq in [(c, False) for c in loop.inequalities + loop.box_ineqs] + \
                [(c, True) for c in loop.equalities]:
            Dg = Dk
            if loop.network_degree is not None and not set(_used(g)) <= loop.interface:
                Dg = min(Dk, loop.network_degree)
            if Dg <= 2 and _replaced(lab, loop.sectors):
                continue  # a quadratic program uses the derived sector instead
            m = _multiplier(prog, g, Dg, equality=eq)
            if m is not None:
                total = total - m * g
                groups.append(_used(g))
                if err.n_terms and np.any(err.coeffs):
                    entries.append((m, err))
        prog.add_sos(total, label=f"decrease #{k}", cliques=_cliques(cliques, total, groups),
                     terms=loop.terms)
        ledger[f"decrease #{k}"] = entries
    return max(degrees), ledger


def _weighted(V, basis: np.ndarray, w: np.ndarray):
    """Σ_β w_β c_β for V = Σ c_β z^β (a scalar affine expression)."""
    from certify.poly.polynomial import PolyExpr

    m = V.matrix.tocsr()
    exps = V.exponents
    acc = None
    for b, wb in zip(basis, w, strict=True):
        hit = np.flatnonzero((exps == b).all(axis=1))
        if not len(hit):
            continue
        row = m[hit[0]]
        acc = row * float(wb) if acc is None else acc + row * float(wb)
    return PolyExpr._raw((), np.zeros((1, 0), dtype=np.int64), acc.tocsr(), V.space)


def _level_program(loop: _Loop, V: Polynomial, degree: int):
    """Eq. (sosroa): maximise γ with |z|²(V − γ) + p_k d_k SOS for each face pair and
    region inequality."""
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    zc = {s: Polynomial.variable(s) for s in loop.states}
    norm = sum((zc[s] * zc[s] for s in loop.states), start=Polynomial.zero())
    faces = []
    for s in loop.plant.states:
        lo, hi = loop.box[s]
        c = loop.center[s]
        faces.append(((zc[s] - (lo - c)) * ((hi - c) - zc[s]), f"box of {s}"))
    faces += [(g, f"region {lab}") for g, lab in loop.region_ineqs]
    for d, lab in faces:
        expr = norm * (V - gamma)
        k = degree + 2 - d.degree
        k -= k % 2
        if k < 0:
            continue
        p = prog.sos_poly(loop.states, k)
        expr = expr + p * d
        prog.add_sos(_on_state_equalities(prog, loop, expr, degree + 2),
                     label=f"level set in {lab}")
    prog.maximize(gamma)
    return prog, gamma


def _abs_poly(p: Any) -> Polynomial:
    if isinstance(p, Polynomial):
        return Polynomial.from_terms(p.vars, p.exponents, np.abs(p.coeffs)) if p.n_terms \
            else p
    return Polynomial.constant(abs(float(p)))


def _perturbations(loop: _Loop, V: Polynomial, sol, entries: list) -> list[Polynomial]:
    """Polynomials with nonnegative coefficients whose sum bounds, term by term, how much
    the exact decrease condition can differ from the float one that was certified: the
    brackets of inexact coefficients (through V) and the rounding of centred constraints
    (through their multipliers)."""
    out = []
    for m, err in entries:
        out.append(_abs_poly(sol.value(m, certificate=True)) * err)
    if loop.eta:
        names = list(loop.eta)
        evars = [f"__e_{k}" for k in names]
        exact_f = []
        for i, p in enumerate(loop.f_kappa):
            q = p.subs({k: loop.kappa[k] + Polynomial.variable(e)
                        for k, e in zip(names, evars, strict=True)})
            q = _shift(q, loop.center)
            if loop.model.time == "discrete":
                q = q - float(loop.z_star[i])
            exact_f.append(q)
        delta = _decrease(loop, V, exact_f) - _decrease(loop, V, loop.dynamics())
        subs = {e: loop.eta[k] for k, e in zip(names, evars, strict=True)}
        keep = [t for t in range(delta.n_terms)
                if delta.exponents[t, [delta.vars.index(e) for e in evars
                                       if e in delta.vars]].sum() > 0]
        if keep:
            d = Polynomial.from_terms(delta.vars, delta.exponents[keep],
                                      np.abs(delta.coeffs[keep]))
            out.append(d.subs(subs))
    return out


def _rounding_margin(loop: _Loop, V: Polynomial, sol, label: str, entries: list
                     ) -> tuple[bool, str]:
    """Whether the validated margin of the decrease certificate absorbs every perturbation
    of :func:`_perturbations` on the box (module docstring)."""
    parts = _perturbations(loop, V, sol, entries)
    if not parts:
        return True, "no rounding to charge"
    checks = [c for c in sol.validation.sos if c.label == label]
    if not checks or not checks[0].blocks or not checks[0].method.endswith("float"):
        return False, "no Gram eigenvalue margin recorded for the decrease certificate"
    con = next(c for c in sol.program.sos if c.label == label)
    lin = set()
    for b in con.blocks:
        blk = sol.program.blocks[b]
        lin.update(blk.vars[int(np.flatnonzero(row)[0])] for row in blk.basis
                   if row.sum() == 1)
    bound = 0.0
    for p in parts:
        for row, c in zip(p.exponents, p.coeffs, strict=True):
            if c == 0:
                continue
            used = [p.vars[i] for i in np.flatnonzero(row)]
            deg = int(row.sum())
            if deg < 2:
                return False, ("a rounding perturbation has a term of degree < 2 (it moves "
                               "the equilibrium); give the plant float64 coefficients")
            missing = [v for v in used if v not in lin]
            if missing:
                return False, (f"the decrease certificate's basis lacks {missing[:3]}, so "
                               "rounding cannot be charged to its margin")
            width = max(max(abs(a) for a in _centred_box(loop, v)) for v in used)
            bound += float(c) * width ** (deg - 2)
    bound = 2.0 * bound + 1e-300
    margin = checks[0].min_margin
    if not margin > bound:
        return False, (f"the rounding of inexact coefficients and constraints ({bound:.2e}) "
                       f"exceeds the decrease certificate's margin ({margin:.2e})")
    return True, f"rounding {bound:.2e} charged to the validated margin {margin:.2e}"


def _centred_box(loop: _Loop, v: str) -> tuple[float, float]:
    c = loop.center.get(v, 0.0)
    if v in loop.box:
        lo, hi = loop.box[v]
    elif v in loop.S.boxes:
        lo, hi = loop.S.boxes[v]
    elif v in loop.model.constraints.boxes:
        lo, hi = loop.model.constraints.boxes[v]
    elif v in loop.model.recast:
        lo, hi = (-1.0, 1.0)
    else:
        return (-math.inf, math.inf)
    return lo - c, hi - c


# ---------------------------------------------------------------- entry point


def certify(model: nn.Module, plant: Any, task: str = "stability", lyapunov_degree: int = 2,
            multiplier_degree: int | None = None, region: Any = None, solver: str = "auto",
            *, epsilon: float = 1e-6, taylor_degree: int = 2, bounds: str = "interval",
            cliques: Any = None, linear: str = "substitute", expand: int = 0,
            network_degree: int | None = None, terms: str = "full", verbose: bool = False
            ) -> Certificate:
    """Certify the loop ``plant`` + ``model`` (module docstring): ``task="stability"``
    proves a Lyapunov function on the region's box (Prop. nflstability), ``"roa"`` also
    the largest level set {V ≤ γ} inside the box and the region (eq. (sosroa)).

    ``lyapunov_degree``: even degree of V; ``multiplier_degree``: the Psatz degree D
    (default the decrease polynomial's degree, rounded up to even); ``region``: a
    :class:`SemialgebraicSet` over the states or a box (default ``plant.region``; its box
    is where the network is exported); ``epsilon``: the decrease margin ΔV ≤ −ε‖z‖²;
    ``bounds``: the export's neuron bounds ("linear" or "interval"); ``cliques``: passed
    to the SOS engine for the decrease constraint; ``linear``: the export's mode
    (``"equality"`` gives pre-activation variables, and tanh neurons local sectors that
    quadratic programs can use); ``expand``: rounds of the log-det re-weighting that
    enlarges {V ≤ 1} (module docstring; each round is one more program-1 solve, kept only
    when validated and larger); ``network_degree``: the Psatz degree of the constraints
    over network-internal variables (e.g. 2 with ``lyapunov_degree=4``: the network's
    sectors keep constant multipliers, the Gram basis grows only by the plant-side
    quadratic monomials); ``terms="sparse"``: the decrease constraint's Gram blocks split by
    term sparsity (:meth:`certify.SOSProgram.add_sos`; a sound restriction that makes the
    paper's full quartic Psatz over deep networks tractable). ``certified`` is True only
    when every
    SOS constraint was validated. Raises :class:`DimensionError` (network and plant do not
    match), :class:`EmptySetError` (no bounded region), :class:`InvalidParameterError`
    (a float32 model), :class:`NotPolynomialError` (a plant term that cannot be handled).
    """
    if task not in _TASKS:
        raise ValueError(f"task must be one of {_TASKS}, got {task!r}")
    if lyapunov_degree < 2 or lyapunov_degree % 2:
        raise ValueError(f"lyapunov_degree must be even and >= 2, got {lyapunov_degree}")
    t_start = time.perf_counter()
    _check_inputs(model, plant)
    reg, box = _region_and_box(region, plant)
    timings: dict[str, float] = {}
    cert = Certificate(False, "", task, None, None, (), reg, {}, timings, plant, model,
                       box=box)
    if any(hi > lo for lo, hi in plant.disturbances.values()):
        cert.reason = ("the plant has disturbances: asymptotic stability of an equilibrium "
                       "cannot hold under persistent disturbances (use reachability)")
        return cert
    try:
        t0 = time.perf_counter()
        loop = _Loop(model, plant, reg, box, taylor_degree, bounds, linear)
        loop.network_degree = network_degree
        loop.terms = terms
        cert.model = loop.model
        cert.states = loop.states
        vertices = _parameter_vertices(loop, lyapunov_degree)
        prog, V, D, ledger = _lyapunov_program(loop, lyapunov_degree, multiplier_degree,
                                               epsilon, task, cliques, vertices)
        timings["build"] = time.perf_counter() - t0
    except _Refused as e:
        cert.reason = str(e)
        timings["build"] = time.perf_counter() - t_start
        return cert
    cert.details.update(program_degree=D, variables=len(loop.vars),
                        blocks=prog.block_sizes, saturated=loop.net is not model)
    log.info("certify: %d variables, Psatz degree %d, Gram blocks %s", len(loop.vars), D,
             sorted(prog.block_sizes)[-5:])
    t0 = time.perf_counter()
    sol = _solve_interior(prog, solver, verbose) if task == "roa" else \
        _solve(prog, solver, verbose)
    timings["lyapunov"] = time.perf_counter() - t0
    cert.solutions["lyapunov"] = sol
    if not sol.validated:
        cert.reason = (f"no validated Lyapunov function (solver status {sol.status!r}; "
                       f"{sol.validation.reason if sol.validation else 'not validated'})")
        return cert
    Vc = sol.value(V, certificate=True)
    ok, why = _charged(loop, Vc, sol, vertices, ledger)
    cert.details["coefficients"] = why
    if not ok:
        cert.reason = why
        return cert
    if task == "roa" and expand:
        t0 = time.perf_counter()
        Vc, why = _expand(loop, Vc, why, expand, lyapunov_degree, multiplier_degree, epsilon,
                          cliques, vertices, solver, verbose, cert)
        timings["expand"] = time.perf_counter() - t0
    cert.details["V_centered"] = Vc
    cert.details["center"] = {s: loop.center[s] for s in loop.states}
    cert.V = Vc.subs({s: Polynomial.variable(s) - loop.center[s] for s in loop.states
                      if loop.center[s] != 0.0})
    if task == "stability":
        cert.certified = True
        where = " ∩ region" if loop.region_ineqs else ""
        cert.reason = (f"Lyapunov function of degree {lyapunov_degree} validated on the box "
                       f"{box}{where} (Prop. nflstability); {why}")
        timings["total"] = time.perf_counter() - t_start
        return cert
    gamma = 1.0 if not loop.region_ineqs else None
    t0 = time.perf_counter()
    lprog, g = _level_program(loop, Vc, lyapunov_degree)
    lsol = _solve(lprog, solver, verbose)
    timings["level_set"] = time.perf_counter() - t0
    cert.solutions["level_set"] = lsol
    if lsol.validated and lsol.validated_bound is not None and lsol.validated_bound > 0:
        gamma = max(gamma or 0.0, float(lsol.validated_bound))
    if gamma is None:
        cert.reason = (f"the level set inside the region was not validated "
                       f"({lsol.status}: {lsol.validation.reason if lsol.validation else ''})")
        return cert
    cert.gamma = gamma
    cert.certified = True
    size = _ellipse_area(Vc, loop, gamma)
    cert.details["size_method"] = "exact ellipse area πγ/√det P" if size is not None else \
        "Monte Carlo (Certificate.estimate_size)"
    size = cert.estimate_size() if size is None else size
    if plant.n_states == 2:
        cert.area = size
    else:
        cert.volume = size
    cert.reason = (f"region of attraction {{V ≤ {gamma:.4g}}} validated inside the box "
                   f"(eq. (sosroa)); {why}")
    timings["total"] = time.perf_counter() - t_start
    return cert


def _charged(loop: _Loop, Vc: Polynomial, sol, vertices: list, ledger: dict
             ) -> tuple[bool, str]:
    """:func:`_rounding_margin` at every parameter vertex."""
    why = ""
    for k in range(len(vertices)):
        ok, why = _rounding_margin(loop, Vc, sol, f"decrease #{k}", ledger[f"decrease #{k}"])
        if not ok:
            return False, why
    return True, why


def _expand(loop: _Loop, Vc: Polynomial, why: str, rounds: int, degree: int, D: int | None,
            eps: float, cliques: Any, vertices: list, solver: str, verbose: bool,
            cert: Certificate) -> tuple[Polynomial, str]:
    """``expand`` rounds from the validated V of program 1: each re-solves program 1 with
    the objective the mean of V over the current set {V_k ≤ 1} ∩ box ∩ region. For a
    quadratic V = zᵀPz that is trace(M_k P) with M_k ∝ P_k⁻¹ (the second moment of the
    ellipsoid), the linearisation of log det P at P_k; log det is concave, so minimising
    its linearisation never increases it (V_k stays feasible): the area of {V ≤ 1} grows
    (the convex-concave procedure; the sample makes it approximate). These solves relax
    the optimum by 0.3 % instead of 5 % (:func:`_solve_interior`). A round is kept only
    when validated, its rounding charged and its set larger (on a fixed sample of the
    box); otherwise the iteration stops with the last kept V."""
    rng = np.random.default_rng(1)
    lo = np.array([loop.box[s][0] for s in loop.plant.states])
    hi = np.array([loop.box[s][1] for s in loop.plant.states])
    zl = loop.model.lift(rng.uniform(lo, hi, (20_000, len(lo)))) - loop.z_star
    cols = {v: zl[:, i] for i, v in enumerate(loop.states)}

    def size(p: Polynomial) -> float:
        return float(np.mean(np.asarray(p.with_vars(tuple(loop.states)).evaluate(cols),
                                        dtype=float) <= 1.0))

    best, kept = size(Vc), 0
    for r in range(rounds):
        prog, V, _, ledger = _lyapunov_program(loop, degree, D, eps, "roa", cliques,
                                               vertices, within=Vc)
        sol = _solve_interior(prog, solver, verbose, slack=0.003)
        cert.solutions[f"expand #{r}"] = sol
        if not sol.validated:
            log.info("expand: round %d not validated (%s); stopping", r, sol.status)
            break
        Vn = sol.value(V, certificate=True)
        ok, note = _charged(loop, Vn, sol, vertices, ledger)
        new = size(Vn)
        log.info("expand %d: set fraction %.4g -> %.4g (%s)", r, best, new, note)
        if not ok or not new > best:
            break
        Vc, why, best, kept = Vn, note, new, kept + 1
    cert.details["expand_rounds"] = kept
    return Vc, why


def _ellipse_area(Vc: Polynomial, loop: _Loop, gamma: float) -> float | None:
    """πγ/√det P when the centred V is a quadratic form zᵀPz in two user states (then
    {V ≤ γ}, proved inside the box, is that ellipse); None otherwise."""
    if len(loop.states) != 2 or tuple(loop.states) != tuple(loop.plant.states):
        return None
    q = Vc.with_vars(tuple(loop.states))
    if not q.n_terms or np.any(q.exponents.sum(axis=1) != 2):
        return None
    p00, p11 = q.coefficient([2, 0]), q.coefficient([0, 2])
    p01 = 0.5 * q.coefficient([1, 1])
    det = p00 * p11 - p01 * p01
    return float(math.pi * gamma / math.sqrt(det)) if p00 > 0 and det > 0 else None


def _parameter_vertices(loop: _Loop, degree: int) -> list[dict[str, float]]:
    params = loop.model.parameters
    if not params:
        return [{}]
    if loop.model.time != "continuous":
        raise _Refused("uncertain parameters are supported in continuous time only "
                       "(their box vertices; the decrease is affine in them there)")
    for p in loop.f_kappa:
        for name in params:
            if name in p.vars and p.degree_in(name) > 1:
                raise _Refused(f"the dynamics are not affine in the parameter {name!r}; "
                               "vertices would not cover its box")
    return loop.model.vertices(list(params))
