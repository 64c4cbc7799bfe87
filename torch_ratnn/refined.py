"""The refined rational neural-network controller, eq. (modifitedrationalNNcont)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn

from torch_ratnn import _denominators as den
from torch_ratnn._checks import as_float64, check_features
from torch_ratnn._dtype import compute, full_precision, result_dtype
from torch_ratnn.monomials import evaluate_monomials, exponent_tensor, n_monomials

__all__ = ["RefinedRationalController"]


class RefinedRationalController(nn.Module):
    """State feedback ``u = π(z)`` of eq. (modifitedrationalNNcont), for ``k = 0..ℓ``::

        y^0 = z
        x_i^{k+1} = Σ_j p_ij^k(y^k) y_j^k / q_i^k(z)      (k < ℓ)
        y^{k+1}  = x^{k+1} + 1
        u_i      = (Σ_j p_ij^ℓ(y^ℓ) y_j^ℓ / q_i^ℓ(z)) · Σ_m z_m²

    ``p_ij^k`` is a polynomial of degree ``num_degree`` over the ``n_k`` variables
    ``y^k`` (full basis, shared graded-lex order), ``q_i^k`` one of degree ``den_degree``
    over the ``n_z`` states. ``hidden`` is an int (one hidden layer) or the widths
    ``n_1..n_ℓ``; ``layer_sizes = [n_z, n_1, …, n_ℓ, n_u]``. Input ``(..., n_states)``,
    output ``(..., n_inputs)``. (The paper indexes ``y_i^{k+1}`` by ``i ≤ n_k`` and ``u_i``
    by ``i ≤ n_z``; we read ``n_{k+1}`` and ``n_u``.)

    Denominators as in :class:`~torch_ratnn.RationalLayer`: ``"sos"`` gives
    ``q_i^k(z) = ε + m(z)ᵀ L L ᵀ m(z) ≥ ε`` by construction (even ``den_degree``),
    ``"free"`` raw coefficients whose sign is the user's responsibility.

    The paper's 1-D example (``x_1 = (λ z⁴ + λ' z²)/(γ z² + γ')``,
    ``u = (λ'' y² + λ''' y) z / (…)``) uses a sparser basis than the equation and
    multiplies the output by ``z``, not ``z²``; this module follows the equation: full
    bases and the factor ``Σ_m z_m²``, so that ``u(0) = 0``.
    """

    def __init__(
        self,
        n_states: int,
        n_inputs: int,
        hidden: int | Sequence[int],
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
        widths = [hidden] if isinstance(hidden, int) else list(hidden)
        sizes = [n_states, *widths, n_inputs]
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes):
            raise ValueError(
                f"{owner}: n_states, n_inputs and the hidden widths must be positive ints, "
                f"got layer sizes {sizes}"
            )
        for name, value in (("num_degree", num_degree), ("den_degree", den_degree)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{owner}: {name} must be a non-negative int, got {value!r}")
        den.check_mode(owner, denominator, den_degree)
        if denominator == "sos" and not denominator_lower_bound > 0:
            raise ValueError(f"{owner}: denominator_lower_bound must be > 0")
        self.layer_sizes = sizes
        self.num_degree, self.den_degree = num_degree, den_degree
        self.denominator_mode = denominator
        self.denominator_lower_bound = (
            float(denominator_lower_bound) if denominator == "sos" else None
        )
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        outputs = sizes[1:]
        self.numerators = nn.ParameterList()
        for k, (n_in, n_out) in enumerate(zip(sizes[:-1], outputs, strict=True)):
            size = n_monomials(n_in, num_degree)
            bound = 1.0 / math.sqrt(n_in * size)
            weight = torch.empty(n_out, n_in, size, **factory).uniform_(-bound, bound)
            self.numerators.append(nn.Parameter(weight))
            exponents = exponent_tensor(n_in, num_degree).to(device=device)
            self.register_buffer(f"_exponents{k}", exponents, persistent=False)
        self._den_size = n_monomials(n_states, den_degree)
        if denominator == "sos":
            half = den_degree // 2
            self._basis_size = n_monomials(n_states, half)
            self.denominator_factors = nn.ParameterList(
                nn.Parameter(den.initial_factor(n, self._basis_size).to(**factory)) for n in outputs
            )
            basis_degree = half
        else:
            self.denominators = nn.ParameterList()
            for n in outputs:
                coefficients = torch.zeros(n, self._den_size, **factory)
                coefficients[:, 0] = 1.0
                self.denominators.append(nn.Parameter(coefficients))
            basis_degree = den_degree
        self._z_degree = basis_degree
        z_exponents = exponent_tensor(n_states, basis_degree).to(device=device)
        self.register_buffer("_z_exponents", z_exponents, persistent=False)

    def _denominators(self, z: Tensor) -> list[Tensor]:
        """All ``q_i^k(z)``, one ``(..., n_{k+1})`` tensor per layer, from one basis evaluation."""
        m = evaluate_monomials(z, self._z_exponents, self._z_degree)
        if self.denominator_mode == "sos":
            factor = torch.cat(list(self.denominator_factors)).to(z.dtype)
            q = den.sos_denominator(m, factor, self.denominator_lower_bound)
        else:
            q = nn.functional.linear(m, torch.cat(list(self.denominators)).to(z.dtype))
        return list(q.split(self.layer_sizes[1:], dim=-1))

    def forward(self, z: Tensor) -> Tensor:
        check_features(z, self.layer_sizes[0], type(self).__name__, "states")
        zc = compute(z)
        with full_precision(zc):
            y, last = zc, len(self.numerators) - 1  # y^0 = z
            layers = zip(self.numerators, self._denominators(zc), strict=True)
            for k, (weight, q) in enumerate(layers):
                m = evaluate_monomials(y, getattr(self, f"_exponents{k}"), self.num_degree)
                features = (y.unsqueeze(-1) * m.unsqueeze(-2)).flatten(-2)  # y_j m_α(y)
                x = nn.functional.linear(features, weight.to(zc.dtype).flatten(1)) / q
                if k < last:
                    y = x + 1.0  # y^{k+1} = x^{k+1} + 1
            u = x * zc.square().sum(-1, keepdim=True)
        return u.to(result_dtype(z))

    def coefficients(self) -> list[dict[str, Tensor]]:
        """Per layer k = 0..ℓ: ``"numerator"`` ``(n_{k+1}, n_k, M_p)``, the coefficients of
        ``p_ij^k`` over ``monomial_exponents(n_k, num_degree)``; ``"denominator"``
        ``(n_{k+1}, M_q)``, the expanded ``q_i^k`` over ``monomial_exponents(n_z, den_degree)``;
        in ``"sos"`` mode also ``"denominator_gram"`` ``(n_{k+1}, M_h, M_h)``. Differentiable.
        """
        out = []
        if self.denominator_mode == "sos":
            matrix = den.product_matrix(self.layer_sizes[0], self.den_degree // 2)
        for k, weight in enumerate(self.numerators):
            block = {"numerator": weight.clone()}
            if self.denominator_mode == "sos":
                factor = self.denominator_factors[k]
                gram = factor @ factor.transpose(-1, -2)
                block["denominator"] = den.gram_to_coefficients(
                    gram, matrix.to(gram.device), self.denominator_lower_bound
                )
                block["denominator_gram"] = gram
            else:
                block["denominator"] = self.denominators[k].clone()
            out.append(block)
        return out

    @torch.no_grad()
    def load_coefficients(self, layers: Sequence[Mapping[str, object]]) -> None:
        """Set every layer from dicts as :meth:`coefficients` returns (arrays or tensors).

        ``"free"``: ``"numerator"`` and ``"denominator"``. ``"sos"``: ``"numerator"`` and
        ``"denominator_gram"`` (PSD, ``q = ε + m(z)ᵀ G m(z)``; a ``"denominator"`` beside
        it must agree with it), with the rules of :meth:`RationalLayer.load_coefficients`.
        Everything is checked before anything changes.
        """
        owner = f"{type(self).__name__}.load_coefficients"
        if len(layers) != len(self.numerators):
            raise ValueError(f"{owner}: expected {len(self.numerators)} layers, got {len(layers)}")
        values = []
        for k, block in enumerate(layers):
            label = f"{owner} (layer {k})"
            unknown = set(block) - {"numerator", "denominator", "denominator_gram"}
            if unknown:
                raise ValueError(f"{label}: unknown keys {sorted(unknown)}")
            if "numerator" not in block:
                raise ValueError(f"{label}: missing 'numerator'")
            weight = self.numerators[k]
            num = as_float64(block["numerator"], label, "numerator", tuple(weight.shape))
            denominator = den.parse_denominator(
                label,
                self.denominator_mode,
                block.get("denominator"),
                block.get("denominator_gram"),
                (weight.shape[0], self._den_size),
                self.layer_sizes[0],
                self.den_degree,
                self.denominator_lower_bound,
            )
            values.append((num, denominator))
        targets = self.denominator_factors if self.denominator_mode == "sos" else self.denominators
        for weight, target, (num, denominator) in zip(
            self.numerators, targets, values, strict=True
        ):
            weight.copy_(num)
            target.copy_(denominator)

    def extra_repr(self) -> str:
        return (
            f"layer_sizes={self.layer_sizes}, num_degree={self.num_degree}, "
            f"den_degree={self.den_degree}, denominator={self.denominator_mode!r}, "
            f"denominator_lower_bound={self.denominator_lower_bound}"
        )
