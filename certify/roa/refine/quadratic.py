"""A quadratic candidate V for refinement in three states or more: the linearisation's
Lyapunov function with a shifted decay rate, chosen by its sampled decrease region
(docs/certify.md, "Refinement").

The local certificate's V_loc solves AᵀPA − P = −I (continuous: AᵀP + PA = −I): its
decrease is |x|², which next to V's largest eigenvalue can be a tiny fraction of V, so
the nonlinear terms overwhelm it close to the equilibrium. The shifted forms ask for a
decay rate: (A/√(1 − a))ᵀP(A/√(1 − a)) − P = −I, i.e. AᵀPA − (1 − a)P ≺ 0 (continuous:
(A + aσI)ᵀP + P(A + aσI) = −I), a a fraction of the stability margin (1 − ρ(A)² or σ =
−max Re λ(A)). Each is scored by the volume of {V ≤ γ_s} ∩ box, γ_s the least V at a
sampled state where V does not decrease (by the cell bounds at points); the best form is
returned when it beats V_loc's. Heuristic only: whatever V it returns is then proved
cell by cell.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

from certify.bounds.batched import Enclosure
from certify.roa.refine.cell_bounds import LoopBounds, positive_quadratic
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["SHIFTS", "shifted_quadratic"]

SHIFTS = (0.2, 0.4, 0.6, 0.8)  # the fractions a of the stability margin tried


def _form(P: np.ndarray, states: tuple[str, ...]) -> ExactPolynomial | None:
    """xᵀPx with P's entries rounded to the floats of nearby 2²⁰-denominator rationals (so
    the claim {V ≤ γ} in floats is the proved set), or None unless positive definite."""
    n = len(P)
    P = 0.5 * (P + P.T) / np.max(np.abs(np.diag(P)))
    terms = {}
    for i in range(n):
        for j in range(i, n):
            a = tuple(int(k == i) + int(k == j) for k in range(n))
            c = Fraction(float(Fraction(P[i, j]).limit_denominator(2 ** 20)))  # a float
            terms[a] = c * (1 if i == j else 2)
    V = ExactPolynomial.from_dict(states, terms)
    return V if positive_quadratic(V) else None


def _score(model, plant, V: ExactPolynomial, box: dict[str, tuple[float, float]],
           z: np.ndarray, uniform: np.ndarray, eps: float) -> float:
    """The share of ``uniform`` samples in {V ≤ γ_s}, γ_s the least V at a state of ``z``
    where the bounds at points do not show V decreasing (and, in discrete time, the
    successor inside the box)."""
    bounds = LoopBounds(model, plant, V, box, None, 0.0, {})
    b = bounds((z, z))
    fails = (b.dv_hi > -eps) | ~b.plus_ok
    level = float(b.v_lo[fails].min()) if fails.any() else np.inf
    v = bounds((uniform, uniform)).v_hi
    return float(np.mean(v <= level))


def shifted_quadratic(model, plant, box: dict[str, tuple[float, float]],
                      V_loc: ExactPolynomial, n: int = 20_000, seed: int = 0,
                      eps: float = 1e-9) -> ExactPolynomial | None:
    """The shifted quadratic form (module docstring) of the largest sampled decrease region
    among :data:`SHIFTS`, if larger than V_loc's; else None."""
    states = tuple(plant.states)
    d = len(states)
    lo = np.array([box[s][0] for s in states])
    hi = np.array([box[s][1] for s in states])
    probe = LoopBounds(model, plant, ExactPolynomial.from_dict(states, {}), box, None, 0.0, {})
    zero = np.zeros((1, d))
    _, _, _, h = probe._pipeline(Enclosure.boxes(zero, zero))
    J = np.stack([0.5 * (h[i].glo[0] + h[i].ghi[0]) for i in range(d)])
    rng = np.random.default_rng(seed)
    scale = 2.0 ** -np.repeat(np.arange(6), -(-n // 6))[:n, None]
    z = np.clip(rng.uniform(lo, hi, (n, d)) * scale, lo, hi)  # dense near the equilibrium
    uniform = rng.uniform(lo, hi, (n, d))
    best, best_V = _score(model, plant, V_loc, box, z, uniform, eps), None
    for a in SHIFTS:
        try:
            if plant.time == "discrete":
                A = J + np.eye(d)
                rho = float(np.max(np.abs(np.linalg.eigvals(A))))
                if not rho < 1:
                    return None
                s = np.sqrt(1 - a * (1 - rho ** 2))
                P = solve_discrete_lyapunov((A / s).T, np.eye(d))
            else:
                sigma = -float(np.max(np.linalg.eigvals(J).real))
                if not sigma > 0:
                    return None
                P = solve_continuous_lyapunov((J + a * sigma * np.eye(d)).T, -np.eye(d))
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.all(np.isfinite(P)):
            continue
        V = _form(P, states)
        if V is None:
            continue
        got = _score(model, plant, V, box, z, uniform, eps)
        if got > best:
            best, best_V = got, V
    return best_V
