"""Conic back ends of :meth:`SOSProgram.solve <certify.sos.program.SOSProgram.solve>`, the
``solver="auto"`` rule and per-back-end memory estimates.

* ``"clarabel"`` — interior point on the sparse KKT system (:mod:`.clarabel`); each PSD cone
  of size ``k`` brings a dense ``(k(k+1)/2)²`` scaling block, so the cost per iteration grows
  like ``Σ_k (k²/2)³``; it wins for small blocks and many scalar inequalities.
* ``"qics"`` — interior point on the standard primal SDP (:mod:`.primal`, :mod:`.qics`): the
  Schur complement of the ``m`` equality rows, ``≈ m³/3 + Σ_k m_k k³`` per iteration; it
  wins for large Gram blocks.
* ``"scs"`` — first-order splitting (:mod:`.scs`); cheap iterations, low accuracy.

``"auto"`` compares these estimates (:func:`choose`). Every answer, whichever back end gave
it, goes through the same independent validation (:mod:`certify.sos.check.core`).
"""

from __future__ import annotations

import functools
import importlib.util
import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from certify.errors import SolverError
from certify.sos.backends.base import Raw
from certify.sos.backends.primal import standard
from certify.sos.compile import Conic

__all__ = ["Raw", "run", "choose", "normalize", "estimate_memory", "flops", "register",
           "SOLVERS"]

log = logging.getLogger(__name__)

SOLVERS = ("auto", "clarabel", "scs", "qics", "mosek")
# qics is chosen when QICS_ADVANTAGE × its estimate is below Clarabel's: a flop of qics' dense
# Cholesky (BLAS-3) is cheaper than one of Clarabel's sparse KKT factorisation; measured on
# degree-4 network bounds (docs/benchmarks.md), qics wins at estimate ratios up to 1.2, loses at 2
QICS_ADVANTAGE = 0.7
SMALL_FLOPS = 2e8  # below this (well under a second) Clarabel is always used
LOG_SECONDS = 3.0  # solves estimated or measured longer than this are logged at INFO


_EXTRA: dict[str, Callable[..., Raw]] = {}


def register(name: str, runner: Callable[..., Raw]) -> None:
    """Add a back end: ``runner(conic, verbose, **options) -> Raw`` reading the conic in
    Clarabel's triangle order and returning ``x`` in its variable order (for instance
    :func:`certify.sos.backends.primal.to_standard` plus another standard-form solver)."""
    name = str(name).lower()
    if name in SOLVERS:
        raise SolverError(f"{name!r} is a built-in back end")
    _EXTRA[name] = runner


def normalize(solver: str) -> str:
    """Lower-case solver name, checked against :data:`SOLVERS` and registered back ends."""
    name = str(solver).lower()
    if name not in SOLVERS and name not in _EXTRA:
        names = ", ".join(SOLVERS + tuple(_EXTRA))
        raise SolverError(f"unknown solver {solver!r}; use one of {names}")
    return name


@functools.cache
def available(solver: str) -> bool:
    """Whether the back end's package is installed (looked up once per process)."""
    return importlib.util.find_spec(solver) is not None


def _sizes(conic: Conic | Sequence[int], n_eq: int | None, n_nonneg: int
           ) -> tuple[list[int], int, int]:
    if isinstance(conic, Conic):
        return list(conic.psd), conic.n_zero, conic.n_nonneg
    if n_eq is None:
        raise SolverError("estimate from block sizes needs n_eq (number of equality rows)")
    return [int(k) for k in conic], int(n_eq), int(n_nonneg)


def flops(conic: Conic | Sequence[int], n_eq: int | None = None, solver: str = "clarabel",
          n_nonneg: int = 0) -> float:
    """Rough floating-point operations of one interior-point iteration.

    Clarabel: the dense scaling blocks, ``Σ_k d_k³/3`` with ``d_k = k(k+1)/2``, plus the
    sparse rest. qics: the Schur complement of the ``m`` equality rows of the standard form
    (coefficient matching plus one per scalar inequality; for a compiled ``conic``, the
    rows left after the standard form's eliminations), ``m³/3``, and its assembly,
    ``Σ_k m k²`` (each row meets a block in about ``k`` entries)."""
    sizes, n_zero, n_in = _sizes(conic, n_eq, n_nonneg)
    d = np.array([k * (k + 1) / 2 for k in sizes], dtype=np.float64)
    k = np.array(sizes, dtype=np.float64)
    if solver == "qics":
        m = float(standard(conic).n_eq) if isinstance(conic, Conic) else float(n_zero + n_in)
        return m**3 / 3 + float(np.sum(m * k**2 + k**3))
    if solver == "scs":
        return float(np.sum(k**3)) + float(d.sum()) * 10
    return float(np.sum(d**3) / 3) + float(n_zero + n_in + d.sum()) * 50


def estimate_memory(conic: Conic | Sequence[int], n_eq: int | None = None,
                    solver: str = "auto", n_nonneg: int = 0) -> int:
    """Bytes a solve is expected to need at its peak (within a small factor): ``conic`` is the
    compiled :class:`~certify.sos.compile.Conic` or the list of Gram block sizes together
    with ``n_eq``, the number of coefficient-matching (equality) rows.

    Clarabel keeps each block's dense ``d_k × d_k`` scaling matrix and its factor (``d_k =
    k(k+1)/2``); qics the dense ``m × m`` Schur complement (``m`` equality rows plus one per
    scalar inequality), its Cholesky factor and a few ``k × k`` work matrices per block; SCS
    only vectors and the sparse data."""
    name = normalize(solver)
    if name == "auto":
        name = choose(conic, n_eq, n_nonneg)
    sizes, n_zero, n_in = _sizes(conic, n_eq, n_nonneg)
    k = np.array(sizes, dtype=np.float64)
    d = k * (k + 1) / 2
    base = 8.0 * 20 * (n_zero + n_in + float(d.sum()))  # vectors and sparse data
    if name == "qics":
        m = float(n_zero + n_in)
        return int(base + 8.0 * (2 * m * m + float(np.sum(8 * k * k))))
    if name == "scs":
        return int(base)
    return int(base + 8.0 * 3 * float(np.sum(d * d)))


def choose(conic: Conic | Sequence[int], n_eq: int | None = None, n_nonneg: int = 0,
           max_memory: float | None = None) -> str:
    """The back end for ``solver="auto"``: Clarabel unless the problem is large and the qics
    estimate of :func:`flops`, times :data:`QICS_ADVANTAGE`, is smaller (and qics installed);
    a back end whose :func:`estimate_memory` exceeds ``max_memory`` (default 80 % of this
    machine's memory) is passed over when the other one fits."""
    limit = 0.8 * physical_memory() if max_memory is None else float(max_memory)
    if not available("qics"):
        return "clarabel"
    cl = flops(conic, n_eq, "clarabel", n_nonneg)
    fits_cl = estimate_memory(conic, n_eq, "clarabel", n_nonneg) <= limit
    if cl < SMALL_FLOPS and fits_cl:  # small and fits: no qics estimate needed
        return "clarabel"
    if fits_cl != (estimate_memory(conic, n_eq, "qics", n_nonneg) <= limit):
        return "clarabel" if fits_cl else "qics"
    if cl < SMALL_FLOPS:
        return "clarabel"
    return "qics" if flops(conic, n_eq, "qics", n_nonneg) * QICS_ADVANTAGE < cl else "clarabel"


def physical_memory() -> float:
    """Bytes of physical memory (``inf`` where unknown)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def run(conic: Conic, solver: str, verbose: bool, **options: Any) -> Raw:
    """Solve ``conic`` with the named back end (``"auto"``: :func:`choose`)."""
    name = normalize(solver)
    if name == "auto":
        name = choose(conic)
    if name == "clarabel":
        from certify.sos.backends.clarabel import run as go
    elif name == "scs":
        from certify.sos.backends.scs import run as go
    elif name == "qics":
        if not available("qics"):
            raise SolverError("solver 'qics' is not installed (pip install qics)")
        from certify.sos.backends.qics import run as go
    elif name in _EXTRA:
        go = _EXTRA[name]
    else:
        raise SolverError(f"solver {name!r} is not a conic back end here; use "
                          "SOSProgram.solve(solver=...) for 'mosek'")
    size = (f"{name}: {conic.n} variables, {conic.n_zero} equalities, {conic.n_nonneg} "
            f"inequalities, PSD blocks {_blocks(conic.psd)}")
    long = flops(conic, solver=name) > 1e9
    log.log(logging.INFO if long else logging.DEBUG, "solving (%s)", size)
    raw = go(conic, verbose, **options)
    log.log(logging.INFO if long or raw.seconds > LOG_SECONDS else logging.DEBUG,
            "solved in %.2fs: %s (%s) [%s]", raw.seconds, raw.status, raw.solver_status, size)
    return raw


def _blocks(sizes: Sequence[int]) -> str:
    if not sizes:
        return "none"
    return f"{len(sizes)} (largest {max(sizes)})"
