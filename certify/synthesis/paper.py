"""The paper's synthesis programs, as stated, for reproduction (docs/synthesis.md).

- :func:`rational_program`: Prop. rationalcontrollersos, ``u = p(z)/q(z)``: ``V − ρ`` SOS and
  ``−∇V·(f + g u) − (p − q u) − Σ s_k d_k`` SOS in ``X = (z, u)``, with the region's and the
  saturation's multipliers as in Prop. rationalNNsos (eq. (Dz), ``|u| ≤ u_max``).
- :func:`refined_program`: Prop. sosmodifiedNNcont for the refined network of eq.
  (modifitedrationalNNcont), in ``X = (z, x^1..x^ℓ, u)``; the equations ``y = x + 1`` are
  eliminated by substitution (exact: they are linear).

Every network equation enters with multiplier 1, so the programs are affine in the free
indeterminates ``u`` and ``x`` and their solutions are degenerate (the output denominator
is forced to ``∂V/∂z·g``, which vanishes at the origin). ``q ≠ 0`` cannot be imposed by a
convex constraint; ``denominators="positive"`` asks for ``q − ε`` SOS (the sign conditions
of the paper's 1-D example, generalised), ``"free"`` leaves ``q`` free.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import torch

from certify.poly.polynomial import PolyExpr, Polynomial
from certify.sets.semialgebraic import SemialgebraicSet
from certify.sos import SOSProgram
from certify.synthesis.problem import SynthesisProblem
from certify.synthesis.psatz import nonneg
from torch_ratnn import RefinedRationalController, monomial_exponents

__all__ = ["PaperProgram", "rational_program", "refined_program", "refined_coefficients"]

log = logging.getLogger(__name__)


@dataclass
class PaperProgram:
    """A paper program: ``V``, the rational controller's ``p``, ``q`` (Prop.
    rationalcontrollersos) or the refined network's ``layers``, and every unknown."""

    prog: SOSProgram
    V: PolyExpr
    unknowns: list
    p: list = field(default_factory=list)
    q: list = field(default_factory=list)
    layers: list = field(default_factory=list)


def _start(problem: SynthesisProblem, names: tuple[str, ...], slack):
    """A fresh program, or the diagnosis' ``(prog, t)``; the relaxation ``t·(1 + ‖X‖²)``."""
    if slack is None:
        return SOSProgram(names), Polynomial.zero()
    prog, t = slack
    return prog, t * (1.0 + problem.norm2(names))


def _input_set(problem: SynthesisProblem) -> SemialgebraicSet:
    """The domain × the saturation box of the inputs."""
    d = problem.domain
    boxes = dict(d.boxes)
    if problem.u_bounds is not None:
        boxes.update({u: tuple(b) for u, b in zip(problem.inputs, problem.u_bounds,
                                                 strict=True)})
    return SemialgebraicSet(d.variables + problem.inputs, d.equalities, d.inequalities, boxes)


def _flow(problem: SynthesisProblem, V, u: list) -> object:
    """``∇V·(f0 + g u)`` with ``u`` indeterminates."""
    total = Polynomial.zero()
    for i, v in enumerate(problem.states):
        flow = problem.f0[i] + sum((problem.g[i][j] * u[j] for j in range(problem.n_inputs)),
                                   Polynomial.zero())
        total = total + V.diff(v) * flow
    return total


def _lyapunov(prog: SOSProgram, problem: SynthesisProblem, degree: int, rho: float, pad):
    """``V`` (``V(0) = 0``) with ``V − ρ‖z‖²`` SOS (the paper's ``V − ρ ∈ Σ[z]``)."""
    V = prog.poly(problem.states, degree, min_degree=1)
    prog.add_sos(V - rho * problem.norm2() + pad, label="V − ρ")
    return V


def _denominator(prog: SOSProgram, vars, degree: int, mode: str, eps: float, slack):
    q = prog.poly(vars, degree)
    if mode == "positive":
        prog.add_sos(q - eps + (0.0 if slack is None else slack[1]), label="q − ε")
    return q


def rational_program(problem: SynthesisProblem, num_degree: int, den_degree: int,
                     lyapunov_degree: int, denominators: str = "positive",
                     epsilon: float = 1e-3, multiplier_degree: int | None = None,
                     slack=None) -> PaperProgram:
    """Prop. rationalcontrollersos (``slack``: the diagnosis' relaxation, see
    :mod:`certify.synthesis.diagnose`)."""
    u = [Polynomial.variable(v) for v in problem.inputs]
    names = problem.states + problem.aux + problem.inputs
    prog, pad = _start(problem, names, slack)
    V = _lyapunov(prog, problem, lyapunov_degree, epsilon, _pad(problem, slack))
    fb = problem.feedback
    p = [prog.poly(fb, num_degree) for _ in u]
    q = [_denominator(prog, fb, den_degree, denominators, epsilon, slack) for _ in u]
    expr = -1.0 * _flow(problem, V, u) + pad
    for j, uj in enumerate(u):
        expr = expr - (p[j] - q[j] * uj)
    nonneg(prog, expr, _input_set(problem), problem.states, multiplier_degree)
    return PaperProgram(prog, V, [V, *p, *q], p=p, q=q)


def _pad(problem: SynthesisProblem, slack):
    return Polynomial.zero() if slack is None else slack[1] * (1.0 + problem.norm2())


def refined_program(problem: SynthesisProblem, controller: RefinedRationalController,
                    lyapunov_degree: int, denominators: str = "positive",
                    epsilon: float = 1e-3, multiplier_degree: int | None = None,
                    slack=None) -> PaperProgram:
    """Prop. sosmodifiedNNcont for the architecture of ``controller``; returns
    ``(prog, V, layers)`` with ``layers[k] = (p[i][j] over x^k, q[i] over z, x^k names)``."""
    sizes = controller.layer_sizes
    z = problem.feedback
    hidden = [tuple(f"x{k}_{i}" for i in range(n)) for k, n in enumerate(sizes[1:-1], 1)]
    names = problem.states + problem.aux + tuple(v for h in hidden for v in h) + problem.inputs
    prog, pad = _start(problem, names, slack)
    V = _lyapunov(prog, problem, lyapunov_degree, epsilon, _pad(problem, slack))
    u = [Polynomial.variable(v) for v in problem.inputs]
    norm2 = problem.norm2(z)
    expr = -1.0 * _flow(problem, V, u) + pad
    layers, unknowns = [], [V]
    for k in range(len(sizes) - 1):
        ins = z if k == 0 else hidden[k - 1]
        ys = [Polynomial.variable(v) for v in z] if k == 0 else \
            [Polynomial.variable(v) + 1.0 for v in ins]  # y^k = x^k + 1
        outs = u if k == len(sizes) - 2 else [Polynomial.variable(v) for v in hidden[k]]
        ps, qs = [], []
        for out in outs:
            row = [prog.poly(ins, controller.num_degree) for _ in ys]
            q = _denominator(prog, z, controller.den_degree, denominators, epsilon, slack)
            unknowns += [*row, q]
            num = sum((pj * yj for pj, yj in zip(row, ys, strict=True)), Polynomial.zero())
            if k == len(sizes) - 2:
                num = num * norm2
            expr = expr - (num - q * out)
            ps.append(row)
            qs.append(q)
        layers.append((ps, qs, tuple(ins)))
    nonneg(prog, expr, _input_set(problem), problem.states, multiplier_degree)
    return PaperProgram(prog, V, unknowns, layers=layers)


def refined_coefficients(sol, layers, controller: RefinedRationalController,
                         feedback: tuple[str, ...]) -> list[dict[str, np.ndarray]]:
    """The solved polynomials as :meth:`RefinedRationalController.load_coefficients` blocks
    (numerators re-expressed in ``y = x + 1`` for the hidden layers)."""
    sizes = controller.layer_sizes
    out = []
    for k, (ps, qs, ins) in enumerate(layers):
        n_in = sizes[k]
        exps = np.array(monomial_exponents(n_in, controller.num_degree), dtype=np.int64)
        index = {tuple(e): m for m, e in enumerate(exps.tolist())}
        num = np.zeros((sizes[k + 1], n_in, len(exps)))
        for i, row in enumerate(ps):
            for j, pj in enumerate(row):
                p = sol.value(pj)
                if k:  # p̃(x) = p(y) with y = x + 1  ⇒  p(y) = p̃(y − 1)
                    p = p.subs({v: Polynomial.variable(v) - 1.0 for v in ins})
                p = p.with_vars(ins)
                for e, c in zip(p.exponents.tolist(), p.coeffs, strict=True):
                    num[i, j, index[tuple(e)]] += c
        qe = monomial_exponents(len(feedback), controller.den_degree)
        qi = {e: m for m, e in enumerate(qe)}
        den = np.zeros((sizes[k + 1], len(qe)))
        for i, q in enumerate(qs):
            qv = sol.value(q).with_vars(feedback)
            for e, c in zip(qv.exponents.tolist(), qv.coeffs, strict=True):
                den[i, qi[tuple(e)]] += c
        out.append({"numerator": torch.as_tensor(num), "denominator": torch.as_tensor(den)})
    return out
