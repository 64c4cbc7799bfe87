"""SCS (first-order splitting), called through its own Python API."""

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
    data = {"A": conic.A, "b": conic.b, "c": conic.c}
    cone = {"z": conic.n_zero, "l": conic.n_nonneg, "s": list(conic.psd)}
    t0 = time.perf_counter()
    sol = scs.SCS(data, cone, **opts).solve()
    secs = time.perf_counter() - t0
    word = str(sol["info"]["status"])
    return Raw(STATUS.get(word, "failed"), word, np.asarray(sol["x"], dtype=np.float64), secs)
