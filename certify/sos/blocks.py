"""The records an :class:`~certify.sos.program.SOSProgram` holds: Gram blocks, SOS
constraints, Positivstellensatz multipliers, and the sparse row store."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import wraps

import numpy as np
import scipy.sparse as sp

from certify.errors import DimensionError
from certify.poly import arrays as A
from certify.poly import plans
from certify.poly.polynomial import PolyExpr, Polynomial
from certify.sos.gram import triangle


@dataclass(frozen=True)
class GramBlock:
    """One Gram matrix ``Q ⪰ 0`` over the monomials ``x^basis``; ``index[t]`` is the decision
    variable of the triangle entry ``t`` (order of :func:`certify.sos.gram.triangle`)."""

    vars: tuple[str, ...]
    basis: np.ndarray
    index: np.ndarray

    @property
    def size(self) -> int:
        return len(self.basis)

    def __repr__(self) -> str:
        return f"GramBlock(size {self.size}, {len(self.vars)} variables)"

    def matrix(self, y: np.ndarray) -> np.ndarray:
        """The symmetric Gram matrix at decision values ``y``."""
        i, j = triangle(self.size)
        q = np.zeros((self.size, self.size))
        q[i, j] = y[self.index]
        q[j, i] = y[self.index]
        return q


@dataclass
class SOSConstraint:
    """The claim "``expr`` is SOS", certified by the Gram blocks ``blocks``."""

    expr: PolyExpr
    blocks: list[int]
    label: str

    def __repr__(self) -> str:
        return (f"SOSConstraint({_clip(self.label)!r}, degree {self.expr.degree}, "
                f"{self.expr.n_terms} terms, blocks {_clip(str(self.blocks), 40)})")


@dataclass
class PsatzMultipliers:
    """What :meth:`SOSProgram.add_nonneg` added (eq. (psatz)): SOS multipliers ``sos[i]`` of
    the inequalities ``g_i >= 0`` (the set's, then its boxes; ``None`` where ``vanish_at``
    left no basis), free multipliers ``free[j]`` of the equalities ``h_j = 0``, the SOS
    constraint on ``p − Σ s_i g_i + Σ t_j h_j``, and the cliques used (``mode`` is
    ``"auto"``, ``"dense"`` or ``"given"``)."""

    sos: list[PolyExpr | None]
    inequalities: list[Polynomial]
    free: list[PolyExpr]
    equalities: list[Polynomial]
    constraint: SOSConstraint
    mode: str = "dense"
    cliques: list[tuple[str, ...]] | None = None

    def __repr__(self) -> str:
        n_sos = sum(s is not None for s in self.sos)
        cl = "" if self.cliques is None else f", {len(self.cliques)} cliques " \
            f"(largest {max((len(c) for c in self.cliques), default=0)})"
        return (f"PsatzMultipliers({n_sos} SOS and {len(self.free)} free multipliers, "
                f"{self.mode}{cl}; {self.constraint!r})")


def _timed(method):
    """A build method: its time counts in ``build_time``; it changes the structure (so the
    compiled form is stale)."""
    @wraps(method)
    def run(self, *args, **kwargs):
        self._touch()
        t0 = time.perf_counter()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.build_time += time.perf_counter() - t0

    return run


@dataclass
class _Rows:
    rows: list[sp.csr_matrix] = field(default_factory=list)

    def add(self, m: sp.csr_matrix) -> None:
        if m.shape[0]:
            self.rows.append(m)

    def stack(self, width: int) -> sp.csr_matrix:
        if not self.rows:
            return sp.csr_matrix((0, width))
        return sp.vstack([A.pad(r, width) for r in self.rows], format="csr")



def _sum(exprs: list[PolyExpr]) -> PolyExpr:
    """The sum of PolyExprs over the same variables, in one canonical pass."""
    e, c = plans.add([x.exponents for x in exprs], [x.matrix for x in exprs])
    return PolyExpr._raw(exprs[0].vars, e, c, exprs[0].space)


def _clip(s: str, n: int = 80) -> str:
    return s if len(s) <= n else s[: n - 1] + "…"


def _raise_unknown(what: str):
    raise DimensionError(f"a set's {what} must be a data polynomial, not an unknown")


def _used_vars(e: PolyExpr) -> tuple[str, ...]:
    """The variables that appear with a nonzero exponent."""
    if not e.n_terms:
        return ()
    return tuple(v for v, u in zip(e.vars, e.exponents.any(axis=0), strict=True) if u)
