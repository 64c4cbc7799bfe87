"""Exact polynomials and plant expressions evaluated on batches of cells (docs/certify.md,
"Refinement").

- :class:`ExactPolynomial`: V with rational coefficients (exponent tuple → Fraction), the
  form a refinement certificate stores; its coefficients enter float arithmetic as outward-
  rounded intervals.
- :func:`compile_expression`: a sympy expression of the plant (states, inputs, parameters;
  +, ×, integer powers, sin, cos, exp, exact rational constants) as a picklable tape, and
  :func:`run_tape` its :class:`~certify.bounds.batched.Enclosure` on cells. Parameters are
  intervals, so an uncertain plant is covered on its whole parameter box.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from certify.bounds.batched import Enclosure, dn, imul, up
from certify.errors import NotPolynomialError
from certify.poly.rounding import round_down, round_up

__all__ = ["ExactPolynomial", "compile_expression", "exact_floats", "run_tape",
           "vanishing_denominator"]

Monomial = tuple[int, ...]


@dataclass(frozen=True)
class ExactPolynomial:
    """Σ c_α x^α over ``vars`` with exact rational ``terms`` {α: c_α}."""

    vars: tuple[str, ...]
    terms: tuple[tuple[Monomial, Fraction], ...]

    @classmethod
    def from_dict(cls, vars: Sequence[str], terms: Mapping[Monomial, Fraction]
                  ) -> ExactPolynomial:
        kept = tuple(sorted((tuple(a), Fraction(c)) for a, c in terms.items() if c != 0))
        return cls(tuple(vars), kept)

    @classmethod
    def rounded(cls, vars: Sequence[str], terms: Mapping[Monomial, float], bits: int = 24
                ) -> ExactPolynomial:
        """Float coefficients rounded to ``bits`` significant bits (dyadic rationals, so
        their float64 values are exact)."""
        out = {}
        for a, c in terms.items():
            c = float(c)
            if c == 0.0 or not math.isfinite(c):
                continue
            m, e = math.frexp(c)
            out[a] = Fraction(round(m * 2 ** bits)) * Fraction(2) ** (e - bits)
        return cls.from_dict(vars, out)

    @property
    def degree(self) -> int:
        return max((sum(a) for a, _ in self.terms), default=0)

    def as_dict(self) -> dict[Monomial, Fraction]:
        return dict(self.terms)

    def derivative(self, i: int) -> ExactPolynomial:
        out: dict[Monomial, Fraction] = {}
        for a, c in self.terms:
            if a[i]:
                b = a[:i] + (a[i] - 1,) + a[i + 1:]
                out[b] = out.get(b, Fraction(0)) + c * a[i]
        return ExactPolynomial.from_dict(self.vars, out)

    def increment(self) -> ExactPolynomial:
        """W(x, h) = V(x + h) − V(x) over ``vars + h-vars`` (exact binomial expansion; the
        pure-x terms cancel)."""
        n = len(self.vars)
        out: dict[Monomial, Fraction] = {}
        for a, c in self.terms:
            for split in np.ndindex(*(k + 1 for k in a)):
                if not any(split):
                    continue
                coef = c
                for k, j in zip(a, split, strict=True):
                    coef *= math.comb(k, j)
                key = tuple(k - j for k, j in zip(a, split, strict=True)) + tuple(split)
                out[key] = out.get(key, Fraction(0)) + coef
        return ExactPolynomial.from_dict(self.vars + tuple(f"h{i}" for i in range(n)), out)

    def lie(self) -> ExactPolynomial:
        """W(x, h) = Σᵢ ∂ᵢV(x)·hᵢ (the derivative along a vector field h)."""
        n = len(self.vars)
        out: dict[Monomial, Fraction] = {}
        for i in range(n):
            for a, c in self.derivative(i).terms:
                key = a + tuple(int(j == i) for j in range(n))
                out[key] = out.get(key, Fraction(0)) + c
        return ExactPolynomial.from_dict(self.vars + tuple(f"h{i}" for i in range(n)), out)

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """Float values at points ``x`` (N, len(vars)) (not rigorous: for fitting and plots)."""
        x = np.atleast_2d(np.asarray(x, np.float64))
        out = np.zeros(len(x))
        for a, c in self.terms:
            out += float(c) * np.prod(x ** np.asarray(a), axis=1)
        return out

    @functools.cached_property
    def _plan(self) -> _Plan:
        return _Plan.of(self)

    def enclose(self, xs: Sequence[Enclosure]) -> Enclosure:
        """The enclosure of the polynomial with the variables' enclosures ``xs``: each
        monomial's interval a product of the variables' power intervals (even powers
        tight), Σ_α [c_α]·[x^α] rounded outward; its gradient by the chain rule
        Σᵢ [∂ᵢP](xs)·∇xᵢ. On coordinates (∇xᵢ = eᵢ) this is the term-by-term product rule's
        enclosure; on composed enclosures each ∇xᵢ is factored out of the sum over terms
        (tighter where many terms share it, looser where the product rule would factor a
        common monomial out), vectorised over terms where the product rule went term by
        term (docs/certify.md, "Refinement")."""
        plan = self._plan
        shape = xs[0].lo.shape
        lo = np.stack([np.broadcast_to(x.lo, shape) for x in xs]).reshape(len(xs), -1)
        hi = np.stack([np.broadcast_to(x.hi, shape) for x in xs]).reshape(len(xs), -1)
        grad = xs[0].glo is not None
        sums = plan.sums if grad else plan.sums[:1]
        out = [(np.empty(lo.shape[1]), np.empty(lo.shape[1])) for _ in sums]
        step = max(1, _CHUNK // max(1, len(plan.last)))
        for s in range(0, lo.shape[1], step):
            mlo, mhi = plan.monomials(lo[:, s:s + step], hi[:, s:s + step])
            for (rows, clo, chi), (olo, ohi) in zip(sums, out, strict=True):
                olo[s:s + step], ohi[s:s + step] = _sum_scaled(rows, clo, chi, mlo, mhi)
        val = Enclosure(out[0][0].reshape(shape), out[0][1].reshape(shape))
        if not grad:
            return val
        glo = ghi = None
        for (dlo, dhi), (rows, _, _), x in zip(out[1:], sums[1:], xs, strict=True):
            if not len(rows):
                continue
            a, b = imul(dlo.reshape(shape)[..., None], dhi.reshape(shape)[..., None],
                        x.glo, x.ghi)
            glo, ghi = (a, b) if glo is None else (dn(glo + a), up(ghi + b))
        if glo is None:
            glo, ghi = np.zeros_like(xs[0].glo), np.zeros_like(xs[0].ghi)
        val.glo, val.ghi = glo, ghi
        return val

    @functools.cached_property
    def _taylor(self) -> _Taylor | None:
        """The plan of :meth:`centred_range` (None for the zero polynomial)."""
        return _Taylor.of(self) if self.terms else None

    def centred_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of P on the boxes [lo, hi] (N, n), from its Taylor expansion about their
        centres c: P(c + h) = Σ_β a_β h^β with a_β = ∂^βP(c)/β! enclosed at c and h^β in
        [0, r^β] (every βᵢ even) or [−r^β, r^β], r the half widths; all rounded outward.
        The terms of degree 2 in h form hᵀMh: where every M in its enclosure is verified
        positive (negative) semidefinite (:func:`_semidefinite`) that part is ≥ 0 (≤ 0) —
        the convexity near a minimum that the terms one by one miss (their cross terms
        add Σ|M_ij|rᵢrⱼ). Far from the origin the a_β keep the cancellations between P's
        terms that the interval form of :meth:`enclose` loses (a degree-6 V of four
        states: −231 there where V ≥ 4 on a root cell)."""
        t = self._taylor
        if t is None:
            return np.zeros(len(lo)), np.zeros(len(lo))
        c = 0.5 * (lo + hi)
        r = up(np.maximum(hi - c, c - lo))
        mlo, mhi = t.plan.monomials(c.T.copy(), c.T.copy())  # x^γ at the centres
        alo, ahi = _matmul_enclosure(mlo.T, mhi.T, t.coef, t.coef_rad)  # a_β (N, B)
        R = t.plan.monomials(r.T.copy(), r.T.copy())[1][t.beta_rows].T  # ≥ r^β
        mag = np.maximum(np.abs(alo), np.abs(ahi))
        tlo = np.where(t.even, dn(np.minimum(alo, 0.0) * R), -up(mag * R))
        thi = np.where(t.even, up(np.maximum(ahi, 0.0) * R), up(mag * R))
        tlo[:, t.constant], thi[:, t.constant] = alo[:, t.constant], ahi[:, t.constant]
        quad = t.quadratic
        olo, ohi = _row_sum(tlo[:, ~quad], thi[:, ~quad])
        if quad.any():
            qlo, qhi = _row_sum(tlo[:, quad], thi[:, quad])
            n = lo.shape[1]
            M = np.zeros((2, len(lo), n, n))
            for k, (i, j) in zip(np.flatnonzero(quad), t.pairs, strict=True):
                half = 1.0 if i == j else 0.5  # exact: M_ij = a_β/2 off the diagonal
                M[0, :, i, j] = M[0, :, j, i] = alo[:, k] * half
                M[1, :, i, j] = M[1, :, j, i] = ahi[:, k] * half
            psd, nsd = _semidefinite(M[0], M[1])
            qlo = np.where(psd, np.maximum(qlo, 0.0), qlo)
            qhi = np.where(nsd, np.minimum(qhi, 0.0), qhi)
            olo, ohi = dn(olo + qlo), up(ohi + qhi)
        return olo, ohi

    def to_json(self) -> dict[str, Any]:
        return {"vars": list(self.vars),
                "terms": [[list(a), f"{c.numerator}/{c.denominator}"] for a, c in self.terms]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ExactPolynomial:
        return cls.from_dict(d["vars"], {tuple(a): Fraction(c) for a, c in d["terms"]})


_CHUNK = 1 << 20  # monomials × cells per block of :meth:`ExactPolynomial.enclose`


@dataclass(frozen=True)
class _Plan:
    """How :meth:`ExactPolynomial.enclose` evaluates a polynomial and its partial
    derivatives: the union of their monomials, each the product of a parent monomial (in
    fewer variables; −1: none) and the power ``power`` of its last variable ``last``, in
    parent-first order and grouped by ``levels`` (the number of variables); ``sums``: per
    polynomial (P, then ∂₁P, …) the rows of its monomials and its coefficients' bounds;
    ``index``: the row of each monomial."""

    last: np.ndarray
    power: np.ndarray
    parent: np.ndarray
    levels: tuple[tuple[int, int], ...]
    top: int
    sums: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]
    index: Mapping[Monomial, int]

    @classmethod
    def of(cls, p: ExactPolynomial) -> _Plan:
        polys = [p] + [p.derivative(i) for i in range(len(p.vars))]
        seen: set[Monomial] = set()
        for q in polys:
            for a, _ in q.terms:
                while a not in seen:  # a and its parents (the last variable dropped)
                    seen.add(a)
                    nz = [i for i, k in enumerate(a) if k]
                    if not nz:
                        break
                    a = a[:nz[-1]] + (0,) * (len(a) - nz[-1])
        order = sorted(seen, key=lambda a: (sum(1 for k in a if k), a))
        row = {a: r for r, a in enumerate(order)}
        last, power, parent = [], [], []
        for a in order:
            nz = [i for i, k in enumerate(a) if k]
            i = nz[-1] if nz else 0
            last.append(i)
            power.append(a[i] if nz else 0)
            parent.append(row[a[:i] + (0,) * (len(a) - i)] if len(nz) > 1 else -1)
        width = [sum(1 for k in a if k) for a in order]
        levels = tuple((width.index(w), len(width) - width[::-1].index(w))
                       for w in sorted(set(width)))
        sums = tuple((np.array([row[a] for a, _ in q.terms], dtype=np.int64),
                      np.array([round_down(c) for _, c in q.terms]),
                      np.array([round_up(c) for _, c in q.terms])) for q in polys)
        return cls(np.array(last, dtype=np.int64), np.array(power, dtype=np.int64),
                   np.array(parent, dtype=np.int64), levels,
                   max(power, default=0), sums, row)

    def monomials(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The monomials' intervals (rows) on the variables' intervals ``lo``, ``hi``
        (n, B)."""
        plo, phi = _power_table(lo, hi, self.top)
        mlo = plo[self.last, self.power]
        mhi = phi[self.last, self.power]
        for a, b in self.levels:
            if self.parent[a] < 0:
                continue
            par = self.parent[a:b]
            mlo[a:b], mhi[a:b] = imul(mlo[par], mhi[par], mlo[a:b], mhi[a:b])
        return mlo, mhi


def _power_table(lo: np.ndarray, hi: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """[x^j] for j = 0, …, k on the intervals [lo, hi] (n, B): arrays (n, k + 1, B), x⁰ = 1
    exactly."""
    out_lo, out_hi = [np.ones_like(lo)], [np.ones_like(hi)]
    for j in range(1, k + 1):
        e = Enclosure(lo, hi).power(j)
        out_lo.append(e.lo)
        out_hi.append(e.hi)
    return np.stack(out_lo, axis=1), np.stack(out_hi, axis=1)


@dataclass(frozen=True)
class _Taylor:
    """How :meth:`ExactPolynomial.centred_range` expands a polynomial about a point: the
    monomials x^γ of every ∂^βP/β! (``plan``, over them all), the matrix ``coef`` (γ × β)
    of Σ_{α = β + γ} c_α·C(α, β) (floats; ``coef_rad`` ≥ their distance to the exact
    rationals), and per β its row in the plan, whether every βᵢ is even, whether it is
    the constant or of degree 2 (``pairs``: the (i, j) of those)."""

    plan: _Plan
    coef: np.ndarray
    coef_rad: np.ndarray
    beta_rows: np.ndarray
    even: np.ndarray
    constant: int
    quadratic: np.ndarray
    pairs: tuple[tuple[int, int], ...]

    @classmethod
    def of(cls, p: ExactPolynomial) -> _Taylor:
        shifted: dict[Monomial, dict[Monomial, Fraction]] = {}
        for a, c in p.terms:
            for b in itertools.product(*(range(k + 1) for k in a)):
                g = tuple(k - j for k, j in zip(a, b, strict=True))
                w = c * math.prod(math.comb(k, j) for k, j in zip(a, b, strict=True))
                row = shifted.setdefault(b, {})
                row[g] = row.get(g, Fraction(0)) + w
        betas = sorted(shifted)
        plan = ExactPolynomial.from_dict(p.vars, {g: Fraction(1) for g in betas})._plan
        coef = np.zeros((len(plan.last), len(betas)))
        rad = np.zeros_like(coef)
        for k, b in enumerate(betas):
            for g, w in shifted[b].items():
                lo_, hi_ = round_down(w), round_up(w)
                coef[plan.index[g], k] = 0.5 * lo_ + 0.5 * hi_
                rad[plan.index[g], k] = max(hi_ - coef[plan.index[g], k],
                                            coef[plan.index[g], k] - lo_)
        quadratic = np.array([sum(b) == 2 for b in betas])
        pairs = tuple(tuple(i for i in range(len(b)) for _ in range(b[i]))
                      for b in betas if sum(b) == 2)
        zero = (0,) * len(p.vars)
        return cls(plan, coef, up(rad) * (rad > 0), np.array([plan.index[b] for b in betas]),
                   np.array([all(k % 2 == 0 for k in b) for b in betas]),
                   betas.index(zero) if zero in shifted else -1, quadratic, pairs)


_U = 2.0 ** -53


def _matmul_enclosure(mlo: np.ndarray, mhi: np.ndarray, C: np.ndarray, C_rad: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """[m]·[C] for interval rows m (N, K) and C ± C_rad (K, B), by float matrix products
    with an a-priori bound of their rounding: |fl(AB) − AB| ≤ γ_K|A||B|, γ_K = Ku/(1 − Ku),
    for any order of summation, with or without fused multiply-adds (Higham, *Accuracy and
    Stability of Numerical Algorithms*, §3.5)."""
    mid = 0.5 * mlo + 0.5 * mhi
    mrad = up(np.maximum(mhi - mid, mid - mlo))
    K = C.shape[0] + 2
    g = K * _U / (1 - K * _U)
    centre = mid @ C
    absC = np.abs(C)
    spread = (mrad + g * np.abs(mid)) @ absC + (np.abs(mid) + mrad) @ C_rad
    err = up(spread * (1 + 4 * g) + g * np.abs(centre) + 1e-300)
    return dn(centre - err), up(centre + err)


def _row_sum(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Σ over the columns of intervals (N, B), with the a-priori bound of float sums."""
    K = lo.shape[1] + 2
    g = K * _U / (1 - K * _U)
    slo, shi = np.sum(lo, axis=1), np.sum(hi, axis=1)
    elo = up(g * np.sum(np.abs(lo), axis=1) * (1 + 4 * g) + 1e-300)
    ehi = up(g * np.sum(np.abs(hi), axis=1) * (1 + 4 * g) + 1e-300)
    return dn(slo - elo), up(shi + ehi)


def _positive_definite(B: np.ndarray) -> np.ndarray:
    """Per matrix of the batch B (N, n, n), symmetric: whether B − αI with α = 10⁻¹⁰·Σ|Bᵢᵢ|
    + 10⁻³⁰⁰ has a floating-point Cholesky factor with positive pivots; then B is positive
    definite (the factorisation's backward error ΔB has ‖ΔB‖₂ ≤ γ_{n+1}·tr ≪ α: Higham,
    *Accuracy and Stability of Numerical Algorithms*, Thm. 10.3; Rump, BIT 2006)."""
    n = B.shape[-1]
    A = B - (1e-10 * np.sum(np.abs(np.diagonal(B, axis1=1, axis2=2)), axis=1)
             + 1e-300)[:, None, None] * np.eye(n)
    ok = np.ones(len(B), dtype=bool)
    L = np.zeros_like(A)
    with np.errstate(invalid="ignore"):
        for k in range(n):
            d = A[:, k, k] - np.sum(L[:, k, :k] ** 2, axis=1)
            ok &= d > 0
            L[:, k, k] = np.sqrt(np.where(d > 0, d, 1.0))
            for i in range(k + 1, n):
                L[:, i, k] = (A[:, i, k] - np.sum(L[:, i, :k] * L[:, k, :k], axis=1)) / \
                    L[:, k, k]
    return ok & np.all(np.isfinite(L), axis=(1, 2))


def _semidefinite(mlo: np.ndarray, mhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, whether every symmetric M with mlo ≤ M ≤ mhi (N, n, n) is positive, and
    whether every one is negative, semidefinite: M = M_c + E with ‖E‖₂ ≤ ‖E‖_F ≤ s, so
    M_c − sI (−M_c − sI) positive definite suffices."""
    mid = 0.5 * (mlo + mhi)
    n = mlo.shape[-1]
    s = np.sqrt(np.sum(up(np.maximum(mhi - mid, mid - mlo)) ** 2, axis=(1, 2)))
    s = up(s * (1 + 4 * (n * n + 2) * _U))[:, None, None] * np.eye(n)  # its float error
    return _positive_definite(mid - s), _positive_definite(-mid - s)


def _sum_scaled(rows: np.ndarray, clo: np.ndarray, chi: np.ndarray, mlo: np.ndarray,
                mhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Σ_t [c_t]·[m_{rows[t]}] (over the rows of the monomials' intervals), pairwise, each
    operation rounded outward."""
    if not len(rows):
        return np.zeros(mlo.shape[1]), np.zeros(mlo.shape[1])
    lo, hi = imul(clo[:, None], chi[:, None], mlo[rows], mhi[rows])
    while len(lo) > 1:
        if len(lo) % 2:
            lo = np.concatenate([lo, np.zeros_like(lo[:1])])
            hi = np.concatenate([hi, np.zeros_like(hi[:1])])
        lo, hi = dn(lo[0::2] + lo[1::2]), up(hi[0::2] + hi[1::2])
    return lo[0], hi[0]


# ---------------------------------------------------------------- plant expressions


def exact_floats(e: Any) -> Any:
    """The sympy expression ``e`` with every float the rational it is exactly (a polynomial
    over sympy's QQ would turn 9.8 into 49/5: a different plant)."""
    import sympy as sp

    return e.xreplace({f: sp.Rational(f) for f in e.atoms(sp.Float)})


def compile_expression(expr: Any, names: Sequence[str],
                       intervals: Mapping[str, tuple[float, float]]) -> tuple:
    """A picklable tape of ``expr``: nested tuples ("var", i), ("const", lo, hi),
    ("add", ...), ("mul", ...), ("pow", e, k), ("reciprocal" | "sin" | "cos" | "exp", e)
    (q⁻ᵏ is (1/q)ᵏ; a cell where q's enclosure reaches 0 gets no bound, and
    :func:`vanishing_denominator` refuses a q that vanishes on the region). ``names``: the
    symbols that are enclosure inputs (states then inputs); ``intervals``: the others
    (parameters) as intervals. Raises :class:`NotPolynomialError` naming an unsupported
    term."""
    import sympy as sp

    index = {n: i for i, n in enumerate(names)}

    def walk(e: Any) -> tuple:
        if isinstance(e, sp.Symbol):
            if e.name in index:
                return ("var", index[e.name])
            if e.name in intervals:
                lo, hi = intervals[e.name]
                return ("const", float(lo), float(hi))
            raise NotPolynomialError(f"the symbol {e.name!r} is neither a state, an input nor "
                                     "a parameter")
        if e.is_Rational:
            q = Fraction(int(e.p), int(e.q))
            return ("const", round_down(q), round_up(q))
        if e.is_Number:
            v = float(e)
            return ("const", float(np.nextafter(v, -np.inf)), float(np.nextafter(v, np.inf)))
        if isinstance(e, sp.Add):
            return ("add",) + tuple(walk(a) for a in e.args)
        if isinstance(e, sp.Mul):
            return ("mul",) + tuple(walk(a) for a in e.args)
        if isinstance(e, sp.Pow) and e.exp.is_Integer and int(e.exp) >= 1:
            return ("pow", walk(e.base), int(e.exp))
        if isinstance(e, sp.Pow) and e.exp.is_Integer and int(e.exp) <= -1:
            return ("pow", ("reciprocal", walk(e.base)), -int(e.exp))
        if isinstance(e, (sp.sin, sp.cos, sp.exp)):
            return (type(e).__name__, walk(e.args[0]))
        raise NotPolynomialError(
            f"the plant term {e} is not supported by per-cell enclosures (use +, ×, "
            "integer powers, sin, cos, exp)")

    return walk(sp.sympify(expr))


def vanishing_denominator(dynamics: Sequence[Any], states: Sequence[str],
                          box: Mapping[str, tuple[float, float]], others: Mapping[str, Any],
                          points: int = 20_000) -> str | None:
    """Where a denominator q of the plant (a base with a negative power) vanishes or changes
    sign on a grid of the box (other symbols at their interval's ends), or None."""
    import itertools

    import sympy as sp

    qs = {p.base for e in dynamics for p in sp.sympify(e).atoms(sp.Pow)
          if p.exp.is_Integer and int(p.exp) < 0}
    k = max(3, int(points ** (1 / max(1, len(states)))))
    axes = [np.linspace(box[s][0], box[s][1], k) for s in states]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(states))
    for q in sorted(qs, key=str):
        names = sorted(str(v) for v in q.free_symbols if str(v) not in states)
        f = sp.lambdify([sp.Symbol(s) for s in states] + [sp.Symbol(v) for v in names], q,
                        "numpy")
        ends = [tuple(float(x) for x in others.get(v, (0.0, 0.0))) for v in names]
        for corner in itertools.product(*ends) if ends else [()]:
            vals = np.broadcast_to(np.asarray(f(*grid.T, *corner), float), (len(grid),))
            bad = (vals == 0) | ~np.isfinite(vals) | (np.sign(vals) != np.sign(vals[0]))
            if bad.any():
                z = dict(zip(states, grid[int(np.flatnonzero(bad)[0])].round(6).tolist(),
                             strict=True))
                return f"the plant's denominator {q} vanishes on the region near {z}"
    return None


def run_tape(tape: tuple, xs: Sequence[Enclosure]) -> Enclosure:
    """The enclosure of a :func:`compile_expression` tape given its inputs' enclosures."""
    op = tape[0]
    if op == "var":
        return xs[tape[1]]
    if op == "const":
        return xs[0].constant_like(tape[1], tape[2])
    if op == "add" or op == "mul":
        parts = [run_tape(t, xs) for t in tape[1:]]
        out = parts[0]
        for p in parts[1:]:
            out = out + p if op == "add" else out * p
        return out
    if op == "pow":
        return run_tape(tape[1], xs).power(tape[2])
    return getattr(run_tape(tape[1], xs), op)()
