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

The default pool is used only where it is safe (:func:`spawn_refusal`): a spawned worker
re-runs the main script, so a script whose call is not under
``if __name__ == "__main__":`` (and a notebook's own classes, which workers cannot import)
gets the programs solved in this process instead, with the reason logged.
"""

from __future__ import annotations

import ast
import logging
import multiprocessing
import os
import pickle
import sys
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

from certify.sos.solution import Solution

log = logging.getLogger(__name__)


def spawn_refusal(payload: Any = None) -> str | None:
    """None when a spawned process pool can run ``payload`` (what the workers receive) for
    the caller, else why not: the main module is a script whose top level reaches this call
    outside ``if __name__ == "__main__":`` (each worker would re-run it), or the main module
    has no file (a notebook, the REPL) and ``payload`` uses objects defined there."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is not None:
        line = _module_line(main)
        if line is None or not _under_main_guard(path, line):
            return (f"the script {os.path.basename(path)} calls it outside "
                    "`if __name__ == \"__main__\":`, so each worker would re-run the script")
        return None
    if payload is None:
        return None
    try:
        data = pickle.dumps(payload)
    except Exception as err:  # any pickling failure means: no processes
        return f"what the workers need cannot be pickled ({type(err).__name__}: {err})"
    if b"__main__" in data:
        return ("it uses objects defined interactively (in __main__), which spawned workers "
                "cannot import")
    return None


def _module_line(main: Any) -> int | None:
    """The line of the main module's top level being run now (None: it is not running)."""
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_globals is main.__dict__ and frame.f_code.co_name == "<module>":
            return frame.f_lineno
        frame = frame.f_back
    return None


def _under_main_guard(path: str, line: int) -> bool:
    """Whether ``line`` of the file ``path`` lies in a top-level ``if __name__ == "__main__":``
    block (the part of a script a spawned worker does not run)."""
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError):
        return False
    for node in tree.body:
        if isinstance(node, ast.If) and _is_main_test(node.test) and node.body and \
                node.body[0].lineno <= line <= (node.body[-1].end_lineno or line):
            return True
    return False


def _is_main_test(test: ast.expr) -> bool:
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1
            and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s.id for s in sides if isinstance(s, ast.Name)]
    consts = [s.value for s in sides if isinstance(s, ast.Constant)]
    return names == ["__name__"] and consts == ["__main__"]


def _solve_one(prog, **solve_kwargs: Any) -> Solution:
    return prog.solve(**solve_kwargs)


def solve_many(programs: Iterable, executor: Any = None, **solve_kwargs: Any
               ) -> list[Solution]:
    """``[p.solve(**solve_kwargs) for p in programs]``, in parallel.

    ``executor=None``: a :class:`~concurrent.futures.ProcessPoolExecutor` (spawned
    workers) with ``min(len(programs), os.cpu_count())`` workers (none for a single
    program, or where :func:`spawn_refusal` says a pool cannot run). Otherwise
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
        why = spawn_refusal(progs[0]) if workers > 1 else None
        if why is not None:
            log.info("solve_many: solving in this process: %s", why)
        if workers <= 1 or why is not None:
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
