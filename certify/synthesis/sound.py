"""Sound synthesis of a rational state feedback ``u = N(z)/D(z)`` (docs/synthesis.md).

The paper's Prop. rationalcontroller asks for ``q ≠ 0`` and a decrease on the constraint
set ``p − q·u = 0``; with the multiplier of that equation fixed to 1 the program is affine
in ``u`` and forces ``q = ∂V/∂z·g``. Here the denominator is cleared instead. With one
denominator ``D`` shared by the inputs, ``u_j = N_j/D`` and the region
``{d_k ≥ 0}`` (scaled coordinates ξ, see :mod:`certify.synthesis.problem`):

- ``D − ε ≥ 0`` on the region, ``D(0) = 1``: the controller is defined on the region;
- ``−∇V·(f·D + g·N) − α‖ξ‖² ≥ 0`` on region × parameters/disturbances: since ``D > 0``,
  ``V̇ ≤ −α‖ξ‖²/D < 0`` away from 0 (``+ β`` with disturbances: ultimately bounded);
- ``u_hi·D − N_j ≥ 0``, ``N_j − u_lo·D ≥ 0`` on the region: the saturation is never hit;
- ``V − ε_V‖ξ‖² ≥ 0`` on the region, and ``V ≥ γ`` on the region's boundary, so that
  ``{ξ ∈ region : V ≤ γ}`` is invariant and every trajectory from it converges.

Each condition is a Positivstellensatz (eq. (psatz)) over its set. The program is linear in
``(N, D)`` for fixed ``V`` and in ``V`` for fixed ``(N, D)``: the search alternates the two
steps, each maximising the decay ``α``, and the result is re-proved by feasibility
programs in which only the multipliers are unknown; those solutions are the certificate.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from tqdm.auto import tqdm

from certify.poly.polynomial import PolyExpr, Polynomial
from certify.sets.semialgebraic import SemialgebraicSet
from certify.sos import Solution, SOSProgram
from certify.synthesis.problem import SynthesisProblem
from certify.synthesis.psatz import bound_coefficients, nonneg

__all__ = ["SoundOptions", "SoundResult", "synthesize_sound", "initial_lyapunov"]

log = logging.getLogger(__name__)


@dataclass
class SoundOptions:
    """Degrees (numerator, shared denominator, Lyapunov function), the denominator floor
    ``epsilon`` (``D(0) = 1``), the bound on every unknown coefficient, the alternation's
    stopping rule (at most ``max_iterations`` rounds, stop when the score — ``α``, or
    ``−β`` with disturbances, where ``α = decay`` — improves by less than ``tol``
    relatively) and the multiplier degree (None: the Psatz default). ``min_decay``: the
    least decay ``α`` that counts as a strict decrease (below it the search found none:
    e.g. a state the input cannot steer). ``time_limit``: wall-clock seconds after which
    the search stops between steps (None: only ``max_iterations`` bounds it, so that the
    result does not depend on the machine's load)."""

    num_degree: int = 3
    den_degree: int = 2
    lyapunov_degree: int = 2
    epsilon: float = 0.01
    lyapunov_epsilon: float = 1e-3
    coefficient_bound: float = 100.0
    alpha_cap: float = 100.0
    decay: float = 0.1
    max_iterations: int = 3
    tol: float = 0.05
    multiplier_degree: int | None = None
    solver: str = "clarabel"
    progress: bool = True
    min_decay: float = 1e-6
    time_limit: float | None = None


@dataclass
class SoundResult:
    """What the search found (scaled coordinates) and the proving solutions."""

    numerators: list[Polynomial]
    denominator: Polynomial
    V: Polynomial
    alpha: float
    beta: float
    gamma: float | None
    solutions: dict[str, Solution]
    history: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    ultimate: float | None = None

    @property
    def validated(self) -> bool:
        return bool(self.solutions) and all(s.validated for s in self.solutions.values())


def decay_refusal(alpha: float, opt: SoundOptions) -> str | None:
    """Why the decrease proved with ``α`` is not strict (None when it is). ``α`` enters
    the decrease program as an exact constant, so a validated proof holds with this value;
    only ``α > min_decay`` makes ``V̇ ≤ −α‖ξ‖²/D`` a strict decrease."""
    if math.isfinite(alpha) and alpha > opt.min_decay:
        return None
    return (f"the best decay found is α = {alpha:.3g} ≤ {opt.min_decay:g}: no strictly "
            "decreasing V was found (is every state steerable by the input on the region?)")


def _decrease(problem: SynthesisProblem, V, N, D, f0, g):
    """``∇V·(f0·D + g·N)`` (one factor data, the other unknown)."""
    total = Polynomial.zero()
    for i, v in enumerate(problem.states):
        flow = f0[i] * D
        for j in range(problem.n_inputs):
            flow = flow + g[i][j] * N[j]
        total = total + V.diff(v) * flow
    return total


def _add_decrease(prog, problem, V, N, D, alpha, beta, deg, pad=None):
    """``−∇V·(f·D + g·N) − α‖ξ‖² (+ β) (+ pad) ≥ 0`` on the domain, one Positivstellensatz
    per vertex of the affinely entering parameters (:attr:`SynthesisProblem.decrease_sets`);
    the multipliers vanish at ξ = 0 when the condition does."""
    domain, vertices = problem.decrease_sets
    for f0, g in vertices:
        expr = -1.0 * _decrease(problem, V, N, D, f0, g) - alpha * problem.norm2()
        if beta is not None:
            expr = expr + beta
        if pad is not None:
            expr = expr + pad
        nonneg(prog, expr, domain, problem.states, deg, vanish=beta is None and pad is None)


def _denominator(prog: SOSProgram, fb: tuple[str, ...], degree: int):
    """``D = 1 + Σ_{1≤|β|≤degree} c_β ξ^β`` (``D(0) = 1``)."""
    return 1.0 + prog.poly(fb, degree, min_degree=1) if degree else Polynomial.constant(1.0)


def initial_lyapunov(problem: SynthesisProblem) -> Polynomial:
    """``V₀ = ξᵀPξ`` from the LQR (Q = I, R = I) of the linearisation at ξ = 0 with the
    auxiliary variables at the centre of their boxes; ``‖ξ‖²`` if that is not
    stabilisable."""
    from scipy.linalg import solve_continuous_are

    n, m = problem.n_states, problem.n_inputs
    a, b = problem.linearization()
    try:
        p = solve_continuous_are(a, b, np.eye(n), np.eye(m))
    except (np.linalg.LinAlgError, ValueError):
        return problem.norm2()
    if not np.all(np.isfinite(p)) or np.linalg.eigvalsh(p).min() <= 0:
        return problem.norm2()
    p = p / np.trace(p) * n
    x = [Polynomial.variable(v) for v in problem.states]
    return sum((float(p[i, k]) * x[i] * x[k] for i in range(n) for k in range(n)),
               Polynomial.zero())


def _solve(prog: SOSProgram, what: str, solver: str) -> Solution:
    sol = prog.solve(solver=solver)
    log.info("%s: %s", what, sol)
    return sol


def controller_step(problem: SynthesisProblem, V: Polynomial, opt: SoundOptions,
                    at_least: float | None = None):
    """Best decay over ``(N, D)`` for fixed ``V`` (``at_least``: feasibility with the score
    at least that, for an interior controller). Returns (program, N, D, score)."""
    fb = problem.feedback
    prog = SOSProgram(problem.states + problem.aux)
    N = [prog.poly(fb, opt.num_degree, min_degree=1) for _ in problem.inputs]
    D = _denominator(prog, fb, opt.den_degree)
    for p in [*N, D]:
        bound_coefficients(prog, p, opt.coefficient_bound)
    deg = opt.multiplier_degree
    nonneg(prog, D - opt.epsilon, problem.region, problem.states, deg)
    if problem.u_bounds is not None:
        for j, (lo, hi) in enumerate(problem.u_bounds):
            nonneg(prog, hi * D - N[j], problem.region, problem.states, deg)
            nonneg(prog, N[j] - lo * D, problem.region, problem.states, deg)
    score = _decrease_condition(prog, problem, V, N, D, opt, at_least)
    return prog, N, D, score


def _decrease_condition(prog, problem, V, N, D, opt, at_least):
    """``−∇V·(f·D + g·N) − α‖ξ‖² (+ β) ≥ 0`` on the domain, and the objective: maximise
    ``α`` or, with disturbances, ``α = decay`` fixed and minimise ``β`` (the score is
    ``α`` or ``−β``)."""
    alpha = prog.scalar("alpha")
    if problem.disturbances:
        beta = prog.scalar("beta", nonneg=True)
        _add_decrease(prog, problem, V, N, D, alpha, beta, opt.multiplier_degree)
        prog.add(alpha == opt.decay)
        score = -1.0 * beta
    else:
        _add_decrease(prog, problem, V, N, D, alpha, None, opt.multiplier_degree)
        prog.add(alpha <= opt.alpha_cap)
        score = alpha
    if at_least is None:
        prog.maximize(score)
    else:
        prog.add(score >= at_least)
    return score


def lyapunov_step(problem: SynthesisProblem, N, D, opt: SoundOptions):
    """Best decay over ``V`` for fixed ``(N, D)``; ``V`` normalised by
    ``Σ_i [ξ_i²]V = n`` and bounded coefficients. Returns (program, V, score)."""
    prog = SOSProgram(problem.states + problem.aux)
    V = prog.poly(problem.states, opt.lyapunov_degree, min_degree=1)
    bound_coefficients(prog, V, opt.coefficient_bound)
    diag = [_coefficient(V, problem.states, i) for i in range(problem.n_states)]
    prog.add(sum(diag[1:], diag[0]) == float(problem.n_states))
    nonneg(prog, V - opt.lyapunov_epsilon * problem.norm2(), problem.region, problem.states,
           opt.multiplier_degree, vanish=True)
    score = _decrease_condition(prog, problem, V, N, D, opt, None)
    return prog, V, score


def _interior(score: float) -> float:
    """Half the best decay, or twice the best ``β`` (an interior point of the step)."""
    return 0.5 * score if score > 0 else 2.0 * score - 1e-9


def _coefficient(p: PolyExpr, vars: tuple[str, ...], i: int) -> PolyExpr:
    """The scalar coefficient of ``ξ_i²`` in ``p``."""
    e = np.zeros(len(vars), np.int64)
    e[i] = 2
    q = p.with_vars(vars)
    hit = np.flatnonzero((q.exponents == e).all(axis=1))
    row = q.matrix[hit] if len(hit) else sp.csr_matrix((0, q.matrix.shape[1]))
    return PolyExpr._raw((), np.zeros((row.shape[0], 0), np.int64), row, p.space)


def level_program(problem: SynthesisProblem, V: Polynomial, opt: SoundOptions):
    """Maximise ``γ`` with ``V ≥ γ`` on each piece ``{d_k = 0}`` of the region's boundary."""
    reg = problem.region
    if not reg.inequalities:
        return None, None
    prog = SOSProgram(problem.states)
    gamma = prog.scalar("gamma")
    for k, d in enumerate(reg.inequalities):
        others = [g for i, g in enumerate(reg.inequalities) if i != k]
        face = SemialgebraicSet(problem.states, [*reg.equalities, d], others)
        nonneg(prog, V - gamma, face, problem.states, opt.multiplier_degree)
    prog.add(gamma <= 1e6)
    prog.maximize(gamma)
    return prog, gamma


def _largest_set(problem: SynthesisProblem, candidates: list[tuple], opt: SoundOptions):
    """Of the validated rounds, the one whose ``{V ≤ γ}`` covers most region samples (the
    decay ``α`` only ranks candidates with equal sets)."""
    from certify.synthesis.analysis import sample_region

    z = sample_region(problem, 4000, seed=1)
    xi = problem.scaled(z)
    scored = []
    for cand in candidates:
        prog, _ = level_program(problem, cand[2], opt)
        gamma = None if prog is None else prog.solve(solver=opt.solver).validated_bound
        share = 0.0 if gamma is None else float(
            (np.asarray(cand[2].with_vars(problem.states).evaluate(xi)) <= gamma).mean())
        log.info("candidate with score %.4g: γ = %s covers %.3g of the region", cand[3], gamma,
                 share)
        scored.append((share, cand[3], cand))
    return max(scored, key=lambda t: (t[0], t[1]))[2]


def ultimate_program(problem: SynthesisProblem, V: Polynomial, radius2: float,
                     opt: SoundOptions):
    """Minimise ``γ_u`` with ``V ≤ γ_u`` on the ball ``‖ξ‖² ≤ β/α`` (where ``V̇`` may be
    positive): trajectories end in ``{V ≤ γ_u}`` if ``γ_u < γ``."""
    prog = SOSProgram(problem.states)
    gu = prog.scalar("gamma_u")
    ball = SemialgebraicSet(problem.states, problem.region.equalities,
                            [radius2 - problem.norm2()])
    nonneg(prog, gu - V, ball, problem.states, opt.multiplier_degree)
    prog.add(gu <= 1e6)
    prog.minimize(gu)
    return prog, gu


def synthesize_sound(problem: SynthesisProblem, opt: SoundOptions,
                     V0: Polynomial | None = None) -> SoundResult:
    """Alternate controller and Lyapunov steps, then prove the result (module docstring)."""
    t0 = time.perf_counter()
    V = V0 if V0 is not None else initial_lyapunov(problem)
    best = None
    candidates: list[tuple] = []
    history: list[dict] = []
    bar = tqdm(range(opt.max_iterations), desc="synthesis", disable=not opt.progress,
               leave=False)
    for it in bar:
        if best is not None and _out_of_time(t0, opt, history):
            break
        prog, N, D, score = controller_step(problem, V, opt)
        sol = _solve(prog, f"controller step {it}", opt.solver)
        if not sol.validated:
            history.append({"step": "controller", "iteration": it, "status": sol.status,
                            "validated": sol.validated})
            if best is None:
                return _failed(problem, V, opt, sol, history, t0)
            break
        a = sol.value(score, certificate=True)
        Nv, Dv = [sol.value(n, certificate=True) for n in N], sol.value(D, certificate=True)
        history.append({"step": "controller", "iteration": it, "score": a})
        improved = best is None or a > best[3] + opt.tol * abs(best[3])
        candidates.append((Nv, Dv, V, a))
        if best is None or a > best[3]:
            best = (Nv, Dv, V, a)
        bar.set_postfix(score=f"{a:.3g}")
        if not improved or it == opt.max_iterations - 1 or _out_of_time(t0, opt, history):
            break
        prog, Vexpr, score_v = lyapunov_step(problem, Nv, Dv, opt)
        sol = _solve(prog, f"Lyapunov step {it}", opt.solver)
        if not sol.validated:
            history.append({"step": "lyapunov", "iteration": it, "status": sol.status})
            break
        V = sol.value(Vexpr, certificate=True)
        history.append({"step": "lyapunov", "iteration": it,
                        "score": sol.value(score_v, certificate=True)})
    search = time.perf_counter() - t0
    Nv, Dv, V, a = _largest_set(problem, candidates, opt) if len(candidates) > 1 else best
    # an interior controller for the chosen V: feasibility with half the best score
    prog, N, D, _ = controller_step(problem, V, opt, at_least=_interior(a))
    sol = _solve(prog, "interior controller", opt.solver)
    if sol.validated:
        Nv, Dv = [sol.value(n, certificate=True) for n in N], sol.value(D, certificate=True)
    # the proof keeps a margin: a quarter of the best decay, or four times the best β
    alpha, beta = (opt.decay, -4.0 * a) if problem.disturbances else (0.25 * a, 0.0)
    result = prove(problem, Nv, Dv, V, alpha, beta, opt)
    result.history, result.timings["search"] = history, search
    result.timings["total"] = time.perf_counter() - t0
    return result


def _out_of_time(t0: float, opt: SoundOptions, history: list[dict]) -> bool:
    """The user's ``time_limit`` is spent (recorded in ``history``); never without one."""
    if opt.time_limit is None or time.perf_counter() - t0 < opt.time_limit:
        return False
    if not history or history[-1].get("step") != "stopped":
        history.append({"step": "stopped", "reason": f"time_limit={opt.time_limit:g} s spent"})
    return True


def prove(problem: SynthesisProblem, N: list[Polynomial], D: Polynomial, V: Polynomial,
          alpha: float, beta: float, opt: SoundOptions) -> SoundResult:
    """Feasibility programs with only multipliers unknown, one per condition (``β`` is
    used only with disturbances)."""
    t0 = time.perf_counter()
    deg = opt.multiplier_degree
    sols: dict[str, Solution] = {}

    def run(name, build):
        prog = SOSProgram(problem.states + problem.aux)
        build(prog)
        sols[name] = _solve(prog, f"proof: {name}", opt.solver)

    run("denominator", lambda p: nonneg(p, D - opt.epsilon, problem.region, problem.states, deg))
    if problem.u_bounds is not None:
        def sat(p):
            for j, (lo, hi) in enumerate(problem.u_bounds):
                nonneg(p, hi * D - N[j], problem.region, problem.states, deg)
                nonneg(p, N[j] - lo * D, problem.region, problem.states, deg)
        run("saturation", sat)
    run("lyapunov", lambda p: nonneg(p, V - opt.lyapunov_epsilon * problem.norm2(),
                                     problem.region, problem.states, deg, vanish=True))

    run("decrease", lambda p: _add_decrease(p, problem, V, N, D, alpha,
                                            beta if problem.disturbances else None, deg))
    gamma = None
    prog, g = level_program(problem, V, opt)
    if prog is not None:
        sols["level set"] = _solve(prog, "proof: level set", opt.solver)
        if sols["level set"].validated_bound is not None:
            gamma = float(sols["level set"].validated_bound)
    ultimate = None
    if problem.disturbances:
        prog, gu = ultimate_program(problem, V, beta / alpha, opt)
        sols["ultimate bound"] = _solve(prog, "proof: ultimate bound", opt.solver)
        if sols["ultimate bound"].validated_bound is not None:
            ultimate = float(sols["ultimate bound"].validated_bound)
    reasons = [f"{k}: {s.status}, not validated" for k, s in sols.items() if not s.validated]
    res = SoundResult(N, D, V, alpha, beta, gamma, sols, reason="; ".join(reasons),
                      ultimate=ultimate)
    res.timings["proof"] = time.perf_counter() - t0
    return res


def _failed(problem, V, opt, sol, history, t0) -> SoundResult:
    from certify.synthesis.diagnose import slack_diagnosis

    why = slack_diagnosis(lambda prog, slack: _slacked_controller(prog, problem, V, opt, slack),
                          opt.coefficient_bound, opt.solver)
    res = SoundResult([], Polynomial.constant(1.0), V, 0.0, 0.0, None, {"controller": sol},
                      history, reason=f"the controller step was {sol.status} "
                      f"(validated={sol.validated}); {why}")
    res.timings["total"] = time.perf_counter() - t0
    return res


def _slacked_controller(prog, problem, V, opt, slack):
    """The controller step's conditions, each relaxed by ``slack·(1 + ‖ξ‖²)``."""
    fb = problem.feedback
    N = [prog.poly(fb, opt.num_degree, min_degree=1) for _ in problem.inputs]
    D = _denominator(prog, fb, opt.den_degree)
    pad = slack * (1.0 + problem.norm2())
    deg = opt.multiplier_degree
    nonneg(prog, D - opt.epsilon + pad, problem.region, problem.states, deg)
    if problem.u_bounds is not None:
        for j, (lo, hi) in enumerate(problem.u_bounds):
            nonneg(prog, hi * D - N[j] + pad, problem.region, problem.states, deg)
            nonneg(prog, N[j] - lo * D + pad, problem.region, problem.states, deg)
    _add_decrease(prog, problem, V, N, D, opt.epsilon, None, deg, pad=pad)
    return [*N, D]
