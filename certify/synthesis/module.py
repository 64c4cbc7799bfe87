"""Synthesised controllers as ordinary ``torch_ratnn`` modules.

The sound synthesis returns ``u = s_u · N(ξ)/D(ξ)`` with ``ξ = (z_F − c_F)/s_F`` the scaled
feedback states; as a module that is ``nn.Sequential(Linear, RationalLayer, Linear)``: an
exact diagonal scaling (powers of two), a :class:`~torch_ratnn.RationalLayer` with
``denominator="free"`` holding exactly the certified coefficients, and the input scaling.
It runs in :meth:`Plant.simulate` and exports through :func:`certify.export`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from certify.poly.polynomial import Polynomial
from torch_ratnn import RationalLayer, monomial_exponents

__all__ = ["coefficient_vector", "rational_module", "rational_parts", "polynomial_from"]


def coefficient_vector(p: Polynomial, vars: tuple[str, ...], degree: int) -> np.ndarray:
    """The coefficients of ``p`` over ``monomial_exponents(len(vars), degree)``."""
    exps = monomial_exponents(len(vars), degree)
    index = {e: k for k, e in enumerate(exps)}
    q = p.with_vars(vars) if p.n_terms else p
    out = np.zeros(len(exps))
    for row, c in zip(q.exponents.tolist() if q.n_terms else [], q.coeffs, strict=False):
        out[index[tuple(row) if vars else ()]] += c
    return out


def polynomial_from(coeffs: np.ndarray, vars: tuple[str, ...], degree: int) -> Polynomial:
    """Inverse of :func:`coefficient_vector`."""
    return Polynomial.from_terms(vars, np.array(monomial_exponents(len(vars), degree)), coeffs)


def rational_module(problem, numerators: list[Polynomial],
                    denominator: Polynomial | list[Polynomial], num_degree: int,
                    den_degree: int) -> nn.Sequential:
    """``z ↦ s_u · N_j(ξ)/D_j(ξ)`` for the plant's state vector ``z`` (float64); one
    ``denominator`` shared by the inputs or one per input."""
    fb, n_user = problem.feedback, len(problem.plant.states) if problem.plant is not None \
        else problem.n_states
    pos = [problem.states.index(v) for v in fb]
    scale_in = nn.Linear(n_user, len(fb), dtype=torch.float64)
    scale_out = nn.Linear(problem.n_inputs, problem.n_inputs, bias=False, dtype=torch.float64)
    layer = RationalLayer(len(fb), problem.n_inputs, num_degree, den_degree, denominator="free",
                          dtype=torch.float64)
    with torch.no_grad():
        w = torch.zeros(len(fb), n_user, dtype=torch.float64)
        for r, (k, i) in enumerate(zip(problem.feedback_index, pos, strict=True)):
            w[r, k] = 1.0 / problem.scale[i]
        scale_in.weight.copy_(w)
        scale_in.bias.copy_(torch.as_tensor(-problem.center[pos] / problem.scale[pos]))
        scale_out.weight.copy_(torch.diag(torch.as_tensor(problem.u_scale, dtype=torch.float64)))
    num = np.stack([coefficient_vector(n, fb, num_degree) for n in numerators])
    dens = denominator if isinstance(denominator, list) else [denominator] * problem.n_inputs
    den = np.stack([coefficient_vector(d, fb, den_degree) for d in dens])
    layer.load_coefficients(num, den)
    model = nn.Sequential(scale_in, layer, scale_out)
    for p in model.parameters():
        p.requires_grad_(False)
    return model.eval()


def rational_parts(model: nn.Sequential, problem) -> tuple[list[Polynomial], Polynomial]:
    """The scaled ``N_j(ξ)`` and the shared ``D(ξ)`` a :func:`rational_module` holds."""
    layer = model[1]
    fb = problem.feedback
    num = layer.numerator_coefficients().detach().numpy()
    den = layer.denominator_coefficients().detach().numpy()
    return ([polynomial_from(row, fb, layer.num_degree) for row in num],
            polynomial_from(den[0], fb, layer.den_degree))
