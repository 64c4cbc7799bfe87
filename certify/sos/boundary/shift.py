"""One solve for a program with an objective (docs/sos.md, "Validated bounds"): every Gram
block is asked for ``Q = Q' + εI`` with ``Q' ⪰ 0``, a constant shift of the PSD cones'
right-hand side (no new variable, no new row). The interior-point optimum of the unshifted
program lies on the boundary of the PSD cone (``λ_min ≈ −10⁻⁸``, which no floating-point
check can prove); the shifted optimum has ``λ_min(Q) ≈ ε > 0`` and passes the ordinary
check. It is the optimum over a subset of the feasible set, so on the safe side of the
optimum, and at most ``ε·Σ_k tr(Z_k)`` from it (``Z_k`` the duals of the shifted blocks:
the optimum is convex in the shift and that is its slope at ``ε``); that bound must not
exceed :data:`SHIFT_COST` ``·(1 + |objective|)``. Where the shifted solve does not
validate (no strict interior, infeasible, too costly, or ``ε`` below the solver's
accuracy), :func:`certify.sos.solve.solve_program` takes the unshifted path."""

from __future__ import annotations

import dataclasses

import numpy as np

from certify.sos.compile import Conic

SHIFT = 2e-8  # ε = SHIFT·(1 + ‖b‖∞): a few times the interior-point feasibility tolerance
# (1e-8, relative), the error of λ_min(Q) at the solver's optimum; measured, docs/benchmarks.md
SHIFT_COST = 1e-5  # the most (relative) a shifted optimum may lie below the optimum; above
# it the unshifted path, whose first back-off costs 1e-7 (certify.sos.outcome.BACKOFF), runs
SHIFT_SOLVERS = ("clarabel", "qics")  # interior point: accurate enough for a margin of ε


def epsilon(conic: Conic) -> float:
    """The shift ``ε`` of ``conic``: :data:`SHIFT` relative to its right-hand side."""
    return SHIFT * (1.0 + float(np.abs(conic.b).max(initial=0.0)))


def shifted(conic: Conic, eps: float) -> Conic:
    """``conic`` with every Gram block ``Q − εI ⪰ 0``: ``b`` lowered by ``ε`` at the rows of
    the Gram diagonals. Kept on ``conic`` and refreshed from its ``b`` on every call (the
    parameters of a parametric program write there); set-up back ends are shared with
    ``conic`` (``Conic.solvers``), so a re-solve updates ``b`` instead of setting up again."""
    hit = getattr(conic, "_shifted", None)
    if hit is None or hit.b.shape != conic.b.shape:
        hit = dataclasses.replace(conic, b=conic.b.copy())
        conic._shifted = hit
    else:
        np.copyto(hit.b, conic.b)
    hit.b[conic.diag] -= eps
    return hit


def shift_cost(eps: float, gram_trace: float | None, value: float | None) -> str:
    """Why the shifted optimum ``value`` is not taken (``""``: it is): no dual trace to bound
    what the shift costs, or that bound ``ε·Σ tr(Z_k)`` above ``SHIFT_COST·(1 + |value|)``."""
    if gram_trace is None or value is None or not np.isfinite(gram_trace):
        return "no dual to bound the cost of the shift"
    cost, most = eps * max(gram_trace, 0.0), SHIFT_COST * (1.0 + abs(value))
    if cost > most:
        return (f"the shift may cost up to ε·Σtr(Z) = {cost:.3g} of the objective, more than "
                f"{most:.3g}")
    return ""
