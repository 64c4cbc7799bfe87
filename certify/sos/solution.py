"""The result of :meth:`SOSProgram.solve`: solver status, values and the checked certificate."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from certify.errors import SolutionWarning, SolverError
from certify.poly.polynomial import PolyExpr, Polynomial
from certify.sos.check.core import Validation

STATUSES = ("optimal", "infeasible", "unbounded", "inaccurate", "failed")


@dataclass
class Solution:
    """``status`` is one of :data:`STATUSES`; ``solver_status`` is the solver's own word.

    ``y`` are the solver's decision values (``value`` reads them); ``certificate_y`` those of
    the certificate that was checked — the same unless a strictly feasible certificate had
    to be re-solved for (then ``validated_bound`` is the objective it proves, a little more
    conservative than ``objective``, and ``certificate_status`` is that solve's status).
    ``validated`` is true only if the solve that produced the certificate reported
    ``optimal`` and its :class:`~certify.sos.check.core.Validation` passed. ``faces`` is set
    when the certificate lies on a face found by facial reduction
    (:mod:`certify.sos.boundary.facial`): block number → exact integer basis ``W`` (list of
    columns) with ``Q = W G Wᵀ``; the certificate is then ``certificate_y`` together with ``faces``
    (``validate(program, certificate_y, faces=faces)`` re-checks it). ``parameters`` are the
    data values the program was solved and checked with (:mod:`certify.sos.parameters`).
    ``tried``: under ``solver="auto"``, the back ends used, in order: a first-order attempt
    that did not validate, the interior-point solve (``solver``), a first-order back-off
    re-solve; ``attempts`` says which one's certificate was validated.
    """

    program: Any
    status: str
    solver: str
    solver_status: str
    y: np.ndarray | None
    objective: float | None
    timings: dict[str, float] = field(default_factory=dict)
    validation: Validation | None = None
    certificate_y: np.ndarray | None = None
    validated_bound: float | None = None
    certificate_status: str | None = None
    attempts: list[str] = field(default_factory=list)
    faces: dict[int, list] | None = None
    parameters: dict[str, np.ndarray] | None = None
    tried: list[str] = field(default_factory=list)

    @property
    def validated(self) -> bool:
        return (self.certificate_status == "optimal" and self.validation is not None
                and self.validation.ok)

    @property
    def block_sizes(self) -> list[int]:
        return self.program.block_sizes

    def _values(self, certificate: bool) -> np.ndarray:
        y = self.certificate_y if certificate and self.certificate_y is not None else self.y
        if y is None:
            raise SolverError(f"no solution values: solver status {self.status!r} "
                              f"({self.solver}: {self.solver_status})")
        return y

    def value(self, expr: Any, certificate: bool = False) -> float | Polynomial:
        """A scalar expression's value (float) or an unknown polynomial's (Polynomial), at the
        solver's values (``certificate=True``: at the checked certificate's). Warns
        (:class:`~certify.errors.SolutionWarning`) when those values come from a solve that
        is not ``optimal``. A scalar may be given by its name (``value("gamma")``)."""
        y = self._values(certificate)
        expr = self.program.space.named(expr) if isinstance(expr, str) else expr
        status = self.certificate_status if certificate and self.certificate_y is not None \
            else self.status
        if status != "optimal":
            warnings.warn(f"reading values of a {status!r} solution ({self.solver}: "
                          f"{self.solver_status}); they are not a certified answer",
                          SolutionWarning, stacklevel=2)
        if isinstance(expr, Polynomial):
            return expr
        if not isinstance(expr, PolyExpr):
            return float(expr)
        p = expr.value(y)
        if expr.is_constant:
            return float(p.coeffs.sum())
        return p

    def gram(self, i: int, certificate: bool = True) -> np.ndarray:
        """Gram matrix of block ``i`` (of the checked certificate by default)."""
        return self.program.blocks[i].matrix(self._values(certificate))

    @property
    def grams(self) -> list[np.ndarray]:
        return [self.gram(i) for i in range(len(self.program.blocks))]

    def basis(self, i: int) -> tuple[tuple[str, ...], np.ndarray]:
        """Variables and monomial exponents of block ``i``."""
        b = self.program.blocks[i]
        return b.vars, b.basis

    @property
    def bases(self) -> list[tuple[tuple[str, ...], np.ndarray]]:
        return [self.basis(i) for i in range(len(self.program.blocks))]

    def __repr__(self) -> str:
        t = ", ".join(f"{k}={v:.3g}s" for k, v in self.timings.items())
        sizes = self.block_sizes
        blocks = f"{len(sizes)} blocks (largest {max(sizes)})" if len(sizes) > 4 else \
            f"blocks={sizes}"
        return (f"Solution(status={self.status!r} [{self.solver}: {self.solver_status}], "
                f"objective={self.objective}, validated={self.validated}, "
                f"validated_bound={self.validated_bound}, {blocks}, {t})")
