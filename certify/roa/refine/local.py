"""The local certificate of a refinement, by bounds alone: the linearisation's Lyapunov
function with a rigorous remainder (docs/certify.md, "Refinement", Lemma L).

With x = z − z*, f(x*) = 0 exactly and B a box around 0, the mean-value theorem gives
F(x) − x* = J x (continuous: f(x) = J x) with each row of J in the interval hull of the
closed loop's gradients on B (:mod:`certify.bounds.batched`). For V_loc = xᵀPx (P the
rational solution of the linearisation's Lyapunov equation) the decrease is
xᵀ(JᵀPJ − P)x (continuous: xᵀ(PJ + JᵀP)x), a symmetric matrix in an interval matrix
[M_c − R, M_c + R]; if λ_max(M_c) + ‖R‖_F < 0 (with a float margin) then V_loc decreases
strictly on B ∖ {0}, and the ellipsoid {V_loc ≤ γ_loc}, inside B by γ_loc ≤ bᵢ²/(P⁻¹)ᵢᵢ
(exact), is a region of attraction (its successors stay in it: it is a sublevel set of
V_loc in the whole space).

When the loop's fixed point is not exactly z* (a network with biases: π(z*) = u* holds in
floats at best), d = F(z*) − z* (continuous: f(z*)) is enclosed instead of assumed zero.
With μ = −(the margin) and λ̄ ≥ λ_max(P), the decrease bound makes the map a contraction in
the norm ‖x‖_P on B (rate ρ ≤ √(1 − μ/λ̄); continuous: the flow contracts at rate μ/λ̄), and
‖d‖_P ≤ μ√γ_loc/(2λ̄) keeps the ellipsoid invariant, so it holds exactly one equilibrium
z_e, ‖z_e‖_P ≤ 2λ̄‖d‖_P/μ, and every trajectory from it converges to z_e
(:func:`offset_holds`; docs/certify.md, "Networks with biases").
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov
from torch import nn

from certify.bounds.batched import Enclosure, imul
from certify.poly.rounding import round_down
from certify.roa.equilibrium import EquilibriumUndecided, equilibrium_residual
from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["LocalCertificate", "local_certificate", "exact_equilibrium", "inverse",
           "origin_refusal", "offset_holds"]


def origin_refusal(plant) -> str | None:
    """Why refinement cannot start from ``plant``'s equilibrium, or None (it is the origin)."""
    if any(v != 0.0 for v in plant.equilibrium.values()) or any(
            u != 0.0 for u in plant.input_equilibrium):
        return "the equilibrium is not the origin (shift the plant's states and inputs)"
    return None


def exact_equilibrium(model: nn.Module, plant) -> str | None:
    """None when the equilibrium is the origin and π(z*) = u*, f(z*, u*) = 0
    (F(z*, u*) = z*) hold exactly (:func:`certify.roa.equilibrium.equilibrium_residual`,
    by the operator table's exact rules), else why not."""
    why = origin_refusal(plant)
    if why is not None:
        return why
    try:
        return equilibrium_residual(model, plant)
    except EquilibriumUndecided as err:
        return str(err)


def _offset(bounds: LoopBounds) -> np.ndarray:
    """Upper bounds of |dᵢ|, d = F(0) − 0 (continuous: f(0)), rigorous."""
    zero = np.zeros((1, len(bounds.states)))
    _, _, _, h, _ = bounds._pipeline(Enclosure.boxes(zero, zero, gradient=False))
    return np.array([max(abs(float(e.lo[0])), abs(float(e.hi[0]))) for e in h])


def offset_holds(bounds: LoopBounds, P: np.ndarray, margin: float, gamma: float,
                 exact: bool) -> float | None:
    """With the decrease margin (< 0) on the local box: None unless the ellipsoid
    {xᵀPx ≤ γ} stays invariant under the offset d (module docstring); else the bound on
    ‖z_e‖_P of the equilibrium it holds (0.0 when ``exact``: z_e = 0)."""
    if exact:
        return 0.0
    if not margin < 0:
        return None
    lam = float(np.abs(P).sum(axis=1).max()) * (1 + 1e-12)  # λ̄ ≥ λ_max(P) (Gershgorin)
    d = float(np.linalg.norm(_offset(bounds))) * (1 + 1e-12)
    d_p = np.sqrt(lam) * d * (1 + 1e-12)  # ‖d‖_P ≤ √λ̄ |d|
    mu = -margin
    if not 2 * d_p <= 0.5 * mu * np.sqrt(gamma) / lam:  # half of the bound: float room
        return None
    return 2 * lam * d_p / mu * (1 + 1e-9)


class LocalCertificate:
    """{V_loc ≤ gamma} ⊂ ``box`` (user states) is a region of attraction."""

    def __init__(self, V: ExactPolynomial, gamma: float, box: dict[str, tuple[float, float]],
                 margin: float, drift: float = 0.0, kind: str = "Lemma L"):
        self.V, self.gamma, self.box, self.margin = V, gamma, box, margin
        self.drift = drift  # ‖z_e‖_P ≤ drift for the equilibrium z_e it holds (0: exact)
        self.kind = kind  # "Lemma L", or "affine piece" (certify.roa.refine.piece_level)

    def __repr__(self) -> str:
        return f"LocalCertificate({self.kind}, gamma={self.gamma:.4g}, box={self.box})"


def _jacobian(bounds: LoopBounds, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Interval hull of the closed loop's Jacobian (of f, or of F − z) on the box."""
    e = Enclosure.boxes(lo[None], hi[None])
    _, _, _, h, _ = bounds._pipeline(e)
    n = len(lo)
    return (np.stack([h[i].glo[0] for i in range(n)]), np.stack([h[i].ghi[0] for i in range(n)]))


def _quadratic(P: np.ndarray, states: tuple[str, ...]) -> ExactPolynomial:
    n = len(states)
    terms = {}
    for i in range(n):
        for j in range(i, n):
            a = [0] * n
            a[i] += 1
            a[j] += 1
            terms[tuple(a)] = Fraction(P[i, j]) * (1 if i == j else 2)
    return ExactPolynomial.from_dict(states, terms)


def _decrease_margin(P: np.ndarray, jlo: np.ndarray, jhi: np.ndarray, time: str) -> float:
    """An upper bound of λ_max of the decrease matrix over the interval Jacobian."""
    n = len(P)
    if time == "continuous":
        plo, phi = np.zeros((n, n)), np.zeros((n, n))
        for k in range(n):
            a = imul(P[:, k:k + 1], P[:, k:k + 1], jlo[k:k + 1, :], jhi[k:k + 1, :])
            plo, phi = np.nextafter(plo + a[0], -np.inf), np.nextafter(phi + a[1], np.inf)
        mlo, mhi = plo + plo.T, phi + phi.T
    else:
        J_lo = np.nextafter(jlo + np.eye(n), -np.inf)  # F = z + h
        J_hi = np.nextafter(jhi + np.eye(n), np.inf)
        pj_lo, pj_hi = np.zeros((n, n)), np.zeros((n, n))
        for k in range(n):
            a = imul(P[:, k:k + 1], P[:, k:k + 1], J_lo[k:k + 1, :], J_hi[k:k + 1, :])
            pj_lo, pj_hi = np.nextafter(pj_lo + a[0], -np.inf), np.nextafter(pj_hi + a[1],
                                                                             np.inf)
        mlo, mhi = np.zeros((n, n)), np.zeros((n, n))
        for k in range(n):
            a = imul(J_lo[k:k + 1, :].T, J_hi[k:k + 1, :].T, pj_lo[k:k + 1, :],
                     pj_hi[k:k + 1, :])
            mlo, mhi = np.nextafter(mlo + a[0], -np.inf), np.nextafter(mhi + a[1], np.inf)
        mlo, mhi = np.nextafter(mlo - P, -np.inf), np.nextafter(mhi - P, np.inf)
    mc = 0.5 * (mlo + mhi)
    rad = np.maximum(mhi - mc, mc - mlo)
    lam = float(np.linalg.eigvalsh(0.5 * (mc + mc.T)).max())
    return lam + float(np.linalg.norm(rad)) * (1 + 1e-12) + 1e-10 * float(np.linalg.norm(mc))


def local_certificate(bounds: LoopBounds, region_box: dict[str, tuple[float, float]],
                      levels: int = 30, steps: int = 12, exact: bool = True
                      ) -> LocalCertificate | None:
    """The largest box B on which Lemma L holds, among the boxes t·(√(P⁻¹)ᵢᵢ)ᵢ clipped to
    the region (those of the ellipsoids {V_loc ≤ t²}, so that γ_loc = t² when B is not
    clipped): t halved from the region's size at most ``levels`` times until Lemma L holds,
    then bisected ``steps`` times; None when no box is found. ``exact``: the fixed point is
    exactly the origin; otherwise its offset is charged (:func:`offset_holds`)."""
    n = len(bounds.states)
    zero = np.zeros(n)
    jlo, jhi = _jacobian(bounds, zero, zero)
    A = 0.5 * (jlo + jhi)
    try:  # a marginal linearisation (an eigenvalue on the stability boundary) is singular
        if bounds.time == "continuous":
            P = solve_continuous_lyapunov(A.T, -np.eye(n))
        else:
            P = solve_discrete_lyapunov(A.T + np.eye(n), np.eye(n))
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(P)) or np.linalg.eigvalsh(0.5 * (P + P.T)).min() <= 0:
        return None
    P = 0.5 * (P + P.T)
    P = np.array([[float(Fraction(v).limit_denominator(2 ** 20)) for v in row] for row in P])
    P = 0.5 * (P + P.T)  # exact: the entries are already symmetric up to this
    V = _quadratic(P, bounds.states)
    Pq = [[Fraction(P[i, j]) for j in range(n)] for i in range(n)]
    inv_diag = _inverse_diagonal(Pq)
    if inv_diag is None:
        return None
    # the box of the ellipsoid {V_loc ≤ t²}: half widths t·√(P⁻¹)ᵢᵢ, inside the region
    shape = np.sqrt([float(d) for d in inv_diag])
    room = np.array([min(-region_box[s][0], region_box[s][1]) for s in bounds.states])
    if np.any(room <= 0):
        return None

    def box_at(t: float) -> np.ndarray:
        return np.minimum(t * shape, room)

    def holds(t: float) -> float | None:
        b = box_at(t)
        jlo, jhi = _jacobian(bounds, -b, b)
        margin = _decrease_margin(P, jlo, jhi, bounds.time)
        if not margin < 0:
            return None
        gamma = min(round_down(Fraction(float(bi)) ** 2 / d) for bi, d in
                    zip(b, inv_diag, strict=True))
        drift = offset_holds(bounds, P, margin, float(gamma), exact)
        return None if drift is None else (margin, gamma, drift)

    t_hi = float(np.max(room / shape))  # beyond it the box is the region's
    t_lo, ok = t_hi, holds(t_hi)
    k = 0
    while ok is None:
        if k == levels:
            return None
        t_hi, t_lo, k = t_lo, 0.5 * t_lo, k + 1
        ok = holds(t_lo)
    for _ in range(steps if k else 0):  # the largest t at which Lemma L holds, to 2⁻ˢᵗᵉᵖˢ
        t = 0.5 * (t_lo + t_hi)
        got = holds(t)
        t_lo, t_hi, ok = (t, t_hi, got) if got is not None else (t_lo, t, ok)
    b = box_at(t_lo)
    margin, gamma, drift = ok
    box = {s: (-float(bi), float(bi)) for s, bi in zip(bounds.states, b, strict=True)}
    return LocalCertificate(V, gamma, box, margin, drift)


def _inverse_diagonal(P: list[list[Fraction]]) -> list[Fraction] | None:
    """The diagonal of P⁻¹, exactly; None unless P is positive definite (:func:`inverse`)."""
    inv = inverse(P)
    return None if inv is None else [inv[i][i] for i in range(len(P))]


def inverse(P: list[list[Fraction]]) -> list[list[Fraction]] | None:
    """P⁻¹, exactly (Gauss-Jordan in rationals); None unless P is positive definite (every
    pivot of the elimination without row exchanges positive)."""
    n = len(P)
    a = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(P)]
    for c in range(n):
        pv = a[c][c]
        if pv <= 0:
            return None
        a[c] = [v / pv for v in a[c]]
        for r in range(n):
            if r != c and a[r][c] != 0:
                f = a[r][c]
                a[r] = [v - f * w for v, w in zip(a[r], a[c], strict=True)]
    return [a[i][n:] for i in range(n)]
