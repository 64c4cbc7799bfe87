"""Solve independent SOS programs in parallel (e.g. one program per facet and step of a
reachable-set computation).

``solve_many(programs)`` uses a local process pool. Any executor with ``.map`` or ``.submit``
works as well, for instance::

    from concurrent.futures import ThreadPoolExecutor
    solve_many(programs, executor=ThreadPoolExecutor(2))
    solve_many(programs, executor=dask_client.get_executor())       # Dask cluster
    solve_many(programs, executor=ray.util.multiprocessing.Pool())   # Ray cluster

Programs travel to the workers by pickling; each :class:`~certify.sos.solution.Solution`
comes back with its ``program`` set to the caller's own program object, so handles such as
``sol.value(V)`` keep working. With processes, limit the BLAS threads of each worker (e.g.
``OMP_NUM_THREADS=1``) so that the workers do not oversubscribe the cores.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from typing import Any

from certify.sos.solution import Solution

log = logging.getLogger(__name__)


def _solve_one(prog, **solve_kwargs: Any) -> Solution:
    return prog.solve(**solve_kwargs)


def solve_many(programs: Iterable, executor: Any = None, **solve_kwargs: Any
               ) -> list[Solution]:
    """``[p.solve(**solve_kwargs) for p in programs]``, in parallel.

    ``executor=None``: a :class:`~concurrent.futures.ProcessPoolExecutor` (spawned
    workers) with ``min(len(programs), os.cpu_count())`` workers (none for a single
    program). Otherwise
    any object with ``.map(fn, items)`` (a ``concurrent.futures`` executor, Dask's
    ``client.get_executor()``, a ``multiprocessing``/Ray pool) or ``.submit(fn, item)``
    returning futures. Results keep the order of ``programs``."""
    progs = list(programs)
    if not progs:
        return []
    fn = partial(_solve_one, **solve_kwargs)
    log.info("solve_many: %d programs", len(progs))
    if executor is None:
        workers = min(len(progs), os.cpu_count() or 1)
        if workers <= 1:
            out = [fn(p) for p in progs]
        else:
            # spawn, not fork: a forked child of a process whose torch/OpenMP threads hold
            # locks can deadlock (seen under pytest)
            with ProcessPoolExecutor(max_workers=workers,
                                     mp_context=multiprocessing.get_context("spawn")) as pool:
                out = list(pool.map(fn, progs))
    elif hasattr(executor, "map"):
        out = [_result(r) for r in executor.map(fn, progs)]
    elif hasattr(executor, "submit"):
        out = [_result(f) for f in [executor.submit(fn, p) for p in progs]]
    else:
        raise TypeError(f"executor {executor!r} has neither .map nor .submit")
    for prog, sol in zip(progs, out, strict=True):
        sol.program = prog
    log.info("solve_many: done (%d validated of %d)", sum(s.validated for s in out), len(out))
    return out


def _result(r: Any) -> Solution:
    """A result, or a future of one (Dask's ``client.map`` returns futures)."""
    return r if isinstance(r, Solution) else r.result()
