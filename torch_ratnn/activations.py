"""Activation modules: the paper's Rtanh, Rsig, IReLU and two trainable rational units.

All act elementwise on inputs of any shape (the per-channel variants on the last
dimension), on any device and dtype (float16/bfloat16 are computed in float32), under
``torch.compile``, ``torch.func`` and ONNX export.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from torch_ratnn import functional as F
from torch_ratnn._checks import check_features
from torch_ratnn._denominators import check_den_degree, gram_to_coefficients, product_matrix
from torch_ratnn.init import Init, pade_fit, rational_fit

__all__ = ["Rtanh", "Rsig", "IReLU", "PadeActivation", "RationalActivation"]


class Rtanh(nn.Module):
    """``Rtanh(x) = 4x / (x² + 4)`` (section "Rational Approximation of Tanh"); drop-in for
    ``nn.Tanh``. Close to tanh only near 0 (``|Rtanh − tanh| < 0.05`` for ``|x| < 1``):
    it peaks at 1 at ``x = 2`` and decays to 0. Semi-algebraic: ``φ(x² + 4) − 4x = 0``.
    """

    def forward(self, x: Tensor) -> Tensor:
        return F.rtanh(x)


class Rsig(nn.Module):
    """``Rsig(x) = (x + 4)² / (2(x² + 16))`` (section "Rational Approximation of Sigmoid");
    drop-in for ``nn.Sigmoid``. It peaks at 1 at ``x = 4`` and tends to 1/2 for ``|x| → ∞``.
    Semi-algebraic: ``2(x² + 16)φ − (x + 4)² = 0``.
    """

    def forward(self, x: Tensor) -> Tensor:
        return F.rsig(x)


class IReLU(nn.Module):
    """``IReLU(x) = sqrt(x² + 1) + x − 1`` (section "Irrational Approximation of ReLU");
    drop-in for ``nn.ReLU``. It tends to ``2x − 1`` for large x and to −1 for very negative
    x. Semi-algebraic: ``φ − y − x + 1 = 0, y² − x² − 1 = 0, y ≥ 0``.
    """

    def forward(self, x: Tensor) -> Tensor:
        return F.irelu(x)


def _init_name(init: Init) -> str:
    return init if isinstance(init, str) else getattr(init, "__name__", type(init).__name__)


def _check_degrees(owner: str, num_degree: int, den_degree: int) -> None:
    for name, value in (("num_degree", num_degree), ("den_degree", den_degree)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{owner}: {name} must be a non-negative int, got {value!r}")


def _per_channel(owner: str, coefficients: Tensor, num_channels: int | None) -> Tensor:
    if num_channels is None:
        return coefficients.clone()
    if not isinstance(num_channels, int) or isinstance(num_channels, bool) or num_channels < 1:
        raise ValueError(
            f"{owner}: num_channels must be None or a positive int, got {num_channels!r}"
        )
    return coefficients.expand(num_channels, *coefficients.shape).clone()


class PadeActivation(nn.Module):
    """Padé activation unit ``P(x) / (1 + |Q(x)|)`` with trainable coefficients.

    The paper's form (section "Rational Neural Networks", after Molina et al.):
    ``P(x) = Σ_{i≤m} a_i x^i``, ``Q(x) = Σ_{j≤n} b_j x^j`` (``b_0`` included). Parameters
    ``numerator`` (m+1,) and ``denominator`` (n+1,), ascending, or ``(num_channels, ·)``
    for one unit per channel of the last dimension. The denominator is ``≥ 1``
    everywhere (``denominator_lower_bound = 1.0``).

    ``init`` is fitted by least squares on ``interval`` (see :mod:`torch_ratnn.init`);
    maximum errors of the default degrees (5, 4) on (−3, 3): relu 2.7e-2,
    leaky_relu 2.7e-2, tanh 3.5e-6, sigmoid 4.8e-9, identity 1e-15 (tested).
    """

    denominator_lower_bound: float = 1.0

    def __init__(
        self,
        num_degree: int = 5,
        den_degree: int = 4,
        init: Init = "leaky_relu",
        interval: tuple[float, float] = (-3.0, 3.0),
        num_channels: int | None = None,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        _check_degrees(type(self).__name__, num_degree, den_degree)
        self.num_degree, self.den_degree = num_degree, den_degree
        self.init, self.interval = _init_name(init), (float(interval[0]), float(interval[1]))
        self.num_channels = num_channels
        a, b = pade_fit(init, num_degree, den_degree, self.interval)
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self.numerator = nn.Parameter(
            _per_channel(type(self).__name__, a, num_channels).to(**factory)
        )
        self.denominator = nn.Parameter(
            _per_channel(type(self).__name__, b, num_channels).to(**factory)
        )

    def forward(self, x: Tensor) -> Tensor:
        if self.num_channels is not None:
            check_features(x, self.num_channels, type(self).__name__, "channels")
        return F.pade(x, self.numerator, self.denominator)

    def numerator_coefficients(self) -> Tensor:
        """``(a_0, …, a_m)`` (per channel: ``(C, m+1)``), ascending; differentiable."""
        return self.numerator.clone()

    def denominator_coefficients(self) -> Tensor:
        """``(b_0, …, b_n)`` of Q (the denominator is ``1 + |Q|``), ascending."""
        return self.denominator.clone()

    def extra_repr(self) -> str:
        return (
            f"num_degree={self.num_degree}, den_degree={self.den_degree}, init={self.init!r}, "
            f"interval={self.interval}, num_channels={self.num_channels}"
        )


class RationalActivation(nn.Module):
    """Rational activation ``P(x) / Q(x)`` (eq. simplerationalAF, Boullé et al.) whose
    denominator cannot vanish.

    ``Q(x) = ε + ‖Lᵀ(1, x, …, x^{n/2})‖²`` with a trainable square ``L``: a constant plus a
    sum of squares, so ``Q ≥ ε = denominator_lower_bound`` for every real x, by
    construction, also during training (and in floating point: the kernel evaluates
    ``max(Q, ε)``). ``den_degree`` must therefore be even; an odd-degree real polynomial
    always has a real root. Parameters: ``numerator`` (m+1,) and ``denominator_factor``
    ``L`` (n/2+1, n/2+1), or with a leading ``num_channels`` dimension (one unit per channel
    of the last dimension). :meth:`denominator_coefficients` gives the expanded Q.

    ``init`` is fitted by least squares on ``interval`` (see :mod:`torch_ratnn.init`);
    maximum errors of the default degrees (3, 2) on (−3, 3) with ε = 0.01: relu 1.24e-1,
    leaky_relu 1.23e-1, tanh 3.6e-3, sigmoid 7.5e-5, identity 1e-15 (tested).
    """

    def __init__(
        self,
        num_degree: int = 3,
        den_degree: int = 2,
        init: Init = "relu",
        interval: tuple[float, float] = (-3.0, 3.0),
        num_channels: int | None = None,
        *,
        denominator_lower_bound: float = 0.01,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        owner = type(self).__name__
        _check_degrees(owner, num_degree, den_degree)
        self.half_degree = check_den_degree(owner, den_degree)
        if not denominator_lower_bound > 0:
            raise ValueError(f"{owner}: denominator_lower_bound must be > 0")
        self.num_degree, self.den_degree = num_degree, den_degree
        self.init, self.interval = _init_name(init), (float(interval[0]), float(interval[1]))
        self.num_channels = num_channels
        self.denominator_lower_bound = float(denominator_lower_bound)
        a, factor = rational_fit(
            init, num_degree, den_degree, self.interval, self.denominator_lower_bound
        )
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self.numerator = nn.Parameter(_per_channel(owner, a, num_channels).to(**factory))
        self.denominator_factor = nn.Parameter(
            _per_channel(owner, factor, num_channels).to(**factory)
        )
        matrix = product_matrix(1, self.half_degree).to(**factory)
        self.register_buffer("_product_matrix", matrix, persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        if self.num_channels is not None:
            check_features(x, self.num_channels, type(self).__name__, "channels")
        return F.rational(
            x,
            self.numerator,
            self.denominator_coefficients(),
            denominator_floor=self.denominator_lower_bound,
        )

    def numerator_coefficients(self) -> Tensor:
        """``(a_0, …, a_m)`` (per channel: ``(C, m+1)``), ascending; differentiable."""
        return self.numerator.clone()

    def denominator_coefficients(self) -> Tensor:
        """Expanded ``(b_0, …, b_n)`` of ``Q = ε + ‖Lᵀ v(x)‖²``, ascending; differentiable."""
        factor = self.denominator_factor
        gram = factor @ factor.transpose(-1, -2)
        return gram_to_coefficients(gram, self._product_matrix, self.denominator_lower_bound)

    def extra_repr(self) -> str:
        return (
            f"num_degree={self.num_degree}, den_degree={self.den_degree}, init={self.init!r}, "
            f"interval={self.interval}, num_channels={self.num_channels}, "
            f"denominator_lower_bound={self.denominator_lower_bound}"
        )
