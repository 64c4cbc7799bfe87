"""The plant as polynomials (:class:`PolynomialModel`, built by :func:`polynomial_model`):
sin/cos of a state recast into new states with sin² + cos² − 1 = 0, as the paper does for
the pendulum (continuous time), or enclosed by sound Taylor polynomials with remainder
variables (:mod:`certify.loops.enclosure`), as is the reciprocal 1/q of a rational term
p/q whose q stays off 0 on the box (docs/certify.md, "Rational plant terms"); inexact
coefficients become coefficient parameters with float brackets (:mod:`certify.loops.plant`,
"Exact coefficients")."""

from __future__ import annotations

import difflib
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from certify.errors import DimensionError, EmptySetError, InvalidParameterError, NotPolynomialError
from certify.loops.enclosure import (
    Enclosure,
    affine_box,
    enclose,
    exact_bracket,
    split_range,
)
from certify.poly.polynomial import Polynomial, _var_name
from certify.poly.rounding import round_down, round_up
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["PolynomialModel", "box_pairs", "polynomial_model", "remainder_sector",
           "upper_polynomial"]

_ENCLOSABLE = ("sin", "cos", "exp")


def _sympy():
    import sympy

    return sympy


def box_pairs(box: Any, names: tuple[str, ...], what: str) -> dict[str, tuple[float, float]]:
    """A box over ``names`` from any of its documented forms (docs/api.md): a mapping
    ``{state: (lo, hi)}`` (names or variables), a sequence of ``(lo, hi)`` pairs in the order
    of ``names``, or a :class:`SemialgebraicSet` (its boxes). Raises :class:`DimensionError`
    for a flat list of numbers, a name that is not one of ``names`` (listing them), a wrong
    number of pairs or an interval that is not a pair."""
    if box is None:
        return {}
    if isinstance(box, SemialgebraicSet):
        return dict(box.boxes)
    if isinstance(box, Mapping):
        out = {}
        for k, v in box.items():
            key = k if isinstance(k, str) else (_var_name(k) if isinstance(k, Polynomial)
                                                 else str(k))
            if key not in names:
                near = difflib.get_close_matches(key, names, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise DimensionError(f"{what}: {key!r} is not a state{hint}; the states are "
                                     f"{names}")
            out[key] = _pair(key, v, what)
        return out
    if isinstance(box, str | bytes) or not isinstance(box, Iterable):
        raise DimensionError(f"{what}: expected {{state: (lo, hi)}} or a sequence of (lo, hi) "
                             f"pairs for the states {names}, got {box!r}")
    pairs = list(box)
    if pairs and all(np.ndim(p) == 0 for p in pairs):
        hint = [tuple(pairs[i:i + 2]) for i in range(0, len(pairs), 2)]
        raise DimensionError(f"{what}: a box is one (lo, hi) pair per state {names}, got the "
                             f"flat list {pairs}; write e.g. {hint} or {{state: (lo, hi)}}")
    if len(pairs) != len(names):
        raise DimensionError(f"{what}: {len(pairs)} intervals for the {len(names)} states {names}")
    return {n: _pair(n, p, what) for n, p in zip(names, pairs, strict=True)}


def _pair(name: str, v: Any, what: str) -> tuple[float, float]:
    if isinstance(v, str | bytes) or np.ndim(v) != 1 or len(v) != 2:
        raise DimensionError(f"{what}: the interval of {name!r} must be a pair (lo, hi), "
                             f"got {v!r}")
    return float(v[0]), float(v[1])


@dataclass
class PolynomialModel:
    """The plant as polynomials (see the module docstring): ``f`` over ``states + inputs +
    aux`` (ż = f or z⁺ = f), ``constraints`` over ``states + aux`` that every
    Positivstellensatz must include, ``equilibrium`` in model states."""

    states: tuple[str, ...]
    inputs: tuple[str, ...]
    f: list[Polynomial]
    aux: tuple[str, ...]
    constraints: SemialgebraicSet
    equilibrium: dict[str, float]
    exact: bool
    time: str = "continuous"
    dt: float | None = None
    user_states: tuple[str, ...] = ()
    parameters: dict[str, tuple[float, float]] = field(default_factory=dict)
    disturbances: dict[str, tuple[float, float]] = field(default_factory=dict)
    coefficients: dict[str, tuple[float, float]] = field(default_factory=dict)
    enclosures: list[Enclosure] = field(default_factory=list)
    recast: dict[str, tuple[str, str]] = field(default_factory=dict)
    box: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def variables(self) -> tuple[str, ...]:
        return self.states + self.inputs + self.aux

    def lift(self, z: Any) -> np.ndarray:
        """User states ``(N, n)`` → model states ``(N, len(states))`` (sin/cos appended)."""
        z = np.atleast_2d(np.asarray(z, dtype=np.float64))
        if z.shape[1] != len(self.user_states):
            raise DimensionError(
                f"lift takes ({len(self.user_states)}) user states {self.user_states}, got "
                f"shape {z.shape}")
        cols = {v: z[:, i] for i, v in enumerate(self.user_states)}
        for s, (fname, x) in self.recast.items():
            cols[s] = np.sin(cols[x]) if fname == "sin" else np.cos(cols[x])
        return np.stack([cols[v] for v in self.states], axis=1)

    def vertices(self, names: Iterable[str] | None = None) -> list[dict[str, float]]:
        """Every combination of box ends of the coefficient parameters ``names`` (default
        all of :attr:`coefficients`): substitutions ``{name: value}`` for ``Polynomial.subs``."""
        names = list(self.coefficients if names is None else names)
        boxes = {**self.coefficients, **self.parameters}
        ends = [sorted(set(boxes[n])) for n in names]
        return [dict(zip(names, pt, strict=True)) for pt in itertools.product(*ends)]

    def nominal(self) -> dict[str, float]:
        """Coefficient parameters and parameters at their box midpoints, disturbances at 0
        (or their midpoints when 0 is outside), remainders at 0."""
        out = {k: 0.5 * (lo + hi) for k, (lo, hi) in {**self.coefficients,
                                                      **self.parameters}.items()}
        out.update({k: (0.0 if lo <= 0 <= hi else 0.5 * (lo + hi))
                    for k, (lo, hi) in self.disturbances.items()})
        out.update({e.remainder: 0.0 for e in self.enclosures})
        return out

    def __repr__(self) -> str:
        kind = "exact" if self.exact else "enclosed"
        return (f"PolynomialModel({self.time}, states={self.states}, inputs={self.inputs}, "
                f"aux={self.aux}, {kind}, degree={max((p.degree for p in self.f), default=0)})")


def polynomial_model(plant: Any, box: Any = None, recast: bool | None = None,
                     taylor_degree: int = 2, polytope: Sequence[Polynomial] = (),
                     center: Mapping[str, float] | None = None) -> PolynomialModel:
    """The dynamics as polynomials (module docstring): sin/cos of a state recast into new
    states (continuous time, ``recast`` default True) or enclosed by a Taylor polynomial
    of degree ``taylor_degree`` with a remainder variable on ``box`` (name → (lo, hi),
    default the region's box). ``polytope``: affine inequalities g(z) ≥ 0 over the
    states (others are ignored); an enclosure's argument then ranges over the box ∩
    polytope (an LP bound, rigorous by duality), so its constraints hold only there —
    the caller must use the model only on that set. ``center``: the states' values the
    Taylor polynomials are expanded about (default the equilibrium; the Lagrange point of
    the remainder lies between the centre and the argument, so the box need not contain
    the centre)."""
    sp = _sympy()
    about = {**plant.equilibrium, **({} if center is None else
                                     {str(k): float(v) for k, v in center.items()})}
    recast = plant.time == "continuous" if recast is None else bool(recast)
    if recast and plant.time == "discrete":
        raise ValueError("recasting sin/cos into states needs continuous time")
    boxes = dict(plant.region.boxes) if plant.region is not None else {}
    boxes.update(box_pairs(box, plant.states, "box"))
    dyn = list(plant.dynamics)
    equalities = list(plant.equalities)
    model_states = list(plant.states)
    rec: dict[str, tuple[str, str]] = {}
    equilibrium = dict(plant.equilibrium)
    enclosures: list[Enclosure] = []
    replace: dict[Any, Any] = {}
    reciprocals: list[Any] = []
    for e in dyn + equalities:
        for atom in _nonpolynomial_atoms(e, set(plant.states)):
            fname = type(atom).__name__
            arg = atom.args[0] if atom.args else None
            if atom in replace or atom in reciprocals:
                continue
            if isinstance(atom, sp.Pow):
                reciprocals.append(atom)
                continue
            single = isinstance(arg, sp.Symbol) and arg.name in plant.states
            syms = arg.free_symbols if arg is not None else set()
            affine = bool(syms) and {v.name for v in syms} <= set(plant.states) and \
                sp.Poly(arg, *syms).total_degree() <= 1
            if fname not in _ENCLOSABLE or not (single or affine):
                raise NotPolynomialError(
                    f"the term {atom} in the dynamics of plant {plant.name!r} cannot be "
                    "recast or enclosed: only sin, cos (recast in continuous time) and "
                    "sin, cos, exp (Taylor enclosure) of a state or an affine expression "
                    "of states are supported")
            if not single:
                if recast:
                    raise NotPolynomialError(
                        f"{atom}: recasting needs a single state as argument; use "
                        "recast=False for a Taylor enclosure")
                missing = [v.name for v in arg.free_symbols if v.name not in boxes]
                if missing:
                    raise EmptySetError(
                        f"the enclosure of {atom} needs bounded boxes of {missing}")
                eq_subs = {sp.Symbol(k): sp.Rational(v) for k, v in about.items()}
                enc = enclose(fname, arg, arg.subs(eq_subs),
                               affine_box(arg, boxes, polytope),
                               taylor_degree, f"r_{fname}_{len(enclosures)}")
                enclosures.append(enc)
                replace[atom] = enc.taylor + sp.Symbol(enc.remainder)
                continue
            x = arg.name
            if recast and fname in ("sin", "cos"):
                s_name, c_name = f"sin_{x}", f"cos_{x}"
                if s_name not in rec:
                    rec[s_name], rec[c_name] = ("sin", x), ("cos", x)
                    model_states += [s_name, c_name]
                    equilibrium[s_name] = float(sp.sin(sp.Rational(plant.equilibrium[x])))
                    equilibrium[c_name] = float(sp.cos(sp.Rational(plant.equilibrium[x])))
                    s_sym, c_sym = sp.Symbol(s_name), sp.Symbol(c_name)
                    equalities.append(s_sym**2 + c_sym**2 - 1)
                replace[atom] = sp.Symbol(s_name if fname == "sin" else c_name)
                continue
            if x not in boxes:
                raise EmptySetError(
                    f"the enclosure of {atom} needs a bounded box of {x}: pass box= or "
                    "give the plant a region")
            rng = affine_box(arg, boxes, polytope) if polytope else boxes[x]
            enc = enclose(fname, arg, sp.Rational(about[x]), rng,
                           taylor_degree, f"r_{fname}_{x}")
            enclosures.append(enc)
            replace[atom] = enc.taylor + sp.Symbol(enc.remainder)
    inverse: dict[Any, Any] = {}
    for atom in sorted(reciprocals, key=sp.count_ops):  # an inner 1/q first
        q = atom.base
        if q not in inverse:
            enc = _reciprocal(q, q.xreplace(replace), plant,
                              {**boxes, **plant.parameters, **plant.disturbances}, about,
                              taylor_degree, f"r_inv_{len(inverse)}")
            enclosures.append(enc)
            inverse[q] = enc.taylor + sp.Symbol(enc.remainder)
        replace[atom] = sp.expand(inverse[q] ** -int(atom.exp))
    dyn = [sp.expand(e.xreplace(replace)) for e in dyn]
    equalities = [sp.expand(e.xreplace(replace)) for e in equalities]
    for fname, x in rec.values():
        xdot = dyn[plant.states.index(x)]
        other = sp.Symbol(f"cos_{x}" if fname == "sin" else f"sin_{x}")
        dyn.append(sp.expand((other if fname == "sin" else -other) * xdot))
    remainders = tuple(e.remainder for e in enclosures)
    aux_base = tuple(plant.parameters) + tuple(plant.disturbances) + remainders
    gens = [sp.Symbol(v) for v in tuple(model_states) + plant.inputs + aux_base]
    coefficients: dict[str, tuple[float, float]] = {}
    kappa: dict[Any, str] = {}

    def rows(e: Any, gens: list[Any]) -> list[tuple[tuple[int, ...], float, str | None]]:
        """The terms of ``e``; a coefficient that is not a float becomes a parameter κ
        bracketed by two floats (never rounded into the model)."""
        row = []
        for monom, c in (sp.Poly(e, *gens).terms() if e != 0 else []):
            if _is_float(c):
                row.append((monom, float(c), None))
            else:
                if c not in kappa:
                    kappa[c] = f"kappa{len(kappa)}"
                    coefficients[kappa[c]] = _bracket(c)
                row.append((monom, 1.0, kappa[c]))
        return row

    polys_terms = [rows(e, gens) for e in dyn]
    eq_gens = [sp.Symbol(v) for v in tuple(model_states) + aux_base]
    for h in equalities:
        extra = sorted(s.name for s in h.free_symbols if s not in set(eq_gens))
        if extra:
            raise NotPolynomialError(
                f"the plant equality {h} = 0 involves {extra}: an equality may relate "
                "states, parameters and disturbances only")
    eq_terms = [rows(h, eq_gens) for h in equalities]
    aux = aux_base + tuple(kappa.values())
    all_vars = tuple(model_states) + plant.inputs + aux
    f = [_poly_from_terms(row, all_vars, len(gens)) for row in polys_terms]
    cons_vars = tuple(model_states) + aux
    eq_polys = [_poly_from_terms(row, cons_vars, len(eq_gens)) for row in eq_terms]
    ineqs, labels = [], []
    cboxes: dict[str, tuple[float, float]] = {}
    for enc in enclosures:
        a, b = enc.sector
        ineqs.append(remainder_sector(enc, cons_vars))
        labels.append(f"{enc.term}: remainder sector {a:.3g} ≤ r/(x − x*) ≤ {b:.3g}")
        cboxes[enc.remainder] = (-enc.bound, enc.bound)
        if enc.state in plant.states:
            cboxes[enc.state] = enc.box
    cboxes.update(plant.parameters)
    cboxes.update(plant.disturbances)
    cboxes.update(coefficients)
    constraints = SemialgebraicSet(
        cons_vars, eq_polys, ineqs, cboxes,
        equality_labels=[f"recast/plant equality {i}" for i in range(len(eq_polys))],
        inequality_labels=labels)
    return PolynomialModel(
        tuple(model_states), plant.inputs, f, aux, constraints,
        {s: equilibrium[s] for s in model_states}, not enclosures, plant.time,
        None if plant.dt is None else float(plant.dt), plant.states, dict(plant.parameters),
        dict(plant.disturbances), coefficients, enclosures, rec,
        {k: v for k, v in boxes.items() if k in plant.states})


def _reciprocal(q: Any, q_model: Any, plant: Any, boxes: dict[str, tuple[float, float]],
                about: Mapping[str, float], degree: int, name: str) -> Enclosure:
    """The enclosure of 1/q (q a denominator of the plant, ``q_model`` its polynomial form
    in the model's variables) over the range of q on ``boxes``, about q at ``about``
    (parameters at their midpoints; about the range's midpoint when that point lies across
    0); a q whose range may reach 0 is refused with the place of its smallest |q| on a grid
    of the box."""
    sp = _sympy()
    others = [v.name for v in q.free_symbols if v.name not in plant.states and
              v.name not in plant.parameters and v.name not in plant.disturbances]
    if others:
        raise NotPolynomialError(
            f"the plant's denominator {q} depends on {sorted(others)}: only states, "
            "parameters and disturbances may appear in a denominator")
    missing = sorted(v.name for v in q.free_symbols if v.name not in boxes)
    if missing:
        raise EmptySetError(f"the reciprocal of the plant's denominator {q} needs bounded "
                            f"boxes of {missing}: pass box= or give the plant a region")
    lo, hi = split_range(q, boxes)
    if not (lo > 0 or hi < 0):
        names = sorted(v.name for v in q.free_symbols)
        f = sp.lambdify([sp.Symbol(v) for v in names], q, "numpy")
        k = max(3, int(20_000 ** (1 / max(1, len(names)))))
        grid = np.stack(np.meshgrid(*[np.linspace(*boxes[v], k) for v in names],
                                    indexing="ij"), -1).reshape(-1, len(names))
        vals = np.abs(np.broadcast_to(np.asarray(f(*grid.T), float), (len(grid),)))
        i = int(np.argmin(vals))
        where = dict(zip(names, grid[i].round(6).tolist(), strict=True))
        raise NotPolynomialError(
            f"the plant's denominator {q} may vanish on the box "
            f"{ {v: boxes[v] for v in names} }: its range there is within [{lo:.6g}, "
            f"{hi:.6g}]; smallest |q| on a grid {vals[i]:.3g} near {where}. Restrict the "
            f"region to where {q} stays away from 0")
    at = {sp.Symbol(k): sp.Rational(v) for k, v in about.items()}
    at.update({sp.Symbol(k): sp.Rational(0.5 * (a + b)) for k, (a, b) in
               {**plant.parameters, **plant.disturbances}.items()})
    center = q.xreplace(at)  # exact where rational, so that r vanishes at z* exactly
    if not center.is_Rational:
        center = sp.Rational(float(sp.N(center, 30)))
    if float(center) * lo <= 0:  # q at z* across 0 from the range (z* off the box)
        center = sp.Rational(lo + (hi - lo) / 2)
    return enclose("reciprocal", q_model, center, (lo, hi), degree, name)


_Ball = tuple[Fraction, Fraction]  # an exact midpoint and a radius


def remainder_sector(enc: Enclosure, vars_: tuple[str, ...]) -> Polynomial:
    """The remainder sector (r − a d)(b d − r) ≥ 0, d = argument − centre, for the true
    plant: expanded in exact rationals from the argument's exact coefficients (an
    irrational one as a ball around a rational), each inexact term's rounding error
    e·|X^α| moved onto even monomials by |X^α| ≤ (X^{2β} + X^{2γ})/2 (β + γ = α), whose
    coefficients are rounded up; the float polynomial is ≥ the exact one everywhere, so it
    holds wherever the exact sector does (docs/soundness.md, "Exact plant coefficients in the
    enclosures")."""
    sp = _sympy()
    d = sp.expand(enc.argument - enc.exact_center)
    dball = {m: _ball(c) for m, c in (sp.Poly(d, *map(sp.Symbol, vars_)).terms()
                                      if d != 0 else [])}
    r = {tuple(int(v == enc.remainder) for v in vars_): (Fraction(1), Fraction(0))}
    a, b = (Fraction(t) for t in enc.sector)
    p1 = _ball_add(r, {m: (-a * c, abs(a) * e) for m, (c, e) in dball.items()})
    p2 = _ball_add({m: (-c, e) for m, (c, e) in r.items()},
                   {m: (b * c, abs(b) * e) for m, (c, e) in dball.items()})
    prod: dict[tuple[int, ...], _Ball] = {}
    for m1, (c1, e1) in p1.items():
        for m2, (c2, e2) in p2.items():
            m = tuple(x + y for x, y in zip(m1, m2, strict=True))
            prod = _ball_add(prod, {m: (c1 * c2, abs(c1) * e2 + e1 * abs(c2) + e1 * e2)})
    return upper_polynomial(prod, vars_, f"the remainder sector of {enc.term}")


def upper_polynomial(terms: Mapping[tuple[int, ...], tuple[Fraction, Fraction]],
                     vars_: tuple[str, ...], what: str) -> Polynomial:
    """A float polynomial ≥ Σ_α (c_α + t_α) X^α everywhere, for every |t_α| ≤ e_α
    (``terms``: α ↦ (c_α, e_α), exact): c_α rounded to nearest, its error plus e_α moved
    onto even monomials by |X^α| ≤ (X^{2β} + X^{2γ})/2 (β + γ = α); the coefficients of
    even monomials rounded up. ``what`` names the polynomial in an overflow error."""
    n = len(vars_)
    rows, coeffs = [], []
    even: dict[tuple[int, ...], Fraction] = {}
    for m, (c, e) in terms.items():
        if all(k % 2 == 0 for k in m):
            even[m] = even.get(m, Fraction(0)) + c + e
            continue
        f = _coefficient(c, what, m, float)
        err = abs(c - Fraction(f)) + e
        if f:
            rows.append(m)
            coeffs.append(f)
        if err:
            beta, left = [], sum(m) // 2
            for k in m:
                beta.append(min(k, left))
                left -= beta[-1]
            for half in (beta, [k - j for k, j in zip(m, beta, strict=True)]):
                sq = tuple(2 * j for j in half)
                even[sq] = even.get(sq, Fraction(0)) + err / 2
    for m, c in even.items():
        if c:
            rows.append(m)
            coeffs.append(_coefficient(c, what, m, round_up))
    exps = np.array(rows, dtype=np.int64).reshape(-1, n)
    return Polynomial.from_terms(vars_, exps, coeffs)


def _coefficient(c: Fraction, what: str, m: tuple[int, ...], rounding: Any) -> float:
    """``rounding(c)`` (to nearest or up), or an :class:`InvalidParameterError` naming the
    polynomial (``what``) with a coefficient past the float64 range."""
    try:
        f = rounding(c)
    except OverflowError:
        f = math.inf
    if math.isinf(f):
        size = math.log10(abs(c.numerator)) - math.log10(c.denominator)
        raise InvalidParameterError(
            f"{what} has a coefficient of magnitude ≈ 10^{size:.0f} at the monomial {m}, "
            "past the float64 range; rescale the plant")
    return f


def _ball(c: Any) -> _Ball:
    sp = _sympy()
    if c.is_Rational or c.is_Float:
        q = sp.Rational(c)
        return Fraction(int(q.p), int(q.q)), Fraction(0)
    lo, hi = (Fraction(t) for t in _bracket(c))
    return (lo + hi) / 2, (hi - lo) / 2


def _ball_add(x: dict[tuple[int, ...], _Ball], y: dict[tuple[int, ...], _Ball]
              ) -> dict[tuple[int, ...], _Ball]:
    out = dict(x)
    for m, (c, e) in y.items():
        c0, e0 = out.get(m, (Fraction(0), Fraction(0)))
        out[m] = (c0 + c, e0 + e)
    return out


def _bracket(c: Any) -> tuple[float, float]:
    """Two floats around the real number ``c`` (a sympy number), rounded outward (±inf past
    the float range)."""
    lo, hi = exact_bracket(c)
    return round_down(lo), round_up(hi)


def _is_float(c: Any) -> bool:
    sp = _sympy()
    return bool(c.is_Rational) and math.isfinite(float(c)) and sp.Rational(float(c)) == c


def _nonpolynomial_atoms(e: Any, states: set[str]) -> list[Any]:
    """Sub-terms that keep ``e`` from being a polynomial: function applications and powers
    with a non-natural exponent of a non-constant base."""
    sp = _sympy()
    out = []
    for sub in sp.preorder_traversal(e):
        if isinstance(sub, sp.Function) or (isinstance(sub, sp.Pow) and not (
                sub.exp.is_Integer and int(sub.exp) >= 0) and sub.base.free_symbols):
            if sub.free_symbols:
                out.append(sub)
    seen, uniq = set(), []
    for s in out:
        if s not in seen:
            seen.add(s)
            uniq.append(s)
    for s in uniq:
        if isinstance(s, sp.Pow) and not s.exp.is_Integer:
            raise NotPolynomialError(
                f"the term {s} (power {s.exp}) is not polynomial or rational; introduce a "
                "new state with an equality")
    return uniq


def _poly_from_terms(row: list[tuple[tuple[int, ...], float, str | None]],
                     all_vars: tuple[str, ...], n_gens: int) -> Polynomial:
    if not row:
        return Polynomial.zero(all_vars)
    exps = np.zeros((len(row), len(all_vars)), dtype=np.int64)
    coeffs = np.zeros(len(row))
    for t, (monom, c, k) in enumerate(row):
        exps[t, :n_gens] = monom
        if k is not None:
            exps[t, all_vars.index(k)] += 1
        coeffs[t] = c
    return Polynomial.from_terms(all_vars, exps, coeffs)
