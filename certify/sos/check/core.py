"""Checked certificates (docs/sos.md, "Checked certificates: the rigour argument").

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
left by the solver are repaired by :mod:`certify.sos.check.support` (``validate(support=True)``).

Scalar linear constraints, plain identities (``add_eq``) and ``nonneg`` scalars are checked
exactly: a row whose float value is farther from its bound than its rounding bound ``δ`` is
decided by the float value, every other row is evaluated in exact rationals
(:mod:`certify.sos.check.rational`). No absolute tolerance enters. A violated row is repaired
(:mod:`certify.sos.check.support`: equalities and violated inequalities solved exactly) and
everything is checked again at the repaired values.

On a set whose variables are boxed, a residual that no Gram margin absorbs is charged
against the constraint (:mod:`certify.sos.check.boxcharge`); a shortfall is paid by moving one
scalar of the objective, and everything is checked again there. A small program that fails
all of this gets an exact rational certificate of the whole program, if it has one
(:func:`certify.sos.check.exact.exact_program`).

The certified object is the polynomial whose float64 coefficients the program holds, at the
float64 decision values ``y`` (or at the exact rational values of ``Validation.exact_y``).
"""

from __future__ import annotations

import logging

import numpy as np

from certify.poly import arrays as A
from certify.sos.check.records import (  # noqa: F401  (re-exported: the records of a check)
    BlockCheck,
    Residual,
    SOSCheck,
    Validation,
    failing_rows,
    linear_failures,
    linear_rows,
)
from certify.sos.finite import require_finite_values

EPS = float(np.finfo(np.float64).eps)
EIG_C = 10.0
log = logging.getLogger(__name__)


def check_sos(con, blocks, y: np.ndarray, grams: list[np.ndarray] | None = None) -> SOSCheck:
    """Check one SOS constraint at decision values ``y``; ``grams`` overrides the Gram
    matrices (e.g. to test the check with a tampered certificate): one finite square
    matrix per block of the constraint, of the block's size, else
    :class:`~certify.errors.InvalidParameterError` (a NaN would compare as no failure)."""
    from certify.sos.gram import gram_map

    if grams is not None:
        grams = _given_grams(grams, [blocks[k].size for k in con.blocks])

    yy = np.concatenate([[1.0], y])
    e = con.expr
    m = e.matrix
    width = m.shape[1]
    rows, cols = np.repeat(np.arange(m.shape[0]), np.diff(m.indptr)), m.indices
    v = yy[:width][cols]  # p = m @ yy and |m| @ |yy|, summed per row in storage order from 0
    p = np.bincount(rows, weights=m.data * v, minlength=m.shape[0])  # (as csr_matvec sums)
    p_abs = np.bincount(rows, weights=np.abs(m.data) * np.abs(v), minlength=m.shape[0])
    p_nnz = np.diff(m.indptr)
    bl = [blocks[k] for k in con.blocks]
    qs = grams if grams is not None else [b.matrix(y) for b in bl]
    if not bl:
        from certify.sos.check.support import exact_coefficient

        bad = float(np.abs(p).max(initial=0.0))
        mc = m.tocsr()
        try:
            ok = all(exact_coefficient(mc, [t], y) == 0 for t in range(mc.shape[0]))
        except (ValueError, OverflowError):  # a non-finite value
            ok = False
        return SOSCheck(con.label, ok, "zero polynomial" if ok else "no Gram basis, nonzero "
                        "polynomial", bad, bad, support_ok=ok)
    # residual over the union of supports: ids shared by p's monomials and every 𝔹_k + 𝔹_k
    st = _structure(e.exponents, [b.basis for b in bl], gram_map)
    ids, n_ids = st.ids, st.n_ids
    r = np.zeros(n_ids)
    bound = np.zeros(n_ids)
    np.add.at(r, ids[0], p)
    np.add.at(bound, ids[0], p_abs)
    terms = st.terms.copy()
    np.add.at(terms, ids[0], p_nnz)
    for b, g, g_abs, (i, j), q, gid in zip(bl, st.g, st.g_abs, st.tri, qs, ids[1:],
                                           strict=False):
        qt = y[b.index] if grams is None else q[i, j]  # Q[i, j] at the triangle entries
        np.add.at(r, gid, -(g @ qt))
        np.add.at(bound, gid, g_abs @ np.abs(qt))
    count, per_block_count, exps = st.count, st.per_block_count, st.exps
    delta = 2.0 * (terms + 2.0) * EPS * bound
    res = Residual(tuple(e.vars), exps, r, delta)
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
                        outside_max, checks, support_ok=False, residual=res)
    worst = min(checks, key=lambda b: b.margin)
    if worst.margin < 0:
        return SOSCheck(con.label, False,
                        f"a Gram block of size {worst.size} has λ_min {worst.min_eig:.3g} < "
                        f"residual bound {worst.residual_norm:.3g} + eig error "
                        f"{worst.eig_error:.3g}", residual_max, outside_max, checks,
                        residual=res)
    return SOSCheck(con.label, True, "Q + R ⪰ 0 proved (Weyl bound)", residual_max,
                    outside_max, checks, residual=res)


class _Structure:
    """What the check of one constraint needs from its exponents and bases alone (the term
    ids, the pair counts ``N_α``, the Gram maps): shared, read only, by every check of a
    constraint of that shape (a solve and its re-solves, the rounds of an alternation)."""

    __slots__ = ("ids", "n_ids", "g", "g_abs", "tri", "count", "per_block_count", "terms",
                 "exps")

    def __init__(self, exponents: np.ndarray, bases: list[np.ndarray], gram_map) -> None:
        from certify.sos.gram import triangle

        maps = [_gram_map(b, gram_map) for b in bases]
        self.g = [g for _, g in maps]
        self.g_abs = [abs(g) for g in self.g]
        self.tri = [triangle(len(b)) for b in bases]
        gexps = [ge for ge, _ in maps]
        self.ids = A.row_ids(exponents, *gexps)
        self.n_ids = n_ids = int(max(x.max(initial=-1) for x in self.ids)) + 1
        self.count = np.zeros(n_ids)  # N_α: ordered pairs over all blocks
        self.per_block_count = []
        self.terms = np.zeros(n_ids)  # the Gram side of k_α
        for g, gid in zip(self.g, self.ids[1:], strict=True):
            pairs = np.asarray(g.sum(axis=1)).ravel()  # weights 1 + 2 = ordered pair counts
            c = np.zeros(n_ids)
            np.add.at(c, gid, pairs)
            self.per_block_count.append(c)
            self.count += c
            np.add.at(self.terms, gid, np.diff(g.indptr))
        self.exps = np.zeros((n_ids, exponents.shape[1]), dtype=np.int64)
        for ex, gid in zip([exponents, *gexps], self.ids, strict=True):
            self.exps[gid] = ex
        for a in (*self.ids, self.count, *self.per_block_count, self.terms, self.exps):
            a.setflags(write=False)


_STRUCT: dict = {}  # (exponents, bases) bytes → _Structure
_STRUCT_MAX = 256


def _structure(exponents: np.ndarray, bases: list[np.ndarray], gram_map) -> _Structure:
    key = (exponents.shape, exponents.tobytes(),
           tuple((b.shape, b.dtype.str, b.tobytes()) for b in bases))
    hit = _STRUCT.get(key)
    if hit is None:
        if len(_STRUCT) >= _STRUCT_MAX:
            _STRUCT.clear()
        hit = _STRUCT[key] = _Structure(np.asarray(exponents, dtype=np.int64), bases,
                                        gram_map)
    return hit


_MAPS: dict = {}  # basis bytes → gram_map(basis), read only here (never mutated)
_MAPS_MAX = 512


def _gram_map(basis: np.ndarray, gram_map):
    """:func:`certify.sos.gram.gram_map`, remembered by the basis' content: programs of one
    shape, checked one after another, share their bases."""
    key = (basis.shape, basis.dtype.str, basis.tobytes())
    hit = _MAPS.get(key)
    if hit is None:
        if len(_MAPS) >= _MAPS_MAX:
            _MAPS.clear()
        hit = _MAPS[key] = gram_map(basis)
    return hit


def _given_grams(grams, sizes: list[int]) -> list[np.ndarray]:
    from certify.errors import InvalidParameterError

    qs = [np.asarray(q, dtype=np.float64) for q in grams]
    if len(qs) != len(sizes):
        raise InvalidParameterError(f"grams: {len(qs)} matrices for a constraint with "
                                    f"{len(sizes)} Gram block(s)")
    for i, (q, k) in enumerate(zip(qs, sizes, strict=True)):
        if q.shape != (k, k):
            raise InvalidParameterError(f"grams[{i}] has shape {q.shape}, the block is "
                                        f"{k} × {k}")
        if not np.all(np.isfinite(q)):
            raise InvalidParameterError(f"grams[{i}] has {int((~np.isfinite(q)).sum())} "
                                        "non-finite entries; a certificate is checked only "
                                        "at finite values")
    return qs


def _outside_zero(con, blocks, y, r, delta, outside) -> bool:
    """Every coefficient of ``p`` outside ``∪(𝔹+𝔹)`` is exactly zero. A computed ``|r̂_α| >
    δ_α`` is certainly nonzero; the others are recomputed in exact rationals."""
    ro = r[outside]
    if not np.all(np.isfinite(ro)) or np.any(np.abs(ro) > delta[outside]):
        return False
    from certify.sos.check.support import exact_coefficient, outside_rows

    m = con.expr.matrix.tocsr()
    try:
        return all(exact_coefficient(m, rows, y) == 0 for rows in outside_rows(con, blocks))
    except (ValueError, OverflowError):  # a non-finite value: nothing exact to compare
        return False


def validate(prog, y: np.ndarray, exact: bool = True, faces: dict | None = None,
             support: bool = True, box: bool = True) -> Validation:
    """Check every SOS constraint of ``prog`` and its linear constraints at ``y``.

    ``y`` must be finite (else :class:`~certify.errors.InvalidParameterError`).
    ``exact=True`` retries a failing small constraint with the exact rational check of
    :mod:`certify.sos.check.exact` (Gram matrices forced onto the boundary of the PSD cone), and a
    small program that fails everything else with an exact certificate of the whole program.
    ``faces`` (block number → exact rational face basis ``W``, from
    :mod:`certify.sos.boundary.facial`) tells that check which face a block lies on.
    ``support=True``: if a coefficient outside ``∪(𝔹+𝔹)`` is not exactly zero or a linear
    row fails, repair ``y`` (:func:`certify.sos.check.support.repair`) and check everything again
    at the repaired values; on success the result records them as ``y`` and the method as
    ``"exact-support"``. ``box=True``: charge unabsorbed residuals of constraints on boxed
    sets (:mod:`certify.sos.check.boxcharge`), paying a shortfall with a scalar of the objective."""
    require_finite_values(y)
    y = np.asarray(y, dtype=np.float64)
    v = _validate(prog, y, exact, faces, box)
    if v.ok:
        return v
    trail = []
    if support and (v.linear or not all(c.support_ok for c in v.sos)):
        from certify.sos.check.support import repair

        y2 = repair(prog, y)
        if y2 is None:
            trail.append("exact-support: no exact repair of the outside coefficients or "
                         "linear rows")
        else:
            v2 = _validate(prog, y2, exact, faces, box)
            for c_old, c in zip(v.sos, v2.sos, strict=True):
                if not c_old.support_ok and c.ok:
                    c.method = "exact-support" if c.method == "float" else \
                        f"exact-support+{c.method}"
            v2.y = y2
            if v2.ok:
                v2.reason += " (exact-support repair)"
                return v2
            trail.append(f"exact-support: at the repaired values, {v2.reason}")
            if not v2.linear and all(c.support_ok for c in v2.sos):
                v = v2
    if box:
        from certify.sos.check.boxcharge import pay

        y0 = v.y if v.y is not None else y
        y3, how = pay(prog, y0, v)
        if y3 is not None:
            v3 = _validate(prog, y3, exact, faces, box)
            if v3.ok:
                v3.y = y3
                v3.argument = f"box-charge, {how}"
                v3.reason += f" (box charge {how})"
                return v3
            trail.append(f"box charge {how}: {v3.reason}")
        elif how:
            trail.append(how)
    if exact and box and prog.objective is not None and any(  # the exact checks deferred
            not c.ok and (c.charged_in or (c.charge is not None and c.charge.applicable))
            for c in v.sos):
        v4 = _validate(prog, y, exact, faces, box, defer=False)
        if v4.ok:
            return v4
    if exact:
        from certify.sos.check.exact import exact_program

        ex, why = exact_program(prog, y, faces)
        if ex is not None:
            for c in v.sos:
                if not c.ok:
                    c.ok, c.method = True, "exact-program"
                    c.reason = "proved by the exact certificate of the whole program"
            return Validation(True, f"exact rational certificate of the whole program ({why})",
                              v.sos, v.linear_violation, [], None, ex, "exact-program")
        if why:
            trail.append(f"exact program: {why}")
    v.y = None
    if trail:
        v.reason += "; " + "; ".join(trail)
    return v


def _validate(prog, y, exact, faces, box, defer: bool = True) -> Validation:
    """One pass: Weyl checks, the box argument, then the exact check of what still fails.
    ``defer``: in a program with an objective, a constraint whose box shortfall can be paid
    skips the (costly) exact check; :func:`validate` runs it if paying fails."""
    sos = [check_sos(con, prog.blocks, y) for con in prog.sos]
    charged = 0.0
    if box and not all(c.ok for c in sos):
        from certify.sos.check.boxcharge import charge_all

        charged = charge_all(prog, sos, y)
    if exact and not all(c.ok for c in sos):
        from certify.sos.check.exact import exact_check

        payable = box and defer and prog.objective is not None
        redo = False
        for i, con in enumerate(prog.sos):
            c = sos[i]
            if c.ok or (payable and (c.charged_in is not None or (
                    c.charge is not None and c.charge.applicable))):
                continue
            sos[i] = exact_check(con, prog.blocks, y, c, faces)
            redo = redo or sos[i].ok
        if redo and box:
            charged += charge_all(prog, sos, y)
    viol, linear = linear_failures(prog, y)
    argument = "box-charge" if charged else "Weyl"
    if any(c.method == "exact" for c in sos):
        argument += "+exact"
    bad = [c for c in sos if not c.ok]
    if bad:
        return Validation(False, f"{bad[0].label}: {bad[0].reason}", sos, viol, linear,
                          argument=argument, charged=charged)
    if linear:
        return Validation(False, f"linear constraints fail (checked exactly): {linear[0]}"
                          + (f" and {len(linear) - 1} more" if len(linear) > 1 else ""),
                          sos, viol, linear, argument=argument, charged=charged)
    return Validation(True, f"{len(sos)} SOS constraints proved", sos, viol, linear,
                      argument=argument, charged=charged)
