"""QICS (primal-dual interior point, MIT, pure Python on numpy/scipy): the standard primal
form of :mod:`certify.sos.backends.primal` with ``G = −I``, so each iteration factors only the
Schur complement ``A H⁻¹ Aᵀ`` of the equality rows — one dense matrix of the size of the
coefficient-matching system, instead of a KKT system holding every Gram block's
``(k(k+1)/2)²`` scaling."""

from __future__ import annotations

import contextlib
import inspect
import io
import time
from typing import Any

import numpy as np

from certify.errors import SolverError
from certify.sos.backends.base import Raw
from certify.sos.backends.primal import to_standard
from certify.sos.compile import Conic

# qics' (sol_status, exit_status) → ours. Only a finished "optimal" is optimal; near-optimal
# and near-infeasible answers (stopped early, within tol_near of the tolerances) are
# "inaccurate"; an ill-posed verdict or an unknown status is "failed".
STATUS = {"optimal": "optimal", "pinfeas": "infeasible", "dinfeas": "unbounded",
          "near_optimal": "inaccurate", "near_pinfeas": "inaccurate",
          "near_dinfeas": "inaccurate", "illposed": "failed", "unknown": "failed"}
INCONSISTENT_TOL = 1e-9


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
    std = to_standard(conic)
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
    return Raw(status, word, x, secs)
