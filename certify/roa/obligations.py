"""From proof to claim: what a loop certificate claims is exactly what its proof covers
(docs/sos.md, "From proof to claim"). The rule is kept here, in one place.

The decrease proof of Prop. nflstability multiplies every constraint it uses by a
Positivstellensatz multiplier, so it holds only where all of them hold. Each is either
enforced on the claimed set or the call is refused with the reason:

1. the export box B (the network's constraints and neuron boxes hold only there): the
   claimed set {V ≤ γ} lies in B — by V − (z_i/h_i)² SOS (γ = 1) or by the level-set
   program's faces of B (:func:`level_set_faces`);
2. the region's inequalities g_k ≥ 0: {V ≤ γ} lies in each — by the level-set program,
   which gets every one of them as a face whatever its degree (:func:`level_set_faces`);
   ``Certificate.contains`` (and so ``area``, ``check``, ``plot``) is {V ≤ γ} ∩ B ∩ region;
3. the plant's enclosure boxes: computed over B ∩ the region's affine inequalities, which
   contain the claimed set by 1 and 2;
4. the region's equalities and the plant's own equalities: the decrease would hold only
   on that manifold, whose invariance under the loop is not proved, so the call is
   refused (:func:`check_claim`); the equalities of a sin/cos recast hold on every lifted
   state and are kept;
5. the equilibrium z* lies strictly inside every region inequality (asymptotic stability
   needs the decrease on a neighbourhood of z*) and strictly inside B;
6. the controller's output at z* is the plant's equilibrium input (otherwise z* is not an
   equilibrium of the loop);
7. ε > 0 and the degrees: :class:`~certify.roa.options.CertifyOptions`.
"""

from __future__ import annotations

from fractions import Fraction

from certify.loops.centring import Refused
from certify.loops.loop import Loop
from certify.poly.polynomial import Polynomial

__all__ = ["check_claim", "level_set_faces"]

_OUTPUT_TOL = 1e-12


def check_claim(loop: Loop) -> None:
    """Obligations 4-6 of the module docstring; raises :class:`Refused` with the reason."""
    region, plant = loop.region, loop.plant
    if region.equalities:
        labels = [lab or "equality" for lab in region.equality_labels]
        raise Refused(
            f"the region has equalities {labels}: the decrease would be proved only on "
            "that manifold, and its invariance under the loop is not proved; certify on a "
            "full-dimensional region (a box and inequalities)")
    if plant.equalities:
        raise Refused(
            f"the plant has equalities {[str(e) for e in plant.equalities]}: the decrease "
            "would be proved only on that manifold, and its invariance under the loop is not "
            "proved; eliminate the dependent states (or recast sin/cos, whose relation "
            "holds by construction)")
    z_star = {s: Fraction(plant.equilibrium[s]) for s in plant.states}
    for g, lab in zip(region.inequalities, region.inequality_labels, strict=True):
        value = _exact_value(g, z_star)
        if not value > 0:
            raise Refused(
                f"the equilibrium {plant.equilibrium} is not strictly inside the region "
                f"inequality {lab or g} (its value there is {float(value):.6g}); asymptotic "
                "stability needs the decrease on a neighbourhood of the equilibrium")
    for o, u_star in zip(loop.S.output_vars, plant.input_equilibrium, strict=True):
        u = loop.center.get(o, 0.0)
        if abs(u - u_star) > _OUTPUT_TOL * max(1.0, abs(u_star)):
            raise Refused(
                f"the controller's output at the equilibrium {plant.equilibrium} is "
                f"{u:.6g} (after the plant's saturation), not the equilibrium input "
                f"{u_star:.6g}, so the equilibrium is not one of the loop; make the network "
                "output the equilibrium input there (e.g. zero its output bias for an "
                "equilibrium at the origin) or give the Plant the matching "
                "input_equilibrium=")


def level_set_faces(loop: Loop) -> list[tuple[Polynomial, str]]:
    """The sets the level-set program keeps {V ≤ γ} inside (obligations 1 and 2), centred:
    the face pair (z_i − lo_i)(hi_i − z_i) ≥ 0 of every state and every region inequality,
    none dropped."""
    faces = []
    for s in loop.plant.states:
        lo, hi = loop.box[s]
        c = loop.center[s]
        z = Polynomial.variable(s)
        faces.append(((z - (lo - c)) * ((hi - c) - z), f"box of {s}"))
    faces += [(g, f"region {lab}") for g, lab in loop.region_ineqs]
    return faces


def _exact_value(g: Polynomial, point: dict[str, Fraction]) -> Fraction:
    """g at ``point`` in exact rationals (g's float coefficients read exactly)."""
    total = Fraction(0)
    for row, c in zip(g.exponents.tolist(), g.coeffs.tolist(), strict=True):
        term = Fraction(c)
        for v, e in zip(g.vars, row, strict=True):
            if e:
                term *= point[v] ** e
        total += term
    return total
