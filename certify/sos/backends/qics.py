"""QICS (primal-dual interior point, MIT, pure Python on numpy/scipy): the standard primal
form of :mod:`certify.sos.backends.primal` with ``G = −I``, so each iteration factors only the
Schur complement ``A H⁻¹ Aᵀ`` of the equality rows — one dense matrix of the size of the
coefficient-matching system, instead of a KKT system holding every Gram block's
``(k(k+1)/2)²`` scaling.

qics assembles that Schur complement cone by cone, each cone's term as a dense ``m × m``
matrix over all equality rows. A Psatz program has many small multiplier blocks, each
touching a few hundred of the ``m`` rows, so :class:`BlockSchur` computes each cone's term
on the rows it touches only and adds it into its place (the same matrix, summed in another
order: nothing is approximated, and the answer is validated independently anyway)."""

from __future__ import annotations

import contextlib
import inspect
import io
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import SolverError
from certify.sos.backends.base import Raw
from certify.sos.backends.primal import standard
from certify.sos.compile import Conic

# qics' (sol_status, exit_status) → ours. Only a finished "optimal" is optimal; near-optimal
# and near-infeasible answers (stopped early, within tol_near of the tolerances) are
# "inaccurate"; an ill-posed verdict or an unknown status is "failed".
STATUS = {"optimal": "optimal", "pinfeas": "infeasible", "dinfeas": "unbounded",
          "near_optimal": "inaccurate", "near_pinfeas": "inaccurate",
          "near_dinfeas": "inaccurate", "illposed": "failed", "unknown": "failed"}
INCONSISTENT_TOL = 1e-9
DENSE_ROWS = 0.9  # a cone touching more than this fraction of the rows is summed in place


def status_of(sol_status: str, exit_status: str) -> str:
    """Our status for qics' pair of words (see :data:`STATUS`)."""
    ours = STATUS.get(sol_status, "failed")
    if ours in ("optimal", "infeasible", "unbounded") and exit_status != "solved":
        return "inaccurate" if ours == "optimal" else "failed"
    return ours


def run(conic: Conic, verbose: bool, **options: Any) -> Raw:
    import qics

    allowed = set(inspect.signature(qics.Solver).parameters) - {"model", "verbose"}
    bad = sorted(set(options) - allowed)
    if bad:
        raise SolverError(f"qics has no setting {bad[0]!r} (settings: {sorted(allowed)})")
    t0 = time.perf_counter()
    std = standard(conic)
    if std.inconsistent > INCONSISTENT_TOL:
        return Raw("failed", f"an equality reduces to 0 = {std.inconsistent:.3g}", None,
                   time.perf_counter() - t0)
    cones = ([qics.cones.NonNegOrthant(std.n_nonneg)] if std.n_nonneg else []) + \
        [qics.cones.PosSemidefinite(k) for k in std.psd]
    if not cones:  # nothing conic left: the program is linear with only free variables
        return Raw("failed", "no cone left after elimination (use clarabel)", None,
                   time.perf_counter() - t0)
    model = qics.Model(c=std.c.reshape(-1, 1), A=std.A, b=std.b.reshape(-1, 1), cones=cones,
                       offset=std.offset)
    settings = {"max_iter": 200, **options}
    solver = qics.Solver(model, verbose=2 if verbose else 0, **settings)
    block_schur(solver)
    quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO())
    with quiet:
        info = solver.solve()
    secs = time.perf_counter() - t0
    word = f"{info['sol_status']}/{info['exit_status']}"
    status = status_of(info["sol_status"], info["exit_status"])
    v = np.asarray(info["x_opt"], dtype=np.float64).ravel()
    x = None
    if status in ("optimal", "inaccurate"):
        x = std.recover(v) if np.all(np.isfinite(v)) else None
        status = status if x is not None else "failed"
    elif status == "unbounded" and np.all(np.isfinite(v)) and np.abs(v).max() > 0:
        x = std.recover(v / np.abs(v).max(), ray=True)  # checked by the caller
    return Raw(status, word, x, secs,
               gram_trace=_gram_trace(info, len(std.psd)) if status == "optimal" else None)


def _gram_trace(info: dict, n_psd: int) -> float | None:
    """``Σ_k tr(Z_k)`` over the PSD cones of qics' dual ``z`` (the last ``n_psd`` cones,
    each a full symmetric matrix: the multipliers of the Gram blocks ``Q_k ⪰ 0``)."""
    mats = getattr(info.get("z_opt"), "mats", None)
    if mats is None or len(mats) < n_psd:
        return None
    return float(sum(np.trace(np.asarray(m[0])) for m in mats[len(mats) - n_psd:]))


def block_schur(solver) -> bool:
    """Make ``solver`` (a ``qics.Solver``) assemble its Schur complement block-sparsely
    (:class:`BlockSchur`); False (qics' own assembly kept) where its internals differ."""
    from qics._stepper.kktsolver import KKTSolver

    kkt = getattr(getattr(solver, "stepper", None), "kktsolver", None)
    model = getattr(kkt, "model", None)
    if type(kkt) is not KKTSolver or not all(
            hasattr(kkt, a) for a in ("solve_sys_3", "solve_sys_3_ir", "c_xyz", "cbh", "ir",
                                      "use_invhess")) or not all(
            hasattr(model, a) for a in ("A_invG_views", "use_G", "use_A", "p", "cones",
                                        "issymmetric")):
        return False
    kkt.__class__ = _block_schur_class()
    kkt.blocks = None
    return True


def _block_schur_class():
    from qics._stepper.kktsolver import KKTSolver

    global BlockSchur
    if BlockSchur is None:
        class _BlockSchur(KKTSolver):
            """qics' KKT solver with the Schur complement ``Σ_k A_k H_k⁻¹ A_kᵀ`` summed over
            each cone's own rows: ``M[r_k, r_k] += A_k[r_k] H_k⁻¹ A_k[r_k]ᵀ``, where ``r_k``
            are the equality rows with a nonzero in cone ``k`` (the other rows of ``A_k`` are
            zero, so their entries of the term are zero). Only the upper triangle is read
            (qics factors with ``cho_factor(lower=False)``); ``r_k`` is sorted, so each
            term's upper triangle lands in ``M``'s."""

            def update_lhs(self, model, point, mu):
                if model.use_G or not model.use_A:
                    return super().update_lhs(model, point, mu)
                from qics._utils.linalg import cho_fact

                self.mu, self.pnt = mu, point
                self.AHA_fact = cho_fact(self.schur(model))
                self.solve_sys_3(self.c_xyz, self.cbh)
                if self.ir and self.use_invhess:
                    self.solve_sys_3_ir(self.c_xyz, self.cbh)

            def schur(self, model) -> np.ndarray:
                if self.blocks is None:
                    self.blocks = _groups(model)
                p = model.p
                out = np.zeros((p, p))
                flat = out.reshape(-1)
                for flat_index, members in self.blocks:
                    term = None
                    for cone, a in members:
                        t = cone.invnt_congr(a) if model.issymmetric else \
                            cone.invhess_congr(a)
                        t = t.toarray() if sp.issparse(t) else t  # the nonnegative orthant's
                        term = t if term is None else term + t
                    if flat_index is None:
                        out += term
                    else:
                        flat[flat_index] += term.reshape(-1)
                return out

        BlockSchur = _BlockSchur
    return BlockSchur


BlockSchur = None


def _groups(model) -> list:
    """The cones grouped by the equality rows they touch: ``(flat index of those rows' block
    in the ``p × p`` Schur complement, or None for all rows, [(cone, A restricted to the
    rows)])``; cones touching no row are left out."""
    groups: dict = {}
    for cone, a in zip(model.cones, model.A_invG_views, strict=True):
        rows, sub = _rows_of(a, model.p)
        if sub is None:
            continue
        key = None if rows is None else rows.tobytes()
        if key not in groups:
            flat = None if rows is None else (rows[:, None] * model.p + rows[None, :]).ravel()
            groups[key] = (flat, [])
        groups[key][1].append((cone, sub))
    return list(groups.values())


def _rows_of(a, p: int):
    """(rows, A restricted to them, sparse) for one cone's columns ``a`` of ``A``:
    ``(None, a)`` when the cone touches most rows, ``(rows, None)`` when it touches none.
    The restriction stays sparse, so that qics takes its sparse-sparse path for every row
    with fewer nonzeros than the cone's order."""
    a = sp.csr_matrix(a)
    rows = np.flatnonzero(np.diff(a.indptr))
    if not len(rows):
        return rows, None
    if len(rows) > DENSE_ROWS * p:
        return None, a.tocoo()
    return rows, a[rows].tocoo()
