"""Clarabel (interior point on the full KKT system), called through its own Python API. A
solver set up for a compiled program is kept on it (``Conic.solvers``) and, when the data
change (parametric programs), updated instead of set up again."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import SolverError
from certify.sos.backends.base import Raw
from certify.sos.compile import Conic

STATUS = {"Solved": "optimal", "PrimalInfeasible": "infeasible",
          "DualInfeasible": "unbounded", "AlmostSolved": "inaccurate",
          "AlmostPrimalInfeasible": "inaccurate", "AlmostDualInfeasible": "inaccurate"}


def run(conic: Conic, verbose: bool, **options: Any) -> Raw:
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = bool(verbose)
    for k, v in options.items():
        if not hasattr(settings, k):
            raise SolverError(f"Clarabel has no setting {k!r}")
        setattr(settings, k, v)
    cones = []
    if conic.n_zero:
        cones.append(clarabel.ZeroConeT(conic.n_zero))
    if conic.n_nonneg:
        cones.append(clarabel.NonnegativeConeT(conic.n_nonneg))
    cones += [clarabel.PSDTriangleConeT(k) for k in conic.psd]
    key = ("clarabel", bool(verbose), tuple(sorted(options.items())))
    t0 = time.perf_counter()
    solver = conic.solvers.get(key)
    if solver is not None and solver.is_data_update_allowed():
        solver.update(q=conic.c, b=conic.b)  # a re-solve for new data: no new set-up
    else:
        p = _zero(conic.n)
        solver = clarabel.DefaultSolver(p, conic.c, conic.A, conic.b, cones, settings)
        if conic.reuse:
            conic.solvers[key] = solver
    sol = solver.solve()
    secs = time.perf_counter() - t0
    word = str(sol.status).split(".")[-1]
    status = STATUS.get(word, "failed")
    x = np.asarray(sol.x, dtype=np.float64) if status == "optimal" or len(sol.x) else None
    z = np.asarray(sol.z, dtype=np.float64) if len(sol.z) else None
    trace = float(z[conic.diag].sum()) if z is not None and status == "optimal" else None
    return Raw(status, word, x, secs, z, trace)


_ZEROS: dict = {}  # n → the empty n × n CSC matrix P (Clarabel copies what it reads)


def _zero(n: int) -> sp.csc_matrix:
    hit = _ZEROS.get(n)
    if hit is None:
        if len(_ZEROS) >= 64:
            _ZEROS.clear()
        hit = _ZEROS[n] = sp.csc_matrix((n, n))
    return hit
