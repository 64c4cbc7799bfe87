"""Denominators of the rational layers: sum of squares (default) or free coefficients.

SOS mode: ``q(x) = ε + m(x)ᵀ L Lᵀ m(x)`` with ``m(x)`` the monomials up to degree
``h = den_degree / 2`` (the shared order of :mod:`torch_ratnn.monomials`) and ``G = L Lᵀ``
the Gram matrix, so ``q ≥ ε`` for every real x, by construction. Expanded, the
coefficient of ``x^γ`` is ``Σ_{α+β=γ} G_αβ`` (+ ε for γ = 0): the Gram-matrix form of an
SOS polynomial (paper, section "Sum of Squares Programming"), so a layer's Gram matrix
and a certificate's mean the same. Free mode: raw coefficients over the monomials up to
``den_degree``; nothing keeps them positive.
"""

from __future__ import annotations

from functools import lru_cache

import torch
from torch import Tensor

from torch_ratnn._checks import as_float64
from torch_ratnn.monomials import monomial_exponents

PSD_TOLERANCE = 1e-8
"""Relative tolerance below zero allowed for a Gram matrix's smallest eigenvalue."""

MODES = ("sos", "free")


def check_den_degree(owner: str, den_degree: int) -> int:
    """``den_degree / 2`` for an SOS denominator; ValueError naming ``owner`` if odd."""
    if den_degree % 2:
        raise ValueError(
            f"{owner}: den_degree must be even for a sum-of-squares denominator, got "
            f"{den_degree}: an odd-degree real polynomial always has a real root, so it "
            "cannot be kept positive (use an even degree, or denominator='free' where offered)"
        )
    return den_degree // 2


def check_mode(owner: str, mode: str, den_degree: int) -> None:
    if mode not in MODES:
        raise ValueError(f"{owner}: denominator must be one of {MODES}, got {mode!r}")
    if mode == "sos":
        check_den_degree(owner, den_degree)


@lru_cache(maxsize=128)
def _product_index(n_vars: int, half_degree: int) -> tuple[int, ...]:
    basis = monomial_exponents(n_vars, 2 * half_degree)
    position = {e: i for i, e in enumerate(basis)}
    half = monomial_exponents(n_vars, half_degree)
    return tuple(
        position[tuple(u + v for u, v in zip(a, b, strict=True))] for a in half for b in half
    )


def product_matrix(n_vars: int, half_degree: int) -> Tensor:
    """0/1 matrix ``S`` (M_h², M_2h), float64: ``vec(G) @ S`` expands ``m(x)ᵀ G m(x)``."""
    index = torch.tensor(_product_index(n_vars, half_degree), dtype=torch.int64)
    size = len(monomial_exponents(n_vars, 2 * half_degree))
    return torch.nn.functional.one_hot(index, size).to(torch.float64)


def gram_to_coefficients(gram: Tensor, matrix: Tensor, eps: float) -> Tensor:
    """Coefficients of ``ε + m(x)ᵀ G m(x)`` for ``G`` (..., M_h, M_h); ``matrix`` is
    :func:`product_matrix`. Plain matrix products, so it exports to ONNX and compiles.
    """
    c = gram.flatten(-2) @ matrix.to(gram.dtype)
    return torch.cat([c[..., :1] + eps, c[..., 1:]], dim=-1)


def initial_factor(outputs: int, size: int) -> Tensor:
    """``L = diag(1, 0.1, …)``: ``q = 1 + ε + 0.01 Σ_{α≠0} m_α(x)²``, full rank."""
    diagonal = torch.full((size,), 0.1, dtype=torch.float64)
    diagonal[0] = 1.0
    return torch.diag(diagonal).expand(outputs, size, size).clone()


def factor_gram(gram: Tensor, owner: str) -> Tensor:
    """``L`` with ``L Lᵀ = G`` for a symmetric PSD float64 ``G`` of shape (..., M, M).

    Eigenvalues in ``[-tol·max(1, max|G|), 0)`` are clipped to 0; a more negative one or
    an asymmetric ``G`` raises a ValueError naming ``owner``.
    """
    scale = gram.abs().amax(dim=(-2, -1)).clamp_min(1.0)
    asym = (gram - gram.mT).abs().amax(dim=(-2, -1))
    if (asym > PSD_TOLERANCE * scale).any():
        i = int(torch.argmax(asym / scale))
        raise ValueError(
            f"{owner}: denominator_gram[{i}] is not symmetric (max |G - Gᵀ| = {asym[i]:.3g})"
        )
    w, v = torch.linalg.eigh(0.5 * (gram + gram.mT))
    low = w.amin(-1)
    if (low < -PSD_TOLERANCE * scale).any():
        i = int(torch.argmin(low / scale))
        raise ValueError(
            f"{owner}: denominator_gram[{i}] is not positive semidefinite (smallest eigenvalue "
            f"{low[i]:.3g}), so ε + m(x)ᵀ G m(x) would not be a sum of squares"
        )
    return v * w.clamp_min(0.0).sqrt().unsqueeze(-2)


def parse_denominator(
    owner: str,
    mode: str,
    denominator,
    gram,
    shape: tuple[int, int],
    n_vars: int,
    den_degree: int,
    eps: float | None,
) -> Tensor:
    """The parameter value (float64) that loading ``denominator``/``gram`` stands for.

    ``shape`` is ``(outputs, M_q)``: q has ``den_degree`` and ``n_vars`` variables. Free
    mode takes raw ``denominator`` coefficients. SOS mode takes ``gram``
    ``(outputs, M_h, M_h)`` with ``q = ε + m(x)ᵀ G m(x)`` and returns its factor ``L``;
    raw coefficients are accepted only beside ``gram``, as a check.
    """
    if mode == "free":
        if gram is not None:
            raise ValueError(
                f"{owner}: denominator='free' takes raw denominator coefficients, not "
                "denominator_gram (a Gram matrix is for denominator='sos')"
            )
        if denominator is None:
            raise ValueError(f"{owner}: give the denominator coefficients, shape {shape}")
        return as_float64(denominator, owner, "denominator", shape)
    if gram is None:
        raise ValueError(
            f"{owner}: denominator='sos' needs denominator_gram, shape (outputs, M_h, M_h), "
            "a PSD Gram matrix G with q(x) = ε + m(x)ᵀ G m(x); raw coefficients do not fix G "
            "(it may not be unique or may not exist), so use denominator='free' for them"
        )
    matrix = product_matrix(n_vars, den_degree // 2)
    size = round(matrix.shape[0] ** 0.5)
    g = as_float64(gram, owner, "denominator_gram", (shape[0], size, size))
    factor = factor_gram(g, owner)
    if denominator is not None:
        expected = gram_to_coefficients(g, matrix, eps)
        given = as_float64(denominator, owner, "denominator", shape)
        tolerance = 1e-9 * float(expected.abs().max())
        if not torch.allclose(given, expected, rtol=1e-6, atol=tolerance):
            raise ValueError(
                f"{owner}: denominator does not equal ε + m(x)ᵀ G m(x) for the given "
                "denominator_gram; give the Gram matrix alone"
            )
    return factor


def sos_denominator(monomials: Tensor, factor: Tensor, eps: float) -> Tensor:
    """``ε + ‖L_iᵀ m(x)‖²`` for every output i: monomials (..., M_h), factor (out, M_h, M_h).

    Evaluated as a sum of squares, so it is ``≥ ε`` also in floating point. Returns (..., out).
    """
    out, m_h, _ = factor.shape
    t = torch.nn.functional.linear(monomials, factor.transpose(1, 2).reshape(out * m_h, m_h))
    return t.unflatten(-1, (out, m_h)).square().sum(-1).add(eps)
