"""Compile an :class:`~certify.sos.program.SOSProgram` to the conic form
``min cᵀy  s.t.  A y + s = b,  s ∈ {0}^{m₀} × ℝ₊^{m₁} × S₊^{n₁} × … × S₊^{n_k}``
(Clarabel's form; SCS reads the same data with its own triangle order).

No modelling layer is involved: the program already holds every constraint as sparse rows
over ``y``, so compiling is stacking. PSD slacks use the scaled triangle
``svec(Q) = (Q₀₀, √2 Q₀₁, Q₁₁, √2 Q₀₂, …)`` (upper triangle by columns for Clarabel;
lower triangle by columns, i.e. upper by rows, for SCS).
"""

from __future__ import annotations

from dataclasses import dataclass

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
    ``r·[1, y] >= 0`` are appended (e.g. an objective cut).
    """
    n_y = prog.space.n
    width = 1 + n_y
    eq = prog.eq_rows.stack(width)
    ineq = prog.ineq_rows.stack(width)
    if extra_ineq is not None:
        ineq = sp.vstack([ineq, A.pad(sp.csr_matrix(extra_ineq), width)], format="csr")
    nn = np.concatenate(prog.nonneg) if prog.nonneg else np.zeros(0, dtype=np.int64)
    n = n_y + (1 if margin else 0)

    # zero cone: r0 + r·y = 0  ->  A = r, b = -r0
    a_eq, b_eq = eq[:, 1:], -eq[:, 0].toarray().ravel()
    # nonneg cone: r0 + r·y >= 0  ->  A = -r, b = r0 ; y_i >= 0 -> A = -e_i
    a_in = sp.vstack([-ineq[:, 1:], sp.csr_matrix(
        (-np.ones(len(nn)), (np.arange(len(nn)), nn)), shape=(len(nn), n_y))], format="csr")
    b_in = np.concatenate([ineq[:, 0].toarray().ravel(), np.zeros(len(nn))])
    if margin:
        cap = sp.csr_matrix(([1.0], ([0], [n_y])), shape=(1, n))
        a_in = sp.vstack([_widen(a_in, n), cap], format="csr")
        b_in = np.concatenate([b_in, [margin_cap]])

    cones = [(b.size, b.index) for b in prog.blocks]
    a_eq = _widen(a_eq, n)
    a_in = _widen(a_in, n)

    # PSD cones: s = svec(Q) − t·svec(I)  ->  A = -scale at Q's entries, +1 at (diag, t)
    sizes = [size for size, _ in cones]
    diag, perm = psd_rows(sizes, order)
    index = np.concatenate([cols for _, cols in cones]) if cones else \
        np.zeros(0, dtype=np.int64)
    scale = np.where(diag, 1.0, SQRT2)
    rows = np.empty(len(perm), dtype=np.int64)
    rows[perm] = np.arange(len(perm))
    a_psd = sp.csr_matrix((-scale, (rows, index)), shape=(len(index), n))
    if margin:
        d = np.flatnonzero(diag)
        a_psd = a_psd + sp.csr_matrix((np.ones(len(d)), (rows[d], np.full(len(d), n_y))),
                                      shape=(len(index), n))
    a = sp.vstack([a_eq, a_in, a_psd], format="csc")
    b = np.concatenate([b_eq, b_in, np.zeros(len(index))])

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
    return Conic(c, c0, a, b, a_eq.shape[0], a_in.shape[0], sizes, n_y, sign)


def _widen(m: sp.csr_matrix, n: int) -> sp.csr_matrix:
    return A.pad(sp.csr_matrix(m), n)



def compiled(prog, order: str = "clarabel") -> Conic:
    """:func:`compile_program` ``(prog, order)``, kept on the program while its structure is
    unchanged: a re-solve after :meth:`~certify.sos.program.SOSProgram.set_parameters` only
    writes the parameters' values into ``b`` (the rows ``θ = value`` of the zero cone)."""
    key = (order, _structure(prog))
    cache = getattr(prog, "_compiled", None)
    hit = cache.get(key) if cache is not None else None
    if hit is None:
        conic = compile_program(prog, order=order)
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
