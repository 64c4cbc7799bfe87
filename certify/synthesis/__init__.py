"""Controller synthesis (paper, section "Recovering Stabilising Controllers using Sum of
Squares"): :func:`synthesize` returns a ``torch_ratnn`` controller and its certificate."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import nn

from certify.errors import InvalidParameterError, SynthesisError
from certify.synthesis.analysis import Analysis, analyse, sample_region
from certify.synthesis.problem import SynthesisProblem
from torch_ratnn import RefinedRationalController

__all__ = ["synthesize", "SynthesisReport"]

log = logging.getLogger(__name__)

MIN_EPSILON = 1e-9  # the least denominator floor D ≥ ε accepted


@dataclass
class SynthesisReport:
    """What :func:`synthesize` did beyond the certificate: the method, the decay ``α``
    (``V̇ ≤ −α‖ξ‖²/D``), the ultimate bound ``β`` with disturbances, the sampled
    :class:`~certify.synthesis.analysis.Analysis`, program sizes and the search history."""

    method: str
    analysis: Analysis | None
    alpha: float | None = None
    beta: float | None = None
    block_sizes: dict[str, list[int]] = field(default_factory=dict)
    history: list[dict] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def synthesize(plant: Any, controller: str | RefinedRationalController = "rational",
               method: str = "sound", *, region: Any = None, num_degree: int = 3,
               den_degree: int = 2, lyapunov_degree: int = 2, epsilon: float = 0.01,
               coefficient_bound: float = 100.0, max_iterations: int = 3,
               multiplier_degree: int | None = None, denominators: str = "positive",
               solver: str = "clarabel", samples: int = 10_000, simulations: int = 100,
               seconds: float = 20.0, dt: float = 0.01, seed: int = 0,
               recast: bool | None = None, progress: bool = True,
               time_limit: float | None = None) -> tuple[nn.Module, Any]:
    """A stabilising rational controller for ``plant`` and its certificate.

    ``method="sound"`` (default): ``u = N/D`` with ``D ≥ ε`` proved on the region, strict
    decrease ``−∇V·(f·D + g·N) ≥ α‖ξ‖²`` and ``|u| ≤ u_max`` proved, alternating convex
    steps (:mod:`certify.synthesis.sound`); the certificate is ``certified`` only if every
    proving solve validated. ``method="paper"``: the paper's programs as stated
    (:mod:`certify.synthesis.paper`, Props. rationalcontrollersos and sosmodifiedNNcont for
    a :class:`~torch_ratnn.RefinedRationalController`), never reported as certified: the
    result is analysed and the reason says what is wrong with it. ``region`` overrides the
    plant's (the certificate's region, eq. (Dz)); ``recast=False`` encloses sin/cos by Taylor
    sectors instead of recasting them into states (see docs/synthesis.md: with θ and sin θ
    both states, the recast model has a curve of equilibria, so no strict Lyapunov function
    exists). Afterwards ``samples`` region points are
    evaluated and ``simulations`` trajectories of ``seconds`` of simulated time (step
    ``dt``) are run (from the certified set when there is one, else from the region).

    The search is bounded by ``max_iterations`` only, so the verdict for the same inputs
    and ``seed`` does not depend on the machine; ``time_limit`` (wall-clock seconds, off by
    default) is the one option that may stop it early, between steps, and is recorded in
    the report's history.

    Returns ``(controller, certificate)``; ``certificate.details["synthesis"]`` is a
    :class:`SynthesisReport`.
    """
    if method not in ("sound", "paper"):
        raise ValueError(f"method must be 'sound' or 'paper', got {method!r}")
    if not (isinstance(controller, RefinedRationalController) or controller == "rational"):
        raise SynthesisError(
            f"controller must be 'rational' or a RefinedRationalController, got {controller!r}")
    _check_arguments(locals())
    t0 = time.perf_counter()
    if method == "sound":
        if isinstance(controller, RefinedRationalController):
            _refuse_refined(plant, region, kw_recast=recast)
        module, cert = _sound(plant, region, locals())
    else:
        module, cert = _paper(plant, region, controller, locals())
    cert.timings["total"] = time.perf_counter() - t0
    return module, cert


def _check_arguments(kw: dict) -> None:
    """Numbers that define the claim or the search: finite and in range, else
    :class:`InvalidParameterError` naming the argument."""
    def bad(name, why):
        raise InvalidParameterError(f"synthesize: {name}={kw[name]!r} {why}")

    for name in ("epsilon", "coefficient_bound", "seconds", "dt"):
        v = kw[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0:
            bad(name, "must be a finite number > 0")
    if kw["epsilon"] < MIN_EPSILON:
        bad("epsilon", f"is below {MIN_EPSILON:g}: the floor D ≥ ε would prove nothing "
            "a rounding error could not undo")
    for name, least in (("num_degree", 1), ("den_degree", 0), ("lyapunov_degree", 2),
                        ("max_iterations", 1), ("samples", 0), ("simulations", 0)):
        v = kw[name]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            bad(name, f"must be an integer ≥ {least}")
    if kw["lyapunov_degree"] % 2:
        bad("lyapunov_degree", "must be even (V must be positive definite)")
    m = kw["multiplier_degree"]
    if m is not None and (isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 0):
        bad("multiplier_degree", "must be None or an integer ≥ 0")
    t = kw["time_limit"]
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                          or math.isnan(t) or t <= 0):
        bad("time_limit", "must be None (no wall-clock limit) or a number of seconds > 0")


def _refuse_refined(plant, region, kw_recast) -> None:
    """The refined network of eq. (modifitedrationalNNcont) has ``u = x^ℓ·Σ z_m²``, so
    ``u = O(‖z‖²)`` and its linearisation at the origin is zero: it cannot stabilise a
    plant whose linearisation has an unstable eigenvalue (Lyapunov's indirect method)."""
    problem = SynthesisProblem.from_plant(plant, region, recast=kw_recast)
    a, _ = problem.linearization()
    eig = np.linalg.eigvals(a)
    if eig.real.max() > 0:
        raise SynthesisError(
            "no RefinedRationalController can stabilise this plant: its output is "
            "x·Σ z_m² = O(‖z‖²), so the closed loop's linearisation is the open loop's, which "
            f"has the unstable eigenvalue {eig[eig.real.argmax()]:.4g}; use "
            "controller='rational' (or method='paper' to reproduce the paper)")
    raise SynthesisError(
        "method='sound' synthesises rational controllers u = N/D (controller='rational'); "
        "the refined network is available with method='paper' only")


def _sound(plant, region, kw) -> tuple[nn.Module, Any]:
    from certify.synthesis.module import rational_module
    from certify.synthesis.sound import SoundOptions, decay_refusal, synthesize_sound

    problem = SynthesisProblem.from_plant(plant, region, recast=kw["recast"])
    opt = SoundOptions(num_degree=kw["num_degree"], den_degree=kw["den_degree"],
                       lyapunov_degree=kw["lyapunov_degree"], epsilon=kw["epsilon"],
                       coefficient_bound=kw["coefficient_bound"],
                       max_iterations=kw["max_iterations"],
                       multiplier_degree=kw["multiplier_degree"], solver=kw["solver"],
                       progress=kw["progress"], time_limit=kw["time_limit"])
    res = synthesize_sound(problem, opt)
    report = SynthesisReport("sound", None, res.alpha, res.beta, history=res.history,
                             block_sizes={k: s.block_sizes for k, s in res.solutions.items()})
    if not res.numerators:
        cert = _certificate(plant, problem, None, None, False, f"no controller found: "
                            f"{res.reason}", res.solutions, res.timings, None, report)
        return None, cert
    module = rational_module(problem, res.numerators, res.denominator, opt.num_degree,
                             opt.den_degree)
    V = problem.to_model(res.V)
    points = sample_region(problem, kw["samples"], kw["seed"])
    inside = _inside(problem, res.V, res.gamma, points)
    start = points[inside][: kw["simulations"]]
    params, noise, final = _uncertainty(plant, problem, res, len(start), kw["seed"])
    inside_set = None if res.gamma is None else (
        lambda z: _inside(problem, res.V, res.gamma * (1 + 1e-6), z)
        & problem.user_region.contains(z, tol=1e-9))
    report.analysis = analyse(module, problem, points, start, kw["seconds"], kw["dt"],
                              parameters=params, disturbance=noise, converged_if=final,
                              inside=inside_set)
    report.problems = report.analysis.problems(_u_max(plant))
    reasons = []
    if not res.validated:
        reasons.append(f"a proving solve did not validate ({res.reason})")
    if not problem.disturbances:
        decay = decay_refusal(res.alpha, opt)
        if decay:
            reasons.append(decay)
    if res.gamma is None or res.gamma <= 0:
        reasons.append("no level set of V inside the region was proved")
    if problem.disturbances and not (res.ultimate is not None and res.gamma is not None
                                     and res.ultimate < res.gamma):
        reasons.append(f"the ultimate bound {{V ≤ {res.ultimate}}} is not inside the "
                       f"certified set {{V ≤ {res.gamma}}}")
    wrong = report.analysis.contradictions()
    if wrong:  # a validated certificate contradicted by samples would be a bug: refuse
        reasons.append("sampled analysis contradicts it: " + "; ".join(wrong))
    ok = not reasons
    reason = "not certified: " + "; ".join(reasons)
    if ok:
        reason = "certified: D ≥ ε and |u| ≤ u_max proved on the region, "
        if problem.disturbances:
            reason += (f"V̇ ≤ (β − α‖ξ‖²)/D with α = {res.alpha:.3g}, β = {res.beta:.3g} for "
                       f"every parameter and disturbance: {{V ≤ {res.gamma:.4g}}} ∩ region is "
                       f"invariant and every trajectory from it ends in "
                       f"{{V ≤ {res.ultimate:.3g}}}")
        else:
            reason += (f"V̇ ≤ −α‖ξ‖²/D with α = {res.alpha:.3g}; invariant set "
                       f"{{V ≤ {res.gamma:.4g}}} ∩ region")
        if report.problems:
            reason += " (sampled: " + "; ".join(report.problems) + ")"
    cert = _certificate(plant, problem, module, V, ok, reason, res.solutions, res.timings,
                        res.gamma, report)
    return module, cert


def _paper(plant, region, controller, kw) -> tuple[nn.Module, Any]:
    from certify.synthesis import paper
    from certify.synthesis.module import rational_module

    problem = SynthesisProblem.from_plant(plant, region, scaled=False, recast=kw["recast"])
    t0 = time.perf_counter()
    if isinstance(controller, RefinedRationalController):
        if controller.denominator_mode != "free":
            raise SynthesisError("method='paper' loads raw denominators: build the "
                                 "RefinedRationalController with denominator='free'")
        if problem.feedback != tuple(str(s) for s in plant.states):
            raise SynthesisError("the refined controller reads every plant state; the plant's "
                                 f"model states are {problem.states}")
        built = paper.refined_program(
            problem, controller, kw["lyapunov_degree"], kw["denominators"],
            multiplier_degree=kw["multiplier_degree"])
    else:
        built = paper.rational_program(
            problem, kw["num_degree"], kw["den_degree"], kw["lyapunov_degree"],
            kw["denominators"], multiplier_degree=kw["multiplier_degree"])
    sol = built.prog.solve(solver=kw["solver"])
    log.info("paper program: %s", sol)
    timings = {"solve": time.perf_counter() - t0}
    report = SynthesisReport("paper", None, block_sizes={"paper": sol.block_sizes})
    if sol.y is None or sol.status not in ("optimal", "inaccurate"):
        from certify.synthesis.diagnose import slack_diagnosis

        why = slack_diagnosis(lambda pr, t: _paper_slacked(pr, t, problem, controller, kw),
                              kw["coefficient_bound"], kw["solver"])
        reason = f"not certified: the paper's program is {sol.status} ({sol.solver_status}); {why}"
        return None, _certificate(plant, problem, None, None, False, reason, {"paper": sol},
                                  timings, None, report)
    if isinstance(controller, RefinedRationalController):
        controller.load_coefficients(paper.refined_coefficients(sol, built.layers, controller,
                                                                problem.feedback))
        module = controller.double().eval()
    else:
        module = rational_module(problem, [sol.value(pj) for pj in built.p],
                                 [sol.value(qj) for qj in built.q], kw["num_degree"],
                                 kw["den_degree"])
    points = sample_region(problem, kw["samples"], kw["seed"])
    report.analysis = analyse(module, problem, points, points[: kw["simulations"]],
                              kw["seconds"], kw["dt"])
    report.problems = report.analysis.problems(_u_max(plant))
    found = [f"solver status {sol.status}, validated={sol.validated}",
             "q ≠ 0 and |u| ≤ u_max are assumed by the program, not proved",
             "the decrease is V̇ ≤ 0, not strict"] + report.problems
    cert = _certificate(plant, problem, module, problem.to_model(sol.value(built.V)), False,
                        "not certified: " + "; ".join(found), {"paper": sol}, timings, None,
                        report)
    return module, cert


def _paper_slacked(prog, t, problem, controller, kw):
    """The paper's decrease condition relaxed by ``t·(1 + ‖X‖²)`` (for the diagnosis)."""
    from certify.synthesis import paper

    built = (paper.refined_program(problem, controller, kw["lyapunov_degree"],
                                   kw["denominators"], multiplier_degree=kw["multiplier_degree"],
                                   slack=(prog, t))
             if isinstance(controller, RefinedRationalController) else
             paper.rational_program(problem, kw["num_degree"], kw["den_degree"],
                                    kw["lyapunov_degree"], kw["denominators"],
                                    multiplier_degree=kw["multiplier_degree"], slack=(prog, t)))
    return built.unknowns


def _uncertainty(plant, problem: SynthesisProblem, res, batch: int, seed: int):
    """Sampled parameters (one per trajectory), disturbances (fresh each step, uniform in
    their boxes) and the convergence test (final state in the ultimate bound)."""
    import torch

    gen = torch.Generator().manual_seed(seed)

    def uniform(lo, hi, n):
        return lo + (hi - lo) * torch.rand(n, generator=gen, dtype=torch.float64)

    params = {k: uniform(lo, hi, batch) for k, (lo, hi) in
              (getattr(plant, "parameters", None) or {}).items()} or None
    dist = getattr(plant, "disturbances", None) or {}
    if not dist:
        return params, None, None

    def noise(step, n):
        return {k: uniform(lo, hi, n) for k, (lo, hi) in dist.items()}

    def final(z):
        if res.ultimate is None:
            return np.zeros(len(z), dtype=bool)
        v = res.V.with_vars(problem.states).evaluate(problem.scaled(z))
        return np.asarray(v) <= res.ultimate * (1 + 1e-9)
    return params, noise, final


def _inside(problem: SynthesisProblem, V, gamma: float | None, points: np.ndarray) -> np.ndarray:
    """Region points in the certified set ``{V ≤ γ}`` (all of them without a γ)."""
    if gamma is None:
        return np.zeros(len(points), dtype=bool)
    xi = problem.scaled(points)
    return np.asarray(V.with_vars(problem.states).evaluate(xi)) <= gamma


def _u_max(plant) -> float | None:
    sat = plant.input_saturation
    return None if sat is None else max(max(abs(lo), abs(hi)) for lo, hi in sat)


def _certificate(plant, problem, module, V, certified, reason, solutions, timings, gamma,
                 report):
    from certify.roa.certificate import Certificate

    region = problem.user_region
    box = {str(v): tuple(b) for v, b in region.boxes.items()} if region is not None else {}
    return Certificate(certified=certified, reason=reason, task="synthesis", V=V, gamma=gamma,
                       states=problem.states, region=region, solutions=solutions,
                       timings=dict(timings), plant=plant, controller=module, box=box,
                       model=problem.model, details={"synthesis": report})

