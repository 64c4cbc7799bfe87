"""Exact support repair: outside coefficients forced to zero (docs/sos.md, "Exact support").

The same repair puts plain identities (``add_eq``) and linear equalities exactly onto their
rows, and makes violated linear inequalities exactly active.

For "``p`` is SOS" with Gram blocks ``𝔹_k``, a monomial ``α`` of ``p`` outside
``∪_k (𝔹_k + 𝔹_k)`` gets no Gram contribution, so its coefficient ``p_α = C_α · [1, y]``
must be *exactly* zero. A solver leaves ``~1e-15`` there, and no margin can absorb it
(:mod:`certify.sos.check.core`). :func:`repair` proposes decision values ``y'`` close to ``y``
on which those affine equations hold exactly for every SOS constraint at once:

1. stack the equations ``C_α · [1, y] = 0`` in exact rationals (``Fraction`` of the float64
   data), restricted to the decision variables they involve;
2. a floating-point least-squares (minimum-norm) correction puts ``y`` onto them up to
   rounding; the involved values are rounded to a dyadic grid ``2^(e−50)`` (``2^e`` above
   their magnitude), so that short dyadic combinations of them stay float64 numbers;
3. an exact reduced echelon form with complete pivoting (largest pivot first) solves the
   pivot variables from the others, exactly; the pivots are rounded to float64.

This only *chooses* ``y'``. The proof is the ordinary check at ``y'``
(:func:`certify.sos.check.core.check_sos`), which verifies every outside coefficient that is
not obviously nonzero exactly in rationals from the float64 values, and bounds the inside
residual by the Weyl margin. If rounding the pivots to float64 breaks an equation, that
check fails: a failure, never a wrong claim.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from certify.poly import arrays as A
from certify.sos.check.exact import pivot_step

MAX_WORK = 2_000_000  # (equations)² × (variables involved) for the exact elimination
GRID_BITS = 50


def outside_rows(con, blocks) -> list[np.ndarray]:
    """For each monomial of ``con.expr`` outside every ``𝔹_k + 𝔹_k``: the row numbers of
    ``con.expr`` carrying it (one group per monomial)."""
    from certify.sos.gram import gram_map

    e = con.expr
    bl = [blocks[k] for k in con.blocks]
    if not bl:
        return [np.array([t]) for t in range(e.matrix.shape[0])]
    ids = A.row_ids(e.exponents, *[gram_map(b.basis)[0] for b in bl])
    inside = np.zeros(int(max(x.max(initial=-1) for x in ids)) + 1, dtype=bool)
    for gid in ids[1:]:
        inside[gid] = True
    pid = ids[0]
    out = np.flatnonzero(~inside[pid])
    groups: dict[int, list[int]] = {}
    for t in out.tolist():
        groups.setdefault(int(pid[t]), []).append(t)
    return [np.array(g) for g in groups.values()]


def exact_coefficient(m, rows, y: np.ndarray) -> Fraction:
    """``Σ_{t ∈ rows} C_t · [1, y]`` in exact rationals (``m`` a CSR matrix over ``[1, y]``,
    its float64 entries and ``y`` taken as the rationals they are)."""
    total = Fraction(0)
    for t in rows:
        lo, hi = m.indptr[t], m.indptr[t + 1]
        for d, j in zip(m.data[lo:hi].tolist(), m.indices[lo:hi].tolist(), strict=True):
            total += Fraction(d) * (1 if j == 0 else Fraction(float(y[j - 1])))
    return total


def _equations(prog) -> list[dict[int, Fraction]]:
    """The outside equations of every SOS constraint: column of ``[1, y]`` → coefficient."""
    eqs = []
    for con in prog.sos:
        m = con.expr.matrix.tocsr()
        for rows in outside_rows(con, prog.blocks):
            eq: dict[int, Fraction] = {}
            for t in rows.tolist():
                lo, hi = m.indptr[t], m.indptr[t + 1]
                for d, j in zip(m.data[lo:hi].tolist(), m.indices[lo:hi].tolist(),
                                strict=True):
                    eq[j] = eq.get(j, Fraction(0)) + Fraction(d)
            eq = {j: v for j, v in eq.items() if v != 0}
            if eq:
                eqs.append(eq)
    return eqs


def _grid(v: np.ndarray) -> list[Fraction]:
    scale = float(np.abs(v).max(initial=0.0))
    if scale == 0.0:
        return [Fraction(0)] * len(v)
    h = Fraction(2) ** (int(np.ceil(np.log2(scale))) - GRID_BITS)
    return [Fraction(round(Fraction(float(x)) / h)) * h for x in v]


def _row_equation(m, t: int) -> dict[int, Fraction]:
    lo, hi = m.indptr[t], m.indptr[t + 1]
    eq: dict[int, Fraction] = {}
    for d, j in zip(m.data[lo:hi].tolist(), m.indices[lo:hi].tolist(), strict=True):
        eq[j] = eq.get(j, Fraction(0)) + Fraction(d)
    return {j: v for j, v in eq.items() if v != 0}


def _value(eq: dict[int, Fraction], y: np.ndarray) -> Fraction:
    return sum((v * (1 if j == 0 else Fraction(float(y[j - 1]))) for j, v in eq.items()),
               Fraction(0))


def repair(prog, y: np.ndarray, rounds: int = 3) -> np.ndarray | None:
    """Float64 decision values ``y'`` near ``y`` meant to make every outside coefficient,
    plain identity and linear equality exactly zero, and every violated linear inequality
    (and ``nonneg`` scalar) exactly active (module docstring); inequalities broken by the
    move are made active in the next round. None when there is nothing to repair, the
    system is too large, or it has no solution."""
    from certify.sos.check.records import failing_rows, linear_rows

    if not np.all(np.isfinite(y)):
        return None
    exact_eqs = _equations(prog)
    for kind, m in linear_rows(prog):
        if kind != "inequality":
            mc = m.tocsr()
            exact_eqs += [e for e in (_row_equation(mc, t) for t in range(mc.shape[0])) if e]
    active: list[dict[int, Fraction]] = []
    cur = np.array(y, dtype=np.float64, copy=True)
    for _ in range(rounds):
        _, rows = failing_rows(prog, cur)
        for kind, m, t, _q in rows:
            if kind == "inequality":
                active.append(_row_equation(m.tocsr(), t))
            elif kind == "nonneg":
                active.append({m + 1: Fraction(1)})
        eqs = exact_eqs + active
        wrong = [e for e in eqs if _value(e, cur) != 0]
        if not wrong:
            return cur if not np.array_equal(cur, y) else None
        nxt = _solve(eqs, wrong, cur)
        if nxt is None:
            return None
        cur = nxt
    return cur


def _solve(eqs, wrong, y: np.ndarray) -> np.ndarray | None:
    """Move the variables of the ``wrong`` equations (and of every equation sharing a moved
    variable) onto all those equations, exactly up to the final rounding."""
    moved = {j for eq in wrong for j in eq if j > 0}
    chosen, rest = list(wrong), [e for e in eqs if not any(e is w for w in wrong)]
    while True:
        add = [e for e in rest if any(j in moved for j in e if j > 0)]
        if not add:
            break
        rest = [e for e in rest if not any(e is a for a in add)]
        chosen += add
        moved |= {j for eq in add for j in eq if j > 0}
    cols = sorted(moved)
    if not chosen or not cols or len(chosen) ** 2 * len(cols) > MAX_WORK:
        return None
    pos = {j: k for k, j in enumerate(cols)}
    n = len(cols)
    rows = []  # [a_1 .. a_n | b] with a · y_J = b
    for eq in chosen:
        r = [Fraction(0)] * (n + 1)
        for j, v in eq.items():
            if j == 0:
                r[n] = -v
            else:
                r[pos[j]] = v
        rows.append(r)
    yj = np.array([y[j - 1] for j in cols], dtype=np.float64)
    af = np.array([[float(v) for v in r[:n]] for r in rows])
    bf = np.array([float(r[n]) for r in rows])
    y1 = yj - np.linalg.lstsq(af, af @ yj - bf, rcond=None)[0]
    x = _grid(y1)
    red, piv = _rref_complete(rows, n)
    if red is None:
        return None
    pivots = set(piv)
    free = [c for c in range(n) if c not in pivots]
    for row, pc in zip(red, piv, strict=True):
        x[pc] = row[n] - sum((row[f] * x[f] for f in free if row[f]), Fraction(0))
    out = np.array(y, dtype=np.float64, copy=True)
    for j, v in zip(cols, x, strict=True):
        out[j - 1] = float(v)
    return out


def _rref_complete(rows: list[list[Fraction]], n: int
                   ) -> tuple[list[list[Fraction]] | None, list[int]]:
    """Exact reduced echelon form of ``[A | b]`` (``n`` columns of ``A``), the pivot taken
    as the largest remaining entry; None when a row reads ``0 = b ≠ 0``."""
    m = [r[:] for r in rows]
    piv: list[int] = []
    r = 0
    while r < len(m):
        best, bi, bc = Fraction(0), -1, -1
        for i in range(r, len(m)):
            for c in range(n):
                if abs(m[i][c]) > best:
                    best, bi, bc = abs(m[i][c]), i, c
        if bi < 0:
            break
        pivot_step(m, r, bi, bc)
        piv.append(bc)
        r += 1
    if any(row[n] != 0 for row in m[r:]):
        return None, piv
    return m[:r], piv
