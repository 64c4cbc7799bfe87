"""``ratnn reproduce``: run experiments, keep going past failures, write the report."""

from __future__ import annotations

import importlib
import logging
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

from tqdm.auto import tqdm

from certify.experiments import EXPERIMENTS
from certify.experiments.report import Row, write_report

log = logging.getLogger(__name__)

QUICK_BUDGET_S = 90.0  # what one experiment may take with quick=True (two cores)
LOG_FILE = "ratnn.log"


def reproduce(names: Iterable[str] | None, out: Path, quick: bool,
              progress: bool = True) -> list[Row]:
    """Run the experiments ``names`` (default: all, in the paper's order) into ``out``.

    An experiment that raises, returns no rows, or names a figure it did not write gives
    a ``"failed"`` row (its traceback goes to ``out/ratnn.log``); the others still run.
    Writes ``out/report.md`` and ``out/report.json``; returns every row.
    """
    names = list(EXPERIMENTS) if not names else list(names)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise KeyError(f"unknown experiments {unknown}; known: {', '.join(EXPERIMENTS)}")
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / LOG_FILE, mode="w")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("certify")
    root.addHandler(handler)
    level = root.level
    root.setLevel(min(level or logging.INFO, logging.INFO))
    start, rows = time.perf_counter(), []
    try:
        bar = tqdm(names, desc="experiments", unit="experiment", disable=not progress)
        for name in bar:
            bar.set_postfix_str(name)
            rows += _run_one(name, out, quick)
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        handler.close()
    write_report(rows, out, quick=quick, seconds=time.perf_counter() - start)
    return rows


def _run_one(name: str, out: Path, quick: bool) -> list[Row]:
    module_name, description = EXPERIMENTS[name]
    log.info("experiment %s (%s), quick=%s", name, description, quick)
    start = time.perf_counter()
    try:
        module = importlib.import_module(module_name)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)  # to the log, not the console
            rows = list(module.run(out, quick))
        _log_warnings(name, caught)
        if not rows:
            raise RuntimeError("the experiment returned no rows")
        for row in rows:
            if not isinstance(row, Row):
                raise TypeError(f"the experiment returned {type(row).__name__}, not a Row")
            if row.figure and not (out / row.figure).is_file():
                raise FileNotFoundError(f"row {row.result!r} names the figure {row.figure}, "
                                        "which was not written")
    except Exception as error:  # reported as a row; the other experiments still run
        log.error("experiment %s failed:\n%s", name, traceback.format_exc())
        return [Row(name, description, "", "", "failed", time.perf_counter() - start,
                    note=f"{type(error).__name__}: {error} (traceback in {LOG_FILE})")]
    seconds = time.perf_counter() - start
    if quick and seconds > QUICK_BUDGET_S:
        log.warning("experiment %s took %.0f s, over the quick budget of %.0f s",
                    name, seconds, QUICK_BUDGET_S)
    log.info("experiment %s: %d rows in %.1f s", name, len(rows), seconds)
    return rows


def _log_warnings(name: str, caught: list[warnings.WarningMessage]) -> None:
    """Each distinct warning an experiment raised, once, with its count, into the log
    (solvers' numerical RuntimeWarnings are frequent and harmless to a result: every
    certificate is checked independently). Other warnings are shown as usual."""
    counts: Counter = Counter()
    for w in caught:
        if issubclass(w.category, RuntimeWarning):
            counts[(w.category.__name__, str(w.message), w.filename, w.lineno)] += 1
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for (kind, message, filename, lineno), n in counts.items():
        log.info("experiment %s: %d × %s %s (%s:%d)", name, n, kind, message, filename, lineno)
