"""Interval bound propagation (IBP) through the modules that ``certify.export`` encodes.

``interval_bounds(model, input_box)`` returns, for every module of the flattened
``nn.Sequential``, the interval of each neuron before (``pre``) and after (``post``)
the module, plus the intervals of the module's auxiliary variables (``internal``).
They become the boxes of the exported set, which tighten every certificate built
on it (docs/export.md, "Interval bounds").

Soundness: every forward value of the network on the input box, in exact arithmetic of
its float64 parameters, lies in the returned intervals. Affine maps, rational layers and
the refined controller use float interval arithmetic widened by an a priori bound of its
rounding (``1e-12·scale·(terms + 1)``, ``scale`` the magnitude of the values involved,
plus the smallest normal float); ReLU, saturation and LeakyReLU are exact; tanh and
sigmoid are monotone (endpoints, widened by ``1e-12·scale`` for the libm error); Rtanh,
Rsig, IReLU, Padé and rational activations are enclosed rigorously by
:mod:`certify.bounds.rigorous` (exact rationals and outward-rounded interval arithmetic, no
point evaluation), then widened by ``1e-12·(1 + |value|)`` so that torch's own float64
values of well-conditioned units lie inside too.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.model import (
    Bounder,
    Box,
    LayerBounds,
    check_features,
    check_finite,
    describe,
    flatten,
    input_box,
    widen,
)
from certify.bounds.rigorous import (
    abs_poly_range,
    clamped_ratio_range,
    pade_range,
    polynomial_range,
    rational_range,
    round_down,
    round_up,
    sqrt_enclosure,
)
from certify.bounds.rules.table import rule_for
from certify.errors import (
    InvalidParameterError,
    UnsupportedModuleError,
)
from torch_ratnn import (
    IReLU,
    PadeActivation,
    RationalActivation,
    RationalLayer,
    RefinedRationalController,
    Rsig,
    Rtanh,
)
from torch_ratnn.monomials import monomial_exponents

__all__ = [
    "BUILTIN_BOUNDERS",
    "affine_bounds",
    "as_numpy",
    "batchnorm_affine",
    "denominator_bounds",
    "flatten",
    "interval_bounds",
    "interval_step",
    "monomial_bounds",
    "per_feature",
    "polynomial_bounds",
    "widen",
]

# --------------------------------------------------------------------------- propagation


def interval_bounds(model: nn.Module, input_box_spec: Any) -> list[LayerBounds]:
    """Propagate the input box through ``model`` (an ``nn.Sequential``, possibly nested, or
    one supported module); one :class:`LayerBounds` per flattened module, in order.

    ``input_box_spec`` is anything :func:`input_box` accepts. Raises
    :class:`UnsupportedModuleError`, :class:`InvalidParameterError` (NaN/inf parameters) or
    :class:`DimensionError` (feature counts that do not chain), each naming the module."""
    _, lo, hi = input_box(input_box_spec)
    modules = flatten(model)
    for position, module in modules:  # unsupported modules fail before any work
        rule_for(position, module, "interval")
    records = []
    for index, (position, module) in enumerate(modules):
        records.append(interval_step(index, position, module, lo, hi))
        lo, hi = records[-1].post
    return records


def interval_step(index: int, position: str, module: nn.Module, lo: np.ndarray,
                  hi: np.ndarray) -> LayerBounds:
    """The :class:`LayerBounds` of one module (flattened ``index`` at ``position``) whose
    inputs lie in ``[lo, hi]``, by its registered bounder; raises as
    :func:`interval_bounds` does."""
    bounder = rule_for(position, module, "interval")
    check_features(position, module, lo.size)
    check_finite(position, module)
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # widen() maps NaN to ±inf
            result = bounder(module, lo, hi)
    except (InvalidParameterError, UnsupportedModuleError) as err:
        raise type(err)(f"{describe(position, module)}: {err}") from None
    post, internal = result if isinstance(result[1], dict) else (result, {})
    post = (np.nan_to_num(np.asarray(post[0], np.float64), nan=-np.inf, posinf=-np.inf,
                          neginf=-np.inf),  # an overflowed end: nothing known (widen)
            np.nan_to_num(np.asarray(post[1], np.float64), nan=np.inf, posinf=np.inf,
                          neginf=np.inf))
    return LayerBounds(index, position, describe(position, module), (lo, hi), post, internal)



# --------------------------------------------------------------------------- arithmetic


def as_numpy(t: torch.Tensor) -> np.ndarray:
    """A tensor as a float64 numpy array (detached, on the CPU)."""
    return t.detach().to(torch.float64).cpu().numpy()


def _overflow_to_inf(fn: Callable) -> Callable:
    """Interval arithmetic may overflow: ±inf is a sound bound, and :func:`widen` turns the
    NaN of inf − inf or inf·0 into ±inf, so numpy's warnings carry no news."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with np.errstate(over="ignore", invalid="ignore"):
            return fn(*args, **kwargs)

    return wrapper


@_overflow_to_inf
def affine_bounds(
    weight: np.ndarray, bias: np.ndarray | None, lo: np.ndarray, hi: np.ndarray
) -> Box:
    """Exact interval image of the box under ``x ↦ W x + b`` (center–radius form), widened."""
    c, r = (lo + hi) / 2, (hi - lo) / 2
    mid = weight @ c + (0.0 if bias is None else bias)
    rad = np.abs(weight) @ r
    scale = np.abs(weight) @ np.maximum(np.abs(lo), np.abs(hi))
    if bias is not None:
        scale = scale + np.abs(bias)
    return widen(mid - rad, mid + rad, scale * (weight.shape[1] + 1))


def _power_bounds(lo: np.ndarray, hi: np.ndarray, e: np.ndarray) -> Box:
    """Exact interval of ``x**e`` (broadcast), ``e`` non-negative integers."""
    plo, phi = lo**e, hi**e
    even = (e % 2 == 0) & (e > 0)
    low = np.where(even, np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(plo, phi)), plo)
    high = np.where(even, np.maximum(plo, phi), phi)
    return low, high


def _mul(a: Box, b: Box) -> Box:
    """Interval product (unwidened)."""
    p = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return p.min(axis=0), p.max(axis=0)


@_overflow_to_inf
def monomial_bounds(exponents: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Box:
    """Intervals of the monomials ``x^β`` (rows β of ``exponents``) over the box."""
    exponents = np.asarray(exponents, dtype=np.int64).reshape(-1, lo.size)
    out_lo = np.ones(exponents.shape[0])
    out_hi = np.ones(exponents.shape[0])
    for j in range(lo.size):
        out_lo, out_hi = _mul((out_lo, out_hi), _power_bounds(lo[j], hi[j], exponents[:, j]))
    return out_lo, out_hi


@_overflow_to_inf
def polynomial_bounds(
    coeffs: np.ndarray, exponents: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> Box:
    """Sound intervals of ``Σ_β c[..., β] x^β`` over the box (interval arithmetic on
    monomials, loose but sound); ``coeffs`` has the monomials on its last axis."""
    mlo, mhi = monomial_bounds(exponents, lo, hi)
    c = np.asarray(coeffs, dtype=np.float64)
    low = np.where(c > 0, c * mlo, np.where(c < 0, c * mhi, 0.0)).sum(axis=-1)
    high = np.where(c > 0, c * mhi, np.where(c < 0, c * mlo, 0.0)).sum(axis=-1)
    size = np.where(c != 0, np.abs(c) * np.maximum(np.abs(mlo), np.abs(mhi)), 0.0)
    scale = size.sum(axis=-1) * (c.shape[-1] + 1)
    return widen(low, high, scale)


@_overflow_to_inf
def _divide(num: Box, den: Box) -> Box:
    """Interval quotient for denominators of one strict sign, widened."""
    q = np.stack([num[0] / den[0], num[0] / den[1], num[1] / den[0], num[1] / den[1]])
    return widen(q.min(axis=0), q.max(axis=0))


def _elementwise(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray,
                 critical: Sequence[float] = ()) -> Box:
    """Bounds of ``f`` on each ``[lo_i, hi_i]`` from the endpoints and the critical points
    (clipped into the interval, so a point outside just repeats an endpoint). The widening
    scale 1 + |f| + |v| covers the absolute rounding error of formulas that cancel, e.g.
    √(v² + 1) + v for very negative v."""
    points = [lo, hi] + [np.clip(c, lo, hi) for c in critical]
    values = np.stack([f(p) for p in points])
    scale = 1 + np.abs(values).max(axis=0) + np.maximum(np.abs(lo), np.abs(hi))
    return widen(values.min(axis=0), values.max(axis=0), scale)


def per_feature(coeffs: torch.Tensor, n: int) -> np.ndarray:
    """Coefficients ``(m+1,)`` or ``(C, m+1)`` as one row per feature, shape ``(n, m+1)``."""
    c = as_numpy(coeffs)
    return np.broadcast_to(c, (n, c.shape[-1])) if c.ndim == 1 else c


# --------------------------------------------------------------------------- bounders


def _linear(m: nn.Linear, lo: np.ndarray, hi: np.ndarray) -> Box:
    return affine_bounds(as_numpy(m.weight), None if m.bias is None else as_numpy(m.bias), lo, hi)


def batchnorm_affine(m: nn.BatchNorm1d) -> tuple[np.ndarray, np.ndarray]:
    """BatchNorm1d in eval mode as ``x ↦ s ⊙ x + t`` (float64). Raises for training mode or
    missing running statistics, where the map depends on the batch."""
    if m.training or m.running_mean is None or m.running_var is None:
        reason = "is in training mode (call model.eval())" if m.training else (
            "has no running statistics (track_running_stats=False)")
        raise UnsupportedModuleError(
            f"nn.BatchNorm1d {reason}: only a BatchNorm1d that uses running statistics is an "
            "affine map with an encoding"
        )
    s = 1.0 / np.sqrt(as_numpy(m.running_var) + m.eps)
    if m.weight is not None:
        s = s * as_numpy(m.weight)
    t = -as_numpy(m.running_mean) * s
    if m.bias is not None:
        t = t + as_numpy(m.bias)
    return s, t


def _batchnorm(m: nn.BatchNorm1d, lo: np.ndarray, hi: np.ndarray) -> Box:
    s, t = batchnorm_affine(m)
    return affine_bounds(np.diag(s), t, lo, hi)


def _identity(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    return lo.copy(), hi.copy()


def _exact_interval(values: list[Fraction]) -> tuple[float, float]:
    return round_down(min(values)), round_up(max(values))


def _leaky_relu(m: nn.LeakyReLU, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, dict[str, Box]]:
    """φ = v (v ≥ 0), α v (v < 0), exactly in rationals and rounded outward; ``aux0``,
    ``aux1`` are the positive and negative parts relu(v), relu(−v)."""
    alpha = Fraction(float(m.negative_slope))

    def f(v: Fraction) -> Fraction:
        return v if v >= 0 else alpha * v

    post = []
    for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
        if not (np.isfinite(a) and np.isfinite(b)):
            post.append((-np.inf, np.inf))
            continue
        pts = [Fraction(a), Fraction(b)] + ([Fraction(0)] if a < 0 < b else [])
        post.append(_exact_interval([f(x) for x in pts]))
    arr = np.array(post, np.float64).reshape(-1, 2)
    aux0 = (np.maximum(lo, 0.0), np.maximum(hi, 0.0))
    aux1 = (np.maximum(-hi, 0.0), np.maximum(-lo, 0.0))
    return (arr[:, 0], arr[:, 1]), {"aux0": aux0, "aux1": aux1}


def _relu(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    return np.maximum(lo, 0.0), np.maximum(hi, 0.0)


def _hardtanh(m: nn.Hardtanh, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, dict[str, Box]]:
    a, b = float(m.min_val), float(m.max_val)
    post = np.clip(lo, a, b), np.clip(hi, a, b)  # exact
    aux0 = widen(np.maximum(lo - a, 0.0), np.maximum(hi - a, 0.0), np.abs(lo) + np.abs(hi) + abs(a))
    aux1 = widen(np.maximum(lo - b, 0.0), np.maximum(hi - b, 0.0), np.abs(lo) + np.abs(hi) + abs(b))
    return post, {"aux0": aux0, "aux1": aux1}


def _within(box: Box, a: float, b: float) -> Box:
    """``box`` intersected with ``[a, b]``, the whole range of the unit (which also holds
    where the widening of a value past the float range left ±inf)."""
    return np.maximum(box[0], a), np.minimum(box[1], b)


def _tanh(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    return _within(_elementwise(np.tanh, lo, hi), -1.0, 1.0)


def _logistic(v: np.ndarray) -> np.ndarray:
    """1/(1 + e^{−v}), accurate to a few ulps relative and without overflow."""
    e = np.exp(-np.abs(v))
    return np.where(v >= 0, 1 / (1 + e), e / (1 + e))


def _sigmoid(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    return _within(_elementwise(_logistic, lo, hi), 0.0, 1.0)


def _rational_unit(p: Sequence[float], q: Sequence[float], critical: Sequence[float],
                   whole: tuple[float, float], lo: np.ndarray, hi: np.ndarray) -> Box:
    """Rigorous bounds of a fixed rational unit ``P/Q`` (Q > 0 on ℝ, range ``whole``) on
    each ``[lo_i, hi_i]``, split at its critical points (:func:`certify.bounds.rigorous.
    rational_range`)."""
    out = [rational_range(p, q, a, b, critical) if np.isfinite(a) and np.isfinite(b) else whole
           for a, b in zip(lo.tolist(), hi.tolist(), strict=True)]
    arr = np.array(out, dtype=np.float64).reshape(-1, 2)
    return _float_slack(*_within((arr[:, 0], arr[:, 1]), *whole))


def _float_slack(lo: np.ndarray, hi: np.ndarray) -> Box:
    """A rigorous box of the exact values, widened by ``1e-12·(1 + |value|)`` so that
    torch's own float64 evaluation of a well-conditioned unit (a few ulps off the exact
    value) lies in it as well. Soundness never rests on this slack."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    big = np.maximum(np.abs(lo), np.abs(hi))  # an infinite end leaves the other's slack alone
    return widen(lo, hi, 1 + np.where(np.isfinite(big), big, np.minimum(np.abs(lo), np.abs(hi))))


def _rtanh(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    """4v/(v² + 4): increasing on [−2, 2], range [−1, 1]."""
    return _rational_unit((0.0, 4.0), (4.0, 0.0, 1.0), (-2.0, 2.0), (-1.0, 1.0), lo, hi)


def _rsig(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    """(v + 4)²/(2(v² + 16)): increasing on [−4, 4], range [0, 1]."""
    return _rational_unit((16.0, 8.0, 1.0), (32.0, 0.0, 2.0), (-4.0, 4.0), (0.0, 1.0), lo, hi)


def _sqrt1(v: float, up: bool) -> Fraction:
    """A rigorous lower (``up=False``) or upper bound of √(v² + 1) at a float ``v``."""
    return sqrt_enclosure(Fraction(v) ** 2 + 1)[int(up)]


def _irelu(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, dict[str, Box]]:
    """IReLU = √(v² + 1) + v − 1 is increasing (range (−1, ∞)); its ``aux`` √(v² + 1) is
    smallest at the least |v|. Square roots are enclosed by exact squaring."""
    post_lo, post_hi, aux_lo, aux_hi = [], [], [], []
    for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
        post_lo.append(round_down(_sqrt1(a, False) + Fraction(a) - 1) if np.isfinite(a)
                       else -1.0)
        post_hi.append(round_up(_sqrt1(b, True) + Fraction(b) - 1) if np.isfinite(b)
                       else np.inf)
        near = 0.0 if a <= 0 <= b else min(abs(a), abs(b))
        far = max(abs(a), abs(b))
        aux_lo.append(round_down(_sqrt1(near, False)))
        aux_hi.append(round_up(_sqrt1(far, True)) if np.isfinite(far) else np.inf)
    post = _float_slack(np.array(post_lo), np.array(post_hi))
    return post, {"aux": _float_slack(np.array(aux_lo), np.array(aux_hi))}


def _pade(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, dict[str, Box]]:
    """P/(1 + |Q|) and |Q| by :func:`certify.bounds.rigorous.pade_range` / ``abs_poly_range``."""
    p = per_feature(m.numerator_coefficients(), lo.size)
    q = per_feature(m.denominator_coefficients(), lo.size)
    post = np.array([pade_range(p[i], q[i], lo[i], hi[i])
                     for i in range(lo.size)]).reshape(-1, 2)
    aux = np.array([abs_poly_range(q[i], lo[i], hi[i]) for i in range(lo.size)]).reshape(-1, 2)
    return _float_slack(post[:, 0], post[:, 1]), {"aux": _float_slack(aux[:, 0], aux[:, 1])}


def _rational_activation(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> tuple[
        Box, dict[str, Box]]:
    """P/max(Q, ε) (what the kernel evaluates) by :func:`certify.bounds.rigorous.
    clamped_ratio_range`; ``internal["den"]`` is the range of Q (the encoding checks
    whether the clamp can be active)."""
    p = per_feature(m.numerator_coefficients(), lo.size)
    q = per_feature(m.denominator_coefficients(), lo.size)
    eps = float(m.denominator_lower_bound)
    post = np.array([clamped_ratio_range(p[i], q[i], eps, lo[i], hi[i])
                     for i in range(lo.size)]).reshape(-1, 2)
    den = np.array([polynomial_range(q[i], lo[i], hi[i])
                    for i in range(lo.size)]).reshape(-1, 2)
    return _float_slack(post[:, 0], post[:, 1]), {"den": (den[:, 0], den[:, 1])}


def denominator_bounds(
    coeffs: np.ndarray, exponents: np.ndarray, lo: np.ndarray, hi: np.ndarray,
    lower: float | None, where: str = "",
) -> Box:
    """Intervals of denominators ``q_i`` over the box, the lower end raised to the known
    lower bound ``lower`` (ε) where given. Raises :class:`InvalidParameterError` when an
    interval contains 0 and no ε is known: the denominator may vanish on the input set."""
    qlo, qhi = polynomial_bounds(coeffs, exponents, lo, hi)
    if lower is not None:
        return np.maximum(qlo, lower), np.maximum(qhi, lower)
    bad = np.flatnonzero((qlo <= 0) & (qhi >= 0))
    if bad.size:
        i = int(bad[0])
        raise InvalidParameterError(
            f"denominator {i}{where} has the interval bound [{qlo[i]:.6g}, {qhi[i]:.6g}] on the "
            "input set and may vanish there; shrink the input set or use a denominator that is "
            "positive by construction (denominator='sos')"
        )
    return qlo, qhi


def _rational_layer(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> Box:
    pc, qc = as_numpy(m.numerator_coefficients()), as_numpy(m.denominator_coefficients())
    num = polynomial_bounds(pc, monomial_exponents(lo.size, m.num_degree), lo, hi)
    den = denominator_bounds(qc, monomial_exponents(lo.size, m.den_degree), lo, hi,
                             m.denominator_lower_bound)
    return _divide(num, den)


def _refined_controller(m: nn.Module, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, dict[str, Box]]:
    """Eq. (modifitedrationalNNcont) by interval arithmetic, layer by layer: the numerators
    Σ_j p_ij(y) y_j over the box of y^k, the denominators q_i(z) over the input box."""
    blocks = m.coefficients()
    q_exp = monomial_exponents(lo.size, m.den_degree)

    def layer(k: int, y: Box) -> tuple[Box, Box]:
        p = polynomial_bounds(as_numpy(blocks[k]["numerator"]),
                              monomial_exponents(y[0].size, m.num_degree), *y)
        terms = _mul(p, (y[0][None, :], y[1][None, :]))  # p_ij(y) y_j, (n_{k+1}, n_k)
        num = widen(terms[0].sum(axis=1), terms[1].sum(axis=1),
                    np.maximum(np.abs(terms[0]), np.abs(terms[1])).sum(axis=1))
        den = denominator_bounds(as_numpy(blocks[k]["denominator"]), q_exp, lo, hi,
                                 m.denominator_lower_bound, f" of layer {k}")
        return num, den

    y: Box = (lo, hi)
    internal: dict[str, Box] = {}
    for k in range(len(blocks) - 1):
        x = _divide(*layer(k, y))
        y = widen(x[0] + 1.0, x[1] + 1.0)
        internal[f"hidden{k + 1}.x"] = x
        internal[f"hidden{k + 1}.y"] = y
    num, den = layer(len(blocks) - 1, y)
    sq = _power_bounds(lo, hi, np.full(lo.size, 2))
    num = widen(*_mul(num, widen(sq[0].sum(), sq[1].sum())))  # times Σ_m z_m²
    return _divide(num, den), internal


BUILTIN_BOUNDERS: dict[type, Bounder] = {
    nn.Linear: _linear,
    nn.Identity: _identity,
    nn.Dropout: _identity,
    nn.Flatten: _identity,
    nn.LeakyReLU: _leaky_relu,
    nn.BatchNorm1d: _batchnorm,
    nn.ReLU: _relu,
    nn.Hardtanh: _hardtanh,
    nn.ReLU6: _hardtanh,
    nn.Tanh: _tanh,
    nn.Sigmoid: _sigmoid,
    Rtanh: _rtanh,
    Rsig: _rsig,
    IReLU: _irelu,
    PadeActivation: _pade,
    RationalActivation: _rational_activation,
    RationalLayer: _rational_layer,
    RefinedRationalController: _refined_controller,
}
"""The interval rules of the built-in modules (their configurations checked by
:mod:`certify.bounds.rules.builtin` before any is called)."""
