"""The level-set form of a region of attraction for a polynomial closed loop with a fixed
quadratic V (docs/certify.md, "The level-set form"; the form of Drake's
``RegionOfAttraction`` and SOSTOOLS): maximise ρ with

    (zᵀz)^d (V − ρ) + λ(z) V̇(z)  SOS,  λ free,

which says V ≥ ρ wherever V̇ = 0 and z ≠ 0. So V̇ has no zero on {V < ρ} \\ {0}, which is
connected (an ellipsoid less its centre, n ≥ 2; two intervals for n = 1, each checked), and
V̇ < 0 at one exactly evaluated point of each part gives V̇ < 0 on all of it: {V ≤ γ}, γ < ρ,
is a region of attraction (Lyapunov's theorem, paper eq. (sosroa)). γ is also capped so
that the ellipsoid lies inside the region's box, so the claim {V ≤ γ} ∩ box is {V ≤ γ}.

It applies when the closed loop is polynomial with exact rational coefficients (a plant
polynomial in states and inputs, no parameters or saturation; a controller of linear layers)
and V is a positive definite quadratic form; :func:`level_form` says why not otherwise, and
refinement's cells are the fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp
from torch import nn

from certify.poly.polynomial import Polynomial
from certify.poly.rounding import is_float, round_down
from certify.roa.refine.affine_piece import piece_or_reason
from certify.roa.refine.cell_bounds import quadratic_matrix
from certify.roa.refine.expressions import ExactPolynomial, exact_floats
from certify.roa.refine.local import _inverse_diagonal
from certify.sos import SOSProgram

__all__ = ["LevelSetProof", "closed_loop", "ellipsoid_inside", "ellipsoid_volume", "level_form"]


def _linear_controller(model: nn.Module, plant: Any) -> tuple[tuple[Fraction, ...], ...] | str:
    """The controller u = K z as exact rationals (its affine piece,
    :func:`certify.roa.refine.affine_piece.affine_piece`, with no face and u(0) = 0), or why
    it is not a linear map."""
    piece = piece_or_reason(model, plant)
    if isinstance(piece, str):
        return piece
    if piece.faces:
        return f"the controller is piecewise linear ({piece.faces[0][2]}), not linear"
    if any(piece.c):
        return "the controller's output at the origin is not 0 (its biases)"
    return piece.K


def closed_loop(model: nn.Module, plant: Any) -> list[ExactPolynomial] | str:
    """ż = f(z, K z) as exact polynomials over the states, or why the loop is not one."""
    if plant.time != "continuous":
        return "the plant is in discrete time"
    if plant.parameters or plant.input_saturation is not None:
        return "the plant has parameters or an input saturation"
    K = _linear_controller(model, plant)
    if isinstance(K, str):
        return K
    zs = [sp.Symbol(s) for s in plant.states]
    u = {sp.Symbol(v): sum((sp.Rational(c.numerator, c.denominator) * z
                            for c, z in zip(row, zs, strict=True)), sp.Integer(0))
         for v, row in zip(plant.inputs, K, strict=True)}
    out = []
    for s, e in zip(plant.states, plant.dynamics, strict=True):
        try:
            p = sp.Poly(sp.expand(exact_floats(sp.sympify(e)).subs(u)), *zs, domain="QQ")
        except (sp.PolynomialError, sp.polys.polyerrors.CoercionFailed):
            return f"the dynamics of {s!r} are not a polynomial with rational coefficients"
        out.append(ExactPolynomial.from_dict(plant.states, {
            m: Fraction(int(c.p), int(c.q)) for m, c in p.terms()}))
    return out


def _lie(V: ExactPolynomial, f: list[ExactPolynomial]) -> ExactPolynomial:
    terms: dict[tuple[int, ...], Fraction] = {}
    for i, fi in enumerate(f):
        for a, c in V.derivative(i).terms:
            for b, d in fi.terms:
                m = tuple(x + y for x, y in zip(a, b, strict=True))
                terms[m] = terms.get(m, Fraction(0)) + c * d
    return ExactPolynomial.from_dict(V.vars, terms)


def _value(p: ExactPolynomial, z: list[Fraction]) -> Fraction:
    out = Fraction(0)
    for a, c in p.terms:
        t = c
        for x, k in zip(z, a, strict=True):
            t *= x ** k
        out += t
    return out


def _as_float(p: ExactPolynomial) -> Polynomial | None:
    """``p`` as a float :class:`Polynomial`, None unless every coefficient is a float64."""
    if not all(is_float(c) for _, c in p.terms):  # (past the float range too)
        return None
    if not p.terms:
        return Polynomial.zero(p.vars)
    return Polynomial.from_terms(p.vars, [a for a, _ in p.terms], [float(c) for _, c in p.terms])


def _decreases_near_origin(V: ExactPolynomial, vdot: ExactPolynomial, rho: float,
                           inv: list[Fraction]) -> bool:
    """V̇ < 0, exactly, at ±t·e₁ inside {V < ρ} (one point per part of {V < ρ} \\ {0})."""
    n = len(V.vars)
    t = Fraction(1)
    while _value(V, [t] + [Fraction(0)] * (n - 1)) >= Fraction(rho) / 4:
        t /= 2
    pts = [[t] + [Fraction(0)] * (n - 1)]
    if n == 1:
        pts.append([-t])
    return all(_value(vdot, z) < 0 for z in pts)


def level_form(model: nn.Module, plant: Any, V: ExactPolynomial,
               box: dict[str, tuple[float, float]], solver: str = "auto"
               ) -> tuple[float, Any] | str:
    """(γ, the validated solution) of the module docstring's program, or why it gives no
    region: not applicable, not validated, or ρ ≤ 0."""
    f = closed_loop(model, plant)
    if isinstance(f, str):
        return f
    P = quadratic_matrix(V)
    inv = None if P is None else _inverse_diagonal(P)
    if inv is None:
        return "V is not a positive definite quadratic form"
    vdot = _lie(V, f)
    Vf, Df = _as_float(V), _as_float(vdot)
    if Vf is None or Df is None:
        return "V or V̇ has coefficients that are not float64 numbers"
    states = tuple(plant.states)
    lam_degree = 2 if Df.degree % 2 == 0 else 1
    d = (lam_degree + Df.degree - 2) // 2
    prog = SOSProgram(states)
    rho = prog.scalar("rho")
    lam = prog.poly(states, lam_degree)
    z = [Polynomial.variable(s) for s in states]
    norm = sum((x * x for x in z), start=Polynomial.zero())
    prog.add_sos(norm ** d * (Vf - rho) + lam * Df, label="V̇ ≠ 0 on {V < ρ}")
    prog.maximize(rho)
    sol = prog.solve(solver=solver)
    if not sol.validated or sol.validated_bound is None or not sol.validated_bound > 0:
        return (f"the level-set program was not validated ({sol.status}: "
                f"{sol.validation.reason if sol.validation else 'no validation'})")
    r = float(sol.validated_bound)
    if not _decreases_near_origin(V, vdot, r, inv):
        return "V̇ is not negative next to the equilibrium"
    room = [min(-box[s][0], box[s][1]) for s in states]
    g_box = min(round_down(Fraction(b) ** 2 / q) for b, q in zip(room, inv, strict=True))
    gamma = min(float(g_box), float(round_down(Fraction(r) * Fraction(1 - 2 ** -30))))
    return gamma, sol


def ellipsoid_inside(V: Any, gamma: float, box: dict[str, tuple[float, float]]) -> bool:
    """Whether V is a positive definite quadratic form over the box's states with {V ≤ γ}
    inside the box, exactly (γ ≤ bᵢ²/(P⁻¹)ᵢᵢ, bᵢ the room of state i on either side)."""
    P = quadratic_matrix(V) if isinstance(V, ExactPolynomial) else None
    inv = None if P is None else _inverse_diagonal(P)
    if inv is None:
        return False
    room = [min(-Fraction(box[s][0]), Fraction(box[s][1])) for s in V.vars]
    return all(b > 0 and Fraction(gamma) * q <= b * b for b, q in zip(room, inv, strict=True))


def ellipsoid_volume(V: ExactPolynomial, gamma: float) -> float:
    """The volume of {zᵀPz ≤ γ}: that of the unit ball times γ^{n/2}/√det P (the area
    πγ/√det P in two states)."""
    P = np.array([[float(c) for c in row] for row in quadratic_matrix(V)])
    n = len(P)
    return float(math.pi ** (n / 2) / math.gamma(n / 2 + 1) * gamma ** (n / 2)
                 / math.sqrt(np.linalg.det(P)))


@dataclass
class LevelSetProof:
    """A level-set region of attraction (module docstring): V, γ and the region's box;
    :meth:`verify` solves the program again from the plant and controller."""

    V: ExactPolynomial
    gamma: float
    region_box: dict[str, tuple[float, float]]

    def polynomial(self) -> Polynomial:
        p = _as_float(self.V)
        if p is None:
            raise ValueError("the proof's V has coefficients that are not float64 numbers")
        return p

    def size(self) -> float:
        """The area (volume) the certificate reports: that of the ellipsoid {V ≤ γ}, which
        the proof places inside the region's box."""
        return ellipsoid_volume(self.V, self.gamma)

    def verify(self, model: nn.Module, plant: Any) -> tuple[bool, str]:
        got = level_form(model, plant, self.V, self.region_box)
        if isinstance(got, str):
            return False, got
        if got[0] < self.gamma:
            return False, f"the level re-proved is γ = {got[0]:.6g} < the claimed {self.gamma}"
        return True, f"level-set program re-solved and validated (γ ≥ {self.gamma:.6g})"

    def plot_cells(self, ax: Any) -> list[Any]:
        return []

    def to_json(self) -> dict[str, Any]:
        return {"kind": "level set", "V": self.V.to_json(), "gamma": self.gamma.hex(),
                "region_box": {k: [a.hex(), b.hex()] for k, (a, b) in self.region_box.items()}}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> LevelSetProof:
        h = float.fromhex
        return cls(ExactPolynomial.from_json(d["V"]), h(d["gamma"]),
                   {k: (h(a), h(b)) for k, (a, b) in d["region_box"].items()})
