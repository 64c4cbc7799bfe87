"""Candidate Lyapunov functions fitted to simulations by one linear program (after Topcu,
Packard & Seiler, Automatica 2008; docs/certify.md, "Refinement").

States sampled uniformly in the region's box are simulated with the library's own plant
model; those that converge to the equilibrium without leaving the box are inside the true
region of attraction, the others outside. V = Σ c_α x̃^α over the monomials of degree 2..d
in the scaled state x̃ = x/s (s a power of two per side) solves

    min Σ s_i + λ Σ w_k t_k   over c, s ≥ 0, t ≥ 0, o ≥ 0 (+ μ Σ o_j)
    V(x_i) ≤ 1 + s_i                       converging states (coverage of {V ≤ 1}),
    V(x_j) ≥ 1 + m − o_j                   states that do not converge,
    ΔV(x_k) + ρ Δt V(x_k) ≤ −δ‖x̃_k‖² + t_k  on converging trajectories (∇V·f + ρV in
                                           continuous time), weighted by w_k,
    V(x) ≥ μ₀‖x̃‖²                          at every sample and on a grid of the box,

re-weighted twice (w_k small where the previous V exceeds 1.5: the decrease matters only on
the level set). Decrease rows sit at 10 states of each converging trajectory before it
enters the local certificate's box (``near``: inside it, where a trajectory spends most of
its steps, Lemma L decides), or in its first quarter (``near`` None). A loop that is odd
about the equilibrium on a symmetric box (a bias-free network, a symmetric saturation, an
odd plant) has a symmetric region of attraction, and V gets the even monomials only
(degrees 2, 4, 6).
In continuous time the samples on the box's faces are asked for V ≥ 1 + m whether or not
they converge: Theorem A needs V > γ on the boundary of the box (but on its closed faces,
:mod:`certify.loops.faces`).
The weight λ of the decrease slacks trades coverage against decrease and its best value
depends on the loop (Δt, the shape of the true region): the fit is solved for λ = 20, 200,
2000, 20000 and keeps the V whose sampled decrease region (:class:`_Score`, 50 000 samples)
is largest; the larger weights are not tried once that region is ``enough`` of the sampled
true region of attraction (a trivial loop needs one weight). Extra decrease samples
(:func:`fit_lyapunov`'s ``extra``: states where a cell check failed) make the
counterexample-guided rounds. The fit is a heuristic: nothing
it returns is trusted; the refinement proves what holds.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch
from scipy.optimize import linprog
from scipy.sparse import csr_matrix, hstack, vstack
from scipy.sparse import eye as speye

from certify.loops.faces import on_open_face, open_sides
from certify.loops.trajectories import STEP, settle
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["fit_lyapunov", "simulate", "simulate_samples"]


def _monomials(n: int, degree: int, even: bool = False) -> list[tuple[int, ...]]:
    return [a for d in range(2, degree + 1, 2 if even else 1)
            for a in itertools.product(range(d + 1), repeat=n) if sum(a) == d]


def _features(x: np.ndarray, mons: list[tuple[int, ...]]) -> np.ndarray:
    return np.stack([np.prod(x ** np.asarray(a), axis=1) for a in mons], axis=1)


def _feature_gradients(x: np.ndarray, mons: list[tuple[int, ...]]) -> np.ndarray:
    """(N, monomials, n): ∂/∂x̃ᵢ of each monomial."""
    out = np.zeros((len(x), len(mons), x.shape[1]))
    for m, a in enumerate(mons):
        for i in range(x.shape[1]):
            if a[i]:
                b = np.array(a)
                b[i] -= 1
                out[:, m, i] = a[i] * np.prod(x ** b, axis=1)
    return out


def simulate_samples(model, plant, lo: np.ndarray, hi: np.ndarray, n: int, seed: int,
                     horizon: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``n`` uniform initial states and n/4 on the box's faces (where a fitted V tends to
    dip), their first trajectories (·, T, states), whether each converged and how many
    stayed undecided (:func:`simulate`)."""
    rng = np.random.default_rng(seed)
    face = rng.uniform(lo, hi, (n // 4, len(lo)))
    side = rng.integers(0, len(lo), n // 4)
    face[np.arange(n // 4), side] = np.where(rng.random(n // 4) < 0.5, lo[side], hi[side])
    z0 = np.vstack([rng.uniform(lo, hi, (n, len(lo))), face])
    tr, conv, undecided = simulate(model, plant, z0, lo, hi, horizon)
    return z0, tr, conv, int(undecided.sum())


def simulate(model, plant, z0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             horizon: float | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trajectories from ``z0``, whether each converged and which are undecided
    (:func:`certify.loops.trajectories.settle`: each runs until it converges, leaves the box
    or comes to rest elsewhere, so an unset ``dt`` does not shorten it). The trajectories
    returned are the first batch, over ``horizon`` time units (default 30) when the plant's
    Δt says how many steps that is (200 to 3000 steps): the part the fit samples."""
    if plant.time == "discrete":
        first = int(min(3000, max(200, math.ceil((horizon or 30.0) / float(plant.dt)))))
    else:
        first = int(math.ceil((horizon or 30.0) / STEP))
    return settle(model, plant, z0, lo, hi, first)


def _decrease_rows(model, plant, tr: np.ndarray, conv: np.ndarray, mons, scale, eq,
                   per_traj: int, rng, near: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Rows D (k, monomials) with D·c the decrease at sampled states, and ‖x̃‖²: states of
    each converging trajectory before it enters the box ``near`` (half widths about the
    equilibrium: the local certificate's, where Lemma L decides; None: the first quarter
    of the steps)."""
    idx = np.flatnonzero(conv)
    if near is None:
        far = np.zeros((len(idx), tr.shape[1]), dtype=bool)
        far[:, : max(1, tr.shape[1] // 4)] = True
    else:
        far = np.any(np.abs(tr[idx] - eq) > near, axis=2)
    picks = [(i, int(k)) for i, f in zip(idx, far, strict=True)
             for k in rng.integers(0, max(1, int(f.sum())), per_traj)]
    if not picks:
        return np.zeros((0, len(mons))), np.zeros(0), np.zeros((0, len(mons)))
    z = np.array([tr[i, k] for i, k in picks])
    return _decrease_at(model, plant, z, mons, scale, eq)


def _decrease_at(model, plant, z: np.ndarray, mons, scale, eq):
    x = (z - eq) / scale
    zt = torch.as_tensor(z)
    with torch.no_grad():
        u = plant.saturate(torch.as_tensor(model(zt), dtype=torch.float64).reshape(len(z), -1))
        f = plant.step(zt, u, [torch.full((len(z),), 0.5 * (a + b)) for a, b in
                               plant.parameters.values()], []).numpy()
    if plant.time == "discrete":
        rows = _features((f - eq) / scale, mons) - _features(x, mons)
    else:
        rows = np.einsum("kmi,ki->km", _feature_gradients(x, mons), f / scale)
    return rows, np.sum(x * x, axis=1), _features(x, mons)


def _odd_loop(model, plant, lo: np.ndarray, hi: np.ndarray, eq: np.ndarray, rng,
              n: int = 2000) -> bool:
    """Whether the closed loop is odd about the equilibrium on sampled states (the step
    F(z* + x) − F(z*), or the field, changes sign with x, as for a bias-free network with a
    symmetric saturation and an odd plant) and the box is symmetric about z*: then V is fitted
    with the even monomials only, so V(z* + x) = V(z* − x) like the true region."""
    if not np.array_equal(hi - eq, eq - lo):
        return False
    x = rng.uniform(lo - eq, hi - eq, (n, len(lo)))
    f = _Score._next(model, plant, np.vstack([eq + x, eq - x, eq[None]]))
    g = f[:2 * n] - f[-1]
    tol = 1e-9 * max(1.0, float(np.abs(g).max()))
    return bool(np.all(np.isfinite(g)) and np.abs(g[:n] + g[n:]).max() <= tol)


def _tie(mons, scale, quadratic: ExactPolynomial | None) -> np.ndarray:
    """T with c = T c': the quadratic part of V is κ·(the local V) when one is given, so
    that V decreases near the equilibrium as the linearisation's Lyapunov function does."""
    m = len(mons)
    if quadratic is None:
        return np.eye(m)
    q = quadratic.as_dict()
    p = np.array([float(q.get(a, 0)) * float(np.prod(scale ** np.asarray(a))) if sum(a) == 2
                  else 0.0 for a in mons])
    higher = [k for k, a in enumerate(mons) if sum(a) > 2]
    T = np.zeros((m, 1 + len(higher)))
    T[:, 0] = p / np.abs(p).max()
    for j, k in enumerate(higher):
        T[k, 1 + j] = 1.0
    return T


def fit_lyapunov(model, plant, lo: np.ndarray, hi: np.ndarray, degree: int, n: int = 3000,
                 seed: int = 0, extra: np.ndarray | None = None, sims=None,
                 quadratic: ExactPolynomial | None = None, outside: np.ndarray | None = None,
                 rate: float = 0.1, per_traj: int = 10,
                 weights: tuple[float, ...] = (20.0, 200.0, 2000.0, 20000.0),
                 enough: float = 1.0, near: np.ndarray | None = None
                 ) -> tuple[ExactPolynomial, dict]:
    """V of ``degree`` fitted on the box [lo, hi] (module docstring), coefficients rounded to
    24-bit dyadic rationals, over x = z − z*; ``quadratic``: the local certificate's V, to
    which V's quadratic part is tied; ``near``: the local certificate's box (half widths),
    inside which no decrease rows are drawn; ``enough``: the weights after the first whose sampled
    decrease region reaches this fraction of the sampled true region are not tried; returns
    V and a record (samples, sampled coverage)."""
    rng = np.random.default_rng(seed)
    eq = np.array([plant.equilibrium[s] for s in plant.states])
    half = np.maximum(np.abs(lo - eq), np.abs(hi - eq))
    scale = 2.0 ** np.ceil(np.log2(half))
    z0, tr, conv, _ = sims if sims is not None else simulate_samples(model, plant, lo, hi, n,
                                                                      seed)
    even = _odd_loop(model, plant, lo, hi, eq, np.random.default_rng(seed))
    mons = _monomials(len(lo), degree, even)
    if outside is not None and len(outside):
        z0 = np.vstack([z0, outside])
        conv = np.concatenate([conv, np.zeros(len(outside), dtype=bool)])
    X = _features((z0 - eq) / scale, mons)
    D, nrm, F = _decrease_rows(model, plant, tr, conv, mons, scale, eq, per_traj, rng, near)
    below = conv.copy()  # the states asked to lie in {V ≤ 1}
    sides = open_sides(plant, dict(zip(plant.states, zip(lo, hi, strict=True), strict=True)))
    face = z0[n:len(tr)]  # Theorem A needs V > γ on the box's faces (but the closed ones)
    below[n:len(tr)] &= ~on_open_face(face, face, lo, hi, sides)
    w = np.ones(len(D))
    if extra is not None and len(extra):
        De, ne, Fe = _decrease_at(model, plant, extra, mons, scale, eq)
        D, nrm, F = np.vstack([D, De]), np.concatenate([nrm, ne]), np.vstack([F, Fe])
        w = np.concatenate([w, 5 * np.ones(len(De))])
    step = _step_length(model, plant, eq) if plant.time == "discrete" else 1.0
    T = _tie(mons, scale, quadratic)
    X, D, F = X @ T, D @ T, F @ T
    k = max(2, int(round(20_000 ** (1 / len(lo)))))
    grid = np.stack([g.ravel() for g in np.meshgrid(*[np.linspace(a, b, k) for a, b in
                                                       zip(lo, hi, strict=True)])], axis=1)
    pos = np.vstack([(z0 - eq) / scale, (grid - eq) / scale])
    score = _Score(model, plant, lo, hi, mons, scale, eq, T, rng)
    true_area = float(np.prod(hi - lo) * conv[:n].mean())
    c, best, w0 = None, -1.0, w
    for weight in weights:
        if best >= enough * true_area:
            break
        cw, w = None, w0
        for _ in range(3):
            c_new = _solve(X, below, D + rate * step * F, nrm * 1e-3 * step, w, pos, mons, T,
                           weight)
            if c_new is None:
                break
            cw = c_new
            w_next = np.where(F @ cw <= 1.5, w0, 0.02 * w0)  # the decrease matters on {V ≤ 1.5}
            if np.array_equal(w_next, w):
                break  # the same weights: the same linear program
            w = w_next
        if cw is None:
            continue
        area = score(cw)
        if area > best:
            c, best = cw, area
    if c is None:
        raise RuntimeError("the fit of V (a linear program) failed")
    terms = {}
    for a, ca in zip(mons, T @ c, strict=True):
        terms[a] = ca / float(np.prod(scale ** np.asarray(a)))
    V = ExactPolynomial.rounded(tuple(plant.states), terms)
    vals = V.evaluate(z0 - eq)
    cover = float(np.mean(vals[conv] <= 1.0)) if conv.any() else 0.0
    return V, {"samples": len(z0), "converged": int(conv.sum()), "coverage": cover,
               "sampled_area": best, "true_area": true_area, "even": even}


def _step_length(model, plant, eq: np.ndarray) -> float:
    """The time a discrete step stands for in the decay rate asked of V: the plant's Δt, but
    at most 3·(−ln ρ) for ρ the spectral radius of the closed loop's Jacobian at the
    equilibrium (central differences), so that a plant whose ``dt`` was left at its default
    1 is not asked to decay 1/Δt times faster than it can (the paper's pendulum and Yin et
    al.'s loop, with their Δt, ask rate·Δt ≈ 0.1–0.2·(−ln ρ): unchanged)."""
    dt = float(plant.dt)
    h = 1e-6 * np.maximum(1.0, np.abs(eq))
    pts = np.vstack([eq + np.diag(h), eq - np.diag(h)])
    f = _Score._next(model, plant, pts)
    n = len(eq)
    J = ((f[:n] - f[n:]) / (2 * h[:, None])).T
    rho = float(np.max(np.abs(np.linalg.eigvals(J)))) if np.all(np.isfinite(J)) else np.inf
    return min(dt, 3.0 * -math.log(rho)) if 0.0 < rho < 1.0 else dt


class _Score:
    """The sampled decrease region of a fitted V: the area (volume) of {V ≤ γ} ∩ box for the
    largest γ below which V decreases at every sample (and, in discrete time, the step stays
    in the box; in continuous time, V > γ on the box's faces but the closed ones,
    :mod:`certify.loops.faces`) — a float estimate of what the
    cells can prove, used only to choose among fits."""

    def __init__(self, model, plant, lo, hi, mons, scale, eq, T, rng, n: int = 50_000):
        z = rng.uniform(lo, hi, (n, len(lo)))
        self.D, nrm, self.F = _decrease_at(model, plant, z, mons, scale, eq)
        self.D, self.F = self.D @ T, self.F @ T
        self.keep = nrm > 1e-4  # the local certificate covers the equilibrium's neighbourhood
        self.out = np.zeros(n, dtype=bool)
        if plant.time == "discrete":
            f = self._next(model, plant, z)
            self.out = ~np.all((f >= lo) & (f <= hi), axis=1)
        face = rng.uniform(lo, hi, (n // 10, len(lo)))
        side = rng.integers(0, len(lo), n // 10)
        face[np.arange(n // 10), side] = np.where(rng.random(n // 10) < 0.5, lo[side], hi[side])
        sides = open_sides(plant, dict(zip(plant.states, zip(lo, hi, strict=True), strict=True)))
        face = face[on_open_face(face, face, lo, hi, sides)]  # the closed faces need nothing
        self.Fb = _features((face - eq) / scale, mons) @ T if len(face) else None
        self.volume = float(np.prod(hi - lo))

    @staticmethod
    def _next(model, plant, z):
        zt = torch.as_tensor(z)
        with torch.no_grad():
            u = plant.saturate(torch.as_tensor(model(zt), dtype=torch.float64).reshape(len(z), -1))
            return plant.step(zt, u, [torch.full((len(z),), 0.5 * (a + b)) for a, b in
                                      plant.parameters.values()], []).numpy()

    def __call__(self, c: np.ndarray) -> float:
        v, dv = self.F @ c, self.D @ c
        bad = ((dv >= 0) | self.out) & self.keep
        g = float(v[bad].min()) if bad.any() else float(v.max())
        if self.Fb is not None:
            g = min(g, float(np.nextafter((self.Fb @ c).min(), -np.inf)))
        return self.volume * float(np.mean(v <= g))


def _solve(X: np.ndarray, conv: np.ndarray, D: np.ndarray, delta: np.ndarray, w: np.ndarray,
           x: np.ndarray, mons, T: np.ndarray, weight: float = 20.0) -> np.ndarray | None:
    m = X.shape[1]
    Xc, Xd = X[conv], X[~conv]
    nc, nd, nk = len(Xc), len(Xd), len(D)
    # variables: c (m, free), s (nc), o (nd), t (nk)
    cost = np.concatenate([np.zeros(m), np.ones(nc) / max(nc, 1), 200 * np.ones(nd) / max(nd, 1),
                           weight * w / max(nk, 1)])
    P = _features(x, [a for a in mons if sum(a) == 2 and max(a) == 2])
    Xall = _features(x, mons) @ T
    blocks, rhs = [], []
    blocks.append(hstack([csr_matrix(Xc), -speye(nc), csr_matrix((nc, nd + nk))]))
    rhs.append(np.ones(nc))
    blocks.append(hstack([csr_matrix(-Xd), csr_matrix((nd, nc)), -speye(nd),
                          csr_matrix((nd, nk))]))
    rhs.append(-1.05 * np.ones(nd))
    blocks.append(hstack([csr_matrix(D), csr_matrix((nk, nc + nd)), -speye(nk)]))
    rhs.append(-delta)
    blocks.append(hstack([csr_matrix(-Xall), csr_matrix((len(Xall), nc + nd + nk))]))
    rhs.append(-1e-3 * P.sum(axis=1))
    A = vstack(blocks).tocsr()
    tied = T.shape[1] < T.shape[0]
    bounds = [(1e-6 if tied else -1e4, 1e4)] + [(-1e4, 1e4)] * (m - 1) + \
        [(0, None)] * (nc + nd + nk)
    res = linprog(cost, A_ub=A, b_ub=np.concatenate(rhs), bounds=bounds, method="highs")
    return res.x[:m] if res.status == 0 else None
