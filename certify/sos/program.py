"""``SOSProgram``: polynomial unknowns, SOS and identity constraints, Positivstellensatz
multipliers (paper, section "Sum of Squares Programming and The Positivstellensatz").

Everything is stored as sparse rows over one vector ``y`` of decision variables (scalars,
free-polynomial coefficients and the upper triangles of the Gram matrices); compiling to
conic form (:mod:`certify.sos.compile`) only stacks those rows.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import wraps
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify import _arrays as A
from certify.errors import DegreeError, DimensionError, UndeclaredVariableError
from certify.poly import (
    DecisionSpace,
    LinearConstraint,
    PolyExpr,
    Polynomial,
    _Base,
    _is_scalar,
    _names,
)
from certify.semialgebraic import box_inequalities
from certify.sos.gram import all_monomials, gram_map, select_blocks, triangle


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


@dataclass
class PsatzMultipliers:
    """What :meth:`SOSProgram.add_nonneg` added (eq. (psatz)): SOS multipliers ``sos[i]`` of
    the inequalities ``g_i >= 0`` (the set's, then its boxes), free multipliers ``free[j]`` of
    the equalities ``h_j = 0``, and the SOS constraint on ``p − Σ s_i g_i + Σ t_j h_j``."""

    sos: list[PolyExpr]
    inequalities: list[Polynomial]
    free: list[PolyExpr]
    equalities: list[Polynomial]
    constraint: SOSConstraint


def _timed(method):
    @wraps(method)
    def run(self, *args, **kwargs):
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


class SOSProgram:
    """An SOS program: ``prog = SOSProgram("x y")``, then unknowns, constraints, objective,
    :meth:`solve`. ``vars`` (optional) declares the indeterminates; an expression using another
    name raises :class:`~certify.errors.UndeclaredVariableError`."""

    def __init__(self, vars: str | Iterable[str] | None = None) -> None:
        self.vars = None if vars is None else _names(vars)
        self.space = DecisionSpace()
        self.blocks: list[GramBlock] = []
        self.sos: list[SOSConstraint] = []
        self.identities: list[PolyExpr] = []
        self.eq_rows = _Rows()
        self.ineq_rows = _Rows()
        self.linear_eq_rows: list[sp.csr_matrix] = []
        self.nonneg: list[np.ndarray] = []
        self.objective: sp.csr_matrix | None = None
        self.sense = "min"
        self.build_time = 0.0

    # -- unknowns ------------------------------------------------------------------------
    @_timed
    def scalar(self, name: str | None = None, nonneg: bool = False) -> PolyExpr:
        """A scalar decision variable (``nonneg=True``: constrained ``>= 0``)."""
        idx = self.space.new(1, name or f"s{self.space.n}")
        if nonneg:
            self.nonneg.append(idx)
        return PolyExpr.decision(self.space, (), np.zeros((1, 0), dtype=np.int64), idx)

    @_timed
    def poly(self, vars: str | Iterable[str], degree: int | None = None,
             monomials: Any = None, min_degree: int = 0) -> PolyExpr:
        """A free polynomial ``Σ_β c_β x^β`` with unknown coefficients, over all monomials of
        degree ``min_degree..degree`` or the given ``monomials``."""
        names = self._declared(_names(vars))
        exps = self._monomials(names, degree, monomials, min_degree)
        return PolyExpr.decision(self.space, names, exps, self.space.new(len(exps), "poly"))

    @_timed
    def sos_poly(self, vars: str | Iterable[str], degree: int | None = None,
                 monomials: Any = None) -> PolyExpr:
        """An SOS polynomial ``(x^𝔹)ᵀ Q x^𝔹`` with ``Q ⪰ 0`` (Theorem 1): 𝔹 = monomials of
        degree ``<= degree/2`` (``degree`` even) or the given ``monomials``."""
        names = self._declared(_names(vars))
        if monomials is None:
            if degree is None or degree < 0 or degree % 2:
                raise DegreeError(f"sos_poly needs an even degree >= 0, got {degree!r}")
            basis = all_monomials(len(names), degree // 2)
        else:
            basis = self._monomials(names, None, monomials, 0)
        k, expr = self._new_block(names, basis)
        self.sos.append(SOSConstraint(expr, [k], f"sos_poly #{len(self.sos)}"))
        return expr

    def _monomials(self, names, degree, monomials, min_degree) -> np.ndarray:
        if monomials is not None:
            from certify.sos.gram import _explicit

            return _explicit(monomials, names)
        if degree is None or degree < 0:
            raise DegreeError(f"a degree >= 0 or explicit monomials are needed, got {degree!r}")
        return all_monomials(len(names), int(degree), int(min_degree))

    def _new_block(self, vars: tuple[str, ...], basis: np.ndarray) -> tuple[int, PolyExpr]:
        n = len(basis)
        index = self.space.new(n * (n + 1) // 2, f"gram{len(self.blocks)}")
        self.blocks.append(GramBlock(vars, basis, index))
        exps, g = gram_map(basis)
        m = sp.csr_matrix((g.data, index[g.indices] + 1, g.indptr),
                          shape=(g.shape[0], 1 + self.space.n))
        return len(self.blocks) - 1, PolyExpr._raw(vars, exps, m, self.space)

    # -- constraints ---------------------------------------------------------------------
    @_timed
    def add_sos(self, expr: Any, basis: Any = None, cliques: Sequence[Sequence[str]] | None = None,
                newton: bool = True, diagonal: bool = True, label: str | None = None
                ) -> SOSConstraint:
        """Constrain ``expr`` to be SOS: ``expr = Σ_k (x^{𝔹_k})ᵀ Q_k x^{𝔹_k}``, ``Q_k ⪰ 0``.

        ``basis``: ``None``/``"newton"`` (Newton polytope + diagonal consistency, the default),
        ``"full"``, or explicit monomials (exponent rows or monomial Polynomials, used as is).
        ``cliques``: lists of variable names, one Gram block each (correlative sparsity).
        """
        e = self._expr(expr)
        used = _used_vars(e)
        if cliques is not None:
            used = A.merged_vars(used, tuple(v for c in cliques for v in c if v in e.vars))
        e = e.with_vars(used)
        label = label or f"sos #{len(self.sos)}"
        if e.n_terms == 0:
            con = SOSConstraint(e, [], label)
            self.sos.append(con)
            return con
        bases = select_blocks(used, e.exponents, basis, cliques, newton, diagonal)
        ids, gram = [], None
        for b in bases:
            k, g = self._new_block(used, b)
            ids.append(k)
            gram = g if gram is None else gram + g
        diff = e if gram is None else e - gram
        self._check_coverable(diff, f"SOS constraint {label!r}", e.degree)
        self.eq_rows.add(diff.matrix)
        con = SOSConstraint(e, ids, label)
        self.sos.append(con)
        return con

    @_timed
    def add_eq(self, expr: Any, label: str | None = None) -> None:
        """A polynomial identity ``expr ≡ 0`` (every coefficient vanishes); for a scalar
        affine ``expr``, the equality ``expr = 0``."""
        e = self._expr(expr)
        self._check_coverable(e, f"identity {label or repr(e)}", None)
        self.identities.append(e)
        self.eq_rows.add(e.matrix)

    @_timed
    def add(self, constraint: LinearConstraint | Iterable[LinearConstraint]) -> None:
        """Linear constraints on scalar affine expressions: ``prog.add(a >= 0.1)``."""
        cons = [constraint] if isinstance(constraint, LinearConstraint) else list(constraint)
        for c in cons:
            if not isinstance(c, LinearConstraint):
                raise DimensionError(
                    f"prog.add takes constraints like `a >= 0.1` on scalar expressions, got "
                    f"{c!r}; use add_sos / add_eq / add_nonneg for polynomials")
            if c.sense == "==":
                self.eq_rows.add(c.row)
                self.linear_eq_rows.append(c.row)
            else:
                self.ineq_rows.add(c.row)

    @_timed
    def add_nonneg(self, expr: Any, on: Any, degree: int | None = None,
                   cliques: Sequence[Sequence[str]] | None = None) -> PsatzMultipliers:
        """``expr >= 0`` on the semi-algebraic set ``on`` via eq. (psatz):
        ``expr − Σ_i s_i g_i + Σ_j t_j h_j`` SOS with ``s_i`` SOS and ``t_j`` free.

        ``on`` has ``.variables``, ``.inequalities`` (``g >= 0``), ``.equalities`` (``h = 0``)
        and ``.boxes`` (name → (lo, hi), used as ``(x − lo)(hi − x) >= 0``, or one side when half
        infinite). Multiplier degrees
        make every product of degree ``<= degree`` (default: the largest degree, rounded up
        to even). With ``cliques`` each multiplier lives on the first clique containing its
        constraint's variables.
        """
        e = self._expr(expr)
        set_vars = _names(getattr(on, "variables", ()))
        gs = [self._data(g, "inequality") for g in getattr(on, "inequalities", [])]
        gs += box_inequalities(dict(getattr(on, "boxes", {}) or {}))
        hs = [self._data(h, "equality") for h in getattr(on, "equalities", [])]
        all_vars = self._declared(A.merged_vars(set_vars, e.vars))
        d = max([e.degree] + [g.degree for g in gs] + [h.degree for h in hs])
        d = int(degree) if degree is not None else d + d % 2
        sos_mult, free_mult = [], []
        total: _Base = e
        for g in gs:
            k = max(0, d - g.degree)
            s = self.sos_poly(self._mult_vars(g, all_vars, cliques), k - k % 2)
            sos_mult.append(s)
            total = total - s * g
        for h in hs:
            t = self.poly(self._mult_vars(h, all_vars, cliques), max(0, d - h.degree))
            free_mult.append(t)
            total = total + t * h
        con = self.add_sos(total, cliques=cliques, label=f"psatz #{len(self.sos)}")
        return PsatzMultipliers(sos_mult, gs, free_mult, hs, con)

    @staticmethod
    def _mult_vars(g: Polynomial, all_vars: tuple[str, ...], cliques) -> tuple[str, ...]:
        if cliques is None:
            return all_vars
        need = {v for v, u in zip(g.vars, g.exponents.any(axis=0), strict=False) if u}
        for c in cliques:
            if need <= set(c):
                return tuple(c)
        return all_vars

    # -- objective -----------------------------------------------------------------------
    @_timed
    def minimize(self, expr: Any) -> None:
        """Minimise a scalar affine expression."""
        self.objective, self.sense = self._expr(expr).scalar_row(), "min"

    @_timed
    def maximize(self, expr: Any) -> None:
        """Maximise a scalar affine expression."""
        self.objective, self.sense = self._expr(expr).scalar_row(), "max"

    # -- solving -------------------------------------------------------------------------
    def solve(self, solver: str = "auto", verbose: bool = False, validate: bool = True,
              **options: Any):
        """Compile, solve and check; returns a :class:`~certify.sos.solution.Solution`.

        For a program with an objective whose first certificate cannot be validated (a
        Gram matrix on the boundary of the PSD cone), the objective is backed off by a small
        ``δ`` and the smallest Gram eigenvalue maximised, giving ``Solution.validated_bound``
        (see docs/sos.md)."""
        from certify.sos.solve import solve_program

        return solve_program(self, solver=solver, verbose=verbose, validate=validate,
                             **options)

    def to_cvxpy(self):
        """The same program as a cvxpy problem (:class:`~certify.sos.cvx.CvxpyModel`)."""
        from certify.sos.cvx import CvxpyModel

        return CvxpyModel(self)

    @property
    def block_sizes(self) -> list[int]:
        return [b.size for b in self.blocks]

    # -- helpers -------------------------------------------------------------------------
    def _declared(self, names: tuple[str, ...]) -> tuple[str, ...]:
        if self.vars is not None:
            bad = [v for v in names if v not in self.vars]
            if bad:
                raise UndeclaredVariableError(
                    f"variables {bad} are not declared to this SOSProgram (declared: "
                    f"{self.vars}); pass them to SOSProgram(vars)")
        return names

    def _expr(self, expr: Any) -> PolyExpr:
        if isinstance(expr, Polynomial):
            e = PolyExpr._raw(expr.vars, expr.exponents, A.as_sparse(expr.coeffs), self.space)
        elif isinstance(expr, PolyExpr):
            if expr.space is not None and expr.space is not self.space:
                raise DimensionError("this expression belongs to another SOSProgram")
            e = expr
        elif _is_scalar(expr):
            e = self._expr(Polynomial.constant(float(expr)))
        else:
            from certify.errors import NotPolynomialError

            raise NotPolynomialError(
                f"{expr!r} is not a polynomial; build it from certify.variables or "
                "Polynomial.from_sympy")
        used = _used_vars(e)
        self._declared(used)
        return e

    def _data(self, p: Any, what: str) -> Polynomial:
        if isinstance(p, Polynomial):
            return p
        if _is_scalar(p):
            return Polynomial.constant(float(p))
        return Polynomial.from_sympy(p) if not isinstance(p, PolyExpr) else _raise_unknown(what)

    @staticmethod
    def _check_coverable(diff: PolyExpr, what: str, degree: int | None) -> None:
        """Rows with no unknown and a nonzero constant are identities that cannot hold."""
        m = diff.matrix
        unknown = np.diff(m[:, 1:].tocsr().indptr) > 0 if m.shape[1] > 1 else \
            np.zeros(m.shape[0], dtype=bool)
        const = np.asarray(m[:, 0].todense()).ravel()
        scale = max(1.0, float(np.abs(const).max(initial=0.0)))
        bad = np.flatnonzero(~unknown & (np.abs(const) > 1e-12 * scale))
        if len(bad):
            t = bad[0]
            term = Polynomial._raw(diff.vars, diff.exponents[t:t + 1], const[t:t + 1])
            hint = (f" (the expression has odd degree {degree})" if degree is not None
                    and degree % 2 else "")
            raise DegreeError(
                f"{what}: the term {term!r} cannot be matched by the Gram basis{hint}; "
                "raise the degree of the basis/multipliers or check the expression")


def _raise_unknown(what: str):
    raise DimensionError(f"a set's {what} must be a data polynomial, not an unknown")


def _used_vars(e: PolyExpr) -> tuple[str, ...]:
    """The variables that appear with a nonzero exponent."""
    if not e.n_terms:
        return ()
    return tuple(v for v, u in zip(e.vars, e.exponents.any(axis=0), strict=True) if u)
