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
- **rational terms** p/q (negative integer powers): 1/q is enclosed the same way, as a
  Taylor polynomial in q about q(z*) plus a remainder, over q's interval range on the box,
  which must exclude 0 (a q that may vanish there is refused naming the box and the grid
  point of smallest |q|; docs/certify.md, "Rational plant terms");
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

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from certify.errors import DimensionError, EmptySetError
from certify.loops.polynomial_model import PolynomialModel, box_pairs, polynomial_model
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import bracket
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["Plant", "PolynomialModel"]

_TIMES = ("continuous", "discrete")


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
                         taylor_degree: int = 2, polytope: Sequence[Polynomial] = (),
                         center: Mapping[str, float] | None = None) -> PolynomialModel:
        """The dynamics as polynomials (:func:`certify.loops.polynomial_model.polynomial_model`):
        sin/cos of a state recast into new states (continuous time, ``recast`` default True)
        or enclosed by a Taylor polynomial of degree ``taylor_degree`` with a remainder
        variable on ``box`` (name → (lo, hi), default the region's box). ``polytope``: affine
        inequalities g(z) ≥ 0 over the states (others are ignored); an enclosure's argument
        then ranges over the box ∩ polytope (an LP bound, rigorous by duality), so its
        constraints hold only there — the caller must use the model only on that set.
        ``center``: the states the Taylor polynomials are expanded about (default the
        equilibrium)."""
        return polynomial_model(self, box, recast, taylor_degree, polytope, center)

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
        return _clip(u, self._saturation_tensors(u.dtype))

    def _saturation_tensors(self, dtype: torch.dtype
                            ) -> tuple[torch.Tensor, torch.Tensor] | None:
        if self.input_saturation is None:
            return None
        return (torch.tensor([s[0] for s in self.input_saturation], dtype=dtype),
                torch.tensor([s[1] for s in self.input_saturation], dtype=dtype))

    def step(self, z: torch.Tensor, u: torch.Tensor, params: list[torch.Tensor],
             dist: list[torch.Tensor], fn: Callable | None = None) -> torch.Tensor:
        """f(z, u) (continuous) or F(z, u) (discrete) for a batch ``z`` (B, n), ``u`` (B, m)."""
        fn = fn or self._torch_dynamics()
        vals = fn(*z.unbind(1), *u.unbind(1), *params, *dist)
        shape = (z.shape[0],)
        return torch.stack([v if isinstance(v, torch.Tensor) and v.shape == shape
                            and v.dtype == torch.float64 else
                            torch.broadcast_to(torch.as_tensor(v, dtype=torch.float64), shape)
                            for v in vals], dim=1)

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
        sat = self._saturation_tensors(torch.float64)
        varying = callable(parameters) or callable(disturbance)
        p = w = None
        with torch.no_grad():
            for k in range(int(steps)):
                if varying or p is None:
                    p = self._values(parameters, self.parameters, k, batch, mid, "parameters")
                    w = self._values(disturbance, self.disturbances, k, batch, zero,
                                     "disturbance")

                def rhs(s: torch.Tensor) -> torch.Tensor:
                    u = _clip(_control(controller, s, self.n_inputs), sat)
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


def _clip(u: torch.Tensor, bounds: tuple[torch.Tensor, torch.Tensor] | None) -> torch.Tensor:
    """``u`` clipped to ``bounds`` (lo, hi); unchanged for None."""
    return u if bounds is None else torch.maximum(torch.minimum(u, bounds[1]), bounds[0])


def _control(controller: Any, z: torch.Tensor, n_inputs: int) -> torch.Tensor:
    u = controller(z)
    u = torch.as_tensor(u, dtype=torch.float64)
    u = u.reshape(z.shape[0], -1)
    if u.shape[1] != n_inputs:
        raise DimensionError(f"the controller returned {u.shape[1]} inputs, the plant has "
                             f"{n_inputs}")
    return u


def _interval(name: Any, v: Any, outward: bool = True) -> tuple[float, float]:
    """``v`` as a float interval: a parameter's or disturbance's range rounded outward
    (±inf past the float range); a saturation, which is the model itself, to nearest."""
    lo, hi = (bracket(v[0])[0], bracket(v[1])[1]) if outward else (_nearest(v[0]),
                                                                     _nearest(v[1]))
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise EmptySetError(f"{name!s}: the interval [{lo}, {hi}] is empty or unbounded")
    return lo, hi


def _nearest(x: Any) -> float:
    """``x`` rounded to nearest, ±inf past the float range."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _region(region: Any, states: tuple[str, ...]) -> SemialgebraicSet | None:
    if region is None:
        return None
    if not isinstance(region, SemialgebraicSet):
        region = SemialgebraicSet.box(box_pairs(region, states, "region"))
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
    out = tuple(_interval(f"saturation of input {i}", p, False) for i, p in enumerate(pairs))
    for i, (lo, hi) in enumerate(out):
        if not lo < hi:
            raise EmptySetError(f"saturation of input {i}: [{lo}, {hi}] has no interior")
    return out




