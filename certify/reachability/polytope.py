"""Template polytopes ``{x : A x ≤ b}``, the sets :func:`certify.reach` returns (the
paper's section "Rational Approximation of Tanh Activation Function": template support
functions), and their template directions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from certify.errors import DimensionError
from certify.poly.polynomial import Polynomial

__all__ = ["Polytope", "projected_vertices", "template_directions"]


@dataclass(frozen=True)
class Polytope:
    """``{x : A x ≤ b}`` over the named states; the first ``2n`` rows are ``±e_i`` (so
    :meth:`box` is the bounding box)."""

    A: np.ndarray
    b: np.ndarray
    states: tuple[str, ...]

    def box(self) -> dict[str, tuple[float, float]]:
        """The bounding box ``{state: (lo, hi)}`` (rows ``e_i`` and ``−e_i``)."""
        n = len(self.states)
        return {s: (-float(self.b[n + i]), float(self.b[i])) for i, s in enumerate(self.states)}

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Boolean ``(N,)``: ``A x ≤ b + tol·(1 + |b|)`` for each row of ``x`` ``(N, n)``."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        return np.all(x @ self.A.T <= self.b + tol * (1 + np.abs(self.b)), axis=1)

    def inequalities(self) -> list[Polynomial]:
        """The non-axis rows as ``b_j − a_jᵀ z ≥ 0`` (the axis rows are the box)."""
        z = [Polynomial.variable(s) for s in self.states]
        return [float(bj) - sum((float(a) * zi for a, zi in zip(row, z, strict=True) if a),
                                Polynomial.constant(0.0))
                for row, bj in zip(self.A[2 * len(self.states):], self.b[2 * len(self.states):],
                                   strict=True)]

    def vertices(self, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
        """Vertices (counter-clockwise) of the polygon of a 2-state polytope, by clipping its
        box with each half-plane (plotting and areas; not used for soundness)."""
        if len(self.states) != 2:
            raise DimensionError(f"vertices need 2 states, this polytope has {self.states}")
        (a0, b0), (a1, b1) = self.box().values()
        poly = np.array([[a0, a1], [b0, a1], [b0, b1], [a0, b1]])
        for row, bj in zip(self.A, self.b, strict=True):
            poly = _clip(poly, row, bj)
            if not len(poly):
                break
        return poly

    def area(self) -> float:
        """Area of a 2-state polytope."""
        v = self.vertices()
        if len(v) < 3:
            return 0.0
        x, y = v[:, 0], v[:, 1]
        return float(0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def _clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Sutherland–Hodgman: the part of the polygon ``poly`` with ``a·x ≤ b``."""
    out = []
    s = poly @ a - b
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if s[i] <= 0:
            out.append(poly[i])
        if (s[i] < 0 < s[j]) or (s[j] < 0 < s[i]):
            out.append(poly[i] + (poly[j] - poly[i]) * s[i] / (s[i] - s[j]))
    return np.array(out).reshape(-1, 2)


def template_directions(n: int, template: str | int | Any) -> np.ndarray:
    """The template's directions, axis directions first: ``"box"`` (``±e_i``), an integer
    ``k`` (2 states: ``k`` directions at angles ``2πj/k``, the axes added), or an array
    ``(m, n)`` of directions (the axes added)."""
    axes = np.vstack([np.eye(n), -np.eye(n)])
    if isinstance(template, str):
        if template != "box":
            raise ValueError(f"template must be 'box', an integer or directions, got {template!r}")
        return axes
    if isinstance(template, (int, np.integer)):
        if n != 2 or template < 3:
            raise DimensionError(
                f"an integer template (k = {template}) needs 2 states and k ≥ 3; this plant has "
                f"{n} states: pass 'box' or an array of directions")
        t = 2 * np.pi * np.arange(int(template)) / int(template)
        extra = np.stack([np.cos(t), np.sin(t)], axis=1)
    else:
        extra = np.atleast_2d(np.asarray(template, dtype=np.float64))
        if extra.ndim != 2 or extra.shape[1] != n:
            raise DimensionError(f"template directions must have shape (m, {n}), got "
                                 f"{extra.shape}")
        if not np.all(np.isfinite(extra)) or np.any(np.abs(extra).sum(axis=1) == 0):
            raise DimensionError("template directions must be finite and non-zero")
    keep = [d for d in extra if not any(np.allclose(d / np.linalg.norm(d), a) for a in axes)]
    return np.vstack([axes] + keep) if keep else axes


def projected_vertices(p: Polytope, dims: tuple[int, int]) -> np.ndarray:
    if len(p.states) == 2 and tuple(dims) == (0, 1):
        return p.vertices()
    box = list(p.box().values())
    (a0, b0), (a1, b1) = box[dims[0]], box[dims[1]]
    return np.array([[a0, a1], [b0, a1], [b0, b1], [a0, b1]])
