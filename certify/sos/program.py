"""``SOSProgram``: polynomial unknowns, SOS and identity constraints, Positivstellensatz
multipliers (paper, section "Sum of Squares Programming and The Positivstellensatz").

Everything is stored as sparse rows over one vector ``y`` of decision variables (scalars,
free-polynomial coefficients and the upper triangles of the Gram matrices); compiling to
conic form (:mod:`certify.sos.compile`) only stacks those rows.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import wraps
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
from certify.sos.check.boxcharge import margin_terms, psatz_info
from certify.sos.finite import require_finite
from certify.sos.gram import all_monomials, gram_map, select_blocks, triangle
from certify.sos.psatz import (
    GramCache,
    KeyCoder,
    PsatzData,
    Staged,
    as_psatz_data,
    must_vanish,
    plan_degrees,
    stage_bytes,
    vanish_point,
    vanishing_basis,
)
from certify.sos.sparsity import chordal_cliques, constraint_groups, smallest_clique

log = logging.getLogger(__name__)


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


MAX_BLOCK_SIZE = 1000  # a larger Gram block is refused before it is built (ProgramTooLargeError)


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
        self.max_block_size = MAX_BLOCK_SIZE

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

    @_timed
    def add_nonneg(self, expr: Any, on: Any, degree: int | None = None,
                   cliques: str | bool | Sequence[Sequence[str]] | None = None,
                   vanish_at: Mapping[str, float] | str | None = None,
                   multiplier_degrees: Mapping[str, int] | None = None,
                   label: str | None = None, margin: Any = None, terms: str = "full"
                   ) -> PsatzMultipliers:
        """``expr >= 0`` on the semi-algebraic set ``on`` via eq. (psatz):
        ``expr − Σ_i s_i g_i + Σ_j t_j h_j`` SOS with ``s_i`` SOS and ``t_j`` free.

        ``on``: a :class:`~certify.SemialgebraicSet` (its ``inequalities`` ``g ≥ 0``, its
        ``equalities`` ``h = 0`` and its ``boxes``, used as ``(x − lo)(hi − x) ≥ 0``, or one
        side when half infinite), or a box shortcut as :func:`certify.export` takes it.
        ``degree``: the even degree of every product (default: the largest degree involved,
        rounded up to even); below a constraint's degree it raises
        :class:`~certify.errors.DegreeError`. ``multiplier_degrees``: per constraint label
        (or ``"inequalities"``, ``"equalities"``, ``"boxes"``) a lower multiplier degree.
        ``cliques``: ``"auto"`` (correlative sparsity, :mod:`certify.sos.sparsity`: one Gram
        block per maximal clique of a chordal extension, each multiplier on the smallest
        clique containing its constraint), ``"dense"``/``False`` (one block over all
        variables), or lists of variable names; ``None`` is ``"auto"`` for a set with
        ``layers`` (every exported network) and ``"dense"`` otherwise.
        ``vanish_at``: a point (mapping name → value, or ``"origin"``) where ``expr``
        vanishes on the set: the SOS multiplier of every ``g_i`` with ``g_i > 0`` there
        (or not fixed by the point) gets a basis of monomials vanishing there, so no
        multiplier forces a kernel on the Gram matrices.
        ``margin = Σ_v ε_v v²`` (e.g. a strict decrease ``ε‖z‖²``): the program constrains
        ``expr − margin`` instead, and validation may spend up to half of the margin on
        residuals over the set's box (:mod:`certify.sos.check.boxcharge`); the claim proved is
        ``expr >= margin / 2`` on ``on``.
        ``terms="sparse"``: the SOS part's blocks split by term sparsity (see :meth:`add_sos`).
        """
        e, cliques = self._expr(expr), _cliques(cliques)
        mp, eps = margin_terms(margin)
        if mp is not None:
            e = e - self._expr(mp)
        data = as_psatz_data(on, _used_vars(e), self._data)
        require_finite([e, *data.inequalities, *data.equalities],
                       "add_nonneg (expression or set)")
        all_vars = self._declared(A.merged_vars(_names(data.variables), e.vars))
        top, sos_deg, free_deg = plan_degrees(e.degree, data, degree, multiplier_degrees)
        point = vanish_point(vanish_at, all_vars)
        mode, clique_list = self._clique_mode(cliques, data, e, all_vars)
        label = label or f"psatz #{len(self.sos)}"
        plans = []  # (multiplier vars, basis) per inequality, None when left out
        dropped = 0
        for g, k in zip(data.inequalities, sos_deg, strict=True):
            mv = self._mult_vars(g, all_vars, clique_list)
            basis = all_monomials(len(mv), k // 2)
            if point is not None and must_vanish(g, point):
                basis = vanishing_basis(mv, basis, point)
                dropped += not len(basis)
            plans.append((mv, basis) if len(basis) else None)
        if dropped:
            log.warning("%s: %d of %d SOS multipliers left out: at degree %d they would need "
                        "a constant term, which vanish_at excludes (raise the degree to use "
                        "them)", label, dropped, len(plans), top)
        free_plans = [(mv := self._mult_vars(h, all_vars, clique_list),
                       all_monomials(len(mv), k)) for h, k in zip(data.equalities, free_deg,
                                                                   strict=True)]
        for c in clique_list or [all_vars]:  # σ₀'s candidate basis, before Newton's reduction
            self._guard_block(math.comb(len(c) + top // 2, top // 2), tuple(c),
                              f"{label}: the SOS part (candidate basis of a clique)")
        staged = Staged(KeyCoder(all_vars, top))
        self._guard_multipliers(plans, data, free_plans, staged.coder.n_words, label,
                                clique_list)
        m = e.matrix.tocoo()
        staged.add(staged.coder.keys(e.vars, e.exponents)[m.row], m.col, m.data)
        cache = GramCache()
        sos_mult: list[PolyExpr | None] = []
        for g, plan, glabel in zip(data.inequalities, plans, data.inequality_labels,
                                   strict=True):
            if plan is None:
                sos_mult.append(None)
                continue
            mv, basis = plan
            exps, gm, gu, gt, gw = cache.get(basis)
            index = self.space.new(len(gu), f"gram{len(self.blocks)}")
            self.blocks.append(GramBlock(mv, basis, index))
            s = PolyExpr._raw(mv, exps, sp.csr_matrix(
                (gm.data, index[gm.indices] + 1, gm.indptr), shape=(gm.shape[0], 1 + self.space.n)),
                self.space)
            self.sos.append(SOSConstraint(s, [len(self.blocks) - 1], f"{label}: s[{glabel}]"))
            sos_mult.append(s)
            staged.product(mv, exps, gu, 1 + index[gt], gw, g, -1.0)
        free_mult = []
        for h, (mv, mono) in zip(data.equalities, free_plans, strict=True):
            idx = self.space.new(len(mono), "poly")
            t = PolyExpr._raw(mv, mono, sp.csr_matrix(
                (np.ones(len(idx)), (np.arange(len(idx)), 1 + idx)),
                shape=(len(idx), 1 + self.space.n)), self.space)
            free_mult.append(t)
            staged.product(mv, mono, np.arange(len(idx)), 1 + idx, np.ones(len(idx)), h, 1.0)
        exps, coeffs = staged.assemble(1 + self.space.n)
        total = PolyExpr._raw(all_vars, exps, coeffs, self.space)
        con = self._add_sos(total, None, clique_list, True, True, label, terms)
        con.psatz = psatz_info(data.boxes, data.inequalities, sos_mult, eps)
        return PsatzMultipliers(sos_mult, data.inequalities, free_mult, data.equalities, con,
                                mode, clique_list)

    def _clique_mode(self, cliques, data: PsatzData, e: PolyExpr, all_vars: tuple[str, ...]
                     ) -> tuple[str, list[tuple[str, ...]] | None]:
        if cliques is None:
            cliques = "auto" if data.layered else "dense"
        if cliques is False or cliques == "dense":
            return "dense", None
        if cliques == "auto":
            groups = constraint_groups(e.vars, e.exponents,
                                       data.inequalities + data.equalities)
            used = {v for grp in groups for v in grp}
            nodes = tuple(v for v in all_vars if v in used)
            return "auto", chordal_cliques(nodes, groups)
        if isinstance(cliques, str) or not isinstance(cliques, Sequence):
            raise DimensionError(f"cliques must be None, 'auto', 'dense', False or lists of "
                                 f"variable names, got {cliques!r}")
        given = [_names(c) for c in cliques]
        labels = data.inequality_labels + data.equality_labels
        for p, lab in zip(data.inequalities + data.equalities, labels, strict=True):
            need = set(_used_vars(p))
            if given and smallest_clique(need, given) is None:
                raise DimensionError(
                    f"no clique holds the variables {sorted(need)} of the constraint {lab!r}, "
                    "so its multiplier would have no place (layer cliques miss every neuron "
                    "equality, which spans two layers); use cliques='auto'")
        return "given", given

    def _guard_multipliers(self, plans, data: PsatzData, free_plans, words: int, label: str,
                           cliques: list[tuple[str, ...]] | None) -> None:
        """Refuse, before any allocation, multiplier blocks or staged terms too large."""
        rows = 0
        for plan, g in zip(plans, data.inequalities, strict=True):
            if plan is not None:
                b = len(plan[1])
                self._guard_block(b, plan[0], f"{label}: a multiplier")
                rows += b * (b + 1) // 2 * g.n_terms
        rows += sum(len(mono) * h.n_terms for (_, mono), h in zip(free_plans, data.equalities,
                                                                   strict=True))
        where = "with one block over all variables" if cliques is None else \
            f"with {len(cliques)} cliques, the largest of {max(map(len, cliques), default=0)}"
        stage_bytes(rows, words, where)

    def _guard_block(self, size: int, vars: tuple[str, ...], what: str) -> None:
        if size > self.max_block_size:
            raise ProgramTooLargeError(
                f"{what} needs a Gram block of size {size:,} over {len(vars)} variables "
                f"({size * (size + 1) // 2:,} entries; limit SOSProgram.max_block_size = "
                f"{self.max_block_size}); use cliques='auto' (or smaller cliques), a lower "
                "degree, or multiplier_degrees")

    @staticmethod
    def _mult_vars(g: Polynomial, all_vars: tuple[str, ...], cliques) -> tuple[str, ...]:
        if not cliques:
            return all_vars
        return smallest_clique(_used_vars(g), cliques) or all_vars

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
        that would abort the process."""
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

        sizes = self.block_sizes
        m = int(sum(r.shape[0] for r in self.eq_rows.rows))
        n_in = int(sum(r.shape[0] for r in self.ineq_rows.rows)) + int(
            sum(len(i) for i in self.nonneg))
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
        from certify.sos.backends import available, physical_memory

        limit = 0.8 * physical_memory() if max_memory is None else float(max_memory)
        info = self.size()
        mem = info["memory"]
        name = str(solver).lower()
        if name == "auto":
            need = min(mem["clarabel"], mem["qics"]) if available("qics") else mem["clarabel"]
        else:
            need = mem.get({"mosek": "qics"}.get(name, name))
        if need is not None and need > limit:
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


def _sum(exprs: list[PolyExpr]) -> PolyExpr:
    """The sum of PolyExprs over the same variables, in one canonical pass."""
    width = max(x.matrix.shape[1] for x in exprs)
    e, c = A.canonical(np.vstack([x.exponents for x in exprs]),
                       sp.vstack([A.pad(x.matrix, width) for x in exprs], format="csr"))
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
