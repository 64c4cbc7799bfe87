"""A plant as synthesis sees it: control-affine dynamics in scaled coordinates.

The model states ``x`` of :meth:`Plant.polynomial_model` are shifted to the equilibrium
and scaled, ``x = c + s·ξ``, the inputs ``u = s_u·û``, every scale a power of two so that
the scaling is exact in floating point (the controller module applies it with the same
exact divisions). Synthesis needs ``ẋ = f(x, a) + g(x, a)·u`` affine in ``u`` (the paper's
eq. (systemrational)); ``a`` are the model's auxiliary variables (uncertain parameters,
disturbances, enclosure remainders), ranging over the model's constraint set.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from certify.errors import DimensionError, SynthesisError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["SynthesisProblem", "power_of_two"]


def power_of_two(half_width: float) -> float:
    """The power of two nearest to ``half_width`` (in log scale); 1 for 0 or inf."""
    if not math.isfinite(half_width) or half_width <= 0:
        return 1.0
    return float(2.0 ** round(math.log2(half_width)))


@dataclass
class SynthesisProblem:
    """``dξ/dt = f0(ξ, a) + Σ_j g[i][j](ξ, a)·û_j`` with ``x = center + scale·ξ``.

    ``region``: the region ``{d_k ≥ 0}`` and the recast equalities, over the states ξ
    (scaled); ``domain``: region × the auxiliary set, over states + aux (the set of every
    Psatz of the decrease condition). ``u_bounds`` ``(m, 2)``: the saturation in scaled
    units (None: no saturation). ``feedback``: the states the controller reads, all of them
    plant (user) states, at positions ``feedback_index`` of the plant's state vector.
    """

    states: tuple[str, ...]
    inputs: tuple[str, ...]
    aux: tuple[str, ...]
    f0: list[Polynomial]
    g: list[list[Polynomial]]
    region: SemialgebraicSet
    domain: SemialgebraicSet
    center: np.ndarray
    scale: np.ndarray
    u_scale: np.ndarray
    u_bounds: np.ndarray | None
    feedback: tuple[str, ...]
    feedback_index: tuple[int, ...]
    disturbances: tuple[str, ...] = ()
    plant: Any = None
    model: Any = None
    user_region: SemialgebraicSet | None = None

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    def scaled(self, z: np.ndarray) -> np.ndarray:
        """Plant states ``(B, n)`` → scaled model states ξ ``(B, len(states))``."""
        x = self.model.lift(z) if self.model is not None else np.atleast_2d(z)
        return (x - self.center) / self.scale

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of ``dξ/dt`` at ξ = 0, û = 0, auxiliary variables at the centre of
        their boxes (0 without a box)."""
        point = {v: 0.0 for v in self.states + self.aux}
        point.update({a: 0.5 * (lo + hi) for a, (lo, hi) in self.domain.boxes.items()})

        def at(p: Polynomial) -> float:
            if not p.n_terms:
                return 0.0
            return float(p.evaluate({v: np.asarray(point[v]) for v in p.vars})) if p.vars \
                else float(p.coeffs.sum())

        a = np.array([[at(fi.diff(v)) for v in self.states] for fi in self.f0])
        b = np.array([[at(gij) for gij in row] for row in self.g])
        return a, b.reshape(self.n_states, self.n_inputs)

    @cached_property
    def decrease_sets(self) -> tuple[SemialgebraicSet, list[tuple[list, list]]]:
        """The decrease condition's sets: auxiliary variables that enter the dynamics
        affinely (every term of degree ≤ 1 in them, jointly) and are constrained by their
        box alone are replaced by the box's vertices — an affine function is ≥ 0 on a box
        iff it is at its vertices — which removes them from the Positivstellensatz.
        Returns the domain without them and one ``(f0, g)`` per vertex."""
        coupled = {v for p in self.domain.inequalities + self.domain.equalities
                   for v in _used(p)}
        terms = [p for p in self.f0 + [gij for row in self.g for gij in row] if p.n_terms]
        cand = [a for a in self.aux if a in self.domain.boxes and a not in coupled
                and all(p.degree_in(a) <= 1 for p in terms)]
        names_all = self.states + self.aux
        idx = [names_all.index(a) for a in cand]
        if cand and any(int(p.with_vars(names_all).exponents[:, idx].sum(axis=1).max()) > 1
                        for p in terms):
            cand = []  # not jointly affine: keep them in the Positivstellensatz
        keep = tuple(a for a in self.aux if a not in cand)
        boxes = {k: b for k, b in self.domain.boxes.items() if k not in cand}
        domain = SemialgebraicSet(self.states + keep, self.domain.equalities,
                                  self.domain.inequalities, boxes)
        corners = [{}]
        for a in cand:
            lo, hi = self.domain.boxes[a]
            corners = [{**c, a: v} for c in corners for v in sorted({lo, hi})]
        names = self.states + keep
        out = []
        for c in corners:
            f0 = [p.subs(c).with_vars(names) if c else p for p in self.f0]
            g = [[p.subs(c).with_vars(names) if c else p for p in row] for row in self.g]
            out.append((f0, g))
        return domain, out

    def norm2(self, names: Sequence[str] | None = None) -> Polynomial:
        """``‖ξ‖²`` over ``names`` (default all states)."""
        return sum((Polynomial.variable(v) ** 2 for v in (names or self.states)),
                   Polynomial.zero())

    def to_model(self, p: Polynomial) -> Polynomial:
        """A polynomial in ξ rewritten in the model states ``x`` (ξ = (x − c)/s)."""
        x = {v: (Polynomial.variable(v) - float(c)) / float(s)
             for v, c, s in zip(self.states, self.center, self.scale, strict=True)}
        return p.subs(x)

    @classmethod
    def from_plant(cls, plant: Any, region: SemialgebraicSet | None = None,
                   feedback: Sequence[str] | None = None, scaled: bool = True,
                   recast: bool | None = None) -> SynthesisProblem:
        """Read ``plant`` (a :class:`certify.Plant`): polynomial model, region (``region``
        overrides the plant's), saturation; ``scaled=False`` keeps the plant's units;
        ``recast`` is passed to :meth:`Plant.polynomial_model` (False: sin/cos enclosed by a
        Taylor polynomial and a sector-bounded remainder instead of recast into states).

        Raises :class:`SynthesisError` for discrete time or dynamics not affine in an input.
        """
        if getattr(plant, "time", "continuous") != "continuous":
            raise SynthesisError(
                f"synthesis supports continuous-time plants (ż = f(z) + g(z)u, paper eq. "
                f"(systemrational)); this plant has time={plant.time!r}")
        region = plant.region if region is None else _as_region(region, plant.states)
        if region is None:
            raise SynthesisError(
                "synthesis needs a bounded region of the states (paper eq. (Dz)): give the "
                "plant a region or pass region= (a SemialgebraicSet or a box {name: (lo, hi)})")
        model = plant.polynomial_model(dict(region.boxes) or None, recast=recast)
        states, inputs, aux = tuple(model.states), tuple(model.inputs), tuple(model.aux)
        user = tuple(str(s) for s in plant.states)
        eq = np.array([float(model.equilibrium.get(v, 0.0)) for v in states])
        boxes = dict(region.boxes)
        scale = np.array([power_of_two(max(abs(boxes[v][0] - c), abs(boxes[v][1] - c)))
                          if v in boxes and scaled else 1.0
                          for v, c in zip(states, eq, strict=True)])
        sat = plant.input_saturation
        if sat is not None and len(sat) != len(inputs):
            raise DimensionError(f"input_saturation has {len(sat)} entries for inputs {inputs}")
        u_scale = np.array([power_of_two(max(abs(lo), abs(hi))) for lo, hi in sat]) \
            if sat and scaled else np.ones(len(inputs))
        u_bounds = np.array(sat, dtype=float) / u_scale[:, None] if sat else None
        xi = {v: float(c) + float(s) * Polynomial.variable(v)
              for v, c, s in zip(states, eq, scale, strict=True)}
        f0, g = [], []
        for i, fi in enumerate(model.f):
            for u in inputs:
                if fi.degree_in(u) > 1:
                    raise SynthesisError(
                        f"the dynamics of {states[i]!r} are not affine in the input {u!r} "
                        f"(degree {fi.degree_in(u)}); synthesis needs ż = f(z) + g(z)u")
            zero = fi.subs({u: 0.0 for u in inputs}) if inputs else fi
            f0.append(_over(zero.subs(xi) / float(scale[i]), states + aux))
            g.append([_over(fi.diff(u).subs(xi) * (float(u_scale[j]) / float(scale[i])),
                            states + aux) for j, u in enumerate(inputs)])
        state_set, domain = _sets(region, model.constraints, states, aux, xi)
        if feedback is None:
            feedback = tuple(v for v in states if v in user)
        missing = [v for v in feedback if v not in user or v not in states]
        if missing or not feedback:
            raise DimensionError(
                f"the controller must read plant states that are model states; {missing or '()'}"
                f" are not (plant states {user}, model states {states})")
        disturbances = tuple(getattr(plant, "disturbances", None) or ())
        return cls(states, inputs, aux, f0, g, state_set, domain, eq, scale, u_scale,
                   u_bounds, tuple(feedback), tuple(user.index(v) for v in feedback),
                   disturbances, plant, model, region)


def _as_region(region: Any, states: Sequence[Any]) -> SemialgebraicSet:
    if isinstance(region, SemialgebraicSet):
        return region
    names = tuple(str(s) for s in states)
    return SemialgebraicSet(names, boxes=dict(region))


def _sets(region: SemialgebraicSet | None, constraints: SemialgebraicSet | None,
          states: tuple[str, ...], aux: tuple[str, ...], xi: dict) -> tuple:
    """The region (with the state-only model constraints) over ξ, and it × the aux set."""
    eqs, ineqs, boxes_aux = [], [], {}
    if region is not None:
        ineqs += [p.subs(xi) for p in region.inequalities]
        eqs += [p.subs(xi) for p in region.equalities]
        for v, (lo, hi) in region.boxes.items():
            x = Polynomial.variable(v)
            ineqs += _box(xi[v] if v in xi else x, lo, hi)
    aux_eqs, aux_ineqs = [], []
    if constraints is not None:
        for p in constraints.equalities:
            (eqs if _only(p, states) else aux_eqs).append(p.subs(xi))
        for p in constraints.inequalities:
            (ineqs if _only(p, states) else aux_ineqs).append(p.subs(xi))
        for v, b in constraints.boxes.items():
            if v in xi:
                ineqs += _box(xi[v], *b)
            else:
                boxes_aux[v] = b
    state_set = SemialgebraicSet(states, eqs, ineqs)
    domain = SemialgebraicSet(states + aux, eqs + aux_eqs, ineqs + aux_ineqs, boxes_aux)
    return state_set, domain


def _over(p: Polynomial, names: tuple[str, ...]) -> Polynomial:
    """``p`` over ``names`` (the variables it uses must be among them)."""
    used = [v for v, e in zip(p.vars, p.exponents.any(axis=0), strict=True) if e] \
        if p.n_terms else []
    bad = [v for v in used if v not in names]
    if bad:
        raise SynthesisError(f"the dynamics use {bad}, which are neither states, inputs nor "
                             f"auxiliary variables of the model ({names})")
    return p.with_vars(names)


def _box(x: Polynomial, lo: float, hi: float) -> list[Polynomial]:
    if math.isfinite(lo) and math.isfinite(hi):
        return [(x - lo) * (hi - x)]
    return [x - lo] if math.isfinite(lo) else [hi - x] if math.isfinite(hi) else []


def _used(p: Polynomial) -> list[str]:
    return [v for v, e in zip(p.vars, p.exponents.any(axis=0), strict=True) if e] \
        if p.n_terms else []


def _only(p: Polynomial, names: tuple[str, ...]) -> bool:
    return all(v in names for v in _used(p))
