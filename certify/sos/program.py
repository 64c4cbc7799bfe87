"""``SOSProgram``: polynomial unknowns, SOS and identity constraints, Positivstellensatz
multipliers (paper, section "Sum of Squares Programming and The Positivstellensatz").

Everything is stored as sparse rows over one vector ``y`` of decision variables (scalars,
free-polynomial coefficients and the upper triangles of the Gram matrices); compiling to
conic form (:mod:`certify.sos.compile`) only stacks those rows.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import (
    DegreeError,
    DimensionError,
    ProgramTooLargeError,
    UndeclaredVariableError,
)
from certify.poly import arrays as A
from certify.poly.polynomial import (
    DecisionSpace,
    LinearConstraint,
    PolyExpr,
    Polynomial,
    _cliques,
    _is_scalar,
    _names,
)
from certify.sos.blocks import (  # noqa: F401  (GramBlock, PsatzMultipliers: re-exported)
    GramBlock,
    PsatzMultipliers,
    SOSConstraint,
    _raise_unknown,
    _Rows,
    _sum,
    _timed,
    _used_vars,
)
from certify.sos.finite import require_finite
from certify.sos.gram import all_monomials, gram_map, select_blocks
from certify.sos.nonneg import PsatzMixin
from certify.sos.parameters import ParametricMixin

MAX_BLOCK_SIZE = 1000  # a larger Gram block is refused before it is built (ProgramTooLargeError)


class SOSProgram(ParametricMixin, PsatzMixin):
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
        self.max_block_size = MAX_BLOCK_SIZE
        self.parameters: dict = {}  # name → certify.sos.parameters.Parameter
        self._compiled: dict = {}  # the compiled forms (certify.sos.compile.compiled)

    def _touch(self) -> None:
        """The structure changes: forget the compiled forms."""
        self._compiled = {}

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
        m = A.csr(g.data.copy(), index[g.indices] + 1, g.indptr.copy(),
                  (g.shape[0], 1 + self.space.n))
        return len(self.blocks) - 1, PolyExpr._raw(vars, exps, m, self.space)

    # -- constraints ---------------------------------------------------------------------
    @_timed
    def add_sos(self, expr: Any, basis: Any = None, cliques: Sequence[Sequence[str]] | None = None,
                newton: bool = True, diagonal: bool = True, label: str | None = None,
                terms: str = "full") -> SOSConstraint:
        """Constrain ``expr`` to be SOS: ``expr = Σ_k (x^{𝔹_k})ᵀ Q_k x^{𝔹_k}``, ``Q_k ⪰ 0``.

        ``basis``: ``None``/``"newton"`` (Newton polytope + diagonal consistency, the default),
        ``"full"``, or explicit monomials (exponent rows or monomial Polynomials, used as is).
        ``cliques``: lists of variable names, one Gram block each (correlative sparsity).
        ``terms="sparse"``: each block split further by term sparsity (a restriction, sound;
        :func:`certify.sos.gram.term_filter`): fewer coefficient-matching rows, possibly a
        weaker relaxation.
        """
        e, cliques = self._expr(expr), _cliques(cliques)
        require_finite(e, f"add_sos({label or 'expression'})")
        return self._add_sos(e, basis, cliques, newton, diagonal, label, terms)

    def _add_sos(self, e: PolyExpr, basis, cliques, newton: bool, diagonal: bool,
                 label: str | None, terms: str = "full") -> SOSConstraint:
        used = _used_vars(e)
        if cliques is not None:
            used = A.merged_vars(used, tuple(v for c in cliques for v in c if v in e.vars))
        e = e.with_vars(used)
        label = label or f"sos #{len(self.sos)}"
        if e.n_terms == 0:
            con = SOSConstraint(e, [], label)
            self.sos.append(con)
            return con
        bases = select_blocks(used, e.exponents, basis, cliques, newton, diagonal,
                              guard=lambda b: self._guard_block(b, used, f"SOS constraint "
                                                                        f"{label!r}"),
                              terms=terms)
        ids, grams = [], []
        for b in bases:
            k, g = self._new_block(used, b)
            ids.append(k)
            grams.append(g)
        diff = e - _sum(grams) if grams else e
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
        require_finite(e, f"add_eq({label or 'expression'})")
        self._check_coverable(e, f"identity {label or repr(e)}", None)
        self.identities.append(e)
        self.eq_rows.add(e.matrix)

    @_timed
    def add(self, constraint: LinearConstraint | Iterable[LinearConstraint]) -> None:
        """Linear constraints on scalar affine expressions: ``prog.add(a >= 0.1)``."""
        cons = [constraint] if isinstance(constraint, LinearConstraint) else list(constraint)
        for c in cons:
            require_finite(c, "a prog.add constraint")
            if not isinstance(c, LinearConstraint):
                raise DimensionError(
                    f"prog.add takes constraints like `a >= 0.1` on scalar expressions, got "
                    f"{c!r}; use add_sos / add_eq / add_nonneg for polynomials")
            if c.sense == "==":
                self.eq_rows.add(c.row)
                self.linear_eq_rows.append(c.row)
            else:
                self.ineq_rows.add(c.row)

    # -- objective -----------------------------------------------------------------------
    @_timed
    def minimize(self, expr: Any) -> None:
        """Minimise a scalar affine expression."""
        self.objective, self.sense = require_finite(
            self._expr(expr).scalar_row(), "minimize objective"), "min"

    @_timed
    def maximize(self, expr: Any) -> None:
        """Maximise a scalar affine expression."""
        self.objective, self.sense = require_finite(
            self._expr(expr).scalar_row(), "maximize objective"), "max"

    # -- solving -------------------------------------------------------------------------
    def solve(self, solver: str = "auto", verbose: bool = False, validate: bool = True,
              **options: Any):
        """Compile, solve and check; returns a :class:`~certify.sos.solution.Solution`.

        For a program with an objective whose first certificate cannot be validated (a
        Gram matrix on the boundary of the PSD cone), the objective is backed off by a small
        ``δ`` and the smallest Gram eigenvalue maximised, giving ``Solution.validated_bound``
        (see docs/sos.md). Before compiling, the solver's memory is estimated
        (:meth:`size`); above ``max_memory=`` bytes (default 80 % of this machine's memory)
        :class:`~certify.errors.ProgramTooLargeError` is raised instead of an allocation
        that would abort the process. ``fallback=False``: ``solver="auto"`` does not retry a
        failed qics solve with Clarabel (whose dense KKT system is the one that may not
        fit)."""
        from certify.sos.solve import solve_program

        self.check_size(solver, options.pop("max_memory", None))
        return solve_program(self, solver=solver, verbose=verbose, validate=validate,
                             **options)

    def size(self) -> dict[str, Any]:
        """What a solve holds: Gram blocks, the largest one, Gram triangle entries, the
        coefficient-matching equality rows, the decision variables, and the peak memory
        (bytes) of each back end, from :func:`certify.sos.backends.estimate_memory`
        (Clarabel: a dense scaling block per PSD cone; qics: the dense Schur complement
        of the equality rows; SCS: vectors and the sparse data)."""
        from certify.sos.backends import estimate_memory

        sizes, m, n_in = self._counts()
        return {
            "blocks": len(sizes),
            "largest_block": max(sizes, default=0),
            "gram_entries": int(sum(k * (k + 1) // 2 for k in sizes)),
            "equality_rows": m,
            "decision_variables": self.space.n,
            "memory": {s: estimate_memory(sizes, m, s, n_in) for s in ("clarabel", "qics",
                                                                        "scs")},
        }

    def check_size(self, solver: str = "auto", max_memory: float | None = None) -> None:
        """Raise :class:`~certify.errors.ProgramTooLargeError` when the estimated memory of
        ``solver`` (:meth:`size`; ``"auto"``: the smaller of Clarabel's and, when installed,
        qics's; MOSEK counts as a Schur-complement solver like qics) exceeds ``max_memory``
        (default: 80 % of physical memory)."""
        from certify.sos.backends import available, estimate_memory, physical_memory

        limit = 0.8 * physical_memory() if max_memory is None else float(max_memory)
        name = str(solver).lower()
        if name == "auto":
            names = ("clarabel", "qics") if available("qics") else ("clarabel",)
        else:
            names = tuple(n for n in ({"mosek": "qics"}.get(name, name),)
                          if n in ("clarabel", "qics", "scs"))  # a registered back end: none
        if not names:
            return
        sizes, m, n_in = self._counts()
        need = min(estimate_memory(sizes, m, n, n_in) for n in names)
        if need > limit:
            info = self.size()
            raise ProgramTooLargeError(
                f"this program needs about {need / 2**30:,.1f} GiB with solver {solver!r} "
                f"(limit {limit / 2**30:,.1f} GiB): {info['blocks']} Gram blocks, the largest "
                f"of size {info['largest_block']}, {info['gram_entries']:,} Gram entries, "
                f"{info['equality_rows']:,} equality rows; use cliques='auto' (smaller "
                "cliques), a lower degree or multiplier_degrees, or pass max_memory=")

    def to_cvxpy(self):
        """The same program as a cvxpy problem (:class:`~certify.sos.cvx.CvxpyModel`)."""
        from certify.sos.cvx import CvxpyModel

        return CvxpyModel(self)

    @property
    def block_sizes(self) -> list[int]:
        return [b.size for b in self.blocks]

    def _counts(self) -> tuple[list[int], int, int]:
        """Gram block sizes, equality rows, scalar inequality rows."""
        m = int(sum(r.shape[0] for r in self.eq_rows.rows))
        n_in = int(sum(r.shape[0] for r in self.ineq_rows.rows)) + int(
            sum(len(i) for i in self.nonneg))
        return self.block_sizes, m, n_in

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
        rows, cols, data = A.triples(m)
        unknown = np.bincount(rows[cols > 0], minlength=m.shape[0]) > 0
        const = np.bincount(rows[cols == 0], weights=data[cols == 0], minlength=m.shape[0])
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


