"""Charging rounding to the decrease certificate's validated margin.

Coefficient parameters (inexact plant coefficients) are set to their nearest float κ̃;
afterwards the certificate is checked to cover every κ in the bracket: the change of the
decrease polynomial, Δ(X, e) = D(X, κ̃ + e) − D(X, κ̃) with |e_k| ≤ η_k, is bounded on the
box by Σ|c|η^γ W^{|β|−2}‖X‖², which must not exceed the validated smallest-eigenvalue
margin of the decrease certificate's Gram blocks. The rounding of centred constraints is
charged the same way, through their multipliers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from certify.loops.centring import shift_exact
from certify.loops.loop import Loop, centred_box
from certify.poly.polynomial import Polynomial
from certify.roa.lyapunov import decrease_polynomial

__all__ = ["charged"]


def _abs_poly(p: Any) -> Polynomial:
    if isinstance(p, Polynomial):
        return Polynomial.from_terms(p.vars, p.exponents, np.abs(p.coeffs)) if p.n_terms \
            else p
    return Polynomial.constant(abs(float(p)))


def _perturbations(loop: Loop, V: Polynomial, sol, entries: list) -> list[Polynomial]:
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
            q = shift_exact(q, loop.center)
            if loop.model.time == "discrete":
                q = q - float(loop.z_star[i])
            exact_f.append(q)
        delta = decrease_polynomial(loop, V, exact_f) - \
            decrease_polynomial(loop, V, loop.dynamics())
        subs = {e: loop.eta[k] for k, e in zip(names, evars, strict=True)}
        keep = [t for t in range(delta.n_terms)
                if delta.exponents[t, [delta.vars.index(e) for e in evars
                                       if e in delta.vars]].sum() > 0]
        if keep:
            d = Polynomial.from_terms(delta.vars, delta.exponents[keep],
                                      np.abs(delta.coeffs[keep]))
            out.append(d.subs(subs))
    return out


def _rounding_margin(loop: Loop, V: Polynomial, sol, label: str, entries: list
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
            width = max(max(abs(a) for a in centred_box(loop, v)) for v in used)
            try:
                bound += float(c) * width ** (deg - 2)
            except OverflowError:  # past the float range: no margin absorbs it
                bound = math.inf
    bound = 2.0 * bound + 1e-300
    margin = checks[0].min_margin
    if not margin > bound:
        return False, (f"the rounding of inexact coefficients and constraints ({bound:.2e}) "
                       f"exceeds the decrease certificate's margin ({margin:.2e})")
    return True, f"rounding {bound:.2e} charged to the validated margin {margin:.2e}"


def charged(loop: Loop, Vc: Polynomial, sol, vertices: list, ledger: dict
             ) -> tuple[bool, str]:
    """:func:`_rounding_margin` at every parameter vertex."""
    why = ""
    for k in range(len(vertices)):
        ok, why = _rounding_margin(loop, Vc, sol, f"decrease #{k}", ledger[f"decrease #{k}"])
        if not ok:
            return False, why
    return True, why
