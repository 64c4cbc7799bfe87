"""What ``certify(..., options=CertifyOptions(verbose=...))`` shows while it works.

``verbose=True`` (or 1): the ``certify`` loggers' INFO lines go to stderr for the duration
of the call — the program sizes, each solve with its solver and time, the outcome — and a
long call adds a line every :data:`EVERY` seconds, so a minute-long solve is not silent.
``verbose=2`` also passes ``verbose=True`` to the solvers (their own iteration logs).
Without ``verbose`` nothing is printed; the same lines, the periodic ones included, stay
available through :mod:`logging` (logger ``"certify"``, level INFO).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["EVERY", "reporting", "solver_verbose"]

EVERY = 15.0  # seconds between the "still working" lines of a long call

log = logging.getLogger("certify.loops")


def solver_verbose(verbose: bool | int) -> bool:
    """Whether the solvers print their own logs: only at ``verbose >= 2``."""
    return int(verbose) >= 2


@contextmanager
def reporting(verbose: bool | int, what: str = "certify", every: float = EVERY
              ) -> Iterator[None]:
    """A "still working" INFO line every ``every`` seconds while the block runs, and (when
    ``verbose``) the ``certify`` loggers' INFO lines routed to stderr."""
    root = logging.getLogger("certify")
    handler, level = None, root.level
    if verbose:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler.setLevel(logging.INFO)
        root.setLevel(logging.INFO if level == logging.NOTSET or level > logging.INFO
                      else level)
        root.addHandler(handler)
    stop = threading.Event()
    start = time.perf_counter()

    def beat() -> None:
        while not stop.wait(every):
            log.info("%s: still working, %.0f s", what, time.perf_counter() - start)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        if handler is not None:
            root.removeHandler(handler)
            root.setLevel(level)
