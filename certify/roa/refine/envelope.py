"""A candidate V fitted to the decaying box envelope of simulated trajectories, for
continuous-time loops of three states or more (docs/certify.md, "Refinement", "The envelope
fit").

Along a converging trajectory z(t) let r(t) = maxᵢ zᵢ(t)/bᵢ be its box norm (bᵢ the
region's side, hi or −lo, on zᵢ's side) and M(t) = sup_{s ≥ t} e^{λ(s − t)} r(s) its
decaying envelope: M never exceeds 1 on a trajectory that stays in the box, and it falls at
rate λ wherever its sup lies ahead, so {M ≤ 1} follows the part of the true region of
attraction that stays in the box rather than an ellipsoid. V = Σ c_α x̃^α (degrees 2..d,
x̃ = x/s, s a power of two per side) solves one squared-hinge least-squares problem:

    min  wᵥ Σ ((V − M²)/(M² + 10⁻³))²                  states along the trajectories
       + Σ max(0, row · c − bound)²  over the inequality rows
    ∇V·f(x_k) ≤ −δ_k ‖x̃_k‖²   states along the trajectories, converging initial states,
                               and states near the equilibrium (δ larger there, so that
                               V's quadratic part is a Lyapunov function of the
                               linearisation with room to spare);
    V ≤ 1 at converging initial states, V ≥ 1.05 at the others and on the box's faces
    (Theorem A needs V > γ there; the closed faces of :mod:`certify.loops.faces` are left
    out: on the 3-state lag loop that takes the sampled decrease region from 97 to 106, where
    leaving them out of r too gave 1.6), V ≥ 10⁻³‖x̃‖² on a grid of the box,

by a semismooth Newton method with a line search (each step one linear solve in the
coefficients: seconds, where the linear program of :mod:`certify.roa.refine.candidate`
takes minutes in three states). It is then re-solved a few times with the states of fresh
samples where V fails to decrease, or dips below 1.05 on a face, added as rows. The fit is
a heuristic: nothing it returns is trusted; the cells prove what holds.
"""

from __future__ import annotations

import numpy as np
import torch

from certify.loops.faces import on_open_face, open_sides
from certify.loops.trajectories import STEP
from certify.roa.refine.candidate import _monomials, _Score
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["fit_envelope"]

RATE = 0.3  # λ, the decay asked of the envelope (per time unit)
NEAR = 3.0  # δ near the equilibrium (scaled states 2⁻³ … 2⁻¹¹ of the box)
DELTA = 0.01  # δ elsewhere
ROUNDS = 8  # re-solves with the failing states of fresh samples


def _envelope(tr: np.ndarray, lo: np.ndarray, hi: np.ndarray, step: float) -> np.ndarray:
    """M² along each trajectory of ``tr`` (·, T, n) sampled every ``step`` time units."""
    r = np.maximum(tr / hi, tr / lo).max(axis=2)  # lo < 0 < hi
    m = r.copy()
    g = np.exp(RATE * step)
    for k in range(m.shape[1] - 2, -1, -1):
        m[:, k] = np.maximum(r[:, k], g * m[:, k + 1])
    return m ** 2


def _features(x: np.ndarray, mons: list[tuple[int, ...]], gradients: bool = False):
    """The monomials at the rows of ``x`` (N, m) and, with ``gradients``, their partial
    derivatives (n arrays (N, m)), from one table of powers."""
    a = np.asarray(mons)
    pw = np.ones((int(a.max()) + 1,) + x.shape)
    for k in range(1, len(pw)):
        pw[k] = pw[k - 1] * x
    per = [pw[a[:, i], :, i].T for i in range(x.shape[1])]  # xᵢ^αᵢ, (N, m)
    value = np.prod(per, axis=0)
    if not gradients:
        return value
    grads = []
    for i in range(x.shape[1]):
        g = a[:, i] * pw[np.maximum(a[:, i] - 1, 0), :, i].T
        for j in range(x.shape[1]):
            if j != i:
                g = g * per[j]
        grads.append(g)
    return value, grads


def _decrease(model, plant, z: np.ndarray, mons, scale: np.ndarray):
    """Rows D (N, m) with D·c = ∇V·f at ``z`` for V = Σ c_α (z/s)^α, ‖z/s‖² and the
    monomials F (N, m)."""
    zt = torch.as_tensor(z)
    with torch.no_grad():
        u = plant.saturate(torch.as_tensor(model(zt), dtype=torch.float64).reshape(len(z), -1))
        f = plant.step(zt, u, [torch.full((len(z),), 0.5 * (a + b)) for a, b in
                               plant.parameters.values()], []).numpy()
    x = z / scale
    F, grads = _features(x, mons, gradients=True)
    D = sum(g * (f[:, i] / scale[i])[:, None] for i, g in enumerate(grads))
    return D, np.sum(x * x, axis=1), F


def _faces(rng, lo: np.ndarray, hi: np.ndarray, k: int, sides: tuple[np.ndarray, np.ndarray]
           ) -> np.ndarray:
    """``k`` states on random faces, those of ``sides`` kept (V > γ is needed there)."""
    z = rng.uniform(lo, hi, (k, len(lo)))
    side = rng.integers(0, len(lo), k)
    z[np.arange(k), side] = np.where(rng.random(k) < 0.5, lo[side], hi[side])
    return z[on_open_face(z, z, lo, hi, sides)]


def _newton(E: np.ndarray, e: np.ndarray, G: np.ndarray, g: np.ndarray, c: np.ndarray
            ) -> np.ndarray:
    """argmin ‖Ec − e‖² + ‖max(0, Gc − g)‖² from ``c``: semismooth Newton steps (the active
    rows' normal equations), each halved until the objective does not grow."""
    EtE, Ete = E.T @ E, E.T @ e

    def objective(x: np.ndarray) -> float:
        return float(np.sum((E @ x - e) ** 2) + np.sum(np.maximum(G @ x - g, 0.0) ** 2))

    f = objective(c)
    ridge = 1e-9 * np.eye(len(c))
    for _ in range(60):
        act = G @ c > g
        Ga = G[act]
        step = np.linalg.solve(EtE + Ga.T @ Ga + ridge, Ete + Ga.T @ g[act]) - c
        t = 1.0
        while t > 1e-4:
            f_new = objective(c + t * step)
            if f_new <= f:
                break
            t *= 0.5
        if t <= 1e-4:
            return c
        done = f - f_new <= 1e-10 * max(f, 1.0)
        c, f = c + t * step, f_new
        if done:
            break
    return c


def fit_envelope(model, plant, lo: np.ndarray, hi: np.ndarray, degree: int, sims, n: int,
                 seed: int = 0, extra: np.ndarray | None = None,
                 outside: np.ndarray | None = None, per_traj: int = 12
                 ) -> tuple[ExactPolynomial, dict]:
    """V of ``degree`` (module docstring) from ``sims`` (:func:`~certify.roa.refine.candidate.
    simulate_samples` of ``n`` uniform initial states and n/4 on the faces: their first
    trajectories, every RK4 step, and whether each converged),
    coefficients rounded to 24-bit dyadic rationals, over x = z (the equilibrium is the
    origin); ``extra``/``outside``: states where a cell failed whose trajectories converge /
    do not (decrease rows / V ≥ 1.05 rows); returns V and a record (samples, sampled
    coverage and decrease region, as :func:`~certify.roa.refine.candidate.fit_lyapunov`)."""
    rng = np.random.default_rng(seed)
    d = len(lo)
    z0, tr, conv, _ = sims
    scale = 2.0 ** np.ceil(np.log2(np.maximum(-lo, hi)))
    mons = _monomials(d, degree)
    good = np.flatnonzero(conv)
    sides = open_sides(plant, dict(zip(plant.states, zip(lo, hi, strict=True), strict=True)))
    T = _envelope(tr[good], lo, hi, STEP)
    K = tr.shape[1]
    tk = np.minimum(K - 2, np.expm1(rng.uniform(0, np.log(K / 4), (len(good), per_traj)))
                    .astype(int))  # geometric in time: the late, small states count too
    rows = np.arange(len(good))[:, None]
    Z, Y = tr[good][rows, tk].reshape(-1, d), T[rows, tk].ravel()
    near = rng.uniform(lo, hi, (6000, d)) * 2.0 ** -rng.integers(3, 12, (6000, 1))
    starts = z0[:n][conv[:n]]
    parts = [Z, near, starts] + ([extra] if extra is not None and len(extra) else [])
    D, nrm, F = _decrease(model, plant, np.vstack(parts), mons, scale)
    delta = np.full(len(nrm), DELTA)
    delta[len(Z):len(Z) + len(near)] = NEAR
    weight = np.ones(len(nrm))
    weight[len(Z) + len(near) + len(starts):] = 3.0
    wv = np.sqrt(0.1) / (Y + 1e-3)
    E, e = F[:len(Z)] * wv[:, None], Y * wv
    below = conv.copy()
    # the open faces' states: V ≥ 1.05 whether or not they converge
    below[n:] &= ~on_open_face(z0[n:], z0[n:], lo, hi, sides)
    X0 = _features(z0 / scale, mons)
    X_out = X0[~below]
    if outside is not None and len(outside):
        X_out = np.vstack([X_out, _features(outside / scale, mons)])
    k = max(2, int(round(20_000 ** (1 / d))))
    grid = np.stack([a.ravel() for a in np.meshgrid(*[np.linspace(a, b, k) for a, b in
                                                       zip(lo, hi, strict=True)])], axis=1)
    pos = np.vstack([grid, Z]) / scale
    pn = np.sum(pos * pos, axis=1) + 1e-12
    wd = np.sqrt(10.0) * weight / nrm
    G = np.vstack([D * wd[:, None], X0[below], -3.0 * X_out,
                   -_features(pos, mons) / pn[:, None]])
    g = np.concatenate([-delta * wd * nrm, np.ones(int(below.sum())),
                        np.full(len(X_out), -3.0 * 1.05), np.full(len(pos), -1e-3)])
    c = _newton(E, e, G, g, np.linalg.lstsq(E, e, rcond=None)[0])
    for _ in range(ROUNDS):
        zq = rng.uniform(lo, hi, (40_000, d)) * 2.0 ** -rng.integers(0, 8, (40_000, 1))
        Dq, nq, Fq = _decrease(model, plant, zq, mons, scale)
        fail = (Dq @ c > -DELTA * nq) & (Fq @ c <= 1.2) & (nq > 1e-10)
        Ff = _features(_faces(rng, lo, hi, 10_000, sides) / scale, mons)
        dip = Ff @ c < 1.05
        if not fail.any() and not dip.any():
            break
        G = np.vstack([G, Dq[fail] * (3 * np.sqrt(10.0) / nq[fail])[:, None], -3.0 * Ff[dip]])
        g = np.concatenate([g, np.full(int(fail.sum()), -3 * np.sqrt(10.0) * DELTA),
                            np.full(int(dip.sum()), -3.0 * 1.05)])
        c = _newton(E, e, G, g, c)
    terms = {a: ca / float(np.prod(scale ** np.asarray(a))) for a, ca in zip(mons, c,
                                                                               strict=True)}
    V = ExactPolynomial.rounded(tuple(plant.states), terms)
    score = _Score(model, plant, lo, hi, mons, scale, np.zeros(d), np.eye(len(mons)), rng)
    vals = V.evaluate(z0)
    true_area = float(np.prod(hi - lo) * conv[:n].mean())
    cover = float(np.mean(vals[conv] <= 1.0)) if conv.any() else 0.0
    return V, {"samples": len(z0), "converged": int(conv.sum()), "coverage": cover,
               "sampled_area": score(c), "true_area": true_area}
