"""CROWN-style backward linear bounds (Zhang et al. 2018, "Efficient neural network
robustness certification with general activation functions").

``linear_bounds(model, input_box)`` returns the same :class:`~certify.bounds.model.LayerBounds`
records as :func:`~certify.bounds.interval.interval_bounds`, never looser and usually tighter after
the second affine layer. Each elementwise activation with a linear relaxation gets, per
neuron and on its pre-activation interval ``[l, u]``, two lines

    a_lo·v + b_lo ≤ f(v) ≤ a_hi·v + b_hi   for every v ∈ [l, u];

the bounds of an affine module's outputs are then found by substituting these lines
backward, module by module, down to the start of the chain, and bounding the resulting
affine function of the chain's inputs over their box. They are intersected with the
interval bounds of the same module, and the tighter pre-activations feed the next
relaxations.

Soundness does not depend on the choice of slopes: for any slope ``a`` the intercepts are
the exact minimum and maximum of ``f(v) − a·v`` on ``[l, u]``, taken over the endpoints,
the kinks and every critical point ``f′(v) = a`` (closed forms for tanh, sigmoid and IReLU,
the real parts of all roots of the polynomial ``P′Q − PQ′ − aQ²`` for Rtanh and Rsig, by
``numpy.polynomial.polynomial.polyroots``). For Rtanh and Rsig the chosen intercepts are
then recomputed rigorously as the range of ``(P − a v Q)/Q`` by
:func:`certify.bounds.rigorous.rational_range`. The slopes are picked among the chord and the
tangents at ``l``, ``u`` and the midpoint (and 0, 1 for the piecewise-linear units) as the
one whose line is nearest ``f`` at the midpoint, i.e. of least area between line and ``f``.

Modules without a relaxation (rational layers, the refined controller, Padé and rational
activations, registered modules) are bounded by interval arithmetic and start a new chain,
whose input box is their output box. Everything is float64; intercepts are widened outward
by ``1e-10·scale`` and concretised bounds by ``1e-12·scale·(dimensions + 1)``, ``scale``
being the magnitude of the values involved (products of absolute values), as in
:func:`~certify.bounds.model.widen`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.polynomial import polynomial as npoly
from torch import nn

from certify.bounds.interval import (
    _logistic,
    as_numpy,
    batchnorm_affine,
    interval_bounds,
    interval_step,
)
from certify.bounds.model import Box, LayerBounds, flatten, input_box, widen
from certify.bounds.rigorous import poly, rational_range
from certify.bounds.rules.table import rule
from torch_ratnn import IReLU, Rsig, Rtanh

__all__ = ["SHAPES", "Relaxation", "linear_bounds", "relaxation"]

_ROOT_RTOL = 1e-10


@dataclass(frozen=True)
class Relaxation:
    """Per-neuron lines ``slope_lo·v + icpt_lo ≤ f(v) ≤ slope_hi·v + icpt_hi`` on ``[l, u]``."""

    slope_lo: np.ndarray
    icpt_lo: np.ndarray
    slope_hi: np.ndarray
    icpt_hi: np.ndarray


@dataclass(frozen=True)
class _Shape:
    """An activation: ``f``, its derivative (only to propose slopes), the critical points
    of ``f(v) − a·v`` for slopes ``a`` (shape (S, n) → (S, K, n), any superset is fine),
    and slopes always tried (0 and 1 for piecewise-linear units)."""

    f: Callable[[np.ndarray], np.ndarray]
    df: Callable[[np.ndarray], np.ndarray]
    critical: Callable[[np.ndarray], np.ndarray]
    fixed_slopes: tuple[float, ...] = ()
    rational: tuple[tuple[float, ...], tuple[float, ...]] | None = None


# --------------------------------------------------------------------------- activations


def _kinks(*points: float) -> Callable[[np.ndarray], np.ndarray]:
    def critical(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.array(points, np.float64)[None, :, None],
                               (a.shape[0], len(points), a.shape[1]))
    return critical


def _tanh_touch(a: np.ndarray) -> np.ndarray:
    """v ≥ 0 with tanh′(v) = 1/cosh²(v) = a, for a ∈ (0, 1]; 0 elsewhere (harmless)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.arccosh(1.0 / np.sqrt(np.clip(a, 1e-300, 1.0)))
    return np.where((a > 0) & (a <= 1), t, 0.0)


def _tanh_critical(a: np.ndarray) -> np.ndarray:
    t = _tanh_touch(a)
    return np.stack([t, -t], axis=1)


def _sigmoid_critical(a: np.ndarray) -> np.ndarray:
    t = 2.0 * _tanh_touch(4.0 * a)  # σ′(v) = ¼ tanh′(v/2)
    return np.stack([t, -t], axis=1)


def _irelu_critical(a: np.ndarray) -> np.ndarray:
    """f′(v) = v/√(v²+1) + 1 = a ⇔ v = c/√(1 − c²), c = a − 1 ∈ (−1, 1)."""
    c = a - 1.0
    ok = np.abs(c) < 1
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(ok, c / np.sqrt(np.where(ok, 1 - c * c, 1.0)), 0.0)
    return v[:, None, :]


def _rational_critical(p: np.ndarray, q: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Critical points of P/Q − a·v (Q > 0 on ℝ): real parts of the roots of
    P′Q − PQ′ − aQ², per slope. Non-real roots add harmless points."""
    base = npoly.polysub(npoly.polymul(npoly.polyder(p), q), npoly.polymul(p, npoly.polyder(q)))
    q2 = npoly.polymul(q, q)
    deg = q2.size - 1

    def critical(a: np.ndarray) -> np.ndarray:
        out = np.zeros((a.shape[0], deg, a.shape[1]))
        for s in range(a.shape[0]):
            for i in range(a.shape[1]):
                c = npoly.polysub(base, a[s, i] * q2)
                c = np.trim_zeros(c, "b")
                if c.size > 1 and np.all(np.isfinite(c)):
                    r = npoly.polyroots(c).real
                    out[s, : r.size, i] = np.where(np.isfinite(r), r, 0.0)
        return out

    return critical


def _rtanh_f(v: np.ndarray) -> np.ndarray:
    return 4 * v / (v * v + 4)


def _rsig_f(v: np.ndarray) -> np.ndarray:
    return (v + 4) ** 2 / (2 * (v * v + 16))


SHAPES: dict[type, Callable[[nn.Module], _Shape]] = {
    nn.ReLU: lambda m: _Shape(lambda v: np.maximum(v, 0.0), lambda v: (v > 0) * 1.0,
                              _kinks(0.0), (0.0, 1.0)),
    nn.Tanh: lambda m: _Shape(np.tanh, lambda v: 1 - np.tanh(v) ** 2, _tanh_critical),
    nn.Sigmoid: lambda m: _Shape(_logistic, lambda v: _logistic(v) * _logistic(-v),
                                 _sigmoid_critical),
    Rtanh: lambda m: _Shape(_rtanh_f, lambda v: (16 - 4 * v * v) / (v * v + 4) ** 2,
                            _rational_critical(np.array([0.0, 4.0]), np.array([4.0, 0, 1])),
                            rational=((0.0, 4.0), (4.0, 0.0, 1.0))),
    Rsig: lambda m: _Shape(_rsig_f, lambda v: 4 * (16 - v * v) / (v * v + 16) ** 2,
                           _rational_critical(np.array([16.0, 8, 1]), np.array([32.0, 0, 2])),
                           rational=((16.0, 8.0, 1.0), (32.0, 0.0, 2.0))),
    IReLU: lambda m: _Shape(lambda v: np.sqrt(v * v + 1) + v - 1,
                            lambda v: v / np.sqrt(v * v + 1) + 1, _irelu_critical),
}


def _hardtanh_shape(m: nn.Module) -> _Shape:
    lo, hi = float(m.min_val), float(m.max_val)
    return _Shape(lambda v: np.clip(v, lo, hi), lambda v: ((v > lo) & (v < hi)) * 1.0,
                  _kinks(lo, hi), (0.0, 1.0))


SHAPES[nn.Hardtanh] = _hardtanh_shape
SHAPES[nn.ReLU6] = _hardtanh_shape


def relaxation(module: nn.Module, lo: np.ndarray, hi: np.ndarray,
               post: tuple[np.ndarray, np.ndarray] | None = None) -> Relaxation | None:
    """Sound lines below and above ``module`` (an elementwise activation) on each
    ``[lo_i, hi_i]``, or ``None`` for a module without a relaxation. ``post`` (interval
    bounds of the outputs) is used for neurons whose interval is not finite."""
    r = rule(type(module))
    make = None if r is None else r.relaxation
    if make is None:
        return None
    shape = make(module)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    finite = np.isfinite(lo) & np.isfinite(hi)
    lv, uv = np.where(finite, lo, 0.0), np.where(finite, hi, 0.0)
    mid = (lv + uv) / 2
    with np.errstate(all="ignore"):
        width = uv - lv
        flat = width <= 1e-12 * (1 + np.abs(mid))
        chord = np.where(flat, 0.0, (shape.f(uv) - shape.f(lv)) / np.where(flat, 1.0, width))
        slopes = [chord, shape.df(lv), shape.df(uv), shape.df(mid), np.zeros_like(lv)]
        slopes += [np.full_like(lv, s) for s in shape.fixed_slopes]
        a = np.stack([np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0) for s in slopes])
        a = np.where(flat[None], 0.0, a)  # (S, n)
        pts = np.concatenate([np.broadcast_to(lv, a.shape)[:, None],
                              np.broadcast_to(uv, a.shape)[:, None],
                              shape.critical(a)], axis=1)  # (S, P, n)
        pts = np.clip(np.nan_to_num(pts, nan=0.0), lv, uv)
        fv = shape.f(pts)
        g = fv - a[:, None, :] * pts
        scale = 1 + np.abs(fv).max(axis=1) + np.abs(a) * np.maximum(np.abs(lv), np.abs(uv)) \
            + np.maximum(np.abs(lv), np.abs(uv))
        b_lo, b_hi = widen(g.min(axis=1), g.max(axis=1), scale, rtol=_ROOT_RTOL)
        # the line nearest f at the midpoint encloses the least area with f
        i_lo = np.argmax(a * mid + b_lo, axis=0)
        i_hi = np.argmin(a * mid + b_hi, axis=0)
    cols = np.arange(lv.size)
    s_lo, c_lo = a[i_lo, cols], b_lo[i_lo, cols]
    s_hi, c_hi = a[i_hi, cols], b_hi[i_hi, cols]
    if shape.rational is not None:
        c_lo, c_hi = _rigorous_intercepts(shape.rational, s_lo, s_hi, lv, uv, c_lo, c_hi)
    if not finite.all():
        p_lo, p_hi = post if post is not None else (np.full(lv.size, -np.inf),
                                                    np.full(lv.size, np.inf))
        s_lo, s_hi = np.where(finite, s_lo, 0.0), np.where(finite, s_hi, 0.0)
        c_lo, c_hi = np.where(finite, c_lo, p_lo), np.where(finite, c_hi, p_hi)
    return Relaxation(s_lo, c_lo, s_hi, c_hi)


def _rigorous_intercepts(pq: tuple[tuple[float, ...], tuple[float, ...]], s_lo: np.ndarray,
                         s_hi: np.ndarray, lv: np.ndarray, uv: np.ndarray, c_lo: np.ndarray,
                         c_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact extrema of ``P/Q − a·v`` = ``(P − a v Q)/Q`` on ``[l, u]`` for a rational
    unit, by :func:`certify.bounds.rigorous.rational_range` (rounded outward, then widened by
    ``1e-12·scale`` so that torch's float64 values lie inside too)."""
    out_lo, out_hi = c_lo.copy(), c_hi.copy()
    for i in range(lv.size):
        out_lo[i] = _exact_intercept(pq, float(s_lo[i]), float(lv[i]), float(uv[i]), 0)
        out_hi[i] = _exact_intercept(pq, float(s_hi[i]), float(lv[i]), float(uv[i]), 1)
    scale = 1 + np.maximum(np.abs(out_lo), np.abs(out_hi)) + np.maximum(np.abs(s_lo), np.abs(
        s_hi)) * np.maximum(np.abs(lv), np.abs(uv))
    return widen(out_lo, out_hi, scale)


@lru_cache(maxsize=1 << 14)
def _exact_intercept(pq: tuple[tuple[float, ...], tuple[float, ...]], slope: float, lo: float,
                     hi: float, side: int) -> float:
    """The outward-rounded minimum (``side`` 0) or maximum (1) of ``(P − a v Q)/Q`` on
    ``[lo, hi]``; memoised, as the same neurons' lines are asked for by the export's bounds,
    the controller lines and the neuron cuts of one reach step (a pure function of its
    arguments)."""
    p, q = poly(pq[0]), poly(pq[1])
    a = Fraction(slope)
    num = list(p) + [Fraction(0)] * (len(q) + 1 - len(p))
    for k, qk in enumerate(q):
        num[k + 1] -= a * qk
    return float(rational_range(num, q, lo, hi)[side])


# --------------------------------------------------------------------------- propagation


def _affine(module: nn.Module) -> tuple[np.ndarray, np.ndarray] | None:
    """``(W, b)`` of an affine module, or ``None``."""
    if type(module) is nn.Linear:
        w = as_numpy(module.weight)
        b = np.zeros(w.shape[0]) if module.bias is None else as_numpy(module.bias)
        return w, b
    if type(module) is nn.BatchNorm1d:
        s, t = batchnorm_affine(module)
        return np.diag(s), t
    return None


def through_relaxation(r: Relaxation, lam_lo: np.ndarray, c_lo: np.ndarray,
                       lam_hi: np.ndarray, c_hi: np.ndarray, cmag: np.ndarray,
                       mag: np.ndarray) -> tuple[np.ndarray, ...]:
    """One back-substitution step of the lines ``lam·φ + c`` through a neuron relaxation
    (lower lines take the lower relaxation where ``lam ≥ 0``, upper lines the upper), and
    the magnitudes ``cmag``, ``mag`` that bound the float rounding of the result."""
    pos, neg = np.maximum(lam_hi, 0.0), np.minimum(lam_hi, 0.0)
    c_hi = c_hi + pos @ r.icpt_hi + neg @ r.icpt_lo
    lam_hi = pos * r.slope_hi + neg * r.slope_lo
    pos, neg = np.maximum(lam_lo, 0.0), np.minimum(lam_lo, 0.0)
    c_lo = c_lo + pos @ r.icpt_lo + neg @ r.icpt_hi
    lam_lo = pos * r.slope_lo + neg * r.slope_hi
    cmag = cmag + mag @ np.maximum(np.abs(r.icpt_lo), np.abs(r.icpt_hi))
    mag = mag * np.maximum(np.abs(r.slope_lo), np.abs(r.slope_hi))
    return lam_lo, c_lo, lam_hi, c_hi, cmag, mag


def _back_substitute(w: np.ndarray, b: np.ndarray, chain: list, x_lo: np.ndarray,
                     x_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of ``W z + b`` over the chain's input box, ``z`` being the output of the
    chain (a list of ``("affine", W, b)`` and ``("relax", Relaxation)`` steps)."""
    lam_lo, lam_hi = w.copy(), w.copy()
    c_lo, c_hi = b.copy(), b.copy()
    mag, cmag = np.abs(w), np.abs(b)  # bounds on |Λ| and on the constants' terms
    dims = w.shape[1] + 1
    for step in reversed(chain):
        if step[0] == "affine":
            _, sw, sb = step
            c_lo, c_hi = c_lo + lam_lo @ sb, c_hi + lam_hi @ sb
            lam_lo, lam_hi = lam_lo @ sw, lam_hi @ sw
            cmag = cmag + mag @ np.abs(sb)
            mag = mag @ np.abs(sw)
            dims += sw.shape[1] + 1
        else:
            lam_lo, c_lo, lam_hi, c_hi, cmag, mag = through_relaxation(
                step[1], lam_lo, c_lo, lam_hi, c_hi, cmag, mag)
            dims += 2
    centre, radius = (x_lo + x_hi) / 2, (x_hi - x_lo) / 2
    low = lam_lo @ centre - np.abs(lam_lo) @ radius + c_lo
    high = lam_hi @ centre + np.abs(lam_hi) @ radius + c_hi
    scale = (mag @ np.maximum(np.abs(x_lo), np.abs(x_hi)) + cmag) * dims
    return widen(low, high, scale)


def linear_bounds(model: nn.Module, input_box_spec: Any) -> list[LayerBounds]:
    """Like :func:`~certify.bounds.interval.interval_bounds` (same arguments, records and errors),
    with CROWN-style linear bounds on the outputs of affine modules, intersected with the
    interval bounds: every interval is contained in the one ``interval_bounds`` gives."""
    _, lo, hi = input_box(input_box_spec)
    reference = interval_bounds(model, input_box_spec)  # validates; never return looser
    x_lo, x_hi = lo, hi  # the box of the current chain's inputs
    chain: list = []
    records = []
    for (index, (position, module)), ref in zip(enumerate(flatten(model)), reference,
                                                strict=True):
        rec = interval_step(index, position, module, lo, hi)
        post = _intersect(rec.post, ref.post)
        affine = _affine(module)
        if type(module) is nn.Identity:
            pass
        elif affine is not None:
            if chain:
                with np.errstate(over="ignore", invalid="ignore"):
                    b_lo, b_hi = _back_substitute(*affine, chain, x_lo, x_hi)
                post = _intersect(post, widen(b_lo, b_hi, 0.0))  # (overflow: ±inf)
            chain.append(("affine", *affine))
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                relax = relaxation(module, lo, hi, post)
            if relax is None:  # no relaxation: a new chain starts at this module's outputs
                chain, (x_lo, x_hi) = [], post
            else:
                chain.append(("relax", relax))
        internal = {k: _intersect(v, ref.internal[k]) if k in ref.internal else v
                    for k, v in rec.internal.items()}
        records.append(LayerBounds(index, position, rec.module, (lo, hi), post, internal))
        lo, hi = post
    return records


def _intersect(a: Box, b: Box) -> Box:
    return np.maximum(a[0], b[0]), np.minimum(a[1], b[1])
