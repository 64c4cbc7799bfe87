"""The closed loop's equilibrium proved exactly (docs/soundness.md, "The equilibrium"):
π(z*) evaluated in rationals through every module (:func:`certify.bounds.rules.exact.pi_at`:
float64 weights as exact numbers, Hardtanh limits, LeakyReLU slopes, eval-mode Dropout as
the identity), the plant's input saturation applied, then sat(π(z*)) = u* and
f(z*, u*) = 0 (continuous) or F(z*, u*) = z* (discrete) checked exactly, before any
Lemma-L, cell or SOS work. Without them z* is no equilibrium of the loop and no set is
attracted to it."""

from __future__ import annotations

from fractions import Fraction
from typing import Any

import sympy as sp
from torch import nn

from certify.bounds.model import check_finite, describe, flatten
from certify.bounds.rules.exact import NotExact
from certify.bounds.rules.table import rule_for

__all__ = ["EquilibriumUndecided", "equilibrium_residual"]


class EquilibriumUndecided(NotExact):
    """π(z*) or the plant's residual at the equilibrium has no exact rational value."""


def _show(v: list[Fraction]) -> str:
    return "[" + ", ".join(f"{float(c):.6g}" for c in v) + "]"


def _controller_at(model: nn.Module, z: list[Fraction]) -> tuple[list[Fraction], str]:
    """π(z) exactly, and which module first moves an all-zero signal off zero (the usual
    culprit: a bias, or a Hardtanh whose limits exclude 0)."""
    v, culprit = list(z), ""
    for position, m in flatten(model):
        fn = rule_for(position, m, "exact")
        check_finite(position, m)
        before = v
        try:
            v = fn(m, v)
        except NotExact as err:
            raise EquilibriumUndecided(f"{describe(position, m)}: {err}") from None
        if not culprit and all(c == 0 for c in before) and any(c != 0 for c in v):
            culprit = f"{describe(position, m)} maps {_show(before)} to {_show(v)}"
    return v, culprit


def equilibrium_residual(model: nn.Module, plant: Any) -> str | None:
    """None when z* (``plant.equilibrium``) is exactly an equilibrium of the loop with
    ``model``, else the residual that shows it is not. Raises
    :class:`EquilibriumUndecided` where a value is irrational (tanh away from 0),
    :class:`~certify.errors.UnsupportedModuleError` for a module without an exact rule."""
    z = [Fraction(float(plant.equilibrium[s])) for s in plant.states]
    u_star = [Fraction(float(c)) for c in plant.input_equilibrium]
    u, culprit = _controller_at(model, z)
    where = f" ({culprit})" if culprit else ""
    u_sat = list(u)
    if plant.input_saturation is not None:
        for j, (a, b) in enumerate(plant.input_saturation):
            lo, hi = Fraction(float(a)), Fraction(float(b))
            if not lo <= u[j] <= hi:
                u_sat[j] = min(max(u[j], lo), hi)
                if u_sat[j] != u_star[j]:
                    return (f"π(z*) = {_show(u)}{where} lies outside the plant's input "
                            f"saturation [{float(a):.6g}, {float(b):.6g}] of "
                            f"{plant.inputs[j]!r}, which makes it {float(u_sat[j]):.6g}, not "
                            f"the equilibrium input {float(u_star[j]):.6g}")
    for j, (got, want) in enumerate(zip(u_sat, u_star, strict=True)):
        if got != want:
            return (f"the controller's output at the equilibrium z* = {_show(z)} is "
                    f"π(z*) = {_show(u)}{where}, not the equilibrium input {_show(u_star)} "
                    f"(residual {float(got - want):.6g} in {plant.inputs[j]!r}), so z* is "
                    "not an equilibrium of the loop; make the network output the equilibrium "
                    "input there (cancel its biases, keep 0 inside every Hardtanh) or give "
                    "the Plant the matching input_equilibrium=")
    subs = {sp.Symbol(s): sp.Rational(c) for s, c in zip(plant.states, z, strict=True)}
    subs |= {sp.Symbol(n): sp.Rational(c) for n, c in zip(plant.inputs, u_sat, strict=True)}
    subs |= {sp.Symbol(k): sp.Rational(Fraction(float(a))) for k, (a, b) in
             plant.parameters.items() if a == b}
    subs |= {sp.Symbol(k): 0 for k in plant.disturbances}
    for k, e in enumerate(plant.dynamics):
        target = subs[sp.Symbol(plant.states[k])] if plant.time == "discrete" else 0
        r = sp.simplify(sp.sympify(e).subs(subs) - target)
        if r == 0:
            continue
        if r.free_symbols:  # a polynomial in the parameters that is not identically 0
            return (f"the dynamics of {plant.states[k]!r} at the equilibrium leave the "
                    f"residual {r}, not 0 for every parameter value, so z* is not an "
                    "equilibrium of the loop")
        if r.is_zero is not False:
            raise EquilibriumUndecided(f"the residual {r} of the dynamics of "
                                       f"{plant.states[k]!r} at z* is not decided exactly")
        kind = "F(z*, u*) − z*" if plant.time == "discrete" else "f(z*, u*)"
        return (f"the dynamics of {plant.states[k]!r} do not vanish at the equilibrium: "
                f"{kind} = {r} ≈ {float(r):.6g}, so z* is not an equilibrium of the loop")
    return None
