"""Exact rational check for certificates on the boundary of the PSD cone.

When ``p`` has real zeros, every Gram matrix of ``p`` is singular (``Q m(x₀) = 0``), so the
floating-point bound of :mod:`certify.sos.check.core` cannot prove it. For small constraints we
then follow Peyrl & Parrilo (2008) with one step of facial reduction:

1. take the numerical kernel of each ``Q_k`` and round a reduced-echelon basis of it to small
   rationals ``V_k`` (within a tolerance set by the eigenvalue gap) — or use the exact face
   basis given by :mod:`certify.sos.boundary.facial`;
2. parametrise ``Q_k = W_k G_k W_kᵀ`` with ``W_k`` an exact rational basis of ``V_k^⊥``;
3. bring the least-squares ``G_k`` onto the coefficient-matching equations
   ``Σ_{β_i+β_j=α} Q_ij = p_α`` (``p_α`` the exact rational value of ``C_α · [1, y]``):
   a floating-point least-squares correction, rounding to a fine dyadic grid, then an
   *exact* solve for the pivot entries of the reduced echelon form of the equations, so that
   they hold exactly (checked again term by term);
4. verify ``G_k ≻ 0`` by an exact LDLᵀ. Then ``p = Σ_k m_kᵀ W_k G_k W_kᵀ m_k`` holds in exact
   arithmetic with ``W_k G_k W_kᵀ ⪰ 0``: ``p`` is SOS, no rounding argument needed.

Steps 1–3 only choose the candidate; the final term-by-term check of step 3 and step 4
are the proof, so a poor kernel or rounding can make the check fail, never pass wrongly.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from certify.sos.check.records import SOSCheck
from certify.sos.gram import triangle

MAX_SIZE = 20  # total Gram dimension handled exactly (pure-Python rationals)
KERNEL_TOL = 1e-6


def _rat(x: float, den: int | None = None) -> Fraction:
    f = Fraction(float(x))
    return f.limit_denominator(den) if den else f


def pivot_step(m: list[list[Fraction]], r: int, row: int, c: int) -> None:
    """One exact Gauss–Jordan step in place: move ``row`` to ``r``, scale its entry in
    column ``c`` to 1 and clear column ``c`` in every other row."""
    m[r], m[row] = m[row], m[r]
    inv = 1 / m[r][c]
    m[r] = [v * inv for v in m[r]]
    for i in range(len(m)):
        if i != r and m[i][c] != 0:
            f = m[i][c]
            m[i] = [a - f * b for a, b in zip(m[i], m[r], strict=True)]


def _rref(rows: list[list[Fraction]]) -> tuple[list[list[Fraction]], list[int]]:
    m = [r[:] for r in rows]
    pivots, r = [], 0
    n_cols = len(m[0]) if m else 0
    for c in range(n_cols):
        piv = next((i for i in range(r, len(m)) if m[i][c] != 0), None)
        if piv is None:
            continue
        pivot_step(m, r, piv, c)
        pivots.append(c)
        r += 1
        if r == len(m):
            break
    return m[:r], pivots


def _nullspace(rows: list[list[Fraction]], n: int) -> list[list[Fraction]]:
    if not rows:
        return [[Fraction(int(i == j)) for i in range(n)] for j in range(n)]
    red, piv = _rref(rows)
    free = [c for c in range(n) if c not in piv]
    basis = []
    for f in free:
        v = [Fraction(0)] * n
        v[f] = Fraction(1)
        for r, pc in zip(red, piv, strict=False):
            v[pc] = -r[f]
        basis.append(v)
    return basis


def _simplest(x: float, tol: float, max_den: int = 1000) -> Fraction | None:
    """The rational with the smallest denominator within ``tol`` of ``x``."""
    f = Fraction(float(x))
    for d in range(1, max_den + 1):
        g = f.limit_denominator(d)
        if abs(g - f) <= tol:
            return g
    return None


def _kernel_sizes(w: np.ndarray) -> list[int]:
    """Plausible kernel dimensions of a numerically singular PSD matrix, best first: cuts at
    a large relative gap in the sorted eigenvalues."""
    scale = max(1.0, float(np.abs(w).max(initial=0.0)))
    small = np.flatnonzero(w < KERNEL_TOL * scale)
    cands = []
    for d in range(1, len(small) + 1):
        if d < len(w) and w[d] > 0:
            cands.append((w[d] / max(abs(w[d - 1]), 1e-300), d))
    return [d for ratio, d in sorted(cands, reverse=True) if ratio > 10][:2]


def _rational_kernel(q: np.ndarray, d: int) -> list[list[Fraction]] | None:
    """A rational basis (reduced echelon rows) of the ``d`` smallest eigenvectors of ``q``."""
    w, v = np.linalg.eigh(q)
    tol = max(1e-4, 10 * float(np.abs(w[:d]).max()) / float(w[d])) if d < len(w) else 1e-4
    rows = []
    for r in float_rref(v[:, :d].T):
        fr = [_simplest(x, tol) for x in r]
        if any(f is None for f in fr):
            return None
        rows.append(fr)
    return rows


def float_rref(m: np.ndarray, pivot_tol: float = 1e-9) -> np.ndarray:
    """Reduced row echelon form with partial pivoting; a column whose best pivot is below
    ``pivot_tol`` is noise, zeroed and skipped."""
    m = m.astype(np.float64).copy()
    r = 0
    for c in range(m.shape[1]):
        if r == m.shape[0]:
            break
        piv = r + int(np.argmax(np.abs(m[r:, c])))
        if abs(m[piv, c]) < pivot_tol:
            m[r:, c] = 0.0
            continue
        m[[r, piv]] = m[[piv, r]]
        m[r] /= m[r, c]
        for i in range(m.shape[0]):
            if i != r:
                m[i] -= m[i, c] * m[r]
        r += 1
    return m[:r]


def is_positive_definite(g: list[list[Fraction]]) -> bool:
    """A symmetric rational matrix is positive definite: exact LDLᵀ, every pivot positive."""
    a = [r[:] for r in g]
    n = len(a)
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            if f:
                for j in range(k + 1, n):
                    a[i][j] -= f * a[k][j]
    return True


def exact_check(con, blocks, y: np.ndarray, chk: SOSCheck,
                faces: dict[int, list[list[Fraction]]] | None = None) -> SOSCheck:
    """Try to prove ``con`` exactly; returns ``chk`` (with an amended reason) on failure.

    ``faces`` maps a block number to an exact rational basis ``W`` (a list of columns) of
    the face it lies on (from :mod:`certify.sos.boundary.facial`): that block is then parametrised
    as ``W G Wᵀ`` directly instead of by rounding its numerical kernel. Soundness does not
    depend on where ``W`` comes from: any rational ``W`` works, ``W G Wᵀ ⪰ 0`` when
    ``G ≻ 0``."""
    from certify.poly import arrays as A
    from certify.sos.gram import triangle

    bl = [blocks[k] for k in con.blocks]
    total = sum(b.size for b in bl)
    if not bl or total > MAX_SIZE:
        return chk

    def fail(why: str) -> SOSCheck:
        chk.reason += f"; exact check: {why}"
        return chk

    m = con.expr.matrix.tocsr()
    if not np.all(np.isfinite(y[: m.shape[1] - 1])):
        return fail("non-finite decision values")
    yy = [Fraction(1)] + [_rat(v) for v in y[: m.shape[1] - 1]]
    p = [sum((_rat(d) * yy[j] for d, j in zip(m.data[m.indptr[t]:m.indptr[t + 1]],
                                                m.indices[m.indptr[t]:m.indptr[t + 1]],
                                                strict=True)),
             Fraction(0)) for t in range(m.shape[0])]
    ids = A.row_ids(con.expr.exponents, *[b.basis[triangle(b.size)[0]] + b.basis[
        triangle(b.size)[1]] for b in bl])
    n_ids = int(max(x.max(initial=-1) for x in ids)) + 1
    rhs = [Fraction(0)] * n_ids
    for t, a in enumerate(ids[0]):
        rhs[a] += p[t]
    cols: list[list[Fraction]] = []  # columns of L, one per entry of each G_k
    meta = []
    for kb, b, gid in zip(con.blocks, bl, ids[1:], strict=False):
        q = b.matrix(y)
        if faces is not None and kb in faces:
            w = faces[kb]
        else:
            w_eig = np.linalg.eigvalsh(q)
            ker: list[list[Fraction]] | None = []
            if w_eig[0] <= KERNEL_TOL * max(1.0, float(np.abs(w_eig).max())):
                ker = next((k for k in (_rational_kernel(q, d) for d in _kernel_sizes(w_eig))
                            if k is not None), None)
            if ker is None:
                return fail(f"no rational kernel found for a block of size {b.size}")
            w = _nullspace(ker, b.size)
        wm = np.array([[float(x) for x in col] for col in w]).T  # (n, r)
        r = wm.shape[1]
        g_num = np.linalg.lstsq(wm, np.linalg.lstsq(wm, q, rcond=None)[0].T, rcond=None)[0]
        if np.linalg.eigvalsh((g_num + g_num.T) / 2)[0] <= 0:  # the exact LDLᵀ would fail
            return fail(f"the Gram matrix of a block of size {b.size} is not positive "
                        f"definite on its face ({r} of {b.size}) in floating point")
        ti, tj = triangle(b.size)
        alpha_of = {(i, j): int(gid[t]) for t, (i, j) in enumerate(zip(ti.tolist(),
                                                                        tj.tolist(), strict=False))}
        gi, gj = triangle(r)
        start = len(cols)
        for a_, b_ in zip(gi.tolist(), gj.tolist(), strict=False):
            col = [Fraction(0)] * n_ids  # Q = W G Wᵀ: entry G_ab (and G_ba) feeds Q_ij
            for i in range(b.size):
                for j in range(b.size):
                    c = w[a_][i] * w[b_][j] + (w[b_][i] * w[a_][j] if a_ != b_ else 0)
                    if c:
                        col[alpha_of[(i, j) if i <= j else (j, i)]] += c
            cols.append(col)
        meta.append((start, r, g_num))
    g = _project(cols, rhs, np.concatenate([g_num[triangle(r)] for _, r, g_num in meta]))
    if g is None:
        return fail("the polynomial is not matched exactly on this face")
    rows = [[cols[c][a] for c in range(len(cols))] for a in range(n_ids)]
    for a in range(n_ids):
        if sum((x * v for x, v in zip(rows[a], g, strict=False)), Fraction(0)) != rhs[a]:
            return fail("the polynomial is not matched exactly on this face")
    for start, r, _ in meta:
        gi, gj = triangle(r)
        gm = [[Fraction(0)] * r for _ in range(r)]
        for k, (a_, b_) in enumerate(zip(gi.tolist(), gj.tolist(), strict=False)):
            gm[a_][b_] = gm[b_][a_] = g[start + k]
        if not is_positive_definite(gm):
            return fail("rounded Gram matrix is not positive definite on the face")
    how = "on the given face" if faces and any(k in faces for k in con.blocks) else \
        "(facial reduction)"
    return SOSCheck(con.label, True, f"exact rational Gram certificate {how}",
                    chk.residual_max, chk.outside_max, chk.blocks, method="exact")


def _project(cols: list[list[Fraction]], rhs: list[Fraction], g0: np.ndarray
             ) -> list[Fraction] | None:
    """An exact rational solution ``g`` of ``L g = rhs`` near ``g0`` (``L``'s columns
    ``cols``), or None when the equations have no solution.

    First a least-squares correction in floating point brings ``g0`` onto the equations up to
    rounding. Its entries are then rounded to a dyadic grid fine enough to keep every digit
    that matters. Last, the reduced echelon form of ``[L | rhs]`` (exact) gives the pivot
    entries from the others, so that the equations hold exactly."""
    n = len(cols)
    if n == 0:
        return [] if all(v == 0 for v in rhs) else None
    lf = np.array([[float(c[a]) for c in cols] for a in range(len(rhs))])
    rf = np.array([float(v) for v in rhs])
    g1 = g0 - np.linalg.lstsq(lf, lf @ g0 - rf, rcond=None)[0]
    scale = max(1.0, float(np.abs(g1).max(initial=0.0)))
    shift = 60 - int(np.ceil(np.log2(scale)))  # 2^-shift ≈ 2^-60 · max|g|
    g = [Fraction(int(np.round(v * 2.0**shift)), 2**shift) if shift >= 0 else
         Fraction(int(np.round(v / 2.0**-shift)) * 2**-shift) for v in g1]
    red, piv = _rref([[c[a] for c in cols] + [rhs[a]] for a in range(len(rhs))])
    if piv and piv[-1] == n:  # a row 0 = nonzero
        return None
    pivots = set(piv)
    free = [c for c in range(n) if c not in pivots]
    for row, pc in zip(red, piv, strict=True):
        g[pc] = row[n] - sum((row[f] * g[f] for f in free if row[f]), Fraction(0))
    return g



MAX_PROGRAM = 300  # decision values of a program handled by the whole-program check


def _face(q: np.ndarray, given) -> list[list[Fraction]] | None:
    """Columns of an exact rational basis ``W`` of the face ``Q = W G Wᵀ`` of one block:
    the given face, ``[]`` for a zero block, the identity for a clearly definite one, else
    the complement of a rounded kernel (as in :func:`exact_check`)."""
    n = len(q)
    if given is not None:
        return given
    w = np.linalg.eigvalsh(q)
    tol = KERNEL_TOL * max(1.0, float(np.abs(w).max(initial=0.0)))
    if w[-1] <= tol:
        return []
    if w[0] > tol:
        return [[Fraction(int(i == j)) for i in range(n)] for j in range(n)]
    ker = next((k for k in (_rational_kernel(q, d) for d in _kernel_sizes(w))
                if k is not None), None)
    return None if ker is None else _nullspace(ker, n)


def exact_program(prog, y: np.ndarray, faces: dict | None = None
                  ) -> tuple[list[Fraction] | None, str]:
    """An exact rational certificate of the whole (small) program near ``y``, or
    ``(None, why)``.

    Unlike :func:`exact_check`, which keeps every polynomial ``p`` fixed at ``y``, this moves
    the scalars and free coefficients too, so that constraints coupled through them (a
    multiplier ``s`` of ``x + 1 − s(1 − x²)`` SOS that must be exactly ½) can all hold at
    once: every block is put on a face ``Q_k = W_k G_k W_kᵀ``, every equality row of the
    program is solved exactly for ``(z, G)`` (``z`` the other decision values), as in
    :func:`_project`. The proof is the final check, independent of how the point was
    chosen: each SOS constraint's coefficients ``p(y*) = Σ_k coeff(m_kᵀ Q_k m_k)`` exactly,
    ``G_k ≻ 0`` by exact LDLᵀ, every linear row and ``nonneg`` scalar exactly. The objective
    is held at its value at ``y`` (rounded to float64 first), so the bound is not moved."""
    from certify.poly import arrays as A
    from certify.sos.check.rational import row_values
    from certify.sos.check.records import linear_rows
    from certify.sos.gram import gram_map

    n_y = prog.space.n
    total = sum(b.size for b in prog.blocks)
    if not prog.blocks or total > MAX_SIZE or n_y > MAX_PROGRAM:
        return None, ""
    in_gram = np.zeros(n_y, dtype=bool)
    for b in prog.blocks:
        in_gram[b.index] = True
    free = np.flatnonzero(~in_gram)
    unk = {int(j): u for u, j in enumerate(free)}  # y column → unknown number
    expand: dict[int, list[tuple[int, Fraction]]] = {}  # Gram y column → Σ coef · G unknown
    g0 = [float(y[j]) for j in free]
    meta = []
    for k, b in enumerate(prog.blocks):
        q = b.matrix(y)
        w = _face(q, None if faces is None else faces.get(k))
        if w is None:
            return None, f"no rational kernel found for block {k} of size {b.size}"
        r = len(w)
        start = len(g0)
        if r:
            wm = np.array([[float(x) for x in col] for col in w]).T
            g_num = np.linalg.lstsq(wm, np.linalg.lstsq(wm, q, rcond=None)[0].T, rcond=None)[0]
            ga, gb = triangle(r)
            g0 += [float(v) for v in ((g_num + g_num.T) / 2)[ga, gb]]
        ti, tj = triangle(b.size)
        for t, (i, j) in enumerate(zip(ti.tolist(), tj.tolist(), strict=True)):
            terms = []
            if r:
                for u, (a_, c_) in enumerate(zip(ga.tolist(), gb.tolist(), strict=True)):
                    c = w[a_][i] * w[c_][j] + (w[c_][i] * w[a_][j] if a_ != c_ else 0)
                    if c:
                        terms.append((start + u, c))
            expand[int(b.index[t])] = terms
        meta.append((start, r, w))
    eq = sp.csr_matrix(prog.eq_rows.stack(1 + n_y))
    if prog.objective is not None:  # keep the objective value: the bound is that of y
        from certify.sos.check.rational import objective_value

        o = sp.csr_matrix(A.pad(sp.csr_matrix(prog.objective), 1 + n_y))
        shift = sp.csr_matrix(([-float(objective_value(prog, y))], ([0], [0])), shape=o.shape)
        eq = sp.vstack([eq, o + shift], format="csr")
    n_u = len(g0)
    cols = [[Fraction(0)] * eq.shape[0] for _ in range(n_u)]
    rhs = [Fraction(0)] * eq.shape[0]
    for a in range(eq.shape[0]):
        for d, j in zip(eq.data[eq.indptr[a]:eq.indptr[a + 1]].tolist(),
                        eq.indices[eq.indptr[a]:eq.indptr[a + 1]].tolist(), strict=True):
            d = Fraction(d)
            if j == 0:
                rhs[a] -= d
            elif j - 1 in unk:
                cols[unk[j - 1]][a] += d
            else:
                for u, c in expand[j - 1]:
                    cols[u][a] += d * c
    sol = _project(cols, rhs, np.array(g0)) if n_u else []
    if sol is None:
        return None, "the equality rows have no exact solution on these faces"
    ystar: list[Fraction] = [Fraction(0)] * n_y
    for j, u in unk.items():
        ystar[j] = sol[u]
    for j, terms in expand.items():
        ystar[j] = sum((sol[u] * c for u, c in terms), Fraction(0))
    for start, r, _ in meta:  # G_k ≻ 0 exactly
        ga, gb = triangle(r)
        gm = [[Fraction(0)] * r for _ in range(r)]
        for t, (a_, c_) in enumerate(zip(ga.tolist(), gb.tolist(), strict=True)):
            gm[a_][c_] = gm[c_][a_] = sol[start + t]
        if r and not is_positive_definite(gm):
            return None, "a rounded Gram matrix is not positive definite on its face"
    for con in prog.sos:  # the proof: p(y*) = Σ_k coeff(m_kᵀ Q_k m_k) exactly
        bl = [prog.blocks[k] for k in con.blocks]
        maps = [gram_map(b.basis) for b in bl]
        ids = A.row_ids(con.expr.exponents, *[g[0] for g in maps])
        n_ids = int(max(x.max(initial=-1) for x in ids)) + 1
        res = [Fraction(0)] * n_ids
        for t, v in zip(ids[0].tolist(), row_values(con.expr.matrix, ystar), strict=True):
            res[t] += v
        for b, (_, g), gid in zip(bl, maps, ids[1:], strict=True):
            qv = [ystar[int(j)] for j in b.index]
            g = g.tocsr()
            for a in range(g.shape[0]):
                lo, hi = g.indptr[a], g.indptr[a + 1]
                res[int(gid[a])] -= sum((Fraction(wt) * qv[c] for wt, c in zip(
                    g.data[lo:hi].tolist(), g.indices[lo:hi].tolist(), strict=True)),
                    Fraction(0))
        if any(res):
            return None, f"{con.label} is not matched exactly"
    for kind, m in linear_rows(prog):
        vals = row_values(m, ystar)
        if any(v < 0 for v in vals) if kind == "inequality" else any(vals):
            return None, f"a linear {kind} row fails at the exact point"
    if any(ystar[int(j)] < 0 for idx in prog.nonneg for j in idx):
        return None, "a nonneg scalar is negative at the exact point"
    return ystar, f"{len(prog.sos)} SOS constraints, {eq.shape[0]} equations"
