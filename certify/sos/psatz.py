"""The pieces of :meth:`certify.sos.program.SOSProgram.add_nonneg` (paper, eq. (psatz)):
the set ``on`` (or a box shortcut), the degree plan, the multiplier bases, and the
Positivstellensatz expression ``p − Σ s_i g_i + Σ t_j h_j`` built in one vectorised pass
over every multiplier (no per-multiplier polynomial arithmetic).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import (
    DegreeError,
    DimensionError,
    InvalidParameterError,
    ProgramTooLargeError,
    UndeclaredVariableError,
)
from certify.poly import arrays as A
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities
from certify.sos.gram import gram_map

MAX_STAGED_BYTES = 2 * 2**30  # exponent rows staged for the Psatz expression


@dataclass
class PsatzData:
    """``on`` as constraint lists: inequalities ``g ≥ 0`` (the set's, then its boxes) and
    equalities ``h = 0``, each with a label; ``layered``: the set comes from
    :func:`certify.export` (it has layers), so ``cliques=None`` means ``"auto"``."""

    variables: tuple[str, ...]
    inequalities: list[Polynomial]
    inequality_labels: list[str]
    equalities: list[Polynomial]
    equality_labels: list[str]
    layered: bool
    boxes: dict[str, tuple[float, float]]


def _pairs(on: Sequence) -> bool:
    return all(isinstance(b, Sequence) and not isinstance(b, str) for b in on)


def as_psatz_data(on: Any, expr_vars: tuple[str, ...], data) -> PsatzData:
    """Normalise ``on``: a :class:`SemialgebraicSet` (or an object with ``variables``,
    ``inequalities``, ``equalities`` and optional ``boxes``), or a box shortcut as
    :func:`certify.export` takes it (a mapping name → ``(lo, hi)``, or a sequence of pairs
    boxing ``x0, x1, …``). Anything else raises :class:`DimensionError`."""
    if isinstance(on, Mapping):
        on = _box(dict(on), None)
    elif isinstance(on, Sequence) and not isinstance(on, str) and _pairs(on):
        on = _box(list(on), None)
        missing = [v for v in expr_vars if v not in on.variables]
        if missing:
            raise DimensionError(
                f"on={list(on.boxes.values())!r} boxes {', '.join(on.variables)} (the names "
                f"export gives), but the expression uses {missing}; pass a mapping "
                "{name: (lo, hi)} instead")
    elif not all(hasattr(on, a) for a in ("variables", "inequalities", "equalities")):
        raise DimensionError(
            f"on must be a SemialgebraicSet or a box (a mapping name -> (lo, hi) or a list of "
            f"(lo, hi) pairs), got {type(on).__name__}")
    gs = [data(g, "inequality") for g in on.inequalities]
    hs = [data(h, "equality") for h in on.equalities]
    g_labels = _labels(getattr(on, "inequality_labels", None), len(gs), "inequality")
    h_labels = _labels(getattr(on, "equality_labels", None), len(hs), "equality")
    for v, box in dict(getattr(on, "boxes", {}) or {}).items():
        for g in box_inequalities({v: box}):
            gs.append(g)
            g_labels.append(f"box of {v}")
    return PsatzData(tuple(on.variables), gs, g_labels, hs, h_labels,
                     bool(getattr(on, "layers", None)), dict(getattr(on, "boxes", {}) or {}))


def _box(bounds, names) -> SemialgebraicSet:
    items = bounds.items() if isinstance(bounds, dict) else enumerate(bounds)
    for k, b in items:
        if len(b) != 2:
            raise DimensionError(f"the box of {k!r} must be a pair (lo, hi), got {b!r}")
        lo, hi = (float(t) for t in b)
        if math.isnan(lo) or math.isnan(hi) or lo == math.inf or hi == -math.inf:
            raise InvalidParameterError(f"the box of {k!r} is not a valid interval: {b!r}")
    return SemialgebraicSet.box(bounds, names)


def _labels(labels, n: int, kind: str) -> list[str]:
    out = [str(s) for s in labels] if labels is not None else []
    if len(out) != n:
        out = [""] * n
    return [s or f"{kind} {j}" for j, s in enumerate(out)]


# ---------------------------------------------------------------- degrees


def _int_degree(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise DegreeError(f"{what} must be an integer >= 0, got {value!r}")
    return int(value)


def plan_degrees(e_degree: int, d: PsatzData, degree: Any,
                 multiplier_degrees: Mapping[str, int] | None
                 ) -> tuple[int, list[int], list[int]]:
    """The product degree and the degree of every multiplier (SOS: even).

    Default product degree: the largest degree involved, rounded up to even. A given
    ``degree`` must be an even integer at least the expression's and every constraint's
    degree (else :class:`DegreeError` naming the constraint and the degree to use): a
    product never exceeds it. ``multiplier_degrees`` maps a constraint label, or one of
    ``"inequalities"``, ``"equalities"``, ``"boxes"``, to a multiplier degree."""
    need = max([e_degree] + [g.degree for g in d.inequalities]
               + [h.degree for h in d.equalities])
    need += need % 2
    if degree is None:
        top = need
    else:
        top = _int_degree(degree, "degree")
        if top % 2:
            raise DegreeError(f"degree must be even (the SOS part has even degree), got {top}")
        if e_degree > top:
            raise DegreeError(f"the expression has degree {e_degree} > degree={top}; "
                              f"use degree >= {e_degree + e_degree % 2}")
        for kind, polys, labels in (("inequality", d.inequalities, d.inequality_labels),
                                    ("equality", d.equalities, d.equality_labels)):
            for p, lab in zip(polys, labels, strict=True):
                if p.degree > top:
                    raise DegreeError(
                        f"degree={top} is below the degree {p.degree} of the {kind} {lab!r}: "
                        f"its multiplier would not be a polynomial (the relaxation would "
                        f"ignore it); use degree >= {need} (degree=None picks it)")
    md = dict(multiplier_degrees or {})
    known = set(d.inequality_labels) | set(d.equality_labels) | {
        "inequalities", "equalities", "boxes"}
    bad = [k for k in md if k not in known]
    if bad:
        raise DegreeError(f"multiplier_degrees names {bad}, which are neither constraint "
                          "labels of the set nor 'inequalities', 'equalities', 'boxes'")
    sos = []
    for g, lab in zip(d.inequalities, d.inequality_labels, strict=True):
        kind = "boxes" if lab.startswith("box of ") else "inequalities"
        k = md.get(lab, md.get(kind))
        if k is None:
            k = top - g.degree
            k -= k % 2
        else:
            k = _int_degree(k, f"multiplier_degrees[{lab!r}]")
            if k % 2 or k + g.degree > top:
                raise DegreeError(
                    f"the SOS multiplier of {lab!r} needs an even degree <= {top - g.degree} "
                    f"(degree={top} minus the constraint's {g.degree}), got {k}")
        sos.append(k)
    free = []
    for h, lab in zip(d.equalities, d.equality_labels, strict=True):
        k = md.get(lab, md.get("equalities"))
        if k is None:
            k = top - h.degree
        else:
            k = _int_degree(k, f"multiplier_degrees[{lab!r}]")
            if k + h.degree > top:
                raise DegreeError(f"the multiplier of {lab!r} needs degree <= "
                                  f"{top - h.degree}, got {k}")
        free.append(k)
    return top, sos, free


# ---------------------------------------------------------------- vanishing bases


def vanish_point(vanish_at: Any, names: tuple[str, ...]) -> dict[str, float] | None:
    """``"origin"`` (every variable 0) or a mapping name → value, checked."""
    if vanish_at is None:
        return None
    if isinstance(vanish_at, str):
        if vanish_at != "origin":
            raise DimensionError(f"vanish_at must be 'origin' or a mapping name -> value, "
                                 f"got {vanish_at!r}")
        return dict.fromkeys(names, 0.0)
    if not isinstance(vanish_at, Mapping):
        raise DimensionError(f"vanish_at must be 'origin' or a mapping name -> value, got "
                             f"{type(vanish_at).__name__}")
    out = {}
    for k, v in vanish_at.items():
        name = k if isinstance(k, str) else _single_name(k)
        if name not in names:
            raise UndeclaredVariableError(
                f"vanish_at names {name!r}, which is neither a variable of the set nor of "
                "the expression")
        out[name] = float(v)
        if not math.isfinite(out[name]):
            raise InvalidParameterError(f"vanish_at[{name!r}] = {v!r} is not finite")
    return out


def _single_name(p: Any) -> str:
    if isinstance(p, Polynomial) and p.n_terms == 1 and p.degree == 1:
        return p.vars[int(np.flatnonzero(p.exponents[0])[0])]
    raise DimensionError(f"vanish_at keys must be variable names, got {p!r}")


def must_vanish(g: Polynomial, point: dict[str, float]) -> bool:
    """Whether the multiplier of ``g ≥ 0`` must vanish at ``point``: ``g(point) > 0`` (or
    ``g`` uses a variable the point does not fix)."""
    if any(v not in point for v, u in zip(g.vars, g.exponents.any(axis=0), strict=True) if u):
        return True
    value = float(g.evaluate({v: np.array([point.get(v, 0.0)]) for v in g.vars})[0]) \
        if g.vars else float(g.coeffs.sum())
    return value > 0


def vanishing_basis(vars: tuple[str, ...], basis: np.ndarray, point: dict[str, float]
                    ) -> np.ndarray:
    """The monomials of ``basis`` that vanish at ``point``: those with a variable the point
    sets to 0 (so ``s = m(x)ᵀ Q m(x)`` vanishes there for every ``Q``)."""
    zero = [i for i, v in enumerate(vars) if point.get(v, math.nan) == 0.0]
    if not zero:
        return basis[:0]
    return basis[(basis[:, zero] > 0).any(axis=1)]


# ---------------------------------------------------------------- batched construction


class KeyCoder:
    """Exact multi-word mixed-radix keys of monomials of degree ``<= degree`` over ``vars``:
    every exponent is below the radix ``degree + 1``, so the key of a product is the sum of
    the factors' keys (no carries) and products are keyed without forming exponent rows."""

    def __init__(self, vars: tuple[str, ...], degree: int) -> None:
        self.vars = vars
        self.base = degree + 1
        per = max(1, int(62 // math.log2(self.base)))
        self.n_words = max(1, -(-len(vars) // per))
        self.word = {v: i // per for i, v in enumerate(vars)}
        self.weight = {v: self.base ** (i % per) for i, v in enumerate(vars)}

    def keys(self, vars: tuple[str, ...], exps: np.ndarray) -> np.ndarray:
        """``(rows, n_words)`` keys of exponent rows over ``vars``."""
        w = np.zeros((len(vars), self.n_words), dtype=np.int64)
        for i, v in enumerate(vars):
            w[i, self.word[v]] = self.weight[v]
        return np.asarray(exps, dtype=np.int64) @ w

    def decode(self, keys: np.ndarray) -> np.ndarray:
        out = np.empty((len(keys), len(self.vars)), dtype=np.int64)
        for i, v in enumerate(self.vars):
            out[:, i] = (keys[:, self.word[v]] // self.weight[v]) % self.base
        return out


@dataclass
class Staged:
    """Terms of the Psatz expression as COO triples: monomial key, column of ``[1, y]``,
    value (one nonzero per term)."""

    coder: KeyCoder
    keys: list[np.ndarray] = field(default_factory=list)
    cols: list[np.ndarray] = field(default_factory=list)
    vals: list[np.ndarray] = field(default_factory=list)

    def add(self, keys: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:
        if len(cols):
            self.keys.append(keys)
            self.cols.append(cols)
            self.vals.append(vals)

    def product(self, mono_vars: tuple[str, ...], mono: np.ndarray, rows: np.ndarray,
                cols: np.ndarray, weights: np.ndarray, factor: Polynomial, sign: float) -> None:
        """Stage ``sign · (Σ_r weights[r] y_{cols[r]} x^{mono[rows[r]]}) · factor``."""
        if len(mono) and int(mono.sum(axis=1).max()) + factor.degree >= self.coder.base:
            raise DegreeError(f"internal: a product of degree above {self.coder.base - 1}")
        mk = self.coder.keys(mono_vars, mono)[rows]
        fk = self.coder.keys(factor.vars, factor.exponents)
        k = len(fk)
        self.add((mk[:, None, :] + fk[None, :, :]).reshape(-1, self.coder.n_words),
                 np.repeat(cols, k), sign * np.multiply.outer(weights, factor.coeffs).ravel())

    def assemble(self, width: int):
        """The staged terms as one canonical ``(exponents, csr)`` over the coder's vars."""
        n = len(self.coder.vars)
        if not self.cols:
            return np.zeros((0, n), dtype=np.int64), sp.csr_matrix((0, width))
        keys = np.ascontiguousarray(np.vstack(self.keys))
        cols = np.concatenate(self.cols)
        vals = np.concatenate(self.vals)
        if keys.shape[1] == 1:
            _, first, inv = np.unique(keys[:, 0], return_index=True, return_inverse=True)
        else:
            first, inv = _group(keys)
        uniq = self.coder.decode(keys[first])
        perm = A.grlex_perm(uniq)
        rank = np.empty_like(perm)
        rank[perm] = np.arange(len(perm))
        m = sp.csr_matrix((vals, (rank[inv.reshape(-1)], cols)), shape=(len(uniq), width))
        m.sum_duplicates()
        m.eliminate_zeros()
        keep = np.flatnonzero(np.diff(m.indptr) > 0)
        return uniq[perm][keep], m[keep]


def _group(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First row of each distinct multi-word key and the inverse map (one lexsort)."""
    order = np.lexsort(keys.T[::-1])
    ks = keys[order]
    new = np.ones(len(ks), dtype=bool)
    new[1:] = (ks[1:] != ks[:-1]).any(axis=1)
    gid = np.cumsum(new) - 1
    inv = np.empty(len(ks), dtype=np.int64)
    inv[order] = gid
    return order[new], inv


class GramCache:
    """``gram_map`` of each distinct basis, as COO (monomial row, triangle entry, weight)."""

    def __init__(self) -> None:
        self._maps: dict[tuple, tuple] = {}

    def get(self, basis: np.ndarray):
        key = (basis.shape, basis.tobytes())
        if key not in self._maps:
            exps, g = gram_map(basis)
            coo = g.tocoo()
            self._maps[key] = (exps, g, coo.row, coo.col, coo.data)
        return self._maps[key]


def stage_bytes(rows: int, words: int, where: str) -> None:
    """Refuse a construction whose staged terms (keys, column, value) would not fit."""
    need = rows * (8 * words + 16)
    if need > MAX_STAGED_BYTES:
        raise ProgramTooLargeError(
            f"the Positivstellensatz expression would stage {rows:,} multiplier terms "
            f"({need / 2**30:.1f} GiB) {where}; use smaller cliques, a lower degree or lower "
            "multiplier_degrees")
