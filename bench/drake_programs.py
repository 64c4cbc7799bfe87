"""The programs of bench/drake_compare.py in Drake's MathematicalProgram (pydrake, optional:
``.venv/bin/pip install drake``; bench-only, never a dependency of certify). The same
mathematical programs as bench/vdp_programs.py and bench/sos.py, solved without any
independent check (Drake has none)."""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, ScsSolver
from pydrake.symbolic import Polynomial as DPoly
from pydrake.symbolic import Variables
from vdp_programs import EPS, lyapunov_p

SOLVERS = {"clarabel": ClarabelSolver, "scs": ScsSolver, "csdp": CsdpSolver}


def _solve(prog, solver: str):
    res = SOLVERS[solver]().Solve(prog)
    return res, bool(res.is_success())


def _vdp(prog):
    x = prog.NewIndeterminates(2, "x")
    f = np.array([-x[1], x[0] + (x[0] ** 2 - 1) * x[1]])
    return x, f


def level(v_of, solver: str, lam_degree: int = 2):
    """max ρ: (xᵀx)^d (V − ρ) + λ V̇ SOS; ``v_of(x)`` gives V as an expression."""
    prog = MathematicalProgram()
    x, f = _vdp(prog)
    v = v_of(x)
    vd = v.Jacobian(x).dot(f)
    vdeg, vddeg = DPoly(v, Variables(x)).TotalDegree(), DPoly(vd, Variables(x)).TotalDegree()
    d = max(0, (lam_degree + vddeg - vdeg) // 2)
    rho = prog.NewContinuousVariables(1, "rho")[0]
    lam = prog.NewFreePolynomial(Variables(x), lam_degree).ToExpression()
    prog.AddSosConstraint(DPoly(x.dot(x) ** d * (v - rho) + lam * vd, Variables(x)))
    prog.AddLinearCost(-rho)
    res, ok = _solve(prog, solver)
    if not ok:
        return None, None, x
    lam_val = res.GetSolution(lam)
    return float(res.GetSolution(rho)), lam_val, x


def v_step(lam_of, solver: str, v_degree: int):
    prog = MathematicalProgram()
    x, f = _vdp(prog)
    lam = lam_of(x)
    mons = [m for m in _monomials(x, v_degree) if m.total_degree() >= 2]
    c = prog.NewContinuousVariables(len(mons), "c")
    v = sum(ci * m.ToExpression() for ci, m in zip(c, mons, strict=True))
    norm = x.dot(x)
    prog.AddSosConstraint(DPoly(v - EPS * norm, Variables(x)))
    vd = v.Jacobian(x).dot(f)
    lam_deg = DPoly(lam, Variables(x)).TotalDegree()
    d = max(0, (lam_deg + 2) // 2)
    prog.AddSosConstraint(DPoly(norm**d * (v - 1) + lam * vd, Variables(x)))
    pts = ((1, 0), (-1, 0), (0, 1), (0, -1))
    obj = sum(v.Substitute({x[0]: a, x[1]: b}) for a, b in pts)
    prog.AddLinearCost(obj)
    res, ok = _solve(prog, solver)
    if not ok:
        return None
    cv = res.GetSolution(c)
    return lambda y: sum(ci * m.ToExpression().Substitute({x[0]: y[0], x[1]: y[1]})
                         for ci, m in zip(cv, mons, strict=True))


def _monomials(x, degree: int):
    from pydrake.symbolic import MonomialBasis

    return list(MonomialBasis(Variables(x), degree))


def _transfer(expr, x_old):
    return lambda y: expr.Substitute({x_old[0]: y[0], x_old[1]: y[1]})


def quadratic_v(y):
    p = lyapunov_p()
    return y.dot(p @ y)


def alternation(solver: str, rounds: int = 3, v_degree: int = 2, level_after: bool = False
                ) -> dict:
    v_of = quadratic_v
    out = {"programs": 0, "solved": 0, "rho": None}
    for _ in range(rounds):
        rho, lam, x = level(v_of, solver)
        out["programs"] += 1
        if rho is None:
            break
        out["solved"] += 1
        out["rho"] = rho
        lam_of = _transfer(lam / rho, x)
        v_new = v_step(lam_of, solver, v_degree)
        out["programs"] += 1
        if v_new is None:
            break
        out["solved"] += 1
        v_of = v_new
        if level_after:
            rho, _, _ = level(v_of, solver)
            out["programs"] += 1
            out["solved"] += rho is not None
            out["rho"] = rho
    return out


def chain(n: int, solver: str) -> bool:
    prog = MathematicalProgram()
    x = prog.NewIndeterminates(n, "x")
    f = [-x[i] + (x[i + 1] ** 2 if i + 1 < n else 0) - x[i] ** 3 for i in range(n)]
    mons = [m for m in _monomials(x, 4) if m.total_degree() >= 2]
    c = prog.NewContinuousVariables(len(mons), "c")
    v = sum(ci * m.ToExpression() for ci, m in zip(c, mons, strict=True))
    norm = x.dot(x)
    prog.AddSosConstraint(DPoly(v - 0.01 * norm, Variables(x)))
    vd = sum(v.Differentiate(x[i]) * f[i] for i in range(n))
    prog.AddSosConstraint(DPoly(-vd - 0.01 * norm, Variables(x)))
    return _solve(prog, solver)[1]


def findbound(solver: str) -> float | None:
    prog = MathematicalProgram()
    a, b, c, d = prog.NewIndeterminates(4, "x")
    gamma = prog.NewContinuousVariables(1, "g")[0]
    p = (a**4 + 1) * (b**4 + 1) * (c**4 + 1) * (d**4 + 1) + 2 * a + 3 * b + 4 * c + 5 * d
    prog.AddSosConstraint(DPoly(p - gamma, Variables([a, b, c, d])))
    prog.AddLinearCost(-gamma)
    res, ok = _solve(prog, solver)
    return float(res.GetSolution(gamma)) if ok else None
