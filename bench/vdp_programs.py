"""The programs of bench/drake_compare.py, on our side: the reversed Van der Pol oscillator
``ẋ₁ = −x₂, ẋ₂ = x₁ + (x₁² − 1) x₂`` (its region of attraction is bounded by the limit
cycle), a level-set program, a V–multiplier alternation, a six-round V search, and the
decrease condition on cells as one parametric program."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from certify import Polynomial, SemialgebraicSet, SOSProgram, variables
from certify.poly import arrays as A
from certify.poly.polynomial import PolyExpr

X1, X2 = variables("x1 x2")
NAMES = ("x1", "x2")
F = [-X2, X1 + (X1**2 - 1) * X2]
EPS = 1e-3


def lyapunov_p() -> np.ndarray:
    """``P`` of ``AᵀP + PA = −I`` for the linearisation ``A = [[0, −1], [1, −1]]``."""
    a = np.array([[0.0, -1.0], [1.0, -1.0]])
    return scipy.linalg.solve_continuous_lyapunov(a.T, -np.eye(2))


def quadratic_v() -> Polynomial:
    p = lyapunov_p()
    return p[0, 0] * X1**2 + 2 * p[0, 1] * X1 * X2 + p[1, 1] * X2**2


def vdot(v) -> Polynomial:
    return sum(g * f for g, f in zip(v.grad(NAMES), F, strict=True))


def level(v: Polynomial, lam_degree: int = 2, solver: str = "auto"):
    """max ρ: (xᵀx)^d (V − ρ) + λ(x) V̇(x) SOS, λ free (the equality-constrained level
    program; d matches the degrees)."""
    vd = vdot(v)
    d = max(0, (lam_degree + vd.degree - v.degree) // 2)
    prog = SOSProgram(NAMES)
    rho = prog.scalar("rho")
    lam = prog.poly(NAMES, lam_degree)
    prog.add_sos((X1**2 + X2**2) ** d * (v - rho) + lam * vd)
    prog.maximize(rho)
    sol = prog.solve(solver=solver)
    return sol, rho, lam


def v_step(lam: Polynomial, v_degree: int, solver: str = "auto"):
    """With λ fixed: V with V − ε‖x‖² SOS and (xᵀx)^d (V − 1) + λ V̇ SOS, minimising the
    value of V at the four points (±1, 0), (0, ±1) (a wider level set)."""
    prog = SOSProgram(NAMES)
    v = prog.poly(NAMES, v_degree, min_degree=2)
    norm = X1**2 + X2**2
    prog.add_sos(v - EPS * norm)
    vd = sum(g * f for g, f in zip(v.grad(NAMES), F, strict=True))
    d = max(0, (lam.degree + v_degree + 2 - v_degree) // 2)
    prog.add_sos(norm**d * (v - 1) + lam * vd)
    prog.minimize(at_points(prog, v, ((1, 0), (-1, 0), (0, 1), (0, -1))))
    sol = prog.solve(solver=solver)
    return sol, v


def at_points(prog: SOSProgram, v, points) -> PolyExpr:
    """``Σ_p V(p)`` as a scalar affine expression (a weighted sum of V's coefficient rows)."""
    pts = np.asarray(points, dtype=float)
    w = np.prod(pts[:, None, :] ** v.exponents[None, :, :], axis=2).sum(axis=0)
    rows, cols, data = A.triples(v.matrix)  # w @ matrix, summed per column in row order
    row = A.assemble(np.zeros(len(cols), dtype=np.int64), cols, w[rows] * data, 1,
                     v.matrix.shape[1])[1]
    return PolyExpr._raw((), np.zeros((1, 0), dtype=np.int64), row, prog.space)


def alternation(rounds: int = 3, v_degree: int = 2, lam_degree: int = 2,
                level_after: bool = False, solver: str = "auto") -> dict:
    """Rounds of (level with V fixed, V with λ fixed[, level of the new V]); every program
    validated. Returns the last validated level ρ of V/ρ-normalised V and the counts."""
    v = quadratic_v()
    out = {"programs": 0, "validated": 0, "rho": None}
    for _ in range(rounds):
        sol, rho, lam = level(v, lam_degree, solver)
        out["programs"] += 1
        out["validated"] += sol.validated
        if not sol.validated:
            break
        r = sol.validated_bound
        out["rho"] = r
        sol2, vv = v_step(sol.value(lam, certificate=True) * (1.0 / r), v_degree, solver)
        out["programs"] += 1
        out["validated"] += sol2.validated
        if not sol2.validated:
            break
        v = sol2.value(vv, certificate=True)
        if level_after:
            sol3, _, _ = level(v, lam_degree, solver)
            out["programs"] += 1
            out["validated"] += sol3.validated
            out["rho"] = sol3.validated_bound
    return out


BOX = SemialgebraicSet(["u", "v"], boxes={"u": (-1.0, 1.0), "v": (-1.0, 1.0)})


def cells(count: int, seed: int = 0) -> list[tuple[float, float, float]]:
    """``count`` cells ``(c₁, c₂, r)`` (centre, half width 0.02) at radii 0.3–2.5: inside
    and outside the region where V decreases."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, count)
    rad = rng.uniform(0.3, 2.5, count)
    return [(float(r * np.cos(a)), float(r * np.sin(a)), 0.02) for a, r in zip(ang, rad,
                                                                                 strict=True)]


def cell_data(c1: float, c2: float, r: float) -> Polynomial:
    """``−V̇(c + r u) − 10⁻³ r²`` on the unit box in ``u``: nonnegative there proves a
    strict decrease of V on the cell ``[c − r, c + r]`` (the cells avoid the origin)."""
    u, w = variables("u v")
    vd = vdot(quadratic_v())
    return -vd.subs({"x1": c1 + r * u, "x2": c2 + r * w}) - 1e-3 * r**2


def cell_program() -> SOSProgram:
    prog = SOSProgram("u v")
    p = prog.parameter_poly("p", "u v", degree=4)
    prog.add_nonneg(p, on=BOX, degree=4)
    return prog


def cell_fresh(data: Polynomial, solver: str = "auto"):
    prog = SOSProgram("u v")
    prog.add_nonneg(data, on=BOX, degree=4)
    return prog.solve(solver=solver)
