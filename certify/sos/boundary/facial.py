"""Facial reduction: re-solve on a face of the PSD cone when every Gram matrix is singular.

Some SOS constraints force a kernel on *every* feasible Gram matrix, whatever the objective.
Zeros at infinity are the usual cause. In the global Goldstein–Price problem the top-degree
form ``9(x+y)⁴(2x−3y)⁴`` vanishes on two lines, so every SOS decomposition
``p = Σ s_i²`` has ``top(s_i) = c_i (x+y)²(2x−3y)²``, and more kernel follows one degree
down. Such a program has no strictly feasible point. The interior-point solver then stops
short (Clarabel: ``AlmostSolved``), and backing the objective off does not help, because the
kernel does not depend on it. This module finds the face and solves again on it:

1. **Detect** (heuristic, from a solver point). The point comes from a feasibility solve
   with the objective kept in the window ``[γ* − δ, γ* − δ/2]`` (maximise; mirrored to
   minimise). A kernel that the optimum itself causes (a real zero of ``p − γ*``) is then
   not forced, and a face that would need it is infeasible in that window. For the nested
   upper sets
   ``S_t = {β ∈ 𝔹 : |β| >= t}`` of the degree grading, take the principal submatrix
   ``Q_{S_t}`` of the solver's Gram matrix. When it has a clear gap (small eigenvalues below
   ``SMALL·λ_max`` and ``GAP`` times below the next one), round a reduced-echelon basis of
   that kernel to small rationals and pad it with zeros. A kernel vector of a principal
   submatrix of a PSD matrix, padded with zeros, is a kernel vector of the whole matrix. So
   the padded vectors are candidates for the forced kernel ``V``. The smallest such slice
   goes first. Its Gram entries are the best resolved, and the rounding errs least there.
2. **Reduce**: with ``W`` an exact integer basis of ``V^⊥`` (columns scaled to coprime
   integers, so ``W`` is exact in float64), substitute ``Q = W G Wᵀ`` and put the PSD cone
   on the smaller ``G``. Every other row of the program (coefficient matching, linear
   constraints, objective, other blocks) is composed with this linear substitution. The
   face is kept if the window solve on it is not infeasible. Then detect again from its new
   point, while more kernel shows (at most ``ROUNDS`` rounds, ``MAX_TRIALS`` trial solves).
   Each round starts from a better-resolved Gram matrix.
3. **Bound**: on the face, maximise (minimise) the objective again, then back it off by
   ``δ`` as in :mod:`certify.sos.solve`. Each back-off is a feasibility solve, then a
   max-margin solve with ``G − tI ⪰ 0``.
4. **Validate**: every certificate is checked by :func:`certify.sos.check.core.validate`.
   For a reduced block, the exact check of :mod:`certify.sos.check.exact` is given the rational
   ``W``. It rounds ``G`` to rationals, solves *exactly* for the pivot entries of the
   coefficient-matching equations ``Σ_k coeff(m_kᵀ W_k G_k W_kᵀ m_k) = p`` (``p_α`` the
   exact rational value of ``C_α·[1, y]``), and verifies ``G_k ≻ 0`` by an exact LDLᵀ.

**Soundness.** Steps 1–3 only *propose* a certificate. Step 4 proves it. With exact
rational ``W_k``, ``G_k`` and ``p`` satisfying ``p = Σ_k m_kᵀ W_k G_k W_kᵀ m_k`` and
``G_k ≻ 0``, we get ``W_k G_k W_kᵀ ⪰ 0`` for *any* real ``W_k``. So ``p`` is SOS, and no
property of the detection (rounding, gap, thresholds) is needed. A wrong face cannot give a
false claim. At worst the equations become inconsistent or ``G`` is not positive definite,
and the check fails. The bound that is reported is the objective at the float64 decision
values whose ``p`` was proved. As everywhere else, the solve that gave those values must
report ``optimal``.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import gcd, lcm

import numpy as np
import scipy.sparse as sp

from certify.poly import arrays as A
from certify.sos.backends import run
from certify.sos.check.core import validate
from certify.sos.check.exact import MAX_SIZE, _nullspace, _rref, float_rref
from certify.sos.compile import compile_program
from certify.sos.gram import triangle
from certify.sos.outcome import BACKOFF, objective, objective_cut, set_certificate

SMALL = 1e-4  # kernel eigenvalues of a slice: at most SMALL · its largest eigenvalue
GAP = 1e3  # ... and at least GAP times below the next eigenvalue
ROUNDS = 4  # detect → reduce → re-solve rounds
MAX_TRIALS = 8  # trial solves on candidate faces, in all rounds together


# -- detection ---------------------------------------------------------------------------
def _gap_dims(w: np.ndarray) -> list[int]:
    """Sizes of clearly separated numerical kernels of a PSD matrix with eigenvalues ``w``
    (ascending), largest first."""
    top = float(w[-1]) if len(w) else 0.0
    if top <= 0:
        return []
    dims = []
    floor = 1e-12 * top
    for d in range(1, len(w)):
        if w[d - 1] > SMALL * top:
            break
        if float(w[d]) >= GAP * max(abs(float(w[d - 1])), floor):
            dims.append(d)
    return dims[::-1]


def _nearest(x: float, tol: float, max_den: int) -> Fraction | None:
    """The rational with the smallest denominator ``<= max_den`` within ``tol`` of ``x``."""
    for d in range(1, max_den + 1):
        n = round(x * d)
        if abs(n / d - x) <= tol:
            return Fraction(n, d)
    return None


def _round_kernel(q: np.ndarray, d: int) -> list[list[Fraction]] | None:
    """A rational basis of the span of the ``d`` smallest eigenvectors of ``q``, or None.

    The float basis is put in reduced echelon form, pivoting on the columns in their order
    and then in reverse order (which of the two gives smaller denominators depends on the
    kernel). Each entry ``x`` must then lie within ``tol·max(1, |x|)`` of a rational. With
    ``ρ`` the ratio of the kernel's largest eigenvalue to the next one, ``tol`` is first
    ``10ρ`` (a perturbation inside the kernel) and then ``2√ρ`` (a PSD matrix can couple its
    kernel to the rest by up to ``√(λ_small λ_big)``). Denominators are capped at
    ``√(0.1/tol)``: with more, any real number would lie that close to some rational by
    chance."""
    w, v = np.linalg.eigh(q)
    rho = max(1e-16, float(np.abs(w[:d]).max()) / float(w[d]))
    n = len(q)
    for tol in (10.0 * rho, 2.0 * np.sqrt(rho)):
        max_den = int(min(1000, np.sqrt(0.1 / tol)))
        if max_den < 1:
            continue
        for order in (np.arange(n), np.arange(n)[::-1]):
            rows = []
            for r in float_rref(v[order, :d].T, min(0.1, 1e3 * tol)):
                fr = [_nearest(x, tol * max(1.0, abs(x)), max_den) for x in r]
                if any(f is None for f in fr):
                    break
                row = [Fraction(0)] * n
                for i, f in zip(order.tolist(), fr, strict=True):
                    row[i] = f
                rows.append(row)
            else:
                if len(rows) == d:
                    return rows
    return None


def slice_kernels(q: np.ndarray, basis: np.ndarray) -> list[list[list[Fraction]]]:
    """Rational kernel candidates (rows of length ``n``) from the principal submatrices of
    ``q`` on the upper sets of the degree grading, smallest slice first."""
    deg = basis.sum(axis=1)
    out = []
    for t in sorted(set(deg.tolist()), reverse=True):
        s = np.flatnonzero(deg >= t)
        qs = q[np.ix_(s, s)]
        for d in _gap_dims(np.linalg.eigvalsh(qs)):
            ker = _round_kernel(qs, d)
            if ker is None:
                continue
            rows = []
            for r in ker:
                v = [Fraction(0)] * len(basis)
                for i, x in zip(s.tolist(), r, strict=True):
                    v[i] = x
                rows.append(v)
            out.append(rows)
    return out


def integer_columns(ker: list[list[Fraction]], n: int) -> list[list[Fraction]]:
    """An exact basis of ``ker^⊥`` (rows of ``ker`` span the kernel), each vector scaled to
    coprime integers so that it is exact in float64."""
    cols = []
    for v in _nullspace(ker, n):
        den = lcm(*[x.denominator for x in v])
        ints = [int(x * den) for x in v]
        g = gcd(*ints) or 1
        cols.append([Fraction(i // g) for i in ints])
    return cols


def _exact_floats(cols: list[list[Fraction]]) -> bool:
    return all(abs(x) < 2**53 for c in cols for x in c)


# -- the reduced program -----------------------------------------------------------------
@dataclass
class _Space:
    n: int


@dataclass
class _Block:
    size: int
    index: np.ndarray


class _Fixed:
    def __init__(self, m: sp.csr_matrix) -> None:
        self.m = m
        self.rows = [m] if m.shape[0] else []

    def stack(self, width: int) -> sp.csr_matrix:
        return A.pad(self.m, width)


class Reduced:
    """``prog`` with block ``k`` replaced by ``W_k G_k W_kᵀ`` (``bases[k] = W_k``, float
    ``(n, r)``), in the duck type :func:`certify.sos.compile.compile_program` reads.
    ``T`` maps ``[1, z]`` (new decision values) to ``[1, y]`` (the program's)."""

    def __init__(self, prog, bases: dict[int, np.ndarray]) -> None:
        n_y = prog.space.n
        keep = np.ones(n_y, dtype=bool)
        for k in bases:
            keep[prog.blocks[k].index] = False
        kept = np.flatnonzero(keep)
        pos = np.full(n_y, -1, dtype=np.int64)
        pos[kept] = np.arange(len(kept))
        rows, cols, vals = [0], [0], [1.0]
        rows += (1 + kept).tolist()
        cols += (1 + pos[kept]).tolist()
        vals += [1.0] * len(kept)
        n_z = len(kept)
        gidx = {}
        for k, w in bases.items():
            b = prog.blocks[k]
            i, j = triangle(b.size)
            a, c = triangle(w.shape[1])
            m = w[i][:, a] * w[j][:, c] + np.where(a != c, 1.0, 0.0) * w[i][:, c] * w[j][:, a]
            gidx[k] = n_z + np.arange(len(a))
            n_z += len(a)
            ti, tg = np.nonzero(m)
            rows += (1 + b.index[ti]).tolist()
            cols += (1 + gidx[k][tg]).tolist()
            vals += m[ti, tg].tolist()
        self.T = sp.csr_matrix((vals, (rows, cols)), shape=(1 + n_y, 1 + n_z))
        self.space = _Space(n_z)
        eq = prog.eq_rows.stack(1 + n_y) @ self.T
        eq = sp.csr_matrix(eq)
        empty = np.diff(eq[:, 1:].tocsr().indptr) == 0
        const = np.asarray(eq[:, 0].todense()).ravel()
        self.consistent = not np.any(empty & (const != 0))
        self.eq_rows = _Fixed(sp.csr_matrix(eq[np.flatnonzero(~empty)]))
        self.ineq_rows = _Fixed(sp.csr_matrix(prog.ineq_rows.stack(1 + n_y) @ self.T))
        self.nonneg = [pos[idx] for idx in prog.nonneg]
        self.blocks = [_Block(bases[k].shape[1], gidx[k]) if k in bases else
                       _Block(b.size, pos[b.index]) for k, b in enumerate(prog.blocks)]
        self.objective = None if prog.objective is None else \
            sp.csr_matrix(A.pad(prog.objective, 1 + n_y) @ self.T)
        self.sense = prog.sense

    def lift(self, z: np.ndarray) -> np.ndarray:
        """The program's decision values ``y`` at the reduced values ``z``."""
        return (self.T @ np.concatenate([[1.0], z[: self.space.n]]))[1:]

    def row(self, r: sp.csr_matrix | None, n_y: int) -> sp.csr_matrix | None:
        """A row over ``[1, y]`` as a row over ``[1, z]``."""
        return None if r is None else sp.csr_matrix(A.pad(sp.csr_matrix(r), 1 + n_y) @ self.T)


# -- the driver --------------------------------------------------------------------------
@dataclass
class Face:
    """Exact face bases ``bases[k]`` (columns of ``W_k``, coprime integers) of some blocks,
    and the program reduced onto them."""

    bases: dict[int, list[list[Fraction]]]
    program: Reduced


def make_face(prog, kernels: dict[int, list[list[Fraction]]]) -> Face | None:
    """The face ``Q_k V_k = 0`` for the rational kernels ``V_k`` (rows), or None when it
    leaves an identity that cannot hold."""
    bases = {k: integer_columns(v, prog.blocks[k].size) for k, v in kernels.items() if v}
    if not bases or not all(_exact_floats(w) for w in bases.values()):
        return None
    red = Reduced(prog, {k: np.array([[float(x) for x in c] for c in w]).T
                         for k, w in bases.items()})
    return Face(bases, red) if red.consistent else None


def _failing_blocks(prog, y: np.ndarray) -> list[int] | None:
    """The blocks of the SOS constraints whose floating-point check fails at ``y``; None if
    one of them is too large for the exact check (facial reduction cannot help then)."""
    out = []
    for con, chk in zip(prog.sos, validate(prog, y, exact=False).sos, strict=True):
        if chk.ok:
            continue
        if not con.blocks or sum(prog.blocks[k].size for k in con.blocks) > MAX_SIZE:
            return None
        out += list(con.blocks)
    return out


def _window(prog, value: float | None, delta: float | None) -> sp.csr_matrix | None:
    """Rows keeping the objective between ``value − δ`` and ``value − δ/2`` (maximise; the
    mirror image to minimise): a kernel that the objective's optimum causes (a real zero of
    ``p − γ*``) is then not forced, and a face that needs it is infeasible."""
    if delta is None or value is None or prog.objective is None:
        return None
    near = objective_cut(prog, value, delta)  # objective at least δ from ...
    far = -objective_cut(prog, value, delta / 2)  # ... and at least δ/2 back from value
    return sp.csr_matrix(sp.vstack([near, far]))


def _usable(raw) -> bool:
    """A solver point worth detecting from: solved, or stopped short but not infeasible."""
    return raw.x is not None and bool(np.all(np.isfinite(raw.x))) and (
        raw.status == "optimal" or raw.solver_status == "AlmostSolved"
        or raw.solver_status.startswith("solved"))


def facial_certify(sol, delta: float | None, order: str, verbose: bool,
                   options: dict) -> bool:
    """Detect a face from a solve with the objective backed off by ``δ`` (kept in the
    window of :func:`_window`), re-solve on it and validate (module docstring). On
    success, set ``sol``'s certificate and ``validated_bound`` and return True."""
    prog = sol.program
    n_y = prog.space.n
    window = _window(prog, sol.objective, delta)

    def solve(red, margin: bool, cut, sense):
        extra = cut if red is prog else red.row(cut, n_y)
        conic = compile_program(red, order=order, margin=margin, extra_ineq=extra,
                                sense=sense)
        raw = run(conic, sol.solver, verbose, **options)
        sol.timings["resolve"] = sol.timings.get("resolve", 0.0) + raw.seconds
        return raw

    raw = solve(prog, False, window, "feasibility")
    if not _usable(raw):
        sol.attempts.append(f"facial reduction: window solve: solver {raw.solver_status}")
        return False
    y_start = raw.x[:n_y]
    blocks = _failing_blocks(prog, y_start)
    if not blocks:
        sol.attempts.append("facial reduction: " + (
            "a failing constraint is too large for the exact check" if blocks is None else
            "every constraint passes the float check at the window point"))
        return False

    # 1–2. detect and reduce, one slice at a time
    kernels: dict[int, list[list[Fraction]]] = {k: [] for k in blocks}
    y, face, trials = y_start, None, 0
    for _ in range(ROUNDS):
        grew = False
        for k in blocks:
            b = prog.blocks[k]
            for cand in slice_kernels(b.matrix(y), b.basis):
                rows, _ = _rref(kernels[k] + cand)
                if not len(kernels[k]) < len(rows) < b.size or trials >= MAX_TRIALS:
                    continue
                trials += 1
                trial = {**kernels, k: rows}
                new = make_face(prog, trial)
                if new is None:
                    continue
                raw = solve(new.program, False, window, "feasibility")
                sol.attempts.append(f"facial reduction: block {k} of size {b.size} → "
                                    f"{b.size - len(rows)}: solver {raw.solver_status}")
                if not _usable(raw):
                    continue
                kernels, y, face, grew = trial, new.program.lift(raw.x), new, True
                break
        if not grew:
            break
    if face is None:
        sol.attempts.append("facial reduction: no forced kernel found")
        return False
    red = face.program

    # 3–4. the objective on the face, then back-offs from it; validate each certificate
    best = sol.objective
    tries: list[tuple[str, bool, sp.csr_matrix | None]] = []
    if prog.objective is not None:
        raw = solve(red, False, None, None)
        if raw.x is not None and raw.status in ("optimal", "inaccurate"):
            best = objective(prog, red.lift(raw.x))
            if raw.status == "optimal" and _accept(sol, face, raw, "face optimum"):
                return True
        tries = [(f"face back-off δ={d * (1 + abs(best)):.3g}", m,
                  objective_cut(prog, best, d * (1 + abs(best))))
                 for d in BACKOFF for m in (False, True)]
    else:
        tries = [("face re-solve", m, None) for m in (False, True)]
    for what, margin, cut in tries:
        raw = solve(red, margin, cut, "feasibility")
        what += " (max margin)" if margin else " (feasibility)"
        if raw.status != "optimal" or raw.x is None:
            sol.attempts.append(f"{what}: solver {raw.solver_status}")
            continue
        if _accept(sol, face, raw, what):
            return True
    return False


def _accept(sol, face: Face, raw, what: str) -> bool:
    """Validate the certificate of the face solve ``raw``; keep it if it passes."""
    y = face.program.lift(raw.x)
    if not np.all(np.isfinite(y)):
        sol.attempts.append(f"{what}: non-finite solver values")
        return False
    y = sol.program.pin(y) if getattr(sol.program, "parameters", None) else y
    check = validate(sol.program, y, faces=face.bases)
    sol.attempts.append(f"{what}: {check.reason}")
    if not check.ok:
        return False
    set_certificate(sol, check, y, raw.status)
    sol.faces = face.bases
    return True
