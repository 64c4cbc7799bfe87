"""Compile an :class:`~certify.sos.program.SOSProgram` to the conic form
``min cᵀy  s.t.  A y + s = b,  s ∈ {0}^{m₀} × ℝ₊^{m₁} × S₊^{n₁} × … × S₊^{n_k}``
(Clarabel's form; SCS reads the same data with its own triangle order).

No modelling layer is involved: the program already holds every constraint as sparse rows
over ``y``, so compiling is stacking. PSD slacks use the scaled triangle
``svec(Q) = (Q₀₀, √2 Q₀₁, Q₁₁, √2 Q₀₂, …)`` (upper triangle by columns for Clarabel;
lower triangle by columns, i.e. upper by rows, for SCS).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from certify.poly import arrays as A
from certify.sos.gram import triangle

SQRT2 = float(np.sqrt(2.0))


@dataclass
class Conic:
    """Conic data. ``n`` decision variables (``n_y`` of the program, plus the margin
    variable ``t`` when present, at index ``n_y``)."""

    c: np.ndarray
    c0: float
    A: sp.csc_matrix
    b: np.ndarray
    n_zero: int
    n_nonneg: int
    psd: list[int]
    n_y: int
    sign: float  # +1 minimise, −1 maximise (c = sign · objective)
    solvers: dict = field(default_factory=dict, repr=False)  # set-up back ends, for re-solves
    reuse: bool = False  # keep set-up back ends in ``solvers`` (parametric programs)
    diag: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    # the rows of the Gram diagonals ``Q_ii`` in the PSD cones (:mod:`certify.sos.boundary.shift`)

    @property
    def n(self) -> int:
        return self.A.shape[1]


def psd_rows(block_sizes: list[int], order: str = "clarabel") -> tuple[np.ndarray, ...]:
    """Per triangle entry (in program order): its diagonal flag and the row permutation to
    the solver's svec order."""
    diag, perm, off = [], [], 0
    for n in block_sizes:
        i, j = triangle(n)
        diag.append(i == j)
        if order == "scs":  # lower triangle by columns = pairs (i, j), i <= j, by i then j
            p = np.lexsort((j, i))
            perm.append(off + p)
        else:
            perm.append(off + np.arange(len(i)))
        off += len(i)
    def cat(xs):
        return (np.concatenate(xs) if xs else np.zeros(0, dtype=np.int64))
    return cat(diag).astype(bool), cat(perm).astype(np.int64)


def compile_program(prog, order: str = "clarabel", margin: bool = False,
                    extra_ineq: sp.csr_matrix | None = None, margin_cap: float = 1.0,
                    objective: sp.csr_matrix | None = None, sense: str | None = None
                    ) -> Conic:
    """Stack the program's rows into :class:`Conic` data.

    ``margin=True`` adds a variable ``t <= margin_cap`` with every Gram block ``Q − tI ⪰ 0``
    and maximises ``t`` (replacing the objective) — used to make a certificate strictly
    feasible; ``sense="feasibility"`` drops the objective. ``extra_ineq`` rows
    ``r·[1, y] >= 0`` are appended (e.g. an objective cut). The matrix is assembled once
    from the rows' triplets (a program of many small row blocks costs one sparse build).
    """
    n_y = prog.space.n
    n = n_y + (1 if margin else 0)
    ineq_blocks = list(prog.ineq_rows.rows) + ([sp.csr_matrix(extra_ineq)]
                                               if extra_ineq is not None else [])
    # zero cone: r0 + r·y = 0  ->  A = r, b = -r0 ; nonneg cone: r0 + r·y >= 0 -> A = -r, b = r0
    rows, cols, vals, b_parts = [], [], [], []
    off = 0
    for blocks, sign in ((prog.eq_rows.rows, 1.0), (ineq_blocks, -1.0)):
        for m in blocks:
            row, col, data = triples(m)
            const = col == 0
            b_parts.append(np.bincount(row[const], weights=-sign * data[const],
                                       minlength=m.shape[0]))
            rows.append(off + row[~const])
            cols.append(col[~const] - 1)
            vals.append(sign * data[~const])
            off += m.shape[0]
        if sign == 1.0:
            n_zero = off
    nn = np.concatenate(prog.nonneg) if prog.nonneg else np.zeros(0, dtype=np.int64)
    rows.append(off + np.arange(len(nn)))  # y_i >= 0 -> A = -e_i, b = 0
    cols.append(nn)
    vals.append(-np.ones(len(nn)))
    b_parts.append(np.zeros(len(nn)))
    off += len(nn)
    if margin:  # t <= margin_cap
        rows.append(np.array([off]))
        cols.append(np.array([n_y]))
        vals.append(np.ones(1))
        b_parts.append(np.array([margin_cap]))
        off += 1
    n_in = off - n_zero

    # PSD cones: s = svec(Q) − t·svec(I)  ->  A = -scale at Q's entries, +1 at (diag, t)
    sizes = [blk.size for blk in prog.blocks]
    diag, perm = psd_rows(sizes, order)
    index = np.concatenate([blk.index for blk in prog.blocks]) if prog.blocks else \
        np.zeros(0, dtype=np.int64)
    psd_row = np.empty(len(perm), dtype=np.int64)
    psd_row[perm] = np.arange(len(perm))
    rows.append(off + psd_row)
    cols.append(index)
    vals.append(-np.where(diag, 1.0, SQRT2))
    if margin:
        d = np.flatnonzero(diag)
        rows.append(off + psd_row[d])
        cols.append(np.full(len(d), n_y))
        vals.append(np.ones(len(d)))
    b_parts.append(np.zeros(len(index)))
    total = off + len(index)
    a = _csc(np.concatenate(vals), np.concatenate(rows), np.concatenate(cols), (total, n))
    b = np.concatenate(b_parts) if b_parts else np.zeros(0)
    diag_rows = off + psd_row[np.flatnonzero(diag)]

    c = np.zeros(n)
    c0 = 0.0
    sign = 1.0
    obj = prog.objective if objective is None else objective
    sense = prog.sense if sense is None else sense
    if margin:
        c[n_y] = -1.0
    elif obj is not None and sense != "feasibility":
        sign = 1.0 if sense == "min" else -1.0
        row = obj.toarray().ravel()
        c[:n_y] = sign * np.pad(row[1:], (0, n_y - (len(row) - 1)))
        c0 = sign * row[0]
    return Conic(c, c0, a, b, n_zero, n_in, sizes, n_y, sign, diag=diag_rows)



def triples(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(row, column, value)`` of a sparse row block's stored entries."""
    if isinstance(m, sp.csr_matrix):
        return A.triples(m)
    c = sp.coo_matrix(m)
    return c.row, c.col, c.data


def _csc(vals: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape) -> sp.csc_matrix:
    """The CSC matrix of the triplets, sorted by column then row (scipy's canonical form,
    which the COO route gives too; built without the constructor's checks); triplets that
    repeat a position go the COO route, which sums them."""
    order = np.lexsort((rows, cols))
    r, c = rows[order], cols[order]
    if len(r) > 1 and np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
        return sp.csc_matrix((vals, (rows, cols)), shape=shape)
    indptr = np.zeros(shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(c, minlength=shape[1]), out=indptr[1:])
    return A.csc(vals[order], r, indptr, shape)


def compiled(prog, order: str = "clarabel") -> Conic:
    """:func:`compile_program` ``(prog, order)``, kept on the program while its structure is
    unchanged: a re-solve after :meth:`~certify.sos.program.SOSProgram.set_parameters` only
    writes the parameters' values into ``b`` (the rows ``θ = value`` of the zero cone), and
    a back end set up for it before is updated (``b``) rather than set up again (SCS also
    starts from its last solution; :mod:`certify.sos.backends`)."""
    key = (order, _structure(prog))
    cache = getattr(prog, "_compiled", None)
    hit = cache.get(key) if cache is not None else None
    if hit is None:
        conic = compile_program(prog, order=order)
        conic.reuse = bool(getattr(prog, "parameters", None))
        if cache is not None:
            for stale in [k for k in cache if k[1] != key[1]]:
                del cache[stale]
            cache[key] = (conic, _pin_rows(prog))
        return conic
    conic, rows = hit
    for p in prog.parameters.values():
        conic.b[rows[p.name]] = p.values
    return conic


def _structure(prog) -> tuple:
    """What fixes the compiled matrix: the row blocks (by identity), the decision space,
    the scalars declared ``>= 0``, the blocks, the objective and its sense."""
    return (prog.space.n, tuple(map(id, prog.eq_rows.rows)), tuple(map(id, prog.ineq_rows.rows)),
            tuple(map(id, prog.nonneg)), len(prog.blocks), id(prog.objective), prog.sense)


def _pin_rows(prog) -> dict[str, np.ndarray]:
    """Each parameter's rows in the compiled zero cone."""
    where, off = {}, 0
    for r in prog.eq_rows.rows:
        where[id(r)] = off
        off += r.shape[0]
    return {p.name: where[id(p.rows)] + np.arange(len(p.index))
            for p in getattr(prog, "parameters", {}).values()}
