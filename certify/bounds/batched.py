"""Batched first-order interval enclosures: a function's values *and* its gradient over many
boxes at once, for the cell-by-cell proofs of a region of attraction (docs/certify.md,
"Refinement").

An :class:`Enclosure` over N boxes holds, per box, an interval of the value and an interval
of every partial derivative with respect to the n box coordinates (forward mode). With the
value at the box's centre c, the mean-value form

    f(z) ∈ f(c) + Σᵢ [∂ᵢf](box) · (zᵢ − cᵢ)

bounds f on the box with an error that shrinks like the square of the box width, where
plain interval arithmetic shrinks only linearly (:meth:`Enclosure.upper`).

Soundness: every value and derivative of the exact-arithmetic function (float64 weights and
inputs read as exact numbers) on the box lies in the intervals. Each float operation is
rounded outward by one ulp (``np.nextafter``; a lower bound that overflowed, NaN or +inf,
becomes −inf, an upper one +inf); matrix products use the centre-radius form
with an a priori bound of their rounding; tanh, sigmoid and the rational activations'
libm/float evaluations are widened by ``_SLACK`` (far above their few-ulp error). At a kink
(ReLU, saturation) the derivative's interval is the hull of the one-sided derivatives, which
contains every difference quotient on a segment through it, so the mean-value form still
holds (the function is Lipschitz and piecewise smooth).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from torch import nn

from certify.bounds.interval import as_numpy, batchnorm_affine
from certify.bounds.model import check_finite, flatten
from certify.bounds.rules.table import rule_for

__all__ = ["Enclosure", "network_enclosure"]

_EPS = 2.0 ** -52
_TINY = 1e-300
_SLACK = 1e-13


def dn(x: np.ndarray) -> np.ndarray:
    """One ulp down. A lower bound that is NaN (inf − inf, inf·0) or +inf overflowed past
    the float range, where round-to-nearest lost it (``m·w − r`` with ``m·w`` = inf): −inf."""
    y = np.nextafter(x, -np.inf)
    y[~(x < np.inf)] = -np.inf
    return y


def up(x: np.ndarray) -> np.ndarray:
    """One ulp up; an upper bound that is NaN or −inf: +inf."""
    y = np.nextafter(x, np.inf)
    y[~(x > -np.inf)] = np.inf
    return y


def imul(alo: np.ndarray, ahi: np.ndarray, blo: np.ndarray, bhi: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """The product of intervals [alo, ahi]·[blo, bhi], rounded outward."""
    p = np.stack(np.broadcast_arrays(alo * blo, alo * bhi, ahi * blo, ahi * bhi))
    return dn(p.min(axis=0)), up(p.max(axis=0))


def _slack(lo: np.ndarray, hi: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi] widened by ``_SLACK·(scale + |value|)`` (libm and short float formulas)."""
    return (dn(lo - _SLACK * (scale + np.abs(lo))), up(hi + _SLACK * (scale + np.abs(hi))))


@dataclass
class Enclosure:
    """Values in [lo, hi] (shape S) and gradients in [glo, ghi] (shape S + (n,)) over N
    boxes (S starts with N); ``glo is None`` for point evaluations (no gradient needed)."""

    lo: np.ndarray
    hi: np.ndarray
    glo: np.ndarray | None = None
    ghi: np.ndarray | None = None

    @classmethod
    def boxes(cls, lo: np.ndarray, hi: np.ndarray, gradient: bool = True) -> Enclosure:
        """The coordinate functions zᵢ on the boxes [lo, hi] (N, n)."""
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        if not gradient:
            return cls(lo.copy(), hi.copy())
        eye = np.broadcast_to(np.eye(lo.shape[1]), lo.shape + (lo.shape[1],)).copy()
        return cls(lo.copy(), hi.copy(), eye, eye.copy())

    def __getitem__(self, i) -> Enclosure:
        """Component ``i`` along the last value axis (``e[..., i]``)."""
        g = None if self.glo is None else (self.glo[..., i, :], self.ghi[..., i, :])
        return Enclosure(self.lo[..., i], self.hi[..., i], *(g or (None, None)))

    @staticmethod
    def stack(parts: list[Enclosure]) -> Enclosure:
        lo = np.stack([p.lo for p in parts], axis=-1)
        hi = np.stack([p.hi for p in parts], axis=-1)
        if parts[0].glo is None:
            return Enclosure(lo, hi)
        return Enclosure(lo, hi, np.stack([p.glo for p in parts], axis=-2),
                         np.stack([p.ghi for p in parts], axis=-2))

    def constant_like(self, lo: float, hi: float) -> Enclosure:
        shape = self.lo.shape
        c = Enclosure(np.full(shape, lo), np.full(shape, hi))
        if self.glo is not None:
            c.glo = np.zeros_like(self.glo)
            c.ghi = np.zeros_like(self.ghi)
        return c

    # ------------------------------------------------------------ arithmetic
    def __add__(self, o: Enclosure) -> Enclosure:
        g = (None, None) if self.glo is None else (dn(self.glo + o.glo), up(self.ghi + o.ghi))
        return Enclosure(dn(self.lo + o.lo), up(self.hi + o.hi), *g)

    def __neg__(self) -> Enclosure:
        g = (None, None) if self.glo is None else (-self.ghi, -self.glo)
        return Enclosure(-self.hi, -self.lo, *g)

    def __sub__(self, o: Enclosure) -> Enclosure:
        return self + (-o)

    def __mul__(self, o: Enclosure) -> Enclosure:
        lo, hi = imul(self.lo, self.hi, o.lo, o.hi)
        if self.glo is None:
            return Enclosure(lo, hi)
        a = imul(self.lo[..., None], self.hi[..., None], o.glo, o.ghi)
        b = imul(o.lo[..., None], o.hi[..., None], self.glo, self.ghi)
        return Enclosure(lo, hi, dn(a[0] + b[0]), up(a[1] + b[1]))

    def chain(self, lo: np.ndarray, hi: np.ndarray, dlo: np.ndarray | None,
              dhi: np.ndarray | None) -> Enclosure:
        """φ(self) given φ's values [lo, hi] and derivative [dlo, dhi] on self's intervals."""
        if self.glo is None:
            return Enclosure(lo, hi)
        g = imul(dlo[..., None], dhi[..., None], self.glo, self.ghi)
        return Enclosure(lo, hi, *g)

    def power(self, k: int) -> Enclosure:
        """self**k for an integer k ≥ 1."""
        if k == 1:
            return self
        if k % 2:
            lo, hi = _ipow(self.lo, self.lo, k)[0], _ipow(self.hi, self.hi, k)[1]
        else:
            a = np.maximum(np.maximum(self.lo, -self.hi), 0.0)
            b = np.maximum(-self.lo, self.hi)
            lo, hi = _ipow(a, a, k)[0], _ipow(b, b, k)[1]
        if self.glo is None:
            return Enclosure(lo, hi)
        d = Enclosure(self.lo, self.hi).power(k - 1)
        dlo, dhi = imul(d.lo, d.hi, np.full_like(d.lo, float(k)), np.full_like(d.lo, float(k)))
        return self.chain(lo, hi, dlo, dhi)

    def sin(self) -> Enclosure:
        lo, hi = _sin(self.lo, self.hi)
        if self.glo is None:
            return Enclosure(lo, hi)
        return self.chain(lo, hi, *_sin(self.lo + np.pi / 2, self.hi + np.pi / 2, shifted=True))

    def cos(self) -> Enclosure:
        lo, hi = _sin(self.lo + np.pi / 2, self.hi + np.pi / 2, shifted=True)
        if self.glo is None:
            return Enclosure(lo, hi)
        slo, shi = _sin(self.lo, self.hi)
        return self.chain(lo, hi, -shi, -slo)

    def exp(self) -> Enclosure:
        lo, hi = _slack(np.exp(self.lo), np.exp(self.hi), 0.0)
        lo = np.maximum(lo, 0.0)
        return self.chain(lo, hi, lo, hi) if self.glo is not None else Enclosure(lo, hi)

    def reciprocal(self) -> Enclosure:
        """1/self, rounded outward, derivative −1/x², where 0 ∉ [lo, hi]; unbounded (±inf,
        so no bound that uses it holds) where the interval reaches 0."""
        ok = (self.lo > 0) | (self.hi < 0)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a, b = 1.0 / self.hi, 1.0 / self.lo
            lo = np.where(ok, dn(np.minimum(a, b)), -np.inf)
            hi = np.where(ok, up(np.maximum(a, b)), np.inf)
            if self.glo is None:
                return Enclosure(lo, hi)
            near = np.minimum(np.abs(self.lo), np.abs(self.hi))
            far = np.maximum(np.abs(self.lo), np.abs(self.hi))
            dlo = np.where(ok, -up(up(1.0 / dn(near * near))), -np.inf)
            dhi = np.where(ok, -dn(dn(1.0 / up(far * far))), np.inf)
            out = self.chain(lo, hi, dlo, dhi)
        out.glo = np.where(np.isnan(out.glo), -np.inf, out.glo)
        out.ghi = np.where(np.isnan(out.ghi), np.inf, out.ghi)
        return out

    def abs(self) -> Enclosure:
        """|self|: exact values, derivative ±1 off zero, [−1, 1] across it."""
        pos, neg = self.lo >= 0, self.hi <= 0
        lo = np.where(pos, self.lo, np.where(neg, -self.hi, 0.0))
        hi = np.maximum(-self.lo, self.hi)
        return self.chain(lo, hi, np.where(pos, 1.0, -1.0), np.where(neg, -1.0, 1.0))

    def clip(self, a: np.ndarray | float, b: np.ndarray | float) -> Enclosure:
        """min(max(self, a), b): exact values, derivative 1 inside, 0 outside, [0, 1] across."""
        lo, hi = np.clip(self.lo, a, b), np.clip(self.hi, a, b)
        inside = (self.lo > a) & (self.hi < b)
        outside = (self.hi < a) | (self.lo > b)
        return self.chain(lo, hi, np.where(inside, 1.0, 0.0), np.where(outside, 0.0, 1.0))

    # ------------------------------------------------------------ bounds on the boxes
    def upper(self, centre: Enclosure, radius: np.ndarray) -> np.ndarray:
        """An upper bound of the function on each box: the least of the interval bound and
        the mean-value form f(c) + Σᵢ max(|∂ᵢf|)·rᵢ (``centre``: the point enclosure at the
        centres c, ``radius`` (N, n) ≥ the half widths)."""
        g = np.maximum(np.abs(self.glo), np.abs(self.ghi))
        mv = up(centre.hi + up(np.sum(up(g * radius), axis=-1) * (1 + 4 * _EPS)))
        return np.fmin(np.minimum(self.hi, mv), np.inf)  # NaN (nothing known): +inf

    def lower(self, centre: Enclosure, radius: np.ndarray) -> np.ndarray:
        g = np.maximum(np.abs(self.glo), np.abs(self.ghi))
        mv = dn(centre.lo - up(np.sum(up(g * radius), axis=-1) * (1 + 4 * _EPS)))
        return np.fmax(np.maximum(self.lo, mv), -np.inf)


def _ipow(lo: np.ndarray, hi: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    rlo, rhi = lo, hi
    for _ in range(k - 1):
        rlo, rhi = imul(rlo, rhi, lo, hi)
    return rlo, rhi


def _sin(lo: np.ndarray, hi: np.ndarray, shifted: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """sin on [lo, hi]: the endpoint values, and ±1 where a maximum π/2 + 2kπ or minimum
    −π/2 + 2kπ may lie inside (tested with a margin, so float π errs towards ±1).
    ``shifted``: the arguments carry the rounding of an added π/2 (cos x = sin(x + π/2))."""
    if shifted:
        lo, hi = dn(lo - 1e-15 * (1 + np.abs(lo))), up(hi + 1e-15 * (1 + np.abs(hi)))
    a, b = np.sin(lo), np.sin(hi)
    vlo, vhi = _slack(np.minimum(a, b), np.maximum(a, b), 1.0)
    two_pi = 2 * np.pi
    margin = 1e-9 * (1 + np.abs(lo) + np.abs(hi))
    kmax = np.ceil((lo - np.pi / 2 - margin) / two_pi)
    has_max = np.pi / 2 + kmax * two_pi <= hi + margin
    kmin = np.ceil((lo + np.pi / 2 - margin) / two_pi)
    has_min = -np.pi / 2 + kmin * two_pi <= hi + margin
    wide = (hi - lo) >= two_pi
    vhi = np.where(has_max | wide, 1.0, np.minimum(vhi, 1.0))
    vlo = np.where(has_min | wide, -1.0, np.maximum(vlo, -1.0))
    return vlo, vhi


# ---------------------------------------------------------------- networks


def _affine(lo: np.ndarray, hi: np.ndarray, w: np.ndarray, b: np.ndarray | None
            ) -> tuple[np.ndarray, np.ndarray]:
    """x ↦ W x + b on boxes along the last axis, centre-radius form with the a priori bound
    (k + 4)·2⁻⁵²·(|W|(|m| + r) + |b|) of the float rounding (k the inner dimension)."""
    m = 0.5 * (lo + hi)
    r = up(np.maximum(hi - m, m - lo))
    aw = np.abs(w)
    ym = m @ w.T
    yr = r @ aw.T
    scale = (np.abs(m) + r) @ aw.T
    if b is not None:
        ym = ym + b
        scale = scale + np.abs(b)
    err = (w.shape[1] + 4) * _EPS * scale + _TINY
    rad = up(yr + err)
    return dn(ym - rad), up(ym + rad)


def _linear(e: Enclosure, w: np.ndarray, b: np.ndarray | None) -> Enclosure:
    lo, hi = _affine(e.lo, e.hi, w, b)
    if e.glo is None:
        return Enclosure(lo, hi)
    glo, ghi = _affine(np.swapaxes(e.glo, -1, -2), np.swapaxes(e.ghi, -1, -2), w, None)
    return Enclosure(lo, hi, np.swapaxes(glo, -1, -2), np.swapaxes(ghi, -1, -2))


def _even_derivative(lo: np.ndarray, hi: np.ndarray, d: Callable[[np.ndarray], np.ndarray]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Range of an even derivative d(x) that decreases in |x| (tanh', σ')."""
    near = np.maximum(np.maximum(lo, -hi), 0.0)
    far = np.maximum(-lo, hi)
    return _slack(d(far), d(near))


def _tanh(e: Enclosure) -> Enclosure:
    lo, hi = _slack(np.tanh(e.lo), np.tanh(e.hi))
    lo, hi = np.maximum(lo, -1.0), np.minimum(hi, 1.0)
    if e.glo is None:
        return Enclosure(lo, hi)
    dlo, dhi = _even_derivative(e.lo, e.hi, lambda x: 1.0 - np.tanh(x) ** 2)
    return e.chain(lo, hi, np.maximum(dlo, 0.0), np.minimum(dhi, 1.0))


def _logistic(v: np.ndarray) -> np.ndarray:
    z = np.exp(-np.abs(v))
    return np.where(v >= 0, 1 / (1 + z), z / (1 + z))


def _sigmoid(e: Enclosure) -> Enclosure:
    lo, hi = _slack(_logistic(e.lo), _logistic(e.hi))
    if e.glo is None:
        return Enclosure(lo, hi)
    dlo, dhi = _even_derivative(e.lo, e.hi, lambda x: _logistic(x) * (1 - _logistic(x)))
    return e.chain(lo, hi, np.maximum(dlo, 0.0), np.minimum(dhi, 0.25))


def _rtanh(e: Enclosure) -> Enclosure:
    """4x/(x² + 4): increasing on [−2, 2] (extremes ±1 there), decreasing outside; its
    derivative (16 − 4s)/(s + 4)², s = x², decreases on s ∈ [0, 12] and increases after."""
    f = lambda x: 4 * x / (x * x + 4)  # noqa: E731
    a, b = f(e.lo), f(e.hi)
    lo, hi = _slack(np.minimum(a, b), np.maximum(a, b))
    hi = np.where((e.lo <= 2) & (e.hi >= 2), 1.0, np.minimum(hi, 1.0))
    lo = np.where((e.lo <= -2) & (e.hi >= -2), -1.0, np.maximum(lo, -1.0))
    if e.glo is None:
        return Enclosure(lo, hi)
    s_lo = np.maximum(np.maximum(e.lo, -e.hi), 0.0) ** 2
    s_hi = np.maximum(-e.lo, e.hi) ** 2
    d = lambda s: (16 - 4 * s) / (s + 4) ** 2  # noqa: E731
    d1, d2 = d(s_lo), d(s_hi)
    dlo, dhi = _slack(np.minimum(d1, d2), np.maximum(d1, d2))
    dlo = np.where((s_lo <= 12.0 * (1 + 1e-9)) & (s_hi >= 12.0 * (1 - 1e-9)), -0.125, dlo)
    return e.chain(lo, hi, np.maximum(dlo, -0.125), np.minimum(dhi, 1.0))


def _relu(e: Enclosure, slope: float = 0.0) -> Enclosure:
    """v (v ≥ 0), slope·v (v < 0) for any slope: the range is the hull of the values at the
    ends and, across 0, at 0 (not monotone for a negative slope); the derivative's the hull
    of 1 and the slope across the kink."""
    f = lambda x: np.where(x >= 0, x, slope * x if slope else 0.0)  # noqa: E731 (0·−inf)
    a, b = f(e.lo), f(e.hi)
    across = (e.lo < 0) & (e.hi > 0)
    lo = np.where(across, np.minimum(np.minimum(a, b), 0.0), np.minimum(a, b))
    hi = np.where(across, np.maximum(np.maximum(a, b), 0.0), np.maximum(a, b))
    if slope not in (0.0, 1.0):
        lo, hi = dn(lo), up(hi)
    pos, neg = e.lo > 0, e.hi < 0
    s_lo, s_hi = min(slope, 1.0), max(slope, 1.0)
    dlo = np.where(pos, 1.0, np.where(neg, slope, s_lo))
    dhi = np.where(pos, 1.0, np.where(neg, slope, s_hi))
    return e.chain(lo, hi, dlo, dhi)


# ---------------------------------------------------------------- the enclosure rules
# ``rule(module, e)``: the enclosure of the module's output given its input's ``e``; the
# module's configuration is checked by its rule (:mod:`certify.bounds.rules`) before.


def linear_rule(m: nn.Linear, e: Enclosure) -> Enclosure:
    return _linear(e, as_numpy(m.weight.detach()),
                   None if m.bias is None else as_numpy(m.bias.detach()))


def batchnorm_rule(m: nn.BatchNorm1d, e: Enclosure) -> Enclosure:
    s, t = batchnorm_affine(m)
    return _linear(e, np.diag(s), t)


def identity_rule(m: nn.Module, e: Enclosure) -> Enclosure:
    return e


def tanh_rule(m: nn.Module, e: Enclosure) -> Enclosure:
    return _tanh(e)


def sigmoid_rule(m: nn.Module, e: Enclosure) -> Enclosure:
    return _sigmoid(e)


def rtanh_rule(m: nn.Module, e: Enclosure) -> Enclosure:
    return _rtanh(e)


def relu_rule(m: nn.Module, e: Enclosure) -> Enclosure:
    return _relu(e)


def leaky_relu_rule(m: nn.LeakyReLU, e: Enclosure) -> Enclosure:
    return _relu(e, float(m.negative_slope))


def hardtanh_rule(m: nn.Hardtanh, e: Enclosure) -> Enclosure:
    return e.clip(float(m.min_val), float(m.max_val))


def network_enclosure(model: nn.Module, x: Enclosure, root: str = "model") -> Enclosure:
    """The enclosure of ``model``'s output (shape (N, outputs)) given its input's ``x``, by
    each module's ``"enclosure"`` rule (:mod:`certify.bounds.rules`); a module without one,
    or in a configuration none bounds (training mode), raises
    :class:`~certify.errors.UnsupportedModuleError` naming it before any work."""
    steps = [(position, m, rule_for(position, m, "enclosure")) for position, m in
             flatten(model, root)]
    for position, m, _ in steps:
        check_finite(position, m)
    e = x
    for _, m, fn in steps:
        e = fn(m, e)
    return e
