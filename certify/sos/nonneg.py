"""``SOSProgram.add_nonneg``: a polynomial nonnegative on a semi-algebraic set through the
Positivstellensatz (paper, eq. (psatz)), with correlative sparsity and vanishing bases."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import DimensionError, ProgramTooLargeError
from certify.poly import arrays as A
from certify.poly.polynomial import PolyExpr, Polynomial, _cliques, _names
from certify.sos.blocks import GramBlock, PsatzMultipliers, SOSConstraint, _timed, _used_vars
from certify.sos.check.boxcharge import margin_terms, psatz_info
from certify.sos.finite import require_finite
from certify.sos.gram import all_monomials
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


class PsatzMixin:
    """The Positivstellensatz methods of :class:`~certify.sos.program.SOSProgram`."""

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
        dropped = chosen = 0  # left out: at the default degree, at one the caller chose
        md = multiplier_degrees or {}
        for g, k, glabel in zip(data.inequalities, sos_deg, data.inequality_labels,
                                strict=True):
            mv = self._mult_vars(g, all_vars, clique_list)
            basis = all_monomials(len(mv), k // 2)
            if point is not None and must_vanish(g, point):
                basis = vanishing_basis(mv, basis, point)
                kind = "boxes" if glabel.startswith("box of ") else "inequalities"
                if not len(basis):
                    chosen += glabel in md or kind in md
                    dropped += glabel not in md and kind not in md
            plans.append((mv, basis) if len(basis) else None)
        if chosen:
            log.info("%s: %d SOS multipliers of the chosen degree left out by vanish_at", label,
                     chosen)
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
