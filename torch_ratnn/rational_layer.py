"""The general rational layer of the paper, eq. (newrationalnn)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from torch_ratnn import _denominators as den
from torch_ratnn._checks import as_float64, check_features
from torch_ratnn._dtype import compute, full_precision, result_dtype
from torch_ratnn.monomials import evaluate_monomials, exponent_tensor, n_monomials

__all__ = ["RationalLayer"]


class RationalLayer(nn.Module):
    """``x_i^{k+1} = p_i(x^k) / q_i(x^k)``, i = 1..out_features (eq. newrationalnn).

    ``p_i`` and ``q_i`` are polynomials over the *full* monomial basis of the input vector
    up to ``num_degree`` and ``den_degree``, in the shared graded-lex order
    (:func:`torch_ratnn.monomial_exponents`); there is no affine map, the coefficients are
    the parameters. The monomials are evaluated once per forward, then everything is
    matrix products. Input ``(..., in_features)``, output ``(..., out_features)``.

    ``denominator="sos"`` (default): ``q_i(x) = ε + m(x)ᵀ L_i L_iᵀ m(x)`` with ``m`` the
    monomials up to ``den_degree / 2`` and trainable ``denominator_factor`` ``L``
    ``(out, M_h, M_h)``: strictly positive, ``q_i ≥ ε = denominator_lower_bound``, by
    construction (``den_degree`` must be even). ``denominator="free"``: raw coefficients,
    parameter ``denominator`` ``(out, M_q)``, initialised to ``q ≡ 1``; nothing then keeps
    ``q`` away from zero, that is the user's (or the synthesis') responsibility, and
    ``denominator_lower_bound`` is None.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        num_degree: int,
        den_degree: int,
        denominator: str = "sos",
        *,
        denominator_lower_bound: float = 0.01,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        owner = type(self).__name__
        for name, value, low in (
            ("in_features", in_features, 1),
            ("out_features", out_features, 1),
            ("num_degree", num_degree, 0),
            ("den_degree", den_degree, 0),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"{owner}: {name} must be an int >= {low}, got {value!r}")
        den.check_mode(owner, denominator, den_degree)
        if denominator == "sos" and not denominator_lower_bound > 0:
            raise ValueError(f"{owner}: denominator_lower_bound must be > 0")
        self.in_features, self.out_features = in_features, out_features
        self.num_degree, self.den_degree = num_degree, den_degree
        self.denominator_mode = denominator
        self.denominator_lower_bound = (
            float(denominator_lower_bound) if denominator == "sos" else None
        )
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self._num_size = n_monomials(in_features, num_degree)
        self._den_size = n_monomials(in_features, den_degree)
        bound = 1.0 / math.sqrt(self._num_size)
        self.numerator = nn.Parameter(
            torch.empty(out_features, self._num_size, **factory).uniform_(-bound, bound)
        )
        if denominator == "sos":
            half = den_degree // 2
            self._basis_size = n_monomials(in_features, half)
            factor = den.initial_factor(out_features, self._basis_size)
            self.denominator_factor = nn.Parameter(factor.to(**factory))
            basis_degree = max(num_degree, half)
        else:
            coefficients = torch.zeros(out_features, self._den_size, **factory)
            coefficients[:, 0] = 1.0
            self.denominator = nn.Parameter(coefficients)
            basis_degree = max(num_degree, den_degree)
        self._basis_degree = basis_degree
        exponents = exponent_tensor(in_features, basis_degree).to(device=device)
        self.register_buffer("_exponents", exponents, persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        check_features(x, self.in_features, type(self).__name__)
        xc = compute(x)
        with full_precision(xc):
            m = evaluate_monomials(xc, self._exponents, self._basis_degree)
            p = nn.functional.linear(m[..., : self._num_size], self.numerator.to(xc.dtype))
            if self.denominator_mode == "sos":
                factor = self.denominator_factor.to(xc.dtype)
                q = den.sos_denominator(
                    m[..., : self._basis_size], factor, self.denominator_lower_bound
                )
            else:
                q = nn.functional.linear(m[..., : self._den_size], self.denominator.to(xc.dtype))
            return (p / q).to(result_dtype(x))

    def numerator_coefficients(self) -> Tensor:
        """``(out_features, M_p)``: row i holds p_i over ``monomial_exponents(in, num_degree)``."""
        return self.numerator.clone()

    def denominator_coefficients(self) -> Tensor:
        """``(out_features, M_q)``: row i holds the expanded q_i over
        ``monomial_exponents(in_features, den_degree)``."""
        if self.denominator_mode == "free":
            return self.denominator.clone()
        gram = self.denominator_gram()
        matrix = den.product_matrix(self.in_features, self.den_degree // 2).to(gram.device)
        return den.gram_to_coefficients(gram, matrix, self.denominator_lower_bound)

    def denominator_gram(self) -> Tensor:
        """``(out, M_h, M_h)``: ``G_i = L_i L_iᵀ``, so ``q_i = ε + m(x)ᵀ G_i m(x)`` ("sos")."""
        if self.denominator_mode != "sos":
            raise ValueError(f"{type(self).__name__}: denominator_gram needs denominator='sos'")
        factor = self.denominator_factor
        return factor @ factor.transpose(-1, -2)

    @torch.no_grad()
    def load_coefficients(self, numerator, denominator=None, denominator_gram=None) -> None:
        """Set the polynomials (arrays or tensors, any float dtype), checked before any change.

        ``numerator`` is ``(out, M_p)``. ``"free"``: ``denominator`` ``(out, M_q)`` raw.
        ``"sos"``: ``denominator_gram`` ``(out, M_h, M_h)``, symmetric PSD, meaning
        ``q_i = ε + m(x)ᵀ G_i m(x)``; it is factored by an eigendecomposition (eigenvalues
        down to ``-1e-8·max(1, max|G|)`` are clipped to 0, more negative ones raise). Raw
        coefficients are then only accepted beside it, as a consistency check.
        Reading back gives what was loaded, up to rounding.
        """
        owner = f"{type(self).__name__}.load_coefficients"
        num = as_float64(numerator, owner, "numerator", (self.out_features, self._num_size))
        value = den.parse_denominator(
            owner,
            self.denominator_mode,
            denominator,
            denominator_gram,
            (self.out_features, self._den_size),
            self.in_features,
            self.den_degree,
            self.denominator_lower_bound,
        )
        self.numerator.copy_(num)
        target = self.denominator_factor if self.denominator_mode == "sos" else self.denominator
        target.copy_(value)

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, "
            f"num_degree={self.num_degree}, den_degree={self.den_degree}, "
            f"denominator={self.denominator_mode!r}, "
            f"denominator_lower_bound={self.denominator_lower_bound}"
        )
