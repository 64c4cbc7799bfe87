"""The Lyapunov program of Prop. nflstability (d = ``lyapunov_degree``, D = the Psatz
degree):

1. V = Σ_{2≤|β|≤d} c_β z^β with V − (z_i/h_i)² SOS for every state (h_i: distance from z*
   to the box's faces), so V is positive definite and {V ≤ 1} ⊆ B; for every affine region
   inequality b − ℓ(z) ≥ 0 (centred, b > 0) also V − (ℓ/b)² SOS, so {V ≤ 1} ⊆ region. The
   objective (``task="roa"``) is the mean of V over a sample of B ∩ region;
2. decrease: −V̇(X) − ε‖z‖² (continuous; V̇ = ∇V·f) or −(V(F(X)) − V(z)) − ε‖z‖²
   (discrete) minus Σ s_i g_i + Σ t_j h_j over the network's, the plant's and the region's
   constraints is SOS. Every multiplier *vanishes at the equilibrium* where its constraint
   does not: a multiplier's basis starts at the degree that makes each product's lowest
   term quadratic (constraints with g(X*) > 0, e.g. boxes, get multipliers without a
   constant term). Rtanh neurons and the saturation also get derived local sector
   inequalities valid on the box (:mod:`certify.loops.sectors`), so that quadratic
   programs can use them (the exact equalities enter from D = 4). ``network_degree``:
   constraints over a network-internal variable get Psatz degree min(D, network_degree),
   the others (states, network outputs, remainders) D.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from certify.errors import SolverError
from certify.loops.centring import constant_term, low_degree, used_vars
from certify.loops.loop import Loop
from certify.loops.sectors import replaced_by_sector
from certify.poly.polynomial import PolyExpr, Polynomial
from certify.sos import SOSProgram
from certify.sos.gram import all_monomials

__all__ = ["decrease_polynomial", "lyapunov_program", "on_state_equalities",
           "psatz_multiplier", "solve_interior", "solve_program"]

log = logging.getLogger(__name__)


def solve_program(prog: SOSProgram, solver: str, verbose: bool, validate: bool = True):
    try:
        return prog.solve(solver=solver, verbose=verbose, validate=validate)
    except SolverError as e:
        if solver == "auto" and "unknown solver" in str(e):
            return prog.solve(solver="clarabel", verbose=verbose, validate=validate)
        raise


def solve_interior(prog: SOSProgram, solver: str, verbose: bool, slack: float = 0.05):
    """Solve a program with an objective in two steps: the optimum J* (not validated; an
    ``inaccurate`` one is good enough), then a feasibility solve with the objective relaxed
    to J* + slack·|J*| and no objective, whose interior-point solution is strictly feasible
    and so validates at once (instead of back-off re-solves on the boundary of the PSD
    cone). If that relaxed program is not validated, plain feasibility (no objective)."""
    first = solve_program(prog, solver, verbose, validate=False)
    row, sense = prog.objective, prog.sense
    prog.objective = None
    note = f"optimum: {first.status}"
    if first.status in ("optimal", "inaccurate") and first.objective is not None and \
            math.isfinite(first.objective):
        obj = PolyExpr._raw((), np.zeros((1, 0), dtype=np.int64), row.tocsr(), prog.space)
        width = slack * abs(first.objective)
        bound = first.objective + (width if sense == "min" else -width)
        prog.add(obj <= bound if sense == "min" else obj >= bound)
        sol = solve_program(prog, solver, verbose)
        note = f"optimum {first.objective:.6g} ({first.status}), relaxed to {bound:.6g}"
        if sol.validated:
            sol.attempts.insert(0, note)
            return sol
        prog.ineq_rows.rows.pop()
    sol = solve_program(prog, solver, verbose)
    sol.attempts.insert(0, note + "; then plain feasibility")
    return sol


def psatz_multiplier(prog: SOSProgram, g: Polynomial, D: int, equality: bool):
    """A multiplier of ``g`` whose product with ``g`` starts at degree 2 and ends at D, or
    None when none fits (see the module docstring)."""
    vars_g = used_vars(g)
    if not vars_g:
        return None
    lo, dg = low_degree(g), g.degree
    if equality:
        t_lo, t_hi = max(0, 2 - lo), D - dg
        if t_lo > t_hi:
            return None
        return prog.poly(vars_g, degree=t_hi, min_degree=t_lo)
    k_lo, k_hi = max(0, (3 - lo) // 2), (D - dg) // 2
    if k_lo > k_hi:
        return None
    if k_hi == 0:
        return prog.scalar(nonneg=True)
    return prog.sos_poly(vars_g, monomials=all_monomials(len(vars_g), k_hi, k_lo))


def _multiplied(prog: SOSProgram, g: Polynomial, D: int, equality: bool):
    m = psatz_multiplier(prog, g, D, equality)
    return None if m is None else m * g


def on_state_equalities(prog: SOSProgram, loop: Any, expr: Any, degree: int) -> Any:
    """``expr`` minus a free multiplier times each of the plant model's state equalities
    (e.g. sin² + cos² − 1 of a recast), so that its SOS condition need only hold on them."""
    for hpoly, _ in loop.state_equalities:
        t = _multiplied(prog, hpoly, degree, equality=True)
        if t is not None:
            expr = expr - t
    return expr


def _cliques(cliques: Any, total: Any, groups: list[tuple[str, ...]]):
    """``"auto"``: correlative sparsity (:mod:`certify.sos.sparsity`) of the decrease
    polynomial and the constraints whose multipliers it carries; None: one dense block."""
    if cliques is None or cliques == "dense":
        return None
    if cliques != "auto":
        return cliques
    from certify.sos.sparsity import chordal_cliques, constraint_groups

    used = constraint_groups(total.vars, total.exponents, []) + groups
    nodes = tuple(v for v in total.vars if any(v in g for g in used))
    found = chordal_cliques(nodes, used)
    log.info("cliques: %d, sizes %s", len(found), [len(c) for c in found[:6]])
    return found


def decrease_polynomial(loop: Loop, V, dyn: list[Polynomial]):
    if loop.model.time == "continuous":
        vdot = sum((V.diff(s) * f for s, f in zip(loop.states, dyn, strict=True)),
                   start=Polynomial.zero())
        return -vdot
    nxt = V.subs(dict(zip(loop.states, dyn, strict=True)))  # dyn: the centred map z ↦ z⁺
    return -(nxt - V)


def _sample_objective(loop: Loop, basis: np.ndarray, n: int = 400,
                      within: Polynomial | None = None) -> np.ndarray:
    """Mean of each V monomial over a fixed sample of the box ∩ region (centred, lifted);
    ``within`` (a centred V): of its set {V ≤ 1} ∩ box ∩ region instead."""
    rng = np.random.default_rng(0)
    lo = np.array([loop.box[s][0] for s in loop.plant.states])
    hi = np.array([loop.box[s][1] for s in loop.plant.states])
    z = rng.uniform(lo, hi, (40 * n, len(lo)))
    keep = np.ones(len(z), dtype=bool)
    for g in loop.region.inequalities:  # a sample of the box ∩ region
        if g.vars:
            cols = {v: z[:, loop.plant.states.index(v)] for v in g.vars}
            keep &= np.asarray(g.evaluate(cols), dtype=float) >= 0
    zl = loop.model.lift(z) - loop.z_star
    if within is not None:
        w = within.with_vars(tuple(loop.states))
        cols = {v: zl[:, i] for i, v in enumerate(loop.states)}
        inside = keep & (np.asarray(w.evaluate(cols), dtype=float) <= 1.0)
        keep = inside if inside.sum() >= 10 else keep
    zl = zl[keep][:n] if keep.sum() >= 10 else zl[:n]
    mon = np.prod(zl[:, None, :] ** basis[None], axis=2)
    return mon.mean(axis=0)


def lyapunov_program(loop: Loop, degree: int, D: int | None, eps: float, task: str,
                      cliques: Any, vertices: list[dict[str, float]],
                      within: Polynomial | None = None):
    """Program 1 (module docstring). ``within`` (``expand``): the objective is the mean of
    V over that V's set {V ≤ 1} ∩ box ∩ region instead of the box ∩ region."""
    prog = SOSProgram()
    basis = all_monomials(len(loop.states), degree, 2)
    V = prog.poly(loop.states, monomials=basis)
    _containment(prog, loop, V, degree)
    D_used, ledger = _decrease_constraints(prog, loop, V, D, eps, cliques, vertices)
    if task == "roa":
        w = _sample_objective(loop, basis, within=within)
        prog.minimize(_weighted(V, basis, w))
    return prog, V, D_used, ledger


def _containment(prog: SOSProgram, loop: Loop, V: Any, degree: int) -> None:
    """V − (z_i/h_i)² SOS for every state (h_i: distance from z* to the box's faces), so V
    is positive definite and {V ≤ 1} ⊆ B."""
    zc = {s: Polynomial.variable(s) for s in loop.states}
    for s in loop.plant.states:
        lo, hi = loop.box[s]
        c = loop.center[s]
        h = min(hi - c, c - lo)
        pos = V - zc[s] * zc[s] * (1.0 / (h * h))
        prog.add_sos(on_state_equalities(prog, loop, pos, degree),
                     label=f"positivity/normalisation {s}")
    for g, lab in loop.region_ineqs:  # g = b − ℓ(z), affine, b > 0: V ≥ (ℓ/b)² ⇒ ℓ ≤ b
        b = constant_term(g)
        if g.degree != 1 or not b > 0:
            continue
        ell = (g - b) * (-1.0 / b)
        pos = V - ell * ell
        prog.add_sos(on_state_equalities(prog, loop, pos, degree),
                     label=f"normalisation in region {lab}")


def _decrease_constraints(prog: SOSProgram, loop: Loop, V: Any, D: int | None, eps: float,
                          cliques: Any, vertices: list[dict[str, float]]
                          ) -> tuple[int, dict[str, list]]:
    """The decrease condition at every parameter vertex: −ΔV − ε‖z‖² − Σ multipliers ·
    constraints SOS (module docstring, program 2). ``loop.network_degree``: the Psatz
    degree of the constraints that involve a network-internal variable (the others — over
    the states, the network's outputs and the plant's remainders — keep D)."""
    zc = {s: Polynomial.variable(s) for s in loop.states}
    norm = sum((zc[s] * zc[s] for s in loop.states), start=Polynomial.zero())
    degrees = []
    ledger: dict[str, list] = {}
    for k, vert in enumerate(vertices):
        dyn = loop.dynamics(params=vert)
        total = decrease_polynomial(loop, V, dyn) - eps * norm
        d_need = max(2, total.degree)
        Dk = D if D is not None else d_need + d_need % 2
        degrees.append(Dk)
        entries: list = []
        groups: list[tuple[str, ...]] = []
        for (g, err, lab), eq in [(c, False) for c in loop.inequalities + loop.box_ineqs] + \
                [(c, True) for c in loop.equalities]:
            Dg = Dk
            if loop.network_degree is not None and not set(used_vars(g)) <= loop.interface:
                Dg = min(Dk, loop.network_degree)
            if Dg <= 2 and replaced_by_sector(lab, loop.sectors):
                continue  # a quadratic program uses the derived sector instead
            m = psatz_multiplier(prog, g, Dg, equality=eq)
            if m is not None:
                total = total - m * g
                groups.append(used_vars(g))
                if err.n_terms and np.any(err.coeffs):
                    entries.append((m, err))
        prog.add_sos(total, label=f"decrease #{k}", cliques=_cliques(cliques, total, groups),
                     terms=loop.terms)
        ledger[f"decrease #{k}"] = entries
    return max(degrees), ledger


def _weighted(V, basis: np.ndarray, w: np.ndarray):
    """Σ_β w_β c_β for V = Σ c_β z^β (a scalar affine expression)."""
    m = V.matrix.tocsr()
    exps = V.exponents
    acc = None
    for b, wb in zip(basis, w, strict=True):
        hit = np.flatnonzero((exps == b).all(axis=1))
        if not len(hit):
            continue
        row = m[hit[0]]
        acc = row * float(wb) if acc is None else acc + row * float(wb)
    return PolyExpr._raw((), np.zeros((1, 0), dtype=np.int64), acc.tocsr(), V.space)
