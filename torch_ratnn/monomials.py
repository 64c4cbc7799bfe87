"""The one monomial order shared by ``torch_ratnn`` and ``certify``.

Exponent tuples β ∈ ℕⁿ_d (the paper's notation, section "Sum of Squares Programming")
are enumerated in *graded lexicographic* order: by total degree |β| ascending, and
within one degree lexicographically descending, so x₁ comes before x₂. For two
variables and degree 2 the basis is ``1, x1, x2, x1², x1·x2, x2²``. The basis of
degree d is a prefix of the basis of degree d + 1, so a coefficient vector keeps
its meaning when a degree is raised. Every coefficient tensor of a rational layer
and every polynomial exported to ``certify`` is indexed by this order.
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import torch

__all__ = ["monomial_exponents", "n_monomials", "evaluate_monomials", "exponent_tensor"]


def n_monomials(n_vars: int, degree: int) -> int:
    """Number of monomials in ``n_vars`` variables of total degree at most ``degree``."""
    _check(n_vars, degree)
    return comb(n_vars + degree, degree)


def _check(n_vars: int, degree: int) -> None:
    if not isinstance(n_vars, int) or n_vars < 0:
        raise ValueError(f"n_vars must be a non-negative int, got {n_vars!r}")
    if not isinstance(degree, int) or degree < 0:
        raise ValueError(f"degree must be a non-negative int, got {degree!r}")


def _of_degree(n_vars: int, d: int) -> list[tuple[int, ...]]:
    """All exponents of total degree exactly ``d``, lexicographically descending."""
    if n_vars == 0:
        return [()] if d == 0 else []
    if n_vars == 1:
        return [(d,)]
    out: list[tuple[int, ...]] = []
    for first in range(d, -1, -1):
        out.extend((first, *rest) for rest in _of_degree(n_vars - 1, d - first))
    return out


@lru_cache(maxsize=256)
def monomial_exponents(
    n_vars: int, degree: int, min_degree: int = 0
) -> tuple[tuple[int, ...], ...]:
    """Exponents of all monomials with ``min_degree <= |β| <= degree``, graded-lex order."""
    _check(n_vars, degree)
    if not 0 <= min_degree <= degree:
        raise ValueError(f"min_degree must lie in [0, degree={degree}], got {min_degree!r}")
    out: list[tuple[int, ...]] = []
    for d in range(min_degree, degree + 1):
        out.extend(_of_degree(n_vars, d))
    return tuple(out)


def exponent_tensor(n_vars: int, degree: int, min_degree: int = 0) -> torch.Tensor:
    """:func:`monomial_exponents` as an int64 tensor of shape ``(M, n_vars)``."""
    exps = monomial_exponents(n_vars, degree, min_degree)
    return torch.tensor(exps, dtype=torch.int64).reshape(len(exps), n_vars)


def evaluate_monomials(
    x: torch.Tensor, exponents: torch.Tensor, max_degree: int | None = None
) -> torch.Tensor:
    """Evaluate the monomials ``x^β`` for each row β of ``exponents``.

    ``x`` has shape ``(..., n)``; ``exponents`` is an integer tensor ``(M, n)``.
    Returns shape ``(..., M)``. Powers are built once by repeated multiplication
    (no ``pow``), so gradients are exact polynomials, also at ``x = 0``.
    ``max_degree``, if given, bounds every entry of ``exponents``; it saves reading the
    tensor, which ``torch.export`` and ``torch.compile(fullgraph=True)`` need.
    """
    n = exponents.shape[-1]
    if x.shape[-1] != n:
        raise ValueError(f"input has {x.shape[-1]} features, the monomial basis expects {n}")
    if max_degree is not None:
        max_deg = max_degree
    else:
        max_deg = int(exponents.max()) if exponents.numel() else 0
    powers = [torch.ones_like(x)]
    for _ in range(max_deg):
        powers.append(powers[-1] * x)
    table = torch.stack(powers, dim=-1)  # (..., n, max_deg + 1)
    idx = exponents.to(device=x.device).T  # (n, M)
    gathered = torch.gather(table, -1, idx.expand(*x.shape[:-1], n, idx.shape[-1]))
    return gathered.prod(dim=-2)
