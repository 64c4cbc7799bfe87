"""Positivstellensatz conditions (eq. (psatz)) whose multipliers vanish at the equilibrium.

A condition such as ``−∇V·(f·D + g·N) − α‖ξ‖² ≥ 0`` on ``{d ≥ 0}`` vanishes to second order
at ``ξ = 0`` where ``d(0) > 0``; every SOS multiplier ``s`` of ``d`` must then vanish there
too, so a Gram matrix over a basis containing 1 is singular and cannot be validated in
floating point. With ``vanish=True`` the multipliers of such ``d`` have bases of monomials
of degree ``≥ 1`` in the states (any degree in the auxiliary variables), which makes
``s(0) = 0`` exact and leaves the Gram matrices free to be strictly positive definite. An
inequality that itself vanishes at the equilibrium (no constant term, e.g. the sector of a
Taylor remainder, ``(r − aθ)(bθ − r) ≥ 0``) keeps the full basis: its constant multiplier
is what matches the condition's terms in the remainder. The basis only decides what can
be found; any multiplier gives a valid Positivstellensatz.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from certify.poly.polynomial import LinearConstraint, PolyExpr
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities
from certify.sos import SOSProgram
from certify.sos.gram import all_monomials

__all__ = ["bound_coefficients", "nonneg"]


def nonneg(prog: SOSProgram, expr, on: SemialgebraicSet, states: tuple[str, ...],
           degree: int | None = None, vanish: bool = False, label: str | None = None):
    """``expr ≥ 0`` on ``on``: ``expr − Σ s_i g_i + Σ t_j h_j`` SOS, ``s_i`` SOS, ``t_j``
    free, every product of degree ``≤ degree`` (default: the largest, rounded up to even)."""
    e = prog._expr(expr)
    gs = list(on.inequalities) + box_inequalities(dict(on.boxes))
    hs = list(on.equalities)
    names = tuple(dict.fromkeys((*on.variables, *_used(e))))
    d = max([e.degree] + [g.degree for g in gs] + [h.degree for h in hs])
    d = int(degree) if degree is not None else d + d % 2
    in_states = np.array([v in states for v in names])
    total = e
    for g in gs:
        k = max(0, d - g.degree) // 2
        basis = all_monomials(len(names), k)
        if vanish and _constant(g) != 0.0:
            basis = basis[basis[:, in_states].sum(axis=1) >= 1]
        if len(basis):
            total = total - prog.sos_poly(names, monomials=basis) * g
    for h in hs:
        total = total + prog.poly(names, max(0, d - h.degree)) * h
    return prog.add_sos(total, label=label)


def _constant(g) -> float:
    """The constant coefficient of the data polynomial ``g``."""
    if not g.n_terms:
        return 0.0
    return float(g.coeffs[~g.exponents.any(axis=1)].sum())


def _used(e) -> tuple[str, ...]:
    if not e.n_terms:
        return ()
    return tuple(v for v, u in zip(e.vars, e.exponents.any(axis=0), strict=True) if u)


def bound_coefficients(prog: SOSProgram, p: PolyExpr, bound: float) -> None:
    """``|c| ≤ bound`` for every unknown coefficient of ``p``."""
    if not isinstance(p, PolyExpr):
        return
    m = p.matrix.tocsr()
    unknown = m[:, 1:]
    rows = unknown[np.diff(unknown.indptr) > 0]
    if not rows.shape[0]:
        return
    const = sp.csr_matrix((np.full(rows.shape[0], bound), (np.arange(rows.shape[0]),
                                                           np.zeros(rows.shape[0], int))),
                          shape=(rows.shape[0], 1))
    for sign in (1.0, -1.0):
        block = sp.hstack([const, -sign * rows], format="csr")
        for r in range(block.shape[0]):
            prog.add(LinearConstraint(block[r], ">="))
