"""Where independent cells run: in this process, on a local process pool, or on a Dask cluster.

Refinement of a region of attraction (docs/certify.md, "Refinement") and partitioned reach
(docs/reach.md, "Partitioned initial sets") prove many cells that do not depend on each
other. They hand each batch to :func:`run_cells`, which returns the results in the order of
the cells whatever ran them, so a certificate never depends on the executor, the number of
workers or the machine's load.

``executor`` is one of

- ``"auto"``: a local process pool (one worker per core) where that is safe, else in this
  process (:func:`certify.sos.parallel.spawn_refusal`: a script calling it outside
  ``if __name__ == "__main__":``, or a notebook's own classes, would break spawned workers);
  decided at the first batch, the reason logged;
- ``"serial"`` (or ``None`` where a caller's default is serial): in this process;
- ``"process"``: a local :class:`concurrent.futures.ProcessPoolExecutor` with one worker per
  core (``workers=`` to choose), started once per :class:`Cells` and reused across batches;
- an ``int`` ``k``: a local process pool of ``k`` workers;
- any :class:`concurrent.futures.Executor` the caller owns (not shut down here);
- a Dask ``distributed.Client`` (optional extra ``torch-ratnn[distributed]``): the function
  (with the data it binds, e.g. a loop's bounds) is scattered to every worker once, then
  batches go through ``client.map`` and ``client.gather``; the same call runs on a
  cluster by creating the client from ``dask_jobqueue`` or ``dask_kubernetes`` instead of
  ``LocalCluster``.

The function and the cells must be picklable (module-level functions and plain data) for
every executor but ``"serial"``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

from certify.errors import InvalidParameterError
from certify.sos.parallel import spawn_refusal

__all__ = ["Cells", "describe_executor", "keep_heap", "run_cells"]

log = logging.getLogger(__name__)


def _is_dask_client(x: Any) -> bool:
    return type(x).__name__ == "Client" and hasattr(x, "gather") and hasattr(x, "map")


def describe_executor(executor: Any) -> str:
    """A short name of ``executor`` for logs and certificates."""
    if executor is None or executor == "serial":
        return "serial"
    if executor == "auto":
        return "auto"
    if executor == "process" or isinstance(executor, int) and not isinstance(executor, bool):
        return "process pool"
    if _is_dask_client(executor):
        return "dask"
    return type(executor).__name__


class Cells:
    """A reusable runner of cell batches on one executor (a context manager: a process pool
    it started is shut down on exit)."""

    def __init__(self, executor: Any = "serial", workers: int | None = None):
        self._owned: Executor | None = None
        self._client = None
        self._shipped: Callable[[Any], Any] | None = None
        self._future: Any = None
        self._pool: Executor | None = None
        self.workers = 1
        self.kind = describe_executor(executor)
        if executor is None or executor == "serial" or executor == "auto":
            pass
        elif executor == "process" or (isinstance(executor, int) and not isinstance(
                executor, bool)):
            n = executor if isinstance(executor, int) else (workers or os.cpu_count() or 1)
            if n < 1:
                raise InvalidParameterError(f"executor={executor!r}: a process pool needs at "
                                            "least one worker")
            self.workers = n
        elif _is_dask_client(executor):
            self._client = executor
            self.workers = max(1, sum(executor.nthreads().values()))
        elif isinstance(executor, Executor):
            self._pool = executor
        else:
            raise InvalidParameterError(
                f"executor={executor!r} is not one of 'auto', 'serial', 'process', a number of "
                "processes, a concurrent.futures.Executor or a dask.distributed.Client")

    def map(self, fn: Callable[[Any], Any], cells: Sequence[Any]) -> list[Any]:
        """``[fn(c) for c in cells]``, computed on the executor, in the order of ``cells``."""
        cells = list(cells)
        if not cells:
            return []
        if self.kind == "auto":
            self._choose(fn, cells[0])
        if self._client is not None:
            if fn is not self._shipped:  # the function (its bound data) goes once per worker
                self._shipped = fn
                self._future = self._client.scatter(fn, broadcast=True, hash=False)
            return list(self._client.gather(self._client.map(_apply, cells, fn=self._future,
                                                             pure=False)))
        if self.kind == "process pool":
            if len(cells) == 1:
                return [fn(cells[0])]
            if self._owned is None or fn is not self._shipped:
                # spawned, not forked: a fork of a process whose solver or BLAS threads
                # hold a lock deadlocks the child (seen with Clarabel after other solves);
                # the function (with the data it binds) goes once per worker, not per task
                self.close()
                self._owned = ProcessPoolExecutor(
                    max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                    initializer=_install, initargs=(fn,))
                self._shipped = fn
            chunk = max(1, len(cells) // (4 * self.workers))
            return list(self._owned.map(_installed, cells, chunksize=chunk))
        if self._pool is not None:
            return list(self._pool.map(fn, cells))
        keep_heap()
        return [fn(c) for c in cells]

    def _choose(self, fn: Callable[[Any], Any], cell: Any) -> None:
        """``"auto"``: a process pool of one worker per core where spawning is safe."""
        n = os.cpu_count() or 1
        why = spawn_refusal((fn, cell)) if n > 1 else "one core"
        if why is None:
            self.kind, self.workers = "process pool", n
        else:
            self.kind = "serial"
            log.info("cells run in this process: %s", why)

    def close(self) -> None:
        if self._owned is not None:
            self._owned.shutdown()
            self._owned = None

    def __enter__(self) -> Cells:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_KEPT: list[bool] = []


def keep_heap() -> None:
    """Ask glibc's allocator to keep freed memory in this process (no trimming of the heap,
    no mmap for large arrays), once per process; nothing where glibc is absent. A batch of
    cells allocates and frees the same large numpy arrays over and over, and handing them
    back to the kernel costs a page fault per page on reuse: on this project's 2-core VM
    75 % of a pool worker's time went to the kernel, and a 2-worker pool went from 0.55× to
    1.50× the serial speed (``bench/refine_cells.py --loop lag4``). The process's memory
    then stays at its peak."""
    if _KEPT:
        return
    _KEPT.append(True)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD


def _apply(cell: Any, fn: Callable[[Any], Any]) -> Any:
    keep_heap()
    return fn(cell)


_INSTALLED: list[Callable[[Any], Any]] = []


def _install(fn: Callable[[Any], Any]) -> None:
    """A pool worker's initializer: keep the function for :func:`_installed`, and the heap
    (:func:`keep_heap`)."""
    keep_heap()
    _INSTALLED[:] = [fn]


def _installed(cell: Any) -> Any:
    return _INSTALLED[0](cell)


def run_cells(fn: Callable[[Any], Any], cells: Iterable[Any], executor: Any = "serial",
              workers: int | None = None) -> list[Any]:
    """One batch: ``[fn(c) for c in cells]`` on ``executor`` (see the module docstring)."""
    with Cells(executor, workers) as runner:
        return runner.map(fn, list(cells))
