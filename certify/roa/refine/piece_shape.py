"""A quadratic V chosen for the controller's affine piece (docs/certify.md, "The affine
piece"): the ellipsoid E = {zᵀPz ≤ 1} of largest volume found inside the piece's polytope
and the region's box on which the decrease that :mod:`certify.roa.refine.piece_level`
must prove holds at sampled states, for the remainders of the plant's Taylor enclosures at
every corner of their sector intervals.

The volume is ∝ det(P)^(−1/2); log det P is concave, so minimising its linearisation
trace(P_k⁻¹P) at the current P_k never increases it (the convex-concave procedure). Each
round samples the states of t·E_k, t ≤ ``trust``, and solves one semidefinite program in P:

    min trace(P_k⁻¹ P)   s.t.  V(F(z, r)) − V(z) ≤ −ε‖z‖²  (∇V·f ≤ −ε‖z‖²) at each sampled
                               z where P_k satisfies it, for each corner r;
                               zᵀPz ≥ 1 at each sampled z where P_k does not;
                               P ⪰ P_k/trust² (E ⊆ trust·E_k, where the samples are);
                               AᵀPA − P ⪯ −2εI (AᵀP + PA) for the linearisation A;
                               wᵀP⁻¹w ≤ b² for each face w·z + b ≥ 0 of the polytope and
                               (P⁻¹)ᵢᵢ ≤ hᵢ² for the box, as Schur complements;

ε as in the piece's program for P_k. P_k is feasible, so the volume never falls on the
samples; a quick directional search (:meth:`~certify.roa.refine.piece_level._Program.sampled_level`)
then looks for failures on the new ellipsoid, which join the next round's samples. The
states sampled are t·d for ``directions`` random d with V_k(d) = 1 and eight t up to
``trust``, with every failing state found so far. On the published PVTOL (six states)
40 rounds from Lemma L's V take the sampled ellipsoid from 6·10⁻⁵ to about 10⁻² (their
trained V's is 0.00295; docs/certify.md). Nothing this returns is trusted: the level of its
V is searched and proved by :func:`certify.roa.refine.piece_level.piece_certificate`."""

from __future__ import annotations

import logging
import math
import time
import warnings
from fractions import Fraction
from typing import Any

import numpy as np
from torch import nn

from certify.loops.progress import note
from certify.roa.refine.cell_bounds import quadratic_matrix
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.local import _quadratic, inverse
from certify.roa.refine.piece_level import _largest_level, _program, _setup

__all__ = ["piece_shape"]

log = logging.getLogger(__name__)


def _samples(P: np.ndarray, trust: float, directions: int, rng: np.random.Generator
             ) -> np.ndarray:
    """States t·d with V_k(d) = 1 along random directions, t on a grid of (0, trust]."""
    n = len(P)
    u = rng.standard_normal((directions, n))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    d = np.linalg.solve(np.linalg.cholesky(P).T, u.T).T
    ts = trust * np.array([0.3, 0.55, 0.7, 0.8, 0.87, 0.92, 0.96, 1.0])
    return (d[:, None, :] * ts[None, :, None]).reshape(-1, n)


def _round(plant: Any, setup: tuple, P: np.ndarray, trust: float, directions: int,
           rng: np.random.Generator, known: np.ndarray) -> np.ndarray | None:
    """One round of the module docstring from P_k = ``P`` (E_k inside the polytope and the
    box, its samples' failures outside it); the new P, or None where the program fails."""
    import cvxpy as cp

    n = len(P)
    states = tuple(plant.states)
    Vk = _quadratic(P, states)
    prog = _program(plant, (setup[0], *_matrices(Vk)), Vk, Fraction(trust * trust))
    if isinstance(prog, str):
        return None
    z = np.vstack([_samples(P, trust, directions, rng), known])
    z = z[np.einsum("mi,ij,mj->m", z, P, z) <= trust * trust]
    ok = prog._violation(z) <= 0
    inside = np.einsum("mi,ij,mj->m", z[~ok], P, z[~ok])
    if len(inside) and inside.min() < 1:  # a failure below the sampled level: shrink E_k
        P = P / (0.98 * inside.min())
    L = np.linalg.cholesky(P)  # in u = Lᵀz, E_k is the unit ball: P = L X Lᵀ
    u = z @ L
    images = prog.images(z) @ L  # corners × rows × n
    X = cp.Variable((n, n), symmetric=True)
    uu = np.einsum("mi,mj->mij", u, u)
    rhs = -prog.eps * np.sum(z[ok] ** 2, axis=1)
    cons = []
    for Y in images[:, ok]:
        if plant.time == "discrete":
            M = np.einsum("mi,mj->mij", Y, Y) - uu[ok]
        else:
            M = np.einsum("mi,mj->mij", Y, u[ok])
            M = M + M.transpose(0, 2, 1)
        cons.append(M.reshape(len(M), -1) @ cp.vec(X, order="C") <= rhs)
    if (~ok).any():
        cons.append(uu[~ok].reshape(-1, n * n) @ cp.vec(X, order="C") >= 1)
    cons.append(X >> np.eye(n) / (trust * trust))
    A = L.T @ prog.linear @ np.linalg.inv(L.T)  # the linearisation in u
    Z = 2 * prog.eps * np.linalg.inv(L) @ np.linalg.inv(L.T)  # 2ε‖z‖² in u
    lin = A.T @ X @ A - X if plant.time == "discrete" else A.T @ X + X @ A
    cons.append(0.5 * (lin + lin.T) << -Z)
    faces = [(np.array([float(v) for v in w]), float(b)) for w, b, _ in setup[0].faces]
    faces += [(np.eye(n)[i], min(-setup[3][s][0], setup[3][s][1])) for i, s in enumerate(states)]
    for w, b in faces:
        wt = np.linalg.solve(L, w)
        cons.append(cp.bmat([[np.array([[b * b]]), wt[None, :]], [wt[:, None], X]]) >> 0)
    problem = cp.Problem(cp.Minimize(cp.trace(X)), cons)
    try:
        with warnings.catch_warnings():  # "inaccurate" is accepted: the result is checked
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver="CLARABEL")
    except cp.error.SolverError as err:
        log.info("piece shape: the round's program failed (%s)", err)
        return None
    if problem.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        log.info("piece shape: the round's program is %s", problem.status)
        return None
    Xv = 0.5 * (X.value + X.value.T)
    log.debug("piece shape: %d decrease and %d exclusion states, trace %.4g", ok.sum(),
              (~ok).sum(), np.trace(Xv))
    return L @ Xv @ L.T


def _matrices(V: ExactPolynomial) -> tuple[list[list[Fraction]], list[list[Fraction]] | None]:
    """P and P⁻¹ (None unless P is invertible) of the quadratic form V, exactly."""
    P = quadratic_matrix(V)
    return P, inverse(P)


STALL = 6  # rounds without progress before the search stops
_QUICK = {"directions": 500, "keep": 8, "tries": 16, "rounds": 8}  # ≈ 50 000 states


def _check(plant: Any, setup: tuple, P: np.ndarray, level: float
           ) -> tuple[float | None, np.ndarray] | None:
    """The sampled cap of zᵀPz at ``level`` with the sectors of that level
    (:meth:`~certify.roa.refine.piece_level._Program.sampled_level`, a quick search) and
    the failing states found, each also at 1.03 … 1.2 times its radius; None where the
    piece's program does not apply."""
    V = _quadratic(P, tuple(plant.states))
    M, Minv = _matrices(V)
    if Minv is None:
        return None
    prog = _program(plant, (setup[0], M, Minv), V, Fraction(level))
    if isinstance(prog, str):
        log.info("piece shape: no program for the round's V (%s)", prog)
        return None
    cap = prog.sampled_level(**_QUICK)
    bad = np.vstack([prog.failures * s for s in (1.0, 1.03, 1.06, 1.1, 1.15, 1.2)])
    return (None if cap is None else float(cap)), bad


def _normalised(plant: Any, setup: tuple, P: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """P scaled so that E = {zᵀPz ≤ 1} lies inside the polytope and the box, below the
    lowest sampled failure at its own level (margin 0.98; the level lowered by at most 0.7
    per search), and the failing states sampled; or None."""
    V = _quadratic(P, tuple(plant.states))
    Minv = _matrices(V)[1]
    if Minv is None:
        return None
    level = float(_largest_level(setup[0], Minv, setup[3], tuple(plant.states))[0])
    known = [np.zeros((0, len(P)))]
    for _ in range(8):
        got = _check(plant, setup, P, level)
        if got is None:
            return None
        cap, bad = got
        known.append(bad)
        log.info("piece shape: level %.4g, sampled cap %s", level,
                 cap if cap is None else f"{cap:.4g}")
        if cap is None:
            return P / level, np.vstack(known)
        level = max(0.98 * cap, 0.7 * level)
    return None


def piece_shape(model: nn.Module, plant: Any, V0: ExactPolynomial,
                region_box: dict[str, tuple[float, float]], rounds: int = 40,
                trust: float = 1.25, directions: int = 1500, seed: int = 0,
                time_limit: float | None = None) -> ExactPolynomial | None:
    """A quadratic V whose ellipsoid {V ≤ 1} on the affine piece is larger than that of the
    quadratic ``V0`` at its sampled level (module docstring), from at most ``rounds``
    programs: a round's P is kept (below its lowest sampled failure, if any) when that
    enlarges the ellipsoid, and the failing states join the next program's; no round starts
    after ``time_limit`` seconds. None where no round enlarges it (or the piece, or V0,
    does not apply)."""
    t0 = time.perf_counter()
    setup = _setup(model, plant, V0)
    if isinstance(setup, str):
        return None
    setup = (*setup, region_box)
    states = tuple(plant.states)
    got = _normalised(plant, setup, np.array([[float(v) for v in row] for row in setup[1]]))
    if got is None:
        return None
    P, known = got
    rng = np.random.default_rng(seed)
    start = logdet = np.linalg.slogdet(P)[1]
    history = [logdet]
    for k in range(rounds):
        if len(history) > STALL and history[-1 - STALL] - logdet < 0.01:
            break  # log det fell by less than 0.01 in the last STALL rounds
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            log.info("piece shape: the time limit (%s s) was reached", time_limit)
            break
        note("choosing a quadratic V on the controller's affine piece", round=k)
        new = _round(plant, setup, P, trust, directions, rng, known)
        if new is None or np.linalg.eigvalsh(new).min() <= 0:
            break
        got = _check(plant, setup, new, 1.0)
        if got is None:
            break
        cap, bad = got
        known = np.vstack([known, bad])
        value = np.linalg.slogdet(new)[1]
        log.info("piece shape round %d: log det P %.4g → %.4g, sampled cap %s (%d failing "
                 "states known)", k, logdet, value, cap, len(known))
        if cap is not None:  # kept at the level below the failure if still larger
            new, value = new / (0.98 * cap), value - len(P) * math.log(0.98 * cap)
        if value < logdet - 1e-3:
            P, logdet = new, value
        elif cap is None:
            break
        history.append(logdet)
    return _quadratic(P, states) if logdet < start - 1e-3 else None
