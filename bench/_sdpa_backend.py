"""Bench-only back end: SDPA through ``sdpa-python`` (GPL-2, so never a dependency of the
package) on the standard primal form of :mod:`certify.sos.backends.primal`. Registered by
``bench/sos.py --solvers ...,sdpa`` when ``import sdpap`` works; every answer still goes
through the package's validation and re-solves."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.sos.backends import Raw
from certify.sos.backends.primal import to_standard
from certify.sos.compile import Conic

PHASE = {"pdOPT": "optimal", "pINF_dFEAS": "infeasible", "pFEAS_dINF": "unbounded"}


def run_sdpa(conic: Conic, verbose: bool, **options: Any) -> Raw:
    import sdpap

    t0 = time.perf_counter()
    std = to_standard(conic)
    cone = sdpap.SymCone(l=std.n_nonneg, s=tuple(std.psd))
    rows = sdpap.SymCone(f=std.n_eq)
    opt = {"print": "display" if verbose else "no", **options}
    x, _, _, _, info = sdpap.solve(sp.csc_matrix(std.A), sp.csc_matrix(std.b.reshape(-1, 1)),
                                   sp.csc_matrix(std.c.reshape(-1, 1)), cone, rows, opt)
    phase = str(info.get("phasevalue"))
    status = PHASE.get(phase, "inaccurate" if "FEAS" in phase else "failed")
    v = np.asarray(x.todense() if sp.issparse(x) else x, dtype=np.float64).ravel()
    y = None
    if status in ("optimal", "inaccurate"):
        y = std.recover(v) if np.all(np.isfinite(v)) else None
        status = status if y is not None else "failed"
    return Raw(status, phase, y, time.perf_counter() - t0)
