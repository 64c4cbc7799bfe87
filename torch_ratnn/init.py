"""Least-squares initial coefficients for the trainable rational activations.

A named target ("relu", "leaky_relu" with slope 0.01, "tanh", "sigmoid", "identity") or
a callable (a function of a float64 tensor) is fitted on a fixed grid of 2001 points of
the interval, in float64, by a linearised least-squares start refined with
Levenberg–Marquardt steps, with a tiny ridge term (1e-8 per grid point) that keeps the
coefficients bounded. Two deterministic starts are refined and the better fit is kept,
so the result is reproducible bit for bit on one machine. Fits of named targets are
cached per process.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np
import torch

__all__ = ["Init", "TARGETS", "pade_fit", "rational_fit"]

TARGETS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "relu": torch.relu,
    "leaky_relu": lambda x: torch.nn.functional.leaky_relu(x, 0.01),
    "tanh": torch.tanh,
    "sigmoid": torch.sigmoid,
    "identity": lambda x: x,
}

_GRID = 2001
_RIDGE = 1e-8
Init = str | Callable[[torch.Tensor], torch.Tensor]
"""A target name of :data:`TARGETS` or a function of a float64 tensor."""


def _samples(init: Init, interval: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (float(v) for v in interval)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"interval must be finite with lo < hi, got {interval!r}")
    if isinstance(init, str):
        if init not in TARGETS:
            raise ValueError(
                f"unknown init {init!r}; expected one of {sorted(TARGETS)} or a callable"
            )
        target = TARGETS[init]
    elif callable(init):
        target = init
    else:
        raise TypeError(f"init must be a name or a callable, got {type(init).__name__}")
    x = torch.linspace(lo, hi, _GRID, dtype=torch.float64)
    with torch.no_grad():
        f = np.asarray(target(x), dtype=np.float64).reshape(-1)
    if f.shape != (_GRID,) or not np.all(np.isfinite(f)):
        raise ValueError(
            "init callable must map a 1-D float64 tensor to finite values of its shape"
        )
    return x.numpy(), f


def _vandermonde(x: np.ndarray, count: int) -> np.ndarray:
    return x[:, None] ** np.arange(count)


def _levenberg_marquardt(
    residual: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    theta: np.ndarray,
    ridge: float = _RIDGE,
    iterations: int = 300,
) -> tuple[np.ndarray, float]:
    """Minimise ‖r(θ)‖² + ridge·N·‖θ‖²; ``residual`` returns (r, ∂r/∂θ)."""
    weight = math.sqrt(ridge * _GRID)

    def augmented(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        r, jac = residual(t)
        r = np.concatenate([r, weight * t])
        jac = np.vstack([jac, weight * np.eye(t.size)])
        return r, jac, float(r @ r)

    r, jac, cost = augmented(theta)
    damping = 1e-3
    with np.errstate(over="ignore", invalid="ignore"):  # wild trial steps are rejected
        for _ in range(iterations):
            normal = jac.T @ jac
            step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -(jac.T @ r))
            r_new, jac_new, cost_new = augmented(theta + step)
            if cost_new < cost:
                converged = cost - cost_new <= 1e-15 * cost
                theta, r, jac, cost = theta + step, r_new, jac_new, cost_new
                damping = max(damping / 3.0, 1e-12)
                if converged:
                    break
            else:
                damping *= 4.0
                if damping > 1e10:
                    break
    return theta, cost


def _best(residual, starts: list[np.ndarray]) -> np.ndarray:
    """Refine every start with the ridge; polish the best fit (starts included) without it."""
    candidates = starts + [_levenberg_marquardt(residual, s)[0] for s in starts]
    theta = min(candidates, key=lambda t: float(np.sum(residual(t)[0] ** 2)))
    return _levenberg_marquardt(residual, theta, ridge=0.0, iterations=100)[0]


def _pade(x: np.ndarray, f: np.ndarray, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    va, vb = _vandermonde(x, m + 1), _vandermonde(x, n + 1)

    def residual(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, q = va @ theta[: m + 1], vb @ theta[m + 1 :]
        den = 1.0 + np.abs(q)
        sign = np.where(q < 0.0, -1.0, 1.0)
        jac = np.hstack([va / den[:, None], (-p * sign / den**2)[:, None] * vb])
        return p / den - f, jac

    # start 1: the polynomial fit (Q = 0); start 2: P - f Q = f (i.e. Q > 0), ridge-regularised
    poly = np.concatenate([np.linalg.lstsq(va, f, rcond=None)[0], np.zeros(n + 1)])
    lin = np.vstack(
        [np.hstack([va, -f[:, None] * vb]), math.sqrt(_RIDGE * _GRID) * np.eye(m + n + 2)]
    )
    linear = np.linalg.lstsq(lin, np.concatenate([f, np.zeros(m + n + 2)]), rcond=None)[0]
    theta = _best(residual, [poly, linear])
    return theta[: m + 1], theta[m + 1 :]


def _rational(
    x: np.ndarray, f: np.ndarray, m: int, n: int, eps: float
) -> tuple[np.ndarray, np.ndarray]:
    h = n // 2
    va, vh = _vandermonde(x, m + 1), _vandermonde(x, h + 1)

    def residual(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = va @ theta[: m + 1]
        t = vh @ theta[m + 1 :].reshape(h + 1, h + 1)  # Lᵀ v(x)
        q = eps + np.sum(t * t, axis=1)
        d_factor = (-2.0 * p / q**2)[:, None, None] * vh[:, :, None] * t[:, None, :]
        return p / q - f, np.hstack([va / q[:, None], d_factor.reshape(x.size, -1)])

    def start(factor: np.ndarray) -> np.ndarray:
        q = eps + np.sum((vh @ factor) ** 2, axis=1)
        return np.concatenate([np.linalg.lstsq(va, f * q, rcond=None)[0], factor.ravel()])

    # start 1: Q = ε + 1 + 0.01 Σ x^{2k}; start 2: the linearised fit P - f Q = 0 with
    # Q(0) = 1, its Q − ε written with an anti-diagonally averaged Gram matrix made PSD
    starts = [start(np.diag([1.0] + [0.1] * h))]
    if n > 0:
        vb = _vandermonde(x, n + 1)
        sol = np.linalg.lstsq(np.hstack([va, -f[:, None] * vb[:, 1:]]), f, rcond=None)[0]
        b = np.concatenate([[1.0 - eps], sol[m + 1 :]])
        k, j = np.indices((h + 1, h + 1))
        counts = np.bincount((k + j).ravel(), minlength=n + 1)
        gram = b[k + j] / counts[k + j]
        w, v = np.linalg.eigh(gram)
        starts.append(start(v * np.sqrt(np.clip(w, 1e-6, None))))
    theta = _best(residual, starts)
    return theta[: m + 1], theta[m + 1 :].reshape(h + 1, h + 1)


@lru_cache(maxsize=64)
def _pade_named(name: str, m: int, n: int, interval: tuple[float, float]):
    a, b = _pade(*_samples(name, interval), m, n)
    return tuple(a), tuple(b)


@lru_cache(maxsize=64)
def _rational_named(name: str, m: int, n: int, interval: tuple[float, float], eps: float):
    a, factor = _rational(*_samples(name, interval), m, n, eps)
    return tuple(a), tuple(map(tuple, factor))


def _interval(interval: tuple[float, float]) -> tuple[float, float]:
    lo, hi = interval
    return float(lo), float(hi)


def pade_fit(
    init: Init, num_degree: int, den_degree: int, interval: tuple[float, float]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Coefficients ``(a, b)`` (float64, ascending) of ``P / (1 + |Q|)`` fitted to ``init``."""
    if isinstance(init, str):
        a, b = _pade_named(init, num_degree, den_degree, _interval(interval))
    else:
        a, b = _pade(*_samples(init, interval), num_degree, den_degree)
    return torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)


def rational_fit(
    init: Init,
    num_degree: int,
    den_degree: int,
    interval: tuple[float, float],
    lower_bound: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(a, L)`` of ``P / (ε + ‖Lᵀ(1, x, …, x^{n/2})‖²)`` fitted to ``init`` (float64).

    ``den_degree`` must be even; ``L`` is square of side ``den_degree / 2 + 1``.
    """
    if isinstance(init, str):
        a, factor = _rational_named(init, num_degree, den_degree, _interval(interval), lower_bound)
    else:
        a, factor = _rational(*_samples(init, interval), num_degree, den_degree, lower_bound)
    return torch.tensor(a, dtype=torch.float64), torch.tensor(factor, dtype=torch.float64)
