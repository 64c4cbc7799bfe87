"""Clarabel (interior point on the full KKT system), called through its own Python API."""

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
    p = sp.csc_matrix((conic.n, conic.n))
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(p, conic.c, conic.A, conic.b, cones, settings).solve()
    secs = time.perf_counter() - t0
    word = str(sol.status).split(".")[-1]
    status = STATUS.get(word, "failed")
    x = np.asarray(sol.x, dtype=np.float64) if status == "optimal" or len(sol.x) else None
    z = np.asarray(sol.z, dtype=np.float64) if len(sol.z) else None
    return Raw(status, word, x, secs, z)
