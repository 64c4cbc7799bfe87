"""Checked certificates (DESIGN.md, "A certificate is a claim we check").

After a solve, each SOS constraint "``p`` is SOS" is checked without the solver. From the
returned decision values ``y`` (float64) we recompute the coefficients ``p_α`` of the claimed
polynomial and each Gram matrix ``Q_k``, and form the residual ``r = p − Σ_k m_kᵀ Q_k m_k``
(``m_k = x^{𝔹_k}``, Theorem 1).

**Soundness.** If every monomial of ``r`` lies in ``∪_k (𝔹_k + 𝔹_k)``, spread each ``r_α``
evenly over the ``N_α`` ordered index pairs ``(k; i, j)`` with ``β_i + β_j = α``:
``R_k[i, j] = r_α / N_α``. Then ``Σ_k m_kᵀ R_k m_k = r`` exactly, ``R_k`` is symmetric and
``‖R_k‖₂ <= ‖R_k‖_F = (Σ_α N_{k,α} r_α² / N_α²)^{1/2}``. So ``p = Σ_k m_kᵀ (Q_k + R_k) m_k``
and, by Weyl's inequality, ``Q_k + R_k ⪰ 0`` — hence ``p`` is SOS — whenever for every block

    λ̂_min(Q_k) − e_k − ‖R_k‖_F >= 0,   e_k = C · n_k · ε · ‖Q_k‖_F   (C = 10, ε = 2⁻⁵²),

where ``λ̂_min`` is LAPACK's ``eigvalsh`` (backward stable: the computed eigenvalues are exact
for a perturbation of norm ``<= p(n) ε ‖Q‖₂``; ``C·n`` is our stated bound for ``p(n)``).
The rounding of the residual itself is covered by replacing ``|r_α|`` with
``|r̂_α| + δ_α``, ``δ_α = 2 (k_α + 2) ε (Σ|C_α||[1,y]| + Σ w|Q_ij|)`` (``k_α`` terms in the
two dot products). A residual term outside ``∪_k (𝔹_k + 𝔹_k)`` fails the check unless it
is exactly zero: ``|r̂_α| > δ_α`` fails at once, the others are recomputed in exact
rationals from the float64 data and ``y`` (a computed zero proves nothing). Such terms
left by the solver are repaired by :mod:`certify.sos.support` (``validate(support=True)``).

The certified object is the polynomial whose float64 coefficients the program holds, at the
float64 decision values ``y``. Scalar linear constraints and plain identities (``add_eq``)
are checked to a stated tolerance only; they are recorded, never hidden.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from certify import _arrays as A

EPS = float(np.finfo(np.float64).eps)
EIG_C = 10.0


@dataclass
class BlockCheck:
    size: int
    min_eig: float
    eig_error: float
    residual_norm: float
    margin: float  # min_eig − eig_error − residual_norm; >= 0 proves the block


@dataclass
class SOSCheck:
    """The record of one SOS constraint's check."""

    label: str
    ok: bool
    reason: str
    residual_max: float  # max |r_α| (computed)
    outside_max: float  # max |r_α| over monomials outside ∪(𝔹+𝔹)
    blocks: list[BlockCheck] = field(default_factory=list)
    method: str = "float"  # "float" (Weyl bound above) or "exact" (rational, see exact.py);
    # prefixed "exact-support" when checked at the repaired y' of certify/sos/support.py
    support_ok: bool = True  # False: a coefficient outside ∪(𝔹+𝔹) is not exactly zero

    @property
    def min_margin(self) -> float:
        return min((b.margin for b in self.blocks), default=0.0)


@dataclass
class Validation:
    """All checks of one solution. ``ok`` iff every SOS check passes and the linear
    constraints hold to ``linear_tol``."""

    ok: bool
    reason: str
    sos: list[SOSCheck]
    linear_violation: float = 0.0
    linear_tol: float = 0.0
    y: np.ndarray | None = None  # the decision values checked, when the support repair moved them

    def __repr__(self) -> str:
        lines = [f"Validation(ok={self.ok}, reason={self.reason!r})"]
        for c in self.sos:
            lines.append(f"  {c.label}: ok={c.ok} margin={c.min_margin:.3g} "
                         f"residual={c.residual_max:.3g} ({c.method}) {c.reason}")
        return "\n".join(lines)


def check_sos(con, blocks, y: np.ndarray, grams: list[np.ndarray] | None = None) -> SOSCheck:
    """Check one SOS constraint at decision values ``y``; ``grams`` overrides the Gram
    matrices (e.g. to test the check with a tampered certificate)."""
    from certify.sos.gram import gram_map, triangle

    yy = np.concatenate([[1.0], y])
    e = con.expr
    m = e.matrix
    width = m.shape[1]
    p = m @ yy[:width]
    p_abs = abs(m) @ np.abs(yy[:width])
    p_nnz = np.diff(m.indptr)
    bl = [blocks[k] for k in con.blocks]
    qs = grams if grams is not None else [b.matrix(y) for b in bl]
    if not bl:
        from certify.sos.support import exact_coefficient

        bad = float(np.abs(p).max(initial=0.0))
        mc = m.tocsr()
        try:
            ok = all(exact_coefficient(mc, [t], y) == 0 for t in range(mc.shape[0]))
        except (ValueError, OverflowError):  # a non-finite value
            ok = False
        return SOSCheck(con.label, ok, "zero polynomial" if ok else "no Gram basis, nonzero "
                        "polynomial", bad, bad, support_ok=ok)
    # residual over the union of supports: ids shared by p's monomials and every 𝔹_k + 𝔹_k
    maps = [gram_map(b.basis) for b in bl]
    tri = [triangle(b.size) for b in bl]
    gexps = [g[0] for g in maps]
    ids = A.row_ids(e.exponents, *gexps)
    n_ids = int(max(x.max(initial=-1) for x in ids)) + 1
    r = np.zeros(n_ids)
    bound = np.zeros(n_ids)
    count = np.zeros(n_ids)  # N_α: ordered pairs over all blocks
    per_block_count = []
    np.add.at(r, ids[0], p)
    np.add.at(bound, ids[0], p_abs)
    terms = np.zeros(n_ids)
    np.add.at(terms, ids[0], p_nnz)
    for (_gexp, g), (i, j), q, gid in zip(maps, tri, qs, ids[1:], strict=False):
        qt = q[i, j]
        np.add.at(r, gid, -(g @ qt))
        np.add.at(bound, gid, abs(g) @ np.abs(qt))
        pairs = np.asarray(g.sum(axis=1)).ravel()  # weights 1 + 2 = ordered pair counts
        c = np.zeros(n_ids)
        np.add.at(c, gid, pairs)
        per_block_count.append(c)
        count += c
        np.add.at(terms, gid, np.diff(g.indptr))
    delta = 2.0 * (terms + 2.0) * EPS * bound
    rabs = np.abs(r) + delta
    outside = count == 0
    outside_max = float(np.abs(r[outside]).max(initial=0.0)) if outside.any() else 0.0
    residual_max = float(np.abs(r).max(initial=0.0))
    checks = []
    for q, c in zip(qs, per_block_count, strict=False):
        with np.errstate(divide="ignore", invalid="ignore"):
            rn = float(np.sqrt(np.sum(np.where(count > 0, c * rabs**2 / np.maximum(count, 1)**2,
                                               0.0))))
        lam = float(np.linalg.eigvalsh(q)[0]) if len(q) else 0.0
        err = EIG_C * len(q) * EPS * float(np.linalg.norm(q))
        checks.append(BlockCheck(len(q), lam, err, rn, lam - err - rn))
    if outside.any() and not _outside_zero(con, blocks, y, r, delta, outside):
        return SOSCheck(con.label, False, "residual has monomials outside the Gram basis "
                        f"𝔹+𝔹 (max {outside_max:.3g}, not exactly zero)", residual_max,
                        outside_max, checks, support_ok=False)
    worst = min(checks, key=lambda b: b.margin)
    if worst.margin < 0:
        return SOSCheck(con.label, False,
                        f"a Gram block of size {worst.size} has λ_min {worst.min_eig:.3g} < "
                        f"residual bound {worst.residual_norm:.3g} + eig error "
                        f"{worst.eig_error:.3g}", residual_max, outside_max, checks)
    return SOSCheck(con.label, True, "Q + R ⪰ 0 proved (Weyl bound)", residual_max,
                    outside_max, checks)


def _outside_zero(con, blocks, y, r, delta, outside) -> bool:
    """Every coefficient of ``p`` outside ``∪(𝔹+𝔹)`` is exactly zero. A computed ``|r̂_α| >
    δ_α`` is certainly nonzero; the others are recomputed in exact rationals."""
    ro = r[outside]
    if not np.all(np.isfinite(ro)) or np.any(np.abs(ro) > delta[outside]):
        return False
    from certify.sos.support import exact_coefficient, outside_rows

    m = con.expr.matrix.tocsr()
    try:
        return all(exact_coefficient(m, rows, y) == 0 for rows in outside_rows(con, blocks))
    except (ValueError, OverflowError):  # a non-finite value: nothing exact to compare
        return False


def validate(prog, y: np.ndarray, linear_tol: float = 1e-7, exact: bool = True,
             faces: dict | None = None, support: bool = True) -> Validation:
    """Check every SOS constraint of ``prog`` and its linear constraints at ``y``.

    ``exact=True`` retries a failing small constraint with the exact rational check of
    :mod:`certify.sos.exact` (Gram matrices forced onto the boundary of the PSD cone).
    ``faces`` (block number → exact rational face basis ``W``, from
    :mod:`certify.sos.facial`) tells that check which face a block lies on.
    ``support=True``: if a coefficient outside ``∪(𝔹+𝔹)`` is not exactly zero, repair ``y``
    (:func:`certify.sos.support.repair`) and check everything again at the repaired values;
    on success the result records them as ``y`` and the method as ``"exact-support"``."""
    v = _validate(prog, y, linear_tol, exact, faces)
    if v.ok or not support or all(c.support_ok for c in v.sos):
        return v
    from certify.sos.support import repair

    y2 = repair(prog, y)
    if y2 is None:
        v.reason += "; exact-support: no exact repair of the outside coefficients"
        return v
    v2 = _validate(prog, y2, linear_tol, exact, faces)
    if not v2.ok:
        v.reason += f"; exact-support: at the repaired values, {v2.reason}"
        return v
    for c_old, c in zip(v.sos, v2.sos, strict=True):
        if not c_old.support_ok:
            c.method = "exact-support" if c.method == "float" else f"exact-support+{c.method}"
    v2.reason += " (exact-support repair)"
    v2.y = y2
    return v2


def _validate(prog, y, linear_tol, exact, faces) -> Validation:
    sos = []
    for con in prog.sos:
        chk = check_sos(con, prog.blocks, y)
        if not chk.ok and exact:
            from certify.sos.exact import exact_check

            chk = exact_check(con, prog.blocks, y, chk, faces)
        sos.append(chk)
    yy = np.concatenate([[1.0], y])
    viol = 0.0
    for rows in prog.ineq_rows.rows:
        viol = max(viol, float(np.maximum(-(A.pad(rows, len(yy)) @ yy), 0.0).max(initial=0.0)))
    for rows in _plain_eq_rows(prog):
        viol = max(viol, float(np.abs(A.pad(rows, len(yy)) @ yy).max(initial=0.0)))
    for idx in prog.nonneg:
        viol = max(viol, float(np.maximum(-y[idx], 0.0).max(initial=0.0)))
    bad = [c for c in sos if not c.ok]
    if bad:
        return Validation(False, f"{bad[0].label}: {bad[0].reason}", sos, viol, linear_tol)
    if viol > linear_tol:
        return Validation(False, f"linear constraints violated by {viol:.3g} > {linear_tol:g}",
                          sos, viol, linear_tol)
    return Validation(True, f"{len(sos)} SOS constraints proved", sos, viol, linear_tol)


def _plain_eq_rows(prog):
    """Equality rows that are not part of an SOS constraint's coefficient matching."""
    return [e.matrix for e in prog.identities] + list(prog.linear_eq_rows)
