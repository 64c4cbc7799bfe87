"""What ``certify(..., options=CertifyOptions(verbose=...))`` shows while it works.

``verbose=None`` (the default): in a terminal or a notebook, a call that runs longer than
:data:`SHOW_AFTER` seconds shows one status line, redrawn in place as tqdm does (a widget in
a notebook): the phase (simulating, fitting V, proving cells, solving the program), its
counts (cells bounded, failing, the level proved so far) and the time; a shorter call, or
output that is not a terminal (a log file, a test), prints nothing.
``verbose=False``: nothing. ``verbose=True`` (or 1): the ``certify`` loggers' INFO lines go
to stderr for the duration of the call — the program sizes, each solve with its solver and
time, the outcome — and a long call adds a line every :data:`EVERY` seconds, so a
minute-long solve is not silent. ``verbose=2`` also passes ``verbose=True`` to the solvers
(their own iteration logs). The INFO lines, the periodic ones included, stay available
through :mod:`logging` (logger ``"certify"``, level INFO) whatever ``verbose`` is.

The proof code says what it is doing with :func:`note` (a no-op when nothing is shown).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["EVERY", "SHOW_AFTER", "interactive", "note", "reporting", "solver_verbose"]

EVERY = 15.0  # seconds between the "still working" lines of a long call
SHOW_AFTER = 2.0  # seconds before the status line of verbose=None appears
REDRAW = 0.5  # seconds between redraws of the status line

log = logging.getLogger("certify.loops")


def solver_verbose(verbose: bool | int | None) -> bool:
    """Whether the solvers print their own logs: only at ``verbose >= 2``."""
    return verbose is not None and int(verbose) >= 2


def interactive() -> bool:
    """Whether stderr is a terminal or the call runs in a notebook (an IPython kernel)."""
    if "ipykernel" in sys.modules:
        shell = getattr(sys.modules.get("IPython"), "get_ipython", lambda: None)()
        if shell is not None and type(shell).__name__ == "ZMQInteractiveShell":
            return True
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


class _Status:
    """The status line of one call: the latest phase and counts, drawn by tqdm."""

    def __init__(self, what: str, show_after: float):
        self.what, self.show_after = what, show_after
        self.phase, self.fields = "starting", {}
        self.start = time.perf_counter()
        self.bar: Any = None
        self.final: str | None = None  # the last words, set by the caller
        self.lock = threading.Lock()

    def set(self, phase: str | None, fields: dict[str, Any]) -> None:
        with self.lock:
            if phase is not None and phase != self.phase:
                self.phase, self.fields = phase, {}
            self.fields.update(fields)

    def text(self) -> str:
        parts = [f"{k.replace('_', ' ')} {_fmt(v)}" for k, v in self.fields.items()
                 if v is not None]
        return " · ".join([f"{self.what}: {self.phase}", *parts,
                           f"{time.perf_counter() - self.start:.0f} s"])

    def draw(self) -> None:
        with self.lock:
            if self.bar is None:
                if time.perf_counter() - self.start < self.show_after:
                    return
                from tqdm.auto import tqdm

                self.bar = tqdm(total=None, bar_format="{desc}", file=sys.stderr,
                                leave=True, dynamic_ncols=True)
            self.bar.set_description_str(self.text(), refresh=True)

    def close(self, final: str | None) -> None:
        with self.lock:
            if self.bar is None:
                return
            if final is not None:
                self.phase, self.fields = final, {}
            self.bar.set_description_str(self.text(), refresh=True)
            self.bar.close()


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, int) and not isinstance(v, bool):
        return f"{v:,}".replace(",", " ")
    return str(v)


_current: _Status | None = None


def note(phase: str | None = None, **fields: Any) -> None:
    """Tell the status line what the call does now: a new ``phase`` (its counts start
    afresh) and/or counts (``cells=..., failing=..., level=...``); nothing when no status
    line is shown."""
    status = _current
    if status is not None:
        status.set(phase, fields)


@contextmanager
def reporting(verbose: bool | int | None, what: str = "certify", every: float = EVERY,
              show_after: float | None = None) -> Iterator[_Status | None]:
    """The display of ``verbose`` (module docstring) while the block runs: a "still
    working" INFO line every ``every`` seconds, the ``certify`` loggers' INFO lines on
    stderr when ``verbose`` is true, the status line when it is None and the output
    :func:`interactive`. The block may set the status line's last words by assigning
    ``status.final``."""
    global _current
    root = logging.getLogger("certify")
    handler, level = None, root.level
    if verbose:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler.setLevel(logging.INFO)
        root.setLevel(logging.INFO if level == logging.NOTSET or level > logging.INFO
                      else level)
        root.addHandler(handler)
    status = None
    if verbose is None and _current is None and interactive():
        status = _Status(what, SHOW_AFTER if show_after is None else show_after)
        _current = status
    stop = threading.Event()
    start = time.perf_counter()

    def beat() -> None:
        last = start
        while not stop.wait(REDRAW if status is not None else every):
            if status is not None:
                status.draw()
            if time.perf_counter() - last >= every:
                last = time.perf_counter()
                log.info("%s: still working, %.0f s", what, last - start)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield status
    finally:
        stop.set()
        thread.join()
        if status is not None:
            _current = None
            status.close(status.final)
        if handler is not None:
            root.removeHandler(handler)
            root.setLevel(level)
