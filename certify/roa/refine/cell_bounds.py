"""Rigorous bounds of the annulus argument's quantities on a batch of cells (boxes of user
states), all at once in numpy (docs/certify.md, "Refinement"):

- the range of V (x = z − z*) on the cell; for a positive definite quadratic V also
  V ≥ max(0, V(c) + ∇V(c)·(x − c)) (convexity), which the interval forms miss for a
  strongly correlated V (large cells would otherwise get V's lower bound negative);
- an upper bound of the decrease: ΔV = V(F(z, π(z))) − V(z) in discrete time, evaluated
  as W(x, h) = V(x + h) − V(x) with the increment h = F(z, u) − z simplified symbolically
  (so V's large values never cancel in floats), or ∇V·f(z, π(z)) in continuous time; for
  a positive definite quadratic V = xᵀPx in discrete time also split at the linearisation
  A (F(x) = Ax + ρ(x)) as ΔV = xᵀ(AᵀPA − P)x + W(Ax, ρ), the quadratic bounded by
  concavity when AᵀPA − P ≺ 0 and W with ρ's mean-value enclosure — the large, nearly
  cancelling terms of W(x, h) are then exact, and only the nonlinear remainder ρ is
  enclosed;
- discrete time: whether the successor z⁺ = z + h stays in the region's box;
- whether the cell lies in the local certificate's set {V_loc ≤ γ_loc} ∩ box_loc.

The network, the saturation and the plant (sin, cos and exp included: their ranges are
taken on each cell, no recast) are enclosed with values and gradients
(:mod:`certify.bounds.batched`), and each bound is the better of the interval bound and the
mean-value form around the cell's centre.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy as sp
from torch import nn

from certify.bounds.batched import _EPS, Enclosure, dn, imul, network_enclosure, up
from certify.loops.faces import open_sides
from certify.poly.rounding import round_down, round_up
from certify.roa.refine.expressions import ExactPolynomial, compile_expression, run_tape
from certify.sos.check.exact import is_positive_definite

__all__ = ["CellBounds", "LoopBounds", "inner_cube", "inner_level", "positive_quadratic",
           "quadratic_matrix"]


def quadratic_matrix(V: ExactPolynomial) -> list[list[Fraction]] | None:
    """P with V = xᵀPx (exact), or None unless V is a quadratic form."""
    if not isinstance(V, ExactPolynomial) or any(sum(a) != 2 for a, _ in V.terms):
        return None
    n = len(V.vars)
    P = [[Fraction(0)] * n for _ in range(n)]
    for a, c in V.terms:
        i, j = [k for k in range(n) for _ in range(a[k])]
        P[i][j] = P[j][i] = c if i == j else c / 2
    return P


def _form(M: list[list[Fraction]], vars: tuple[str, ...]) -> ExactPolynomial:
    n = len(M)
    terms = {}
    for i in range(n):
        for j in range(i, n):
            terms[tuple(int(k == i) + int(k == j) for k in range(n))] = \
                M[i][j] * (1 if i == j else 2)
    return ExactPolynomial.from_dict(vars, terms)


def positive_quadratic(V: ExactPolynomial) -> bool:
    """V = xᵀPx with P positive definite, exactly."""
    P = quadratic_matrix(V)
    return P is not None and is_positive_definite(P)


@dataclass
class CellBounds:
    """Per cell (arrays of length N): ``v_lo``/``v_hi`` the range of V; ``dv_hi`` an upper
    bound of the decrease; ``plus_ok`` the successor stays in the region (always True in
    continuous time); ``loc_ok`` the cell's part in {V ≤ γ₀} lies in the local
    certificate's set L (the whole cell does; or {V ≤ inner} ⊂ L for a level ``inner`` of
    :func:`inner_level`: then every cell, with Theorem A's γ₀ ≤ inner; or {V ≤ inner} ∩ C
    ⊂ L for the cube C of :func:`inner_cube`: every cell in C, with γ₀ ≤ inner); ``axis`` the
    side whose width contributes most to the decrease bound (where to split)."""

    v_lo: np.ndarray
    v_hi: np.ndarray
    dv_hi: np.ndarray
    plus_ok: np.ndarray
    loc_ok: np.ndarray
    axis: np.ndarray

    def intersect(self, parent: CellBounds) -> CellBounds:
        """Bounds of sub-cells, tightened by those of the cells that contain them."""
        return CellBounds(np.maximum(self.v_lo, parent.v_lo), np.minimum(self.v_hi, parent.v_hi),
                          np.minimum(self.dv_hi, parent.dv_hi), self.plus_ok | parent.plus_ok,
                          self.loc_ok | parent.loc_ok, self.axis)

    @staticmethod
    def concat(parts: list[CellBounds]) -> CellBounds:
        return CellBounds(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                            ("v_lo", "v_hi", "dv_hi", "plus_ok", "loc_ok", "axis")))

    def take(self, idx: np.ndarray) -> CellBounds:
        return CellBounds(*(getattr(self, f)[idx] for f in
                            ("v_lo", "v_hi", "dv_hi", "plus_ok", "loc_ok", "axis")))


def inner_level(V: ExactPolynomial, V_loc: ExactPolynomial | None, gamma_loc: float
                ) -> float | None:
    """A level g with {V ≤ g} ⊂ {V_loc ≤ γ_loc} (L's ellipsoid), exactly: γ_loc when V is
    V_loc; γ_loc/λ̄ when both are positive definite quadratic forms and λ̄V − V_loc is
    positive semidefinite (checked in rationals: V_loc ≤ λ̄V); else None."""
    if V_loc is None or not gamma_loc > 0:
        return None
    if V == V_loc:
        return gamma_loc
    if not (positive_quadratic(V) and positive_quadratic(V_loc)):
        return None
    lam_q = _ratio(V, V_loc, Fraction)
    return None if lam_q is None else float(round_down(Fraction(gamma_loc) / lam_q))


def _ratio(V: ExactPolynomial, V_loc: ExactPolynomial, exact) -> Fraction | None:
    """λ̄ = ``exact``(the largest eigenvalue of P⁻¹Q, a little above) for V = xᵀPx and V_loc =
    xᵀQx positive definite, when λ̄V − V_loc is positive definite in rationals (V_loc ≤ λ̄V);
    else None."""
    P, Q = (np.array([[float(v) for v in row] for row in quadratic_matrix(U)])
            for U in (V, V_loc))
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(P, Q)).real)) * (1 + 1e-6)
    if not (np.isfinite(lam) and lam > 0):
        return None
    lam_q = exact(lam)
    gap = {a: lam_q * c for a, c in V.terms}
    for a, c in V_loc.terms:
        gap[a] = gap.get(a, Fraction(0)) - c
    return lam_q if positive_quadratic(ExactPolynomial.from_dict(V.vars, gap)) else None


def _dyadic_up(x: float, bits: int = 12) -> Fraction:
    """A dyadic rational ≥ x > 0 with ``bits`` significant bits: the same on every machine
    for a nearby x, so a re-check recomputes the same level."""
    m, e = math.frexp(x)
    return Fraction(math.ceil(m * 2 ** bits)) * Fraction(2) ** (e - bits)


def _dyadic_down(x: float, bits: int = 12) -> Fraction:
    m, e = math.frexp(x)
    return Fraction(math.floor(m * 2 ** bits)) * Fraction(2) ** (e - bits)


def inner_cube(V: ExactPolynomial, V_loc: ExactPolynomial | None, gamma_loc: float
               ) -> tuple[float, list[Fraction]] | None:
    """For V = V₂ + H (V₂ its quadratic part, positive definite; H of degrees ≥ 3) a level g
    and half sides ρ of a cube C = {|xᵢ| ≤ ρᵢ} with {x ∈ C : V(x) ≤ g} ⊂ {V_loc ≤ γ_loc},
    exactly; else None. On C, with yᵢ = xᵢ/ρᵢ ∈ [−1, 1]: |H(x)| ≤ Σ|h_α|ρ^α ‖y‖_∞^|α| ≤
    K‖y‖² and V₂(x) ≥ μ‖y‖² (μ ≤ λ_min(DP₂D), D = diag ρ), so V ≥ (1 − K/μ)V₂; with
    V_loc ≤ λ̄V₂ (λ̄V₂ − V_loc positive semidefinite), V ≤ g = (1 − K/μ)γ_loc/λ̄ gives
    V_loc ≤ γ_loc. The cube is twice (or 1.5, 1.25 times) the extent of {V₂ ≤ γ_loc/λ̄},
    so that {V ≤ g} lies well inside it; the cells show V > g off C."""
    if V_loc is None or not gamma_loc > 0 or not isinstance(V, ExactPolynomial) or \
            not positive_quadratic(V_loc) or any(sum(a) < 2 for a, _ in V.terms):
        return None
    V2 = ExactPolynomial.from_dict(V.vars, {a: c for a, c in V.terms if sum(a) == 2})
    if not positive_quadratic(V2):
        return None
    lam_q = _ratio(V2, V_loc, _dyadic_up)
    if lam_q is None:
        return None
    g2 = Fraction(gamma_loc) / lam_q  # {V₂ ≤ g2} ⊂ {V_loc ≤ γ_loc}
    P2 = quadratic_matrix(V2)
    P = np.array([[float(v) for v in row] for row in P2])
    extent = np.sqrt(float(g2) * np.diag(np.linalg.inv(P)))
    n = len(V.vars)
    for factor in (2.0, 1.5, 1.25):
        rho = [_dyadic_up(factor * e) for e in extent]
        M = [[P2[i][j] * rho[i] * rho[j] for j in range(n)] for i in range(n)]
        mu = float(np.min(np.linalg.eigvalsh(np.array([[float(v) for v in r] for r in M]))))
        if not mu > 0:
            continue
        mu_q = _dyadic_down(mu * (1 - 1e-6))
        if not is_positive_definite([[M[i][j] - (mu_q if i == j else 0) for j in range(n)]
                                     for i in range(n)]):
            continue
        K = Fraction(0)
        for a, c in V.terms:
            if sum(a) >= 3:
                K += abs(c) * functools.reduce(operator.mul, (r ** k for r, k in
                                                              zip(rho, a, strict=True)))
        delta = K / mu_q
        if delta < Fraction(1, 2):
            return round_down((1 - delta) * g2), rho
    return None


class LoopBounds:
    """The closed loop ``plant`` + ``model`` with a fixed V (over x = z − z*, exact
    coefficients) and the local certificate ({V_loc ≤ γ_loc} ∩ ``local_box``, V_loc over
    x as well), ready to bound cells. Picklable (for process pools and Dask)."""

    def __init__(self, model: nn.Module, plant, V: ExactPolynomial,
                 region_box: dict[str, tuple[float, float]], V_loc: ExactPolynomial | None,
                 gamma_loc: float, local_box: dict[str, tuple[float, float]]):
        self.model = model
        self.states = tuple(plant.states)
        self.time = plant.time
        self.sides = open_sides(plant, region_box)  # faces where Theorem A needs V > γ
        self.z_star = np.array([plant.equilibrium[s] for s in self.states])
        self.saturation = plant.input_saturation
        names = self.states + tuple(plant.inputs)
        syms = [sp.Symbol(s) for s in self.states]
        if plant.time == "discrete":
            incr = [sp.expand(f - z) for f, z in zip(plant.dynamics, syms, strict=True)]
            self.W = V.increment()
        else:
            incr = list(plant.dynamics)
            self.W = V.lie()
        exact = isinstance(V, ExactPolynomial)  # a user's module V has its own increment
        self.grad_V = [V.derivative(i) for i in range(len(self.states))] if exact and \
            plant.time == "continuous" else None
        self.composed = exact
        self.tapes = [compile_expression(e, names, plant.parameters) for e in incr]
        self.V = V
        self.convex = positive_quadratic(V)
        self.V_loc = V_loc
        self.inner = inner_level(V, V_loc, float(gamma_loc))  # {V ≤ inner} ⊂ L's ellipsoid
        self.inner_lo = self.inner_hi = None  # or {V ≤ inner} ∩ C ⊂ L, C = [inner_lo, inner_hi]
        nested = inner_cube(V, V_loc, float(gamma_loc)) if self.inner is None else None
        if nested is not None:
            self.inner, rho = nested
            zq = [Fraction(float(v)) for v in self.z_star]
            self.inner_lo = np.array([round_up(z - r) for z, r in zip(zq, rho, strict=True)])
            self.inner_hi = np.array([round_down(z + r) for z, r in zip(zq, rho, strict=True)])
        self.split = None  # (A, xᵀ(AᵀPA − P)x) of the split decrease (module docstring)
        if self.convex and plant.time == "discrete":
            self.split = self._linear_split()
        self.lie_split = None  # (A, ∇V·Ax) of the split Lie derivative (module docstring)
        if exact and plant.time == "continuous":
            self.lie_split = self._lie_linear()
        self.gamma_loc = float(gamma_loc)
        self.region_lo = np.array([region_box[s][0] for s in self.states])
        self.region_hi = np.array([region_box[s][1] for s in self.states])
        self.local_lo = np.array([local_box[s][0] for s in self.states]) if local_box else None
        self.local_hi = np.array([local_box[s][1] for s in self.states]) if local_box else None

    def _pipeline(self, z: Enclosure, at: tuple[list[Enclosure], list[Enclosure]] | None = None,
                  r: np.ndarray | None = None
                  ) -> tuple[Enclosure, Enclosure, Enclosure | None, list[Enclosure],
                             list[Enclosure]]:
        """V, the decrease, V_loc, the increment h (F − z, or f) and the inputs on ``z``;
        with the centres' inputs and increments ``at`` and the half widths ``r``, the values
        of the inputs and of h are narrowed by their mean-value forms (:func:`_narrow`)
        before V's decrease is enclosed."""
        n = len(self.states)
        x = [z[i] - z[i].constant_like(self.z_star[i], self.z_star[i]) for i in range(n)]
        v = self.V.enclose(x)
        u = network_enclosure(self.model, z)
        us = [u[j] for j in range(u.lo.shape[-1])]
        if self.saturation is not None:
            us = [e.clip(a, b) for e, (a, b) in zip(us, self.saturation, strict=True)]
        if at is not None:
            us = [_narrow(e, c, r) for e, c in zip(us, at[0], strict=True)]
        zs = [z[i] for i in range(n)]
        h = [run_tape(t, zs + us) for t in self.tapes]
        if at is not None:
            h = [_narrow(e, c, r) for e, c in zip(h, at[1], strict=True)]
        dv = self.W.enclose(x + h)
        if z.glo is not None and self.composed:  # cells, not centres: gradients matter
            dv = _meet(dv, self._decrease(x, h, v))
        vloc = self.V_loc.enclose(x) if self.V_loc is not None else None
        return v, dv, vloc, h, us

    def _decrease(self, x: list[Enclosure], h: list[Enclosure], v: Enclosure) -> Enclosure:
        """The decrease composed rather than expanded: V(x + h) − V(x), or Σᵢ ∂ᵢV(x)·hᵢ."""
        if self.time == "discrete":
            return self.V.enclose([a + b for a, b in zip(x, h, strict=True)]) - v
        parts = [d.enclose(x) * e for d, e in zip(self.grad_V, h, strict=True)]
        return functools.reduce(operator.add, parts)

    def _centred(self, zc: Enclosure) -> list[Enclosure]:
        """x = c − z* at the centres, with gradients (outward rounded)."""
        e = Enclosure.boxes(zc.lo, zc.hi)
        return [e[i] - e[i].constant_like(self.z_star[i], self.z_star[i])
                for i in range(len(self.states))]

    def _jacobian(self) -> np.ndarray:
        """The midpoint of ∂h (∂F − I in discrete time, ∂f in continuous) at the
        equilibrium, in floats."""
        zero = self.z_star[None]
        _, _, _, h, _ = self._pipeline(Enclosure.boxes(zero, zero))
        return np.stack([0.5 * (e.glo[0] + e.ghi[0]) for e in h])

    def _linear_split(self) -> tuple[np.ndarray, ExactPolynomial] | None:
        """A = I + (the midpoint of ∂h at the equilibrium) in floats and the quadratic
        q = xᵀ(AᵀPA − P)x in exact rationals, when q is negative definite; else None."""
        n = len(self.states)
        A = np.eye(n) + self._jacobian()
        if not np.all(np.isfinite(A)):
            return None
        P = quadratic_matrix(self.V)
        Aq = [[Fraction(float(v)) for v in row] for row in A]
        PA = [[sum(P[i][k] * Aq[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
        M = [[sum(Aq[k][i] * PA[k][j] for k in range(n)) - P[i][j] for j in range(n)]
             for i in range(n)]
        q = _form(M, self.V.vars)
        if not positive_quadratic(_form([[-v for v in row] for row in M], self.V.vars)):
            return None
        return A, q

    def _lie_linear(self) -> tuple[np.ndarray, ExactPolynomial] | None:
        """A = the midpoint of ∂f at the equilibrium (floats) and q = ∇V·Ax in exact
        rationals; None where A is not finite."""
        n = len(self.states)
        A = self._jacobian()
        if not np.all(np.isfinite(A)):
            return None
        q: dict[tuple[int, ...], Fraction] = {}
        for i, d in enumerate(self.grad_V):
            for j in range(n):
                if A[i, j] != 0.0:
                    a_ij = Fraction(float(A[i, j]))
                    for a, c in d.terms:
                        b = a[:j] + (a[j] + 1,) + a[j + 1:]
                        q[b] = q.get(b, Fraction(0)) + c * a_ij
        return A, ExactPolynomial.from_dict(self.V.vars, q)

    def _split_lie(self, x: list[Enclosure], xc: list[Enclosure], h: list[Enclosure],
                   hc: list[Enclosure], r: np.ndarray) -> np.ndarray:
        """The upper bound of ∇V·f = q(x) + ∇V(x)·ρ(x), ρ = f − Ax, on the cells (module
        docstring): q by its Taylor form about the centres (its quadratic part, which
        dominates near the equilibrium, without the widths of the network's gradients),
        ρ by its mean-value form (∂ρ = ∂f − A is small there), ∇V by its Taylor form."""
        A, q = self.lie_split
        n = len(self.states)

        def rho(xx: list[Enclosure], hh: list[Enclosure]) -> list[Enclosure]:
            out = []
            for i in range(n):
                t = hh[i]
                for j in range(n):
                    if A[i, j] != 0.0:
                        t = t - xx[j].constant_like(A[i, j], A[i, j]) * xx[j]
                out.append(t)
            return out

        lo = np.stack([e.lo for e in x], axis=1)
        hi = np.stack([e.hi for e in x], axis=1)
        total = q.centred_range(lo, hi)[1]
        for e, ec, d in zip(rho(x, h), rho(xc, hc), self.grad_V, strict=True):
            plo, phi = e.lower(ec, r), e.upper(ec, r)
            dlo, dhi = d.centred_range(lo, hi)
            total = up(total + imul(dlo, dhi, plo, phi)[1])
        return total

    def _split_decrease(self, z: Enclosure, zc: Enclosure, h: list[Enclosure],
                        hc: list[Enclosure], r: np.ndarray) -> np.ndarray:
        """The upper bound of ΔV = q(x) + W(Ax, ρ), ρ = x + h − Ax, on the cells (module
        docstring): q ≤ q(c) + ∇q(c)·(x − c) (q concave), W by its mean-value form with ρ
        enclosed by its own (∂ρ = I + ∂h − A carries no cancelling terms)."""
        A, q = self.split
        n = len(self.states)

        def parts(e: Enclosure, hh: list[Enclosure]) -> tuple[list, list]:
            x = [e[i] - e[i].constant_like(self.z_star[i], self.z_star[i]) for i in range(n)]
            y = []
            for i in range(n):
                t = x[0].constant_like(0.0, 0.0)
                for j in range(n):
                    if A[i, j] != 0.0:
                        t = t + x[j].constant_like(A[i, j], A[i, j]) * x[j]
                y.append(t)
            return y, [x[i] + hh[i] - y[i] for i in range(n)]

        y, rho = parts(z, h)
        yc, rhoc = parts(zc, hc)
        rho = [Enclosure(np.maximum(e.lo, e.lower(ec, r)), np.minimum(e.hi, e.upper(ec, r)),
                         e.glo, e.ghi) for e, ec in zip(rho, rhoc, strict=True)]
        w = self.W.enclose(y + rho).upper(self.W.enclose(yc + rhoc), r)
        e = q.enclose(self._centred(zc))
        g = np.maximum(np.abs(e.glo), np.abs(e.ghi))
        q_hi = up(e.hi + up(np.sum(up(g * r), axis=-1) * (1 + 4 * _EPS)))
        return up(q_hi + w)

    def _plus_loc(self, lo: np.ndarray, hi: np.ndarray, plus: list[Enclosure],
                  vloc_hi: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``plus_ok`` and ``loc_ok`` of :class:`CellBounds` on the cells [lo, hi], with the
        successors' enclosures ``plus`` and an upper bound of V_loc."""
        plus_ok = np.ones(len(lo), dtype=bool)
        if self.time == "discrete":
            for i, p in enumerate(plus):
                plus_ok &= (p.lo >= self.region_lo[i]) & (p.hi <= self.region_hi[i])
        if vloc_hi is None:
            return plus_ok, np.zeros(len(lo), dtype=bool)
        if self.inner is not None and self.inner_lo is None:
            return plus_ok, np.ones(len(lo), dtype=bool)
        inside = np.all((lo >= self.local_lo) & (hi <= self.local_hi), axis=1)
        loc_ok = inside & (vloc_hi <= self.gamma_loc)
        if self.inner_lo is not None:  # a cell in C: its part in {V ≤ inner} lies in L
            loc_ok |= np.all((lo >= self.inner_lo) & (hi <= self.inner_hi), axis=1)
        return plus_ok, loc_ok

    def points(self, z: np.ndarray) -> CellBounds:
        """The bounds at the states ``z`` (N, n), cells of no width: the loop enclosed once,
        without gradients (the sampled caps of :func:`~certify.roa.refine.annulus.
        sampled_levels`)."""
        e = Enclosure.boxes(z, z, gradient=False)
        v, dv, vloc, h, _ = self._pipeline(e)
        plus_ok, loc_ok = self._plus_loc(z, z, [e[i] + h[i] for i in range(len(h))],
                                         None if vloc is None else vloc.hi)
        return CellBounds(v.lo, v.hi, dv.hi, plus_ok, loc_ok, np.zeros(len(z), dtype=np.int64))

    def __call__(self, cells: tuple[np.ndarray, np.ndarray]) -> CellBounds:
        lo, hi = cells
        if lo is hi or np.array_equal(lo, hi):
            return self.points(lo)
        c = 0.5 * (lo + hi)
        r = np.nextafter(np.maximum(hi - c, c - lo), np.inf)
        zc = Enclosure.boxes(c, c, gradient=False)
        vc, dvc, vlocc, hc, uc = self._pipeline(zc)
        z = Enclosure.boxes(lo, hi)
        v, dv, vloc, h, _ = self._pipeline(z, (uc, hc), r)
        g = np.maximum(np.abs(dv.glo), np.abs(dv.ghi)) * r
        plus_ok, loc_ok = self._plus_loc(lo, hi, [z[i] + h[i] for i in range(len(h))],
                                         None if vloc is None else vloc.upper(vlocc, r))
        v_lo, v_hi = v.lower(vc, r), v.upper(vc, r)
        x = [z[i] - z[i].constant_like(self.z_star[i], self.z_star[i])
             for i in range(len(self.states))]
        if self.composed and self.V.degree > 2:  # the Taylor form about the centres
            t_lo, t_hi = self.V.centred_range(np.stack([e.lo for e in x], axis=1),
                                              np.stack([e.hi for e in x], axis=1))
            v_lo, v_hi = np.maximum(v_lo, t_lo), np.minimum(v_hi, t_hi)
        if self.convex:  # V ≥ V(c) + ∇V(c)·(x − c) ≥ V(c) − Σ|∂ᵢV(c)| rᵢ, and V ≥ 0
            e = self.V.enclose(self._centred(zc))
            gc = np.maximum(np.abs(e.glo), np.abs(e.ghi))
            tangent = dn(e.lo - up(np.sum(up(gc * r), axis=-1) * (1 + 4 * _EPS)))
            v_lo = np.maximum(v_lo, np.maximum(tangent, 0.0))
        dv_hi = dv.upper(dvc, r)
        if self.split is not None:
            dv_hi = np.minimum(dv_hi, self._split_decrease(z, zc, h, hc, r))
        if self.lie_split is not None:
            xc = [zc[i] - zc[i].constant_like(self.z_star[i], self.z_star[i])
                  for i in range(len(self.states))]
            dv_hi = np.minimum(dv_hi, self._split_lie(x, xc, h, hc, r))
        return CellBounds(v_lo, v_hi, dv_hi, plus_ok, loc_ok, np.argmax(g, axis=1))


def _narrow(e: Enclosure, centre: Enclosure, r: np.ndarray) -> Enclosure:
    """``e`` (values and gradients on the cells) with its values intersected with the
    mean-value form around the centres (``centre``: the point enclosure there, ``r`` ≥ the
    half widths): every value on a cell lies in both, so the narrower values are as sound,
    and the products of V's decrease that multiply them by gradients are much tighter than
    with the interval values alone. The gradients are unchanged."""
    return Enclosure(e.lower(centre, r), e.upper(centre, r), e.glo, e.ghi)


def _meet(a: Enclosure, b: Enclosure) -> Enclosure:
    """Two enclosures of one function on the same cells, intersected (values and gradients):
    each holds every value and derivative, so both together do. For the decrease, ``a`` is
    W(x, h), whose values are tight but whose gradients add the widths of W's many terms, and
    ``b`` is V(x + h) − V(x) (discrete time), whose gradients ∇V(x + h)·(I + ∂h) − ∇V(x)
    are far narrower on small cells, or Σᵢ ∂ᵢV(x)·hᵢ with each ∂ᵢV enclosed whole
    (continuous time)."""
    return Enclosure(np.maximum(a.lo, b.lo), np.minimum(a.hi, b.hi), np.maximum(a.glo, b.glo),
                     np.minimum(a.ghi, b.ghi))


def evaluate_cells(bounds: LoopBounds, cells: tuple[np.ndarray, np.ndarray]) -> CellBounds:
    """Module-level entry for executors: ``bounds(cells)``."""
    return bounds(cells)
