"""The closed loop of Prop. nflstability in centred coordinates (:class:`Loop`).

The network (with ``nn.Hardtanh`` appended for the plant's input saturation, unless
interval bounds show the saturation is inactive on the box) is exported on a box B of
states (:func:`certify.export`); its constraints and neuron boxes hold only there. The
plant becomes polynomials (:meth:`certify.Plant.polynomial_model`); its inputs are the
network's outputs. All variables X = (states, neurons, remainders) are centred at the
equilibrium X* (the forward pass at z*); the shift is done in exact rationals and must be
exact in float64, otherwise the loop is refused.

Regions with affine inequalities. A region given as B ∩ {g_k(z) ≥ 0} with affine g_k
(e.g. a slab |θ| ≤ θ̄ on top of the box) tightens the plant's Taylor enclosures: their
arguments range over B ∩ polytope (an LP bound made rigorous by duality,
:mod:`certify.loops.enclosure`), so the remainder sectors hold only there. That is sound
because the decrease is only used on the certified set, which the Lyapunov and level-set
programs keep inside B ∩ region. The network is still exported on B (its bounds do not
use the inequalities: sound, maybe looser).

Coefficient parameters (inexact plant coefficients, see :mod:`certify.loops.plant`) are
set to their nearest float κ̃ (their brackets are charged to the margin,
:mod:`certify.roa.margin`); uncertain parameters enter by their box vertices
(continuous time, affine dependence)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.interval import interval_bounds
from certify.bounds.model import flatten, in_features
from certify.encode import export
from certify.errors import DimensionError, EmptySetError, InvalidParameterError
from certify.loops.centring import Refused, shift_exact, shift_with_error, used_vars
from certify.loops.polynomial_model import box_pairs
from certify.loops.sectors import derived_sectors, saturation_gains
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities

__all__ = ["Loop", "centred_box", "check_inputs", "parameter_vertices", "region_and_box"]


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


class Loop:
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
        # sin/cos always by Taylor enclosures, never recast into states: the controller reads
        # θ, so the lifted loop in (θ, sin θ, cos θ) has a curve of equilibria and no V
        # decreases strictly (docs/certify.md, "Continuous time")
        pm = plant.polynomial_model(box=box, recast=False, taylor_degree=taylor_degree,
                                    polytope=polytope)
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
        ws = saturation_gains(net, plant, box, polytope)
        derived = derived_sectors(self.S, ws)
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
        self.state_equalities = [(shift_exact(h, self.center), lab) for h, lab in
                                 zip(mc.equalities, mc.equality_labels, strict=True)]
        self.equalities = [(*shift_with_error(h, self.center), lab) for h, lab in eqs]
        self.inequalities = [(*shift_with_error(g, self.center), lab) for g, lab in ineqs]
        for g, err, lab in derived:  # their variables are centred at 0 (checked)
            if any(self.center.get(v, 0.0) for v in used_vars(g)):
                continue
            self.inequalities.append((g, err, lab))
        self.box_ineqs = [(*shift_with_error(g, self.center), lab) for g, lab in self.box_ineqs]
        self.region_ineqs = [(shift_exact(g, self.center), lab) for g, lab in
                             zip(region.inequalities, region.inequality_labels, strict=True)]

    def dynamics(self, kappa: dict[str, float] | None = None,
                 params: dict[str, float] | None = None) -> list[Polynomial]:
        """The centred f (continuous) or F − z* (discrete) at coefficient values ``kappa``."""
        subs = dict(self.kappa if kappa is None else kappa)
        subs.update(params or {})
        out = []
        for i, p in enumerate(self.f_kappa):
            q = p.subs(subs) if subs else p
            q = shift_exact(q, self.center)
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


def check_inputs(model: nn.Module, plant: Any) -> None:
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


def region_and_box(region: Any, plant: Any) -> tuple[SemialgebraicSet,
                                                        dict[str, tuple[float, float]]]:
    reg = region if region is not None else plant.region
    if reg is None:
        raise EmptySetError(
            f"certify needs a bounded region of the states {plant.states} (the network's "
            "constraints hold only on the box it is exported on): pass region=")
    if not isinstance(reg, SemialgebraicSet):
        reg = SemialgebraicSet.box(box_pairs(reg, plant.states, "region"))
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


def parameter_vertices(loop: Loop, degree: int) -> list[dict[str, float]]:
    params = loop.model.parameters
    if not params:
        return [{}]
    if loop.model.time != "continuous":
        raise Refused("uncertain parameters are supported in continuous time only "
                       "(their box vertices; the decrease is affine in them there)")
    for p in loop.f_kappa:
        for name in params:
            if name in p.vars and p.degree_in(name) > 1:
                raise Refused(f"the dynamics are not affine in the parameter {name!r}; "
                               "vertices would not cover its box")
    return loop.model.vertices(list(params))


def centred_box(loop: Loop, v: str) -> tuple[float, float]:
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
