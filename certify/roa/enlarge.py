"""Enlarging the certified set (``expand=k``, ``task="roa"``): k more solves of the
Lyapunov program whose objective is the mean of V over the last set {V_k ≤ 1} — for
quadratic V the linearisation of log det, so the area grows."""

from __future__ import annotations

import logging

import numpy as np

from certify.loops.loop import Loop
from certify.poly.polynomial import Polynomial
from certify.roa.certificate import Certificate
from certify.roa.lyapunov import lyapunov_program, solve_interior
from certify.roa.margin import charged
from certify.roa.options import CertifyOptions

__all__ = ["enlarge"]

log = logging.getLogger(__name__)


def enlarge(loop: Loop, Vc: Polynomial, why: str, opts: CertifyOptions, vertices: list,
            cert: Certificate) -> tuple[Polynomial, str]:
    """``opts.expand`` rounds from the validated V of the Lyapunov program (program 1 of
    :mod:`certify.roa.lyapunov`): each re-solves it with the objective the mean of V over
    the current set {V_k ≤ 1} ∩ box ∩ region. For a quadratic V = zᵀPz that is trace(M_k P)
    with M_k ∝ P_k⁻¹ (the second moment of the ellipsoid), the linearisation of log det P at
    P_k; log det is concave, so minimising its linearisation never increases it (V_k stays
    feasible): the area of {V ≤ 1} grows (the convex-concave procedure; the sample makes it
    approximate). These solves relax the optimum by 0.3 % instead of 5 %
    (:func:`solve_interior`). A round is kept only when validated, its rounding charged and
    its set larger (on a fixed sample of the box); otherwise the iteration stops with the
    last kept V."""
    rng = np.random.default_rng(1)
    lo = np.array([loop.box[s][0] for s in loop.plant.states])
    hi = np.array([loop.box[s][1] for s in loop.plant.states])
    zl = loop.model.lift(rng.uniform(lo, hi, (20_000, len(lo)))) - loop.z_star
    cols = {v: zl[:, i] for i, v in enumerate(loop.states)}

    def size(p: Polynomial) -> float:
        return float(np.mean(np.asarray(p.with_vars(tuple(loop.states)).evaluate(cols),
                                        dtype=float) <= 1.0))

    best, kept = size(Vc), 0
    for r in range(opts.expand):
        prog, V, _, ledger = lyapunov_program(loop, opts.lyapunov_degree,
                                              opts.multiplier_degree, opts.epsilon, "roa",
                                              opts.cliques, vertices, within=Vc)
        sol = solve_interior(prog, opts.solver, opts.verbose, slack=0.003)
        cert.solutions[f"expand #{r}"] = sol
        if not sol.validated:
            log.info("expand: round %d not validated (%s); stopping", r, sol.status)
            break
        Vn = sol.value(V, certificate=True)
        ok, note = charged(loop, Vn, sol, vertices, ledger)
        new = size(Vn)
        log.info("expand %d: set fraction %.4g -> %.4g (%s)", r, best, new, note)
        if not ok or not new > best:
            break
        Vc, why, best, kept = Vn, note, new, kept + 1
    cert.details["expand_rounds"] = kept
    return Vc, why
