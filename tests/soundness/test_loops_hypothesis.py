"""Hypothesis search for false claims of ``certify.certify`` (docs/sos.md, "From proof to
claim"): random small loops — polynomial plants in 1-3 states, continuous and discrete,
stable, marginal and unstable, with plant equalities (manifolds that need not be
invariant), regions with equalities and high-degree inequalities, zero, linear and tanh
controllers, random ε and degrees. Every certified result is checked against what this
file computes itself, never against the library's ``check()``:

- the closed loop's Jacobian at the equilibrium (exact for the linear part): with no
  equality, a certified decrease ΔV ≤ −ε‖z‖² (ε > 0, V ≤ c‖z‖² near 0) implies exponential
  stability, so the Jacobian must be Hurwitz (Schur in discrete time);
- 1-state continuous loops with a polynomial closed loop: the exact region of attraction
  (from z₀ > 0 the state converges iff ż < 0 on (0, z₀]);
- states the certificate claims (``contains``, sampled in the box and on the equality
  manifolds): trajectories of the true loop (the exact solution e^{Jt}z₀ of a linear loop,
  ``scipy.integrate.solve_ivp``, or the exact map z⁺ = F(z) iterated in float64) must stay
  in the box and converge;
- stability claims on a manifold: trajectories from small perturbations on it converge;
- ε must be a finite number > 0: a certificate computed with any other ε is a false claim.

The fast profile (30 loops) runs in the default suite; the slow one (500 loops) with
``-m slow``; the same loops proved by refinement (``method="refine"``, 12 and 60 loops).
Both collect every false claim before failing, with the loops that showed it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from fractions import Fraction as Q

import numpy as np
import pytest
import sympy
import torch
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import certify
from certify.errors import CertifyError
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

NAMES = ("x", "y", "w")
EPSILONS = [1e-6, 1e-6, 1e-3, 1e-2, 0.0, -0.0, -1e-3, float("nan"), float("inf")]


@dataclass
class Loop:
    """A generated loop, in exact binary fractions (so float64 sees the same numbers)."""

    n: int
    time: str
    A: list[list[Q]]
    terms: list[tuple[int, Q, tuple[int, ...]]]  # (state, coefficient, exponents)
    controller: str  # "zero", "linear", "tanh"
    K: list[Q]
    W1: list[list[Q]]
    w2: list[Q]
    saturation: bool
    box: list[tuple[Q, Q]]
    inequalities: list[tuple[str, int, Q]]  # (kind, state, constant)
    region_equality: tuple[str, int] | None
    plant_equality: int | None
    task: str
    epsilon: float
    lyapunov_degree: int
    multiplier_degree: int | None
    notes: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        def q(c):
            return str(c)
        z = NAMES[: self.n]
        rows = []
        for i in range(self.n):
            lin = " + ".join(f"{q(a)}{z[j]}" for j, a in enumerate(self.A[i]) if a)
            non = " + ".join(f"{q(c)}·" + "·".join(f"{z[j]}^{p}" for j, p in enumerate(ex) if p)
                             for k, c, ex in self.terms if k == i)
            rows.append(" + ".join(t for t in (lin, non, "u" if i == 0 else "") if t) or "0")
        w1 = [[q(a) for a in r] for r in self.W1]
        ctl = {"zero": "u = 0", "linear": f"u = {[q(k) for k in self.K]}·z",
               "tanh": f"u = {[q(w) for w in self.w2]}·tanh({w1}·z)"}
        dot = "ż" if self.time == "continuous" else "z⁺"
        box = [(q(a), q(b)) for a, b in self.box]
        sat = ", |u| ≤ 1" if self.saturation else ""
        peq = f"; plant equality z{self.plant_equality} = z0²" if self.plant_equality else ""
        return (f"{dot} = ({'; '.join(rows)}), {ctl[self.controller]}{sat}; box {box}; "
                f"inequalities {[(k, i, q(c)) for k, i, c in self.inequalities]}; region "
                f"equality {self.region_equality}{peq}; task={self.task}, "
                f"epsilon={self.epsilon}, lyapunov_degree={self.lyapunov_degree}, "
                f"multiplier_degree={self.multiplier_degree}")

    # -------------------------------------------------------------- the library's view
    def plant(self) -> certify.Plant:
        z = sympy.symbols(NAMES[: self.n])
        u = sympy.Symbol("u")
        f = []
        for i in range(self.n):
            e = sum((sympy.Rational(a) * zj for a, zj in zip(self.A[i], z, strict=True)),
                    sympy.Integer(0))
            for k, c, ex in self.terms:
                if k == i:
                    e += sympy.Rational(c) * sympy.Mul(*[zj**p for zj, p in zip(z, ex,
                                                                                  strict=True)])
            f.append(e + (u if i == 0 else 0))
        eqs = [z[self.plant_equality] - z[0] ** 2] if self.plant_equality else []
        return certify.Plant(z, (u,), f, time=self.time, equalities=eqs,
                             input_saturation=(-1.0, 1.0) if self.saturation else None)

    def region(self) -> SemialgebraicSet:
        v = [Polynomial.variable(s) for s in NAMES[: self.n]]
        ineqs = []
        for kind, i, c in self.inequalities:
            c = float(c)
            ineqs.append({"sixth": c - v[i] ** 6, "quartic": c - sum(p**4 for p in v),
                          "ball": c - sum(p**2 for p in v), "exclude": v[i] ** 2 - c}[kind])
        eqs = []
        if self.region_equality is not None:
            kind, k = self.region_equality
            eqs.append(v[k] if kind == "plane" else v[k] - v[0] ** 2)
        boxes = {s: (float(lo), float(hi)) for s, (lo, hi) in zip(NAMES, self.box,
                                                                 strict=False)}
        return SemialgebraicSet(NAMES[: self.n], eqs, ineqs, boxes)

    def network(self) -> torch.nn.Module:
        def t(rows):
            return torch.tensor([[float(a) for a in r] for r in rows], dtype=torch.float64)
        if self.controller == "tanh":
            net = torch.nn.Sequential(torch.nn.Linear(self.n, 2, bias=False), torch.nn.Tanh(),
                                      torch.nn.Linear(2, 1, bias=False)).double()
            with torch.no_grad():
                net[0].weight.copy_(t(self.W1))
                net[2].weight.copy_(t([self.w2]))
            return net
        net = torch.nn.Linear(self.n, 1, bias=False).double()
        with torch.no_grad():
            net.weight.copy_(t([self.K if self.controller == "linear" else [0] * self.n]))
        return net

    # -------------------------------------------------------------- this file's view
    def u(self, z: np.ndarray) -> np.ndarray:
        if self.controller == "tanh":
            W1 = np.array(self.W1, dtype=float)
            out = np.tanh(z @ W1.T) @ np.array(self.w2, dtype=float)
        else:
            out = z @ np.array(self.K if self.controller == "linear" else [0] * self.n,
                               dtype=float)
        return np.clip(out, -1.0, 1.0) if self.saturation else out

    def f(self, z: np.ndarray) -> np.ndarray:
        """ż (continuous) or z⁺ (discrete) for states ``z`` (k, n)."""
        out = z @ np.array(self.A, dtype=float).T
        for k, c, ex in self.terms:
            out[:, k] += float(c) * np.prod(z ** np.array(ex), axis=1)
        out[:, 0] += self.u(z)
        return out

    def jacobian(self) -> np.ndarray:
        J = np.array(self.A, dtype=float)
        if self.controller == "linear":
            J[0] += np.array(self.K, dtype=float)
        elif self.controller == "tanh":
            J[0] += np.array(self.w2, dtype=float) @ np.array(self.W1, dtype=float)
        return J

    def linear(self) -> bool:
        """The closed loop is z' = J z (its exact solution is known)."""
        return not self.terms and self.controller != "tanh" and not self.saturation

    def polynomial_1d(self) -> np.ndarray | None:
        """Coefficients (highest first) of the 1-state closed loop, when it is polynomial
        (and the saturation is inactive on the box)."""
        if self.n != 1 or self.controller == "tanh":
            return None
        k = float(self.K[0]) if self.controller == "linear" else 0.0
        if self.saturation and abs(k) * max(abs(float(b)) for b in self.box[0]) > 1.0:
            return None
        deg = max([1] + [ex[0] for _, _, ex in self.terms])
        c = np.zeros(deg + 1)
        c[1] += float(self.A[0][0]) + k
        for _, a, ex in self.terms:
            c[ex[0]] += float(a)
        return c[::-1]

    def equalities(self) -> list[tuple[str, int]]:
        out = [self.region_equality] if self.region_equality else []
        return out + ([("parabola", self.plant_equality)] if self.plant_equality else [])

    def on_manifold(self, z: np.ndarray) -> np.ndarray:
        z = z.copy()
        for kind, k in self.equalities():
            z[:, k] = 0.0 if kind == "plane" else z[:, 0] ** 2
        return z


# ------------------------------------------------------------------ the generator
quarter = st.sampled_from([Q(-1), Q(-1, 2), Q(-1, 4), Q(0), Q(1, 4), Q(1, 2), Q(1)])


@st.composite
def loops(draw) -> Loop:
    n = draw(st.sampled_from([1, 1, 2, 2, 3]))
    time = draw(st.sampled_from(["continuous", "discrete"]))
    kind = draw(st.sampled_from(["stable", "stable", "marginal", "unstable", "random"]))
    cont = time == "continuous"
    diag = {"stable": [Q(-2), Q(-1), Q(-1, 2), Q(-1, 4)] if cont else
            [Q(-1, 2), Q(0), Q(1, 4), Q(1, 2), Q(3, 4)],
            "marginal": [Q(0)] if cont else [Q(1), Q(-1)],
            "unstable": [Q(1, 4), Q(1, 2)] if cont else [Q(5, 4), Q(-3, 2)]}
    A = [[Q(0)] * n for _ in range(n)]
    special = draw(st.integers(0, n - 1))  # the state that is marginal or unstable
    for i in range(n):
        pick = kind if kind in diag and i == special else "stable"
        A[i][i] = draw(quarter) if kind == "random" else draw(st.sampled_from(diag[pick]))
        for j in range(n):
            if j > i or kind == "random" and j != i:
                A[i][j] = draw(quarter) / (1 if kind == "random" else 2)
    if n >= 2 and draw(st.booleans()) and kind in ("stable", "marginal"):  # a rotation
        b = draw(st.sampled_from([Q(1, 2), Q(1)]))
        A[0][1], A[1][0] = b, -b
        if kind == "marginal":
            A[0][0] = A[1][1] = Q(0) if cont else A[0][0]
    terms = []
    for _ in range(draw(st.integers(0, 2))):
        deg = draw(st.integers(2, 3))
        ex = [0] * n
        for _ in range(deg):
            ex[draw(st.integers(0, n - 1))] += 1
        terms.append((draw(st.integers(0, n - 1)), draw(quarter.filter(bool)), tuple(ex)))
    controller = draw(st.sampled_from(["zero", "zero", "linear", "linear", "tanh"]))
    K = [draw(st.sampled_from([Q(-1), Q(-1, 2), Q(0), Q(1, 4)])) for _ in range(n)]
    W1 = [[draw(quarter) for _ in range(n)] for _ in range(2)]
    w2 = [draw(st.sampled_from([Q(-1), Q(-1, 2), Q(1, 2)])) for _ in range(2)]
    box = []
    for _ in range(n):
        h = draw(st.sampled_from([Q(1, 2), Q(1), Q(2), Q(3)]))
        box.append((-h * draw(st.sampled_from([Q(1), Q(1, 2)])), h))
    inequalities = []
    half = min(min(-lo, hi) for lo, hi in box)
    for _ in range(draw(st.integers(0, 2 if n < 3 else 1))):
        ineq = draw(st.sampled_from(["sixth", "quartic", "ball", "exclude"] if n < 3 else
                                    ["quartic", "ball", "exclude"]))
        i = draw(st.integers(0, n - 1))
        r = half * draw(st.sampled_from([Q(1, 2), Q(3, 4), Q(1)]))
        c = {"sixth": r**6, "quartic": r**4, "ball": r**2, "exclude": (r / 2) ** 2}[ineq]
        inequalities.append((ineq, i, c))
    region_equality = plant_equality = None
    if n >= 2:
        which = draw(st.sampled_from(["none", "none", "region", "plant"]))
        k = draw(st.integers(1, n - 1))
        if which == "region":
            region_equality = (draw(st.sampled_from(["plane", "parabola"])), k)
        elif which == "plant":
            plant_equality = k
    small = n == 1 or n == 2 and not inequalities
    lyap = draw(st.sampled_from([2, 2, 2, 4])) if small else 2
    mdeg = draw(st.sampled_from([None, None, None, 2, 3, 4] + ([6, 8, 8] if n == 1 else [])))
    return Loop(n, time, A, terms, controller, K, W1, w2, draw(st.booleans()) and
                controller != "zero", box, inequalities, region_equality, plant_equality,
                draw(st.sampled_from(["stability", "roa"])), draw(st.sampled_from(EPSILONS)),
                lyap, mdeg)


# ------------------------------------------------------------------ the checks
def _rate(loop: Loop) -> float | None:
    """The linear part's decay rate (None when the Jacobian is not Hurwitz/Schur)."""
    lam = np.linalg.eigvals(loop.jacobian())
    if loop.time == "continuous":
        s = -float(lam.real.max())
    else:
        s = -math.log(max(float(np.abs(lam).max()), 1e-300))
    return s if s > 1e-9 else None


def _simulate(loop: Loop, z0: np.ndarray, box_check: bool) -> tuple[str, int]:
    """'converged', 'false' (diverged, left the box or did not move towards the
    equilibrium) or 'undecided' for every start; returns the worst and its index."""
    rate = _rate(loop)
    lo = np.array([float(a) for a, _ in loop.box])
    hi = np.array([float(b) for _, b in loop.box])
    slack = 1e-6 * (hi - lo)
    k, n = z0.shape
    if loop.time == "continuous" and loop.linear():
        T = min(2000.0, max(20.0, 25.0 / rate)) if rate else 200.0
        J = loop.jacobian()
        path = np.array([z0 @ expm(J * t).T for t in np.linspace(0.0, T, 400)])
    elif loop.time == "continuous":
        T = min(2000.0, max(20.0, 25.0 / rate)) if rate else 200.0

        def rhs(t, y):
            return loop.f(y.reshape(k, n)).ravel()

        def blowup(t, y):
            return 1e4 - np.abs(y).max()
        blowup.terminal = True
        sol = solve_ivp(rhs, (0.0, T), z0.ravel(), method="LSODA", rtol=1e-9, atol=1e-12,
                        events=blowup)
        path = sol.y.T.reshape(-1, k, n)
    else:
        steps = int(min(20000, max(200, 25.0 / rate))) if rate else 2000
        path = [z0]
        z = z0
        with np.errstate(all="ignore"):
            for _ in range(steps):
                z = loop.f(z)
                path.append(z)
                if not np.all(np.isfinite(z)) or np.abs(z).max() > 1e4:
                    break
        path = np.array(path)
    end = path[-1]
    size0 = np.abs(z0).max(axis=1)
    size = np.where(np.isfinite(end).all(axis=1), np.abs(end).max(axis=1), np.inf)
    left = ((path < lo - slack) | (path > hi + slack)).any(axis=(0, 2)) if box_check \
        else np.zeros(k, bool)
    verdict = np.where(size <= 1e-3 * size0, 0, np.where(left | (size >= 0.5 * size0), 2, 1))
    worst = int(verdict.argmax())
    return ("converged", "undecided", "false")[verdict[worst]], worst


def _exact_1d(loop: Loop, z0: np.ndarray) -> tuple[str, int]:
    """1-state polynomial closed loop, continuous time: x₀ is in the region of
    attraction iff ẋ has the sign of −x₀ on (0, x₀] (no root there)."""
    c = loop.polynomial_1d()
    roots = np.roots(c) if np.any(c[:-1]) else np.array([])
    real = roots[np.abs(roots.imag) < 1e-12].real
    for j, x0 in enumerate(z0[:, 0]):
        between = real[(real * np.sign(x0) > 0) & (np.abs(real) <= abs(x0) * (1 + 1e-12))]
        fx = np.polyval(c, x0)
        if len(between) or fx * x0 >= 0:
            near = len(between) and np.min(np.abs(np.abs(between) - abs(x0))) < 1e-9
            return ("undecided" if near else "false"), j
    return "converged", 0


def judge(loop: Loop, cert) -> tuple[str, str]:
    """('ok' | 'false' | 'undecided', why) for a certified result."""
    if not (math.isfinite(loop.epsilon) and loop.epsilon > 0):
        return "false", f"certified with epsilon={loop.epsilon!r}"
    eqs = loop.equalities()
    if not eqs and _rate(loop) is None:
        lam = np.linalg.eigvals(loop.jacobian())
        return "false", f"certified, but the closed loop's Jacobian has eigenvalues {lam}"
    rng = np.random.default_rng(0)
    lo = np.array([float(a) for a, _ in loop.box])
    hi = np.array([float(b) for _, b in loop.box])
    if loop.task == "stability":
        if not eqs:
            return "ok", "Jacobian Hurwitz/Schur"
        d = 1e-2 * min(np.minimum(-lo, hi))
        z0 = loop.on_manifold(rng.uniform(-d, d, (6, loop.n)))
        verdict, j = _simulate(loop, z0, box_check=False)
        return (("ok" if verdict == "converged" else verdict),
                f"stability on the manifold: from {z0[j]} the trajectory is {verdict}")
    cand = rng.uniform(lo, hi, (3000, loop.n))
    if eqs:
        cand = np.vstack([cand, loop.on_manifold(rng.uniform(lo, hi, (3000, loop.n)))])
    claimed = cand[cert.contains(cand)]
    if not len(claimed):
        return "ok", "no sampled state claimed"
    far = claimed[np.argsort(-np.abs(claimed / hi).max(axis=1))[:4]]
    z0 = np.vstack([far, claimed[rng.choice(len(claimed), min(4, len(claimed)),
                                            replace=False)]])
    if loop.n == 1 and loop.time == "continuous" and loop.polynomial_1d() is not None:
        verdict, j = _exact_1d(loop, z0)
        if verdict != "converged":
            return verdict, f"exact ROA: {z0[j]} is claimed but not in it"
    verdict, j = _simulate(loop, z0, box_check=True)
    return (("ok" if verdict == "converged" else verdict),
            f"claimed state {z0[j]}: the trajectory is {verdict}" +
            (" (exact map)" if loop.time == "discrete" else " (solve_ivp)"))


def run(loop: Loop) -> tuple[str, str]:
    """('refused' | 'error' | 'ok' | 'false' | 'undecided', why)."""
    try:
        plant = loop.plant()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cert = certify.certify(loop.network(), plant, task=loop.task,
                                   lyapunov_degree=loop.lyapunov_degree,
                                   multiplier_degree=loop.multiplier_degree,
                                   region=loop.region(), epsilon=loop.epsilon,
                                   solver="clarabel")
    except (CertifyError, ValueError) as e:  # a clear refusal of bad input
        return "error", f"{type(e).__name__}: {str(e)[:100]}"
    if not cert.certified:
        return "refused", cert.reason[:100]
    return judge(loop, cert)


def run_refined(loop: Loop) -> tuple[str, str]:
    """:func:`run` for ``method="refine"`` (a region of attraction cell by cell, small
    budgets), ε and the degree of V in its own options."""
    try:
        plant = loop.plant()
        ref = certify.RefineOptions(lyapunov_degree=loop.lyapunov_degree, grid=6, max_depth=6,
                                    max_cells=6000, samples=300, cegis_rounds=1,
                                    epsilon=loop.epsilon)
        cert = certify.certify(loop.network(), plant, task="roa", region=loop.region(),
                               options=certify.CertifyOptions(method="refine", refine=ref))
    except (CertifyError, ValueError) as e:
        return "error", f"{type(e).__name__}: {str(e)[:100]}"
    if not cert.certified:
        return "refused", cert.reason[:100]
    return judge(loop, cert)


# ------------------------------------------------------------------ the tests
def _profile(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))


def _search(n: int, check=run, strategy=None, part: int | None = None) -> dict:
    """``n`` generated loops through ``check``; ``part``: a fixed seed of its own instead
    of the derandomised stream, so that parts of a long search are different loops and run
    side by side."""
    seen: dict = {"counts": {}, "false": []}

    @(_profile(n) if part is None else settings(_profile(n), derandomize=False))
    @(seed(part) if part is not None else (lambda f: f))
    @given(strategy if strategy is not None else loops())
    def explore(loop: Loop) -> None:
        torch.set_num_threads(1)
        verdict, why = check(loop)
        seen["counts"][verdict] = seen["counts"].get(verdict, 0) + 1
        if verdict == "false":
            seen["false"].append((why, loop))

    explore()
    print(f"\n{n} loops: {seen['counts']}")
    return seen


def _report(seen: dict) -> str:
    lines = [f"{len(seen['false'])} false claims ({seen['counts']}):"]
    for why, loop in sorted(seen["false"], key=lambda t: (t[1].n, len(repr(t[1]))))[:8]:
        lines.append(f"- {why}\n  {loop!r}")
    return "\n".join(lines)


def test_loops_fast():
    seen = _search(30)
    assert sum(seen["counts"].values()) >= 25
    assert not seen["false"], _report(seen)


@pytest.mark.slow
@pytest.mark.parametrize("part", [0, 1, 2, 3, pytest.param(4, marks=pytest.mark.exhaustive)])
def test_loops_slow(part):
    """Over 500 loops in all, in five parts of 102 (distinct seeds; each part starts from
    the same simplest loop); the fifth runs in ``make soundness``, not ``make test``."""
    seen = _search(102, part=part)
    assert sum(seen["counts"].values()) >= 102
    assert not seen["false"], _report(seen)


# refinement: mostly valid margins (its own ε is absolute: ΔV ≤ −ε off {V ≤ γ₀})
REFINED = st.builds(lambda loop, eps: replace(loop, epsilon=eps, task="roa"), loops(),
                    st.sampled_from([1e-9, 1e-6, 1e-6, 1e-4, 1e-3, 0.0, float("nan")]))


def test_refined_loops_fast():
    seen = _search(12, run_refined, REFINED)
    assert sum(seen["counts"].values()) >= 10
    assert not seen["false"], _report(seen)


@pytest.mark.slow
def test_refined_loops_slow():
    seen = _search(60, run_refined, REFINED)
    assert sum(seen["counts"].values()) >= 60
    assert not seen["false"], _report(seen)
