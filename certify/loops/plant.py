"""``Plant``: the closed loop's other half (paper, eq. (nfl2) and section "Non-linear Inverted
Pendulum"): states, inputs and dynamics ż = f(z, u) or z⁺ = F(z, u), with a region,
uncertain parameters, disturbances and input saturation.

:meth:`Plant.polynomial_model` turns the dynamics into polynomials an SOS program can use
(:class:`PolynomialModel`):

- **recast** (continuous time): ``sin θ`` and ``cos θ`` of a state θ become new states
  ``sin_θ``, ``cos_θ`` with d/dt sin θ = cos θ·θ̇, d/dt cos θ = −sin θ·θ̇ and the equality
  sin² + cos² − 1 = 0, exactly as the paper does for the pendulum;
- **enclosure** (discrete time, or ``recast=False``): ``φ(x)`` for φ ∈ {sin, cos, exp} of a
  state x becomes its Taylor polynomial T of degree ``taylor_degree`` about the
  equilibrium plus a remainder variable ``r = φ(x) − T(x)``, with two constraints that hold
  on the given box of x, from Lagrange's remainder r = φ⁽ᵏ⁺¹⁾(ξ)(x − x*)ᵏ⁺¹/(k+1)!: the box
  |r| ≤ R and the sector (r − a(x − x*))(b(x − x*) − r) ≥ 0 with a ≤ r/(x − x*) ≤ b. Both
  constants are computed in interval arithmetic and rounded outward. The sector vanishes
  at the equilibrium, so constant Positivstellensatz multipliers can use it;
- anything else raises :class:`~certify.errors.NotPolynomialError` naming the term.

**Exact coefficients.** The dynamics are kept as exact sympy expressions (Python floats
are read as their exact binary values). A coefficient of the expanded polynomial that is a
float64 stays as it is; any other (e.g. 80/3 = 1/(m l²)) becomes a *coefficient
parameter* ``kappa{j}`` with the box [c⁻, c⁺] of the two floats around it
(``PolynomialModel.coefficients``). Such a parameter enters f affinely, so a condition
that is affine (continuous time) or concave (discrete time with a convex V) in it holds
on its box when it holds at the box's two ends; :func:`certify.certify` uses exactly that.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
import torch

from certify.errors import DimensionError, EmptySetError, NotPolynomialError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["Plant", "PolynomialModel"]

_TIMES = ("continuous", "discrete")
_ENCLOSABLE = ("sin", "cos", "exp")


def _sympy():
    import sympy

    return sympy


def _symbols(names: Any, what: str) -> tuple[str, ...]:
    sp = _sympy()
    if names is None:
        return ()
    if isinstance(names, str):
        names = names.replace(",", " ").split()
    out = []
    for n in names:
        if isinstance(n, sp.Symbol):
            n = n.name
        elif isinstance(n, Polynomial):
            n = n.vars[int(np.flatnonzero(n.exponents.any(axis=0))[0])]
        if not isinstance(n, str) or not n:
            raise DimensionError(f"{what} must be names or sympy symbols, got {n!r}")
        out.append(n)
    if len(set(out)) != len(out):
        raise DimensionError(f"{what} repeat: {out}")
    return tuple(out)


def _exact(expr: Any) -> Any:
    """A sympy expression with every Float replaced by its exact binary value."""
    sp = _sympy()
    if isinstance(expr, Polynomial):
        expr = expr.to_sympy()
    e = sp.sympify(expr)
    floats = e.atoms(sp.Float)
    return e.xreplace({f: sp.Rational(f) for f in floats}) if floats else e


def _box_pairs(box: Any, names: tuple[str, ...], what: str) -> dict[str, tuple[float, float]]:
    if box is None:
        return {}
    if isinstance(box, SemialgebraicSet):
        return dict(box.boxes)
    if isinstance(box, Mapping):
        return {str(k): (float(v[0]), float(v[1])) for k, v in box.items()}
    pairs = list(box)
    if len(pairs) != len(names):
        raise DimensionError(f"{what}: {len(pairs)} intervals for the {len(names)} states {names}")
    return {n: (float(lo), float(hi)) for n, (lo, hi) in zip(names, pairs, strict=True)}


def _down(x: float) -> float:
    return math.nextafter(x, -math.inf)


def _up(x: float) -> float:
    return math.nextafter(x, math.inf)


def _bracket(c: Any) -> tuple[float, float]:
    """Two floats around the real number ``c`` (a sympy number), rounded outward."""
    sp = _sympy()
    if c.is_Rational:
        f = float(c)
        lo, hi = (f, f) if sp.Rational(f) == c else (_down(f), _up(f))
        if sp.Rational(lo) > c:
            lo = _down(lo)
        if sp.Rational(hi) < c:
            hi = _up(hi)
        return lo, hi
    f = float(sp.N(c, 40))
    return _down(_down(f)), _up(_up(f))


def _is_float(c: Any) -> bool:
    sp = _sympy()
    return bool(c.is_Rational) and math.isfinite(float(c)) and sp.Rational(float(c)) == c


# ---------------------------------------------------------------- interval helpers


def _widen(lo: float, hi: float, rel: float = 1e-13) -> tuple[float, float]:
    s = max(abs(lo), abs(hi), 1e-300)
    return _down(lo - rel * s), _up(hi + rel * s)


def _sin_range(lo: float, hi: float) -> tuple[float, float]:
    """An enclosure of sin on [lo, hi] (endpoints widened against rounding)."""
    lo, hi = _widen(lo, hi)
    if hi - lo >= 2 * math.pi:
        return -1.0, 1.0
    vals = [math.sin(lo), math.sin(hi)]
    k0 = math.floor((lo - math.pi / 2) / (2 * math.pi)) - 1
    top = any(lo <= math.pi / 2 + 2 * math.pi * k <= hi for k in range(k0, k0 + 4))
    bottom = any(lo <= -math.pi / 2 + 2 * math.pi * k <= hi for k in range(k0, k0 + 4))
    a, b = min(vals), max(vals)
    a, b = _widen(a, b, 1e-15)
    return (-1.0 if bottom else max(a - 1e-15, -1.0)), (1.0 if top else min(b + 1e-15, 1.0))


def _derivative_range(fname: str, order: int, lo: float, hi: float) -> tuple[float, float]:
    """An enclosure of the ``order``-th derivative of sin/cos/exp on [lo, hi]."""
    if fname == "exp":
        return _widen(math.exp(lo), math.exp(hi), 1e-14)
    shift = (order + (1 if fname == "cos" else 0)) * math.pi / 2
    return _sin_range(lo + shift, hi + shift)


def _imul(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    p = [a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]]
    return _widen(min(p), max(p), 1e-15)


def _ipow(a: tuple[float, float], k: int) -> tuple[float, float]:
    lo, hi = a
    if k == 0:
        return 1.0, 1.0
    cands = [lo**k, hi**k]
    if k % 2 == 0 and lo <= 0 <= hi:
        cands.append(0.0)
    return _widen(min(cands), max(cands), 1e-15)


@dataclass(frozen=True)
class Enclosure:
    """``r = φ(x) − T(x)`` on ``x ∈ box``: ``a ≤ r/(x − center) ≤ b`` and ``|r| ≤ bound``;
    ``state`` names the argument x (a state, or an affine expression of states)."""

    term: str
    state: str
    remainder: str
    taylor: Any
    center: float
    box: tuple[float, float]
    sector: tuple[float, float]
    bound: float
    argument: Any = None


def _enclose(fname: str, arg: Any, center: Any, box: tuple[float, float], degree: int,
             name: str) -> Enclosure:
    """The enclosure of fname(arg) for ``arg`` (a state or an affine expression of states)
    ranging over ``box`` around ``center`` = arg at the equilibrium."""
    sp = _sympy()
    s = sp.Dummy("s")
    fn = getattr(sp, fname)
    taylor = sp.series(fn(s), s, center, degree + 1).removeO()
    c = float(center)
    lo, hi = box
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise EmptySetError(
            f"the enclosure of {fname}({arg}) needs a bounded box, got [{lo}, {hi}]")
    d = _widen(lo - c, hi - c, 1e-15)
    fact = math.factorial(degree + 1)
    parts = []  # ξ lies between x* and x: bound each side of x* on its own; on the side
    # x ≤ x*, ξ ∈ [lo, x*], on the side x ≥ x*, ξ ∈ [x*, hi] (the hull with x*, also when
    # the box does not contain x*)
    for xs, xi in (((lo, min(c, hi)), (lo, c)), ((max(c, lo), hi), (c, hi))):
        if xs[0] <= xs[1]:
            deriv = _derivative_range(fname, degree + 1, *xi)
            parts.append(_imul(deriv, _ipow(_widen(xs[0] - c, xs[1] - c, 1e-15), degree)))
    a, b = _widen(min(p[0] for p in parts) / fact, max(p[1] for p in parts) / fact, 1e-14)
    bound = _up(max(abs(a), abs(b)) * max(abs(d[0]), abs(d[1])) * (1 + 1e-14))
    return Enclosure(f"{fname}({arg})", str(arg), name, sp.expand(taylor.subs(s, arg)), c,
                     box, (a, b), bound, arg)


def _affine_box(arg: Any, boxes: dict[str, tuple[float, float]],
                polytope: Sequence[Polynomial] = ()) -> tuple[float, float]:
    """The range of an affine expression of states over their boxes, rounded outward;
    with ``polytope`` (affine g(z) ≥ 0), over the boxes ∩ polytope (:func:`_lp_bound`)."""
    sp = _sympy()
    poly = sp.Poly(arg, *sorted(arg.free_symbols, key=lambda t: t.name))
    lin: dict[str, Fraction] = {}
    c0 = Fraction(0)
    for monom, c in poly.terms():
        q = sp.Rational(c)
        if sum(monom) == 0:
            c0 += Fraction(int(q.p), int(q.q))
        else:
            lin[poly.gens[monom.index(1)].name] = Fraction(int(q.p), int(q.q))
    lo = c0 - _box_max({v: -c for v, c in lin.items()}, boxes)
    hi = c0 + _box_max(lin, boxes)
    rows = [g for g in polytope if g.n_terms and g.degree <= 1]
    if rows:
        hi = min(hi, c0 + _lp_bound(lin, boxes, rows))
        lo = max(lo, c0 - _lp_bound({v: -c for v, c in lin.items()}, boxes, rows))
    return _down(float(lo)), _up(float(hi))


def _box_max(lin: Mapping[str, Fraction], boxes: dict[str, tuple[float, float]]) -> Fraction:
    """max of Σ c_v z_v over the boxes, exactly."""
    out = Fraction(0)
    for v, c in lin.items():
        if c:
            a, b = (Fraction(t) for t in boxes[v])
            out += max(c * a, c * b)
    return out


def _lp_bound(lin: Mapping[str, Fraction], boxes: dict[str, tuple[float, float]],
              rows: Sequence[Polynomial]) -> Fraction:
    """An upper bound of Σ c_v z_v over boxes ∩ {g_k(z) ≥ 0} (g_k affine), from LP duality:
    with g_k = b_k − a_k·z and any multipliers y ≥ 0 (the LP's duals, clipped at 0),
    c·z = Σ y_k a_k·z + (c − Σ y_k a_k)·z ≤ Σ y_k b_k + max_box (c − Σ y_k a_k)·z for every
    z in the set. Evaluated in exact rationals from the float64 data, so the bound is
    rigorous whatever the LP solver returned (y = 0 gives the box bound)."""
    from scipy.optimize import linprog

    names = sorted(set(lin) | {v for g in rows for v in g.vars if v in boxes})
    idx = {v: i for i, v in enumerate(names)}
    a = np.zeros((len(rows), len(names)))
    b = np.zeros(len(rows))
    for k, g in enumerate(rows):
        for row, c in zip(g.exponents, g.coeffs, strict=True):
            if row.sum() == 0:
                b[k] += c
            else:
                v = g.vars[int(np.flatnonzero(row)[0])]
                if v not in idx:
                    return _box_max(lin, boxes)  # a constraint over an unboxed variable
                a[k, idx[v]] = -c  # g = b − a·z
    cvec = np.array([float(lin.get(v, 0)) for v in names])
    res = linprog(-cvec, A_ub=a, b_ub=b, bounds=[boxes[v] for v in names], method="highs")
    if res.status != 0 or res.ineqlin is None:
        return _box_max(lin, boxes)
    y = [Fraction(max(float(-m), 0.0)) for m in res.ineqlin.marginals]
    rest = {v: lin.get(v, Fraction(0)) - sum((y[k] * Fraction(a[k, i]) for k in range(len(rows))),
                                              Fraction(0))
            for v, i in idx.items()}
    bound = sum((y[k] * Fraction(b[k]) for k in range(len(rows))), Fraction(0)) + \
        _box_max(rest, boxes)
    return min(bound, _box_max(lin, boxes))


# ---------------------------------------------------------------- the polynomial model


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


# ---------------------------------------------------------------- the plant


class Plant:
    """A plant ż = f(z, u) (``time="continuous"``) or z⁺ = F(z, u) (``"discrete"``).

    ``states`` / ``inputs``: names or sympy symbols; ``dynamics``: one sympy expression,
    string or :class:`~certify.Polynomial` per state, in the states, inputs, ``parameters``
    (name → (lo, hi), uncertain constants) and ``disturbances`` (name → (lo, hi)).
    ``region``: a :class:`SemialgebraicSet` over the states or a box (mapping or sequence of
    pairs). ``equalities``: algebraic relations between states (expressions = 0).
    ``input_saturation``: one (lo, hi) for every input or one pair per input.
    ``equilibrium``: state values (default the origin) with ``input_equilibrium`` (default 0);
    checked to be an equilibrium of the nominal dynamics.
    """

    def __init__(self, states: Any, inputs: Any, dynamics: Sequence[Any],
                 time: str = "continuous", dt: float | None = None, region: Any = None,
                 equalities: Iterable[Any] = (), parameters: Mapping[str, Any] | None = None,
                 disturbances: Mapping[str, Any] | None = None,
                 input_saturation: Any = None, equilibrium: Mapping[str, float] | None = None,
                 input_equilibrium: Sequence[float] | None = None, name: str = "plant") -> None:
        sp = _sympy()
        if time not in _TIMES:
            raise ValueError(f"time must be one of {_TIMES}, got {time!r}")
        self.name = name
        self.time = time
        self.states = _symbols(states, "states")
        self.inputs = _symbols(inputs, "inputs")
        self.parameters = {str(k): _interval(k, v) for k, v in (parameters or {}).items()}
        self.disturbances = {str(k): _interval(k, v) for k, v in (disturbances or {}).items()}
        dyn = list(dynamics) if not isinstance(dynamics, (str, Polynomial)) else [dynamics]
        if len(dyn) != len(self.states):
            raise DimensionError(
                f"{len(dyn)} dynamics expressions for the {len(self.states)} states "
                f"{self.states}")
        self.dynamics = [_exact(e) for e in dyn]
        self.equalities = [_exact(e) for e in equalities]
        known = set(self.states + self.inputs) | set(self.parameters) | set(self.disturbances)
        for i, e in enumerate(self.dynamics + self.equalities):
            extra = sorted(s.name for s in e.free_symbols if s.name not in known)
            if extra:
                where = f"dynamics of {self.states[i]}" if i < len(self.dynamics) else "equality"
                raise DimensionError(
                    f"the {where} uses {extra}, which are not states, inputs, parameters or "
                    "disturbances")
        if dt is not None and not (math.isfinite(float(dt)) and float(dt) > 0):
            raise ValueError(f"dt must be a positive number, got {dt!r}")
        if time == "discrete" and dt is None:
            dt = 1.0
        self.dt = None if dt is None else (sp.Rational(dt) if isinstance(dt, (int, float))
                                           else sp.sympify(dt))
        self.region = _region(region, self.states)
        self.input_saturation = _saturation(input_saturation, len(self.inputs))
        eq = dict(equilibrium or {})
        self.equilibrium = {s: float(eq.get(s, 0.0)) for s in self.states}
        self.input_equilibrium = tuple(float(u) for u in (input_equilibrium or
                                                          [0.0] * len(self.inputs)))
        self._check_equilibrium()

    # ------------------------------------------------------------ sizes and printing
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    def __repr__(self) -> str:
        sat = f", saturation={self.input_saturation}" if self.input_saturation else ""
        return (f"Plant({self.name!r}, {self.time}, states={self.states}, inputs={self.inputs}"
                f"{sat})")

    def _nominal_subs(self) -> dict[Any, Any]:
        sp = _sympy()
        subs = {sp.Symbol(k): sp.Rational(0.5 * (lo + hi)) for k, (lo, hi) in
                self.parameters.items()}
        subs.update({sp.Symbol(k): sp.Rational(0.0 if lo <= 0 <= hi else 0.5 * (lo + hi))
                     for k, (lo, hi) in self.disturbances.items()})
        return subs

    def _check_equilibrium(self) -> None:
        sp = _sympy()
        subs = self._nominal_subs()
        subs.update({sp.Symbol(s): sp.Rational(v) for s, v in self.equilibrium.items()})
        subs.update({sp.Symbol(u): sp.Rational(v) for u, v in
                     zip(self.inputs, self.input_equilibrium, strict=True)})
        for s, e in zip(self.states, self.dynamics, strict=True):
            val = float(sp.N(e.subs(subs)))
            target = self.equilibrium[s] if self.time == "discrete" else 0.0
            if abs(val - target) > 1e-9 * max(1.0, abs(target)):
                raise ValueError(
                    f"{self.equilibrium} (inputs {self.input_equilibrium}) is not an "
                    f"equilibrium: the dynamics of {s} give {val}, not {target}")

    # ------------------------------------------------------------ discretisation
    def euler(self, dt: Any) -> Plant:
        """The explicit Euler discretisation z⁺ = z + Δt f(z, u) of a continuous plant."""
        sp = _sympy()
        if self.time != "continuous":
            raise ValueError("euler() discretises a continuous-time plant")
        h = sp.Rational(dt) if isinstance(dt, (int, float)) else sp.sympify(dt)
        dyn = [sp.Symbol(s) + h * f for s, f in zip(self.states, self.dynamics, strict=True)]
        return Plant(self.states, self.inputs, dyn, time="discrete", dt=h, region=self.region,
                     equalities=self.equalities, parameters=self.parameters,
                     disturbances=self.disturbances, input_saturation=self.input_saturation,
                     equilibrium=self.equilibrium, input_equilibrium=self.input_equilibrium,
                     name=f"{self.name} (Euler, dt={h})")

    def linear_transform(self, T: Any, names: Sequence[str] | None = None) -> Plant:
        """The same plant in the coordinates y = T⁻¹ z (z = T y): ẏ = T⁻¹ f(T y, u) or
        y⁺ = T⁻¹ F(T y, u), exactly (T's float entries are read as exact rationals). A
        network π(z) becomes π(T y) (prepend ``nn.Linear`` with weight T). Useful to
        export a network on a box aligned with its first layer (``region`` is dropped)."""
        sp = _sympy()
        t = sp.Matrix([[sp.Rational(float(v)) if isinstance(v, (int, float, np.floating))
                        else sp.sympify(v) for v in row] for row in np.asarray(T).tolist()])
        if t.shape != (self.n_states, self.n_states) or t.det() == 0:
            raise DimensionError(f"T must be an invertible {self.n_states}×{self.n_states} "
                                 f"matrix, got shape {t.shape}")
        names = tuple(names or (f"y{i}" for i in range(self.n_states)))
        ys = sp.Matrix([sp.Symbol(n) for n in names])
        z = t * ys
        subs = {sp.Symbol(s): z[i] for i, s in enumerate(self.states)}
        f = sp.Matrix([e.xreplace(subs) for e in self.dynamics])
        dyn = [sp.expand(e) for e in t.inv() * f]
        z_eq = t.inv() * sp.Matrix([sp.Rational(self.equilibrium[s]) for s in self.states])
        return Plant(names, self.inputs, dyn, time=self.time, dt=self.dt,
                     parameters=self.parameters, disturbances=self.disturbances,
                     input_saturation=self.input_saturation,
                     equilibrium={n: float(z_eq[i]) for i, n in enumerate(names)},
                     input_equilibrium=self.input_equilibrium,
                     name=f"{self.name} (y = T⁻¹z)")

    # ------------------------------------------------------------ polynomial model
    def polynomial_model(self, box: Any = None, recast: bool | None = None,
                         taylor_degree: int = 2, polytope: Sequence[Polynomial] = ()
                         ) -> PolynomialModel:
        """The dynamics as polynomials (module docstring): sin/cos of a state recast into new
        states (continuous time, ``recast`` default True) or enclosed by a Taylor polynomial
        of degree ``taylor_degree`` with a remainder variable on ``box`` (name → (lo, hi),
        default the region's box). ``polytope``: affine inequalities g(z) ≥ 0 over the
        states (others are ignored); an enclosure's argument then ranges over the box ∩
        polytope (an LP bound, rigorous by duality), so its constraints hold only there —
        the caller must use the model only on that set."""
        sp = _sympy()
        recast = self.time == "continuous" if recast is None else bool(recast)
        if recast and self.time == "discrete":
            raise ValueError("recasting sin/cos into states needs continuous time")
        boxes = dict(self.region.boxes) if self.region is not None else {}
        boxes.update(_box_pairs(box, self.states, "box"))
        dyn = list(self.dynamics)
        equalities = list(self.equalities)
        model_states = list(self.states)
        rec: dict[str, tuple[str, str]] = {}
        equilibrium = dict(self.equilibrium)
        enclosures: list[Enclosure] = []
        replace: dict[Any, Any] = {}
        for e in dyn + equalities:
            for atom in _nonpolynomial_atoms(e, set(self.states)):
                fname = type(atom).__name__
                arg = atom.args[0] if atom.args else None
                if atom in replace:
                    continue
                single = isinstance(arg, sp.Symbol) and arg.name in self.states
                syms = arg.free_symbols if arg is not None else set()
                affine = bool(syms) and {v.name for v in syms} <= set(self.states) and \
                    sp.Poly(arg, *syms).total_degree() <= 1
                if fname not in _ENCLOSABLE or not (single or affine):
                    raise NotPolynomialError(
                        f"the term {atom} in the dynamics of plant {self.name!r} cannot be "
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
                    eq_subs = {sp.Symbol(k): sp.Rational(v) for k, v in self.equilibrium.items()}
                    enc = _enclose(fname, arg, arg.subs(eq_subs),
                                   _affine_box(arg, boxes, polytope),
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
                        equilibrium[s_name] = float(sp.sin(sp.Rational(self.equilibrium[x])))
                        equilibrium[c_name] = float(sp.cos(sp.Rational(self.equilibrium[x])))
                        s_sym, c_sym = sp.Symbol(s_name), sp.Symbol(c_name)
                        equalities.append(s_sym**2 + c_sym**2 - 1)
                    replace[atom] = sp.Symbol(s_name if fname == "sin" else c_name)
                    continue
                if x not in boxes:
                    raise EmptySetError(
                        f"the enclosure of {atom} needs a bounded box of {x}: pass box= or "
                        "give the plant a region")
                rng = _affine_box(arg, boxes, polytope) if polytope else boxes[x]
                enc = _enclose(fname, arg, sp.Rational(self.equilibrium[x]), rng,
                               taylor_degree, f"r_{fname}_{x}")
                enclosures.append(enc)
                replace[atom] = enc.taylor + sp.Symbol(enc.remainder)
        dyn = [sp.expand(e.xreplace(replace)) for e in dyn]
        equalities = [sp.expand(e.xreplace(replace)) for e in equalities]
        for fname, x in rec.values():
            xdot = dyn[self.states.index(x)]
            other = sp.Symbol(f"cos_{x}" if fname == "sin" else f"sin_{x}")
            dyn.append(sp.expand((other if fname == "sin" else -other) * xdot))
        remainders = tuple(e.remainder for e in enclosures)
        aux_base = tuple(self.parameters) + tuple(self.disturbances) + remainders
        gens = [sp.Symbol(v) for v in tuple(model_states) + self.inputs + aux_base]
        coefficients: dict[str, tuple[float, float]] = {}
        kappa: dict[Any, str] = {}
        polys_terms = []
        for e in dyn:
            terms = sp.Poly(e, *gens).terms() if e != 0 else []
            row = []
            for monom, c in terms:
                if _is_float(c):
                    row.append((monom, float(c), None))
                else:
                    if c not in kappa:
                        kappa[c] = f"kappa{len(kappa)}"
                        coefficients[kappa[c]] = _bracket(c)
                    row.append((monom, 1.0, kappa[c]))
            polys_terms.append(row)
        aux = aux_base + tuple(kappa.values())
        all_vars = tuple(model_states) + self.inputs + aux
        f = [_poly_from_terms(row, all_vars, len(gens)) for row in polys_terms]
        cons_vars = tuple(model_states) + aux
        eq_polys = [Polynomial.from_sympy(h, cons_vars) for h in equalities]
        ineqs, labels = [], []
        cboxes: dict[str, tuple[float, float]] = {}
        for enc in enclosures:
            r = Polynomial.variable(enc.remainder)
            d = Polynomial.from_sympy(enc.argument, cons_vars) - enc.center
            a, b = enc.sector
            ineqs.append((r - a * d) * (b * d - r))
            labels.append(f"{enc.term}: remainder sector {a:.3g} ≤ r/(x − x*) ≤ {b:.3g}")
            cboxes[enc.remainder] = (-enc.bound, enc.bound)
            if enc.state in self.states:
                cboxes[enc.state] = enc.box
        cboxes.update(self.parameters)
        cboxes.update(self.disturbances)
        cboxes.update(coefficients)
        constraints = SemialgebraicSet(
            cons_vars, eq_polys, ineqs, cboxes,
            equality_labels=[f"recast/plant equality {i}" for i in range(len(eq_polys))],
            inequality_labels=labels)
        return PolynomialModel(
            tuple(model_states), self.inputs, f, aux, constraints,
            {s: equilibrium[s] for s in model_states}, not enclosures, self.time,
            None if self.dt is None else float(self.dt), self.states, dict(self.parameters),
            dict(self.disturbances), coefficients, enclosures, rec,
            {k: v for k, v in boxes.items() if k in self.states})

    # ------------------------------------------------------------ numerics
    def _torch_dynamics(self) -> Callable[..., list[torch.Tensor]]:
        sp = _sympy()
        args = [sp.Symbol(v) for v in self.states + self.inputs + tuple(self.parameters)
                + tuple(self.disturbances)]
        mods = {"sin": torch.sin, "cos": torch.cos, "exp": torch.exp, "tanh": torch.tanh,
                "sqrt": torch.sqrt, "Abs": torch.abs, "log": torch.log}
        fn = sp.lambdify(args, self.dynamics, modules=[mods, "math"])
        return fn

    def _values(self, spec: Any, boxes: dict[str, tuple[float, float]], step: int, batch: int,
                default: Callable[[float, float], float], what: str) -> list[torch.Tensor]:
        out = []
        for name, (lo, hi) in boxes.items():
            if callable(spec):
                v = spec(step, batch)
                v = v[name] if isinstance(v, Mapping) else v
            elif isinstance(spec, Mapping):
                v = spec.get(name, default(lo, hi))
            elif spec is None:
                v = default(lo, hi)
            else:
                v = spec
            t = torch.as_tensor(v, dtype=torch.float64)
            if t.ndim and t.shape[-1] == len(boxes) and len(boxes) > 1 and not isinstance(
                    spec, Mapping):
                t = t[..., list(boxes).index(name)]
            out.append(torch.broadcast_to(t, (batch,)))
        return out

    def saturate(self, u: torch.Tensor) -> torch.Tensor:
        """``u`` clipped to :attr:`input_saturation` (unchanged without saturation)."""
        if self.input_saturation is None:
            return u
        lo = torch.tensor([s[0] for s in self.input_saturation], dtype=u.dtype)
        hi = torch.tensor([s[1] for s in self.input_saturation], dtype=u.dtype)
        return torch.maximum(torch.minimum(u, hi), lo)

    def step(self, z: torch.Tensor, u: torch.Tensor, params: list[torch.Tensor],
             dist: list[torch.Tensor], fn: Callable | None = None) -> torch.Tensor:
        """f(z, u) (continuous) or F(z, u) (discrete) for a batch ``z`` (B, n), ``u`` (B, m)."""
        fn = fn or self._torch_dynamics()
        cols = [z[:, i] for i in range(z.shape[1])] + [u[:, j] for j in range(u.shape[1])]
        vals = fn(*cols, *params, *dist)
        return torch.stack([torch.broadcast_to(torch.as_tensor(v, dtype=torch.float64),
                                               (z.shape[0],)) for v in vals], dim=1)

    def simulate(self, controller: Any, z0: Any, steps: int, dt: float | None = None,
                 parameters: Any = None, disturbance: Any = None) -> torch.Tensor:
        """Closed-loop trajectories ``(B, steps + 1, n_states)`` in float64 from ``z0``
        (B, n): continuous time by RK4 with step ``dt`` (default the plant's, else 0.01) and
        the controller evaluated at every stage (the ODE ż = f(z, π(z))), discrete time by
        iterating F; saturation applied. ``parameters`` / ``disturbance``: fixed values (a
        number, a mapping name → value or tensor (B,)), or a callable ``(step, B)``
        returning them; default parameters at their midpoints and zero disturbance."""
        z = torch.as_tensor(np.asarray(z0, dtype=np.float64) if not torch.is_tensor(z0)
                            else z0, dtype=torch.float64)
        z = z.reshape(1, -1) if z.ndim == 1 else z
        if z.shape[1] != self.n_states:
            raise DimensionError(f"z0 has {z.shape[1]} columns, the plant has {self.n_states} "
                                 f"states {self.states}")
        h = float(dt if dt is not None else (self.dt if self.dt is not None else 0.01))
        fn = self._torch_dynamics()
        batch = z.shape[0]
        out = [z]
        mid = lambda lo, hi: 0.5 * (lo + hi)  # noqa: E731
        zero = lambda lo, hi: 0.0 if lo <= 0 <= hi else 0.5 * (lo + hi)  # noqa: E731
        with torch.no_grad():
            for k in range(int(steps)):
                p = self._values(parameters, self.parameters, k, batch, mid, "parameters")
                w = self._values(disturbance, self.disturbances, k, batch, zero, "disturbance")
                def rhs(s: torch.Tensor) -> torch.Tensor:
                    u = self.saturate(_control(controller, s, self.n_inputs))
                    return self.step(s, u, p, w, fn)  # noqa: B023

                if self.time == "discrete":
                    z = rhs(z)
                else:
                    k1 = rhs(z)
                    k2 = rhs(z + 0.5 * h * k1)
                    k3 = rhs(z + 0.5 * h * k2)
                    k4 = rhs(z + h * k3)
                    z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                out.append(z)
        return torch.stack(out, dim=1)

    def linearize(self, z0: Mapping[str, float] | Sequence[float] | None = None,
                  u0: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The Jacobians ``(A, B)`` of f (or F) at ``(z0, u0)`` (default the equilibrium),
        parameters at their midpoints and zero disturbance."""
        sp = _sympy()
        if z0 is None:
            zs = [self.equilibrium[s] for s in self.states]
        elif isinstance(z0, Mapping):
            zs = [float(z0[s]) for s in self.states]
        else:
            zs = [float(v) for v in z0]
        us = list(self.input_equilibrium if u0 is None else u0)
        subs = self._nominal_subs()
        subs.update({sp.Symbol(s): sp.Rational(v) for s, v in zip(self.states, zs,
                                                                  strict=True)})
        subs.update({sp.Symbol(u): sp.Rational(float(v)) for u, v in zip(self.inputs, us,
                                                                         strict=True)})
        m = sp.Matrix(self.dynamics)
        a = m.jacobian([sp.Symbol(s) for s in self.states]).subs(subs)
        b = m.jacobian([sp.Symbol(u) for u in self.inputs]).subs(subs)
        return np.array(a.evalf(), dtype=np.float64), np.array(b.evalf(), dtype=np.float64)


def _control(controller: Any, z: torch.Tensor, n_inputs: int) -> torch.Tensor:
    u = controller(z)
    u = torch.as_tensor(u, dtype=torch.float64)
    u = u.reshape(z.shape[0], -1)
    if u.shape[1] != n_inputs:
        raise DimensionError(f"the controller returned {u.shape[1]} inputs, the plant has "
                             f"{n_inputs}")
    return u


def _interval(name: Any, v: Any) -> tuple[float, float]:
    lo, hi = (float(v[0]), float(v[1]))
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise EmptySetError(f"{name!s}: the interval [{lo}, {hi}] is empty or unbounded")
    return lo, hi


def _region(region: Any, states: tuple[str, ...]) -> SemialgebraicSet | None:
    if region is None:
        return None
    if not isinstance(region, SemialgebraicSet):
        region = SemialgebraicSet.box(_box_pairs(region, states, "region"))
    bad = [v for v in region.variables if v not in states]
    if bad:
        raise DimensionError(f"the region uses {bad}, which are not states {states}")
    return region


def _saturation(sat: Any, n_inputs: int) -> tuple[tuple[float, float], ...] | None:
    if sat is None:
        return None
    pairs = [sat] if np.ndim(sat) == 1 else list(sat)
    if len(pairs) == 1 and n_inputs > 1:
        pairs = pairs * n_inputs
    if len(pairs) != n_inputs:
        raise DimensionError(f"{len(pairs)} saturation intervals for {n_inputs} inputs")
    out = tuple(_interval(f"saturation of input {i}", p) for i, p in enumerate(pairs))
    for i, (lo, hi) in enumerate(out):
        if not lo < hi:
            raise EmptySetError(f"saturation of input {i}: [{lo}, {hi}] has no interior")
    return out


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
        if isinstance(s, sp.Pow):
            raise NotPolynomialError(
                f"the term {s} (power {s.exp}) is not polynomial; clear denominators or "
                "introduce a new state with an equality")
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
