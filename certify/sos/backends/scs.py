"""SCS (first-order splitting), called through its own Python API. A solver set up for a
compiled program is kept on it (``Conic.solvers``); a re-solve for new data updates ``b``
and ``c`` and starts from the last solution (a warm start)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from certify.sos.backends.base import Raw
from certify.sos.compile import Conic

STATUS = {"solved": "optimal", "infeasible": "infeasible", "unbounded": "unbounded",
          "solved/inaccurate": "inaccurate", "infeasible/inaccurate": "inaccurate",
          "unbounded/inaccurate": "inaccurate"}


def run(conic: Conic, verbose: bool, **options: Any) -> Raw:
    import scs

    opts = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200_000, "verbose": bool(verbose)}
    opts.update(options)
    key = ("scs", tuple(sorted(opts.items())))
    t0 = time.perf_counter()
    solver = conic.solvers.get(key)
    if solver is not None:  # a re-solve for new data: no new set-up, warm started
        solver.update(b=conic.b, c=conic.c)
        sol = solver.solve(warm_start=True)
    else:
        data = {"A": conic.A, "b": conic.b, "c": conic.c}
        cone = {"z": conic.n_zero, "l": conic.n_nonneg, "s": list(conic.psd)}
        solver = scs.SCS(data, cone, **opts)
        if conic.reuse:
            conic.solvers[key] = solver
        sol = solver.solve()
    secs = time.perf_counter() - t0
    word = str(sol["info"]["status"])
    return Raw(STATUS.get(word, "failed"), word, np.asarray(sol["x"], dtype=np.float64), secs)
