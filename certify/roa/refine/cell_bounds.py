"""Rigorous bounds of the annulus argument's quantities on a batch of cells (boxes of user
states), all at once in numpy (docs/certify.md, "Refinement"):

- the range of V (x = z − z*) on the cell;
- an upper bound of the decrease: ΔV = V(F(z, π(z))) − V(z) in discrete time, evaluated
  as W(x, h) = V(x + h) − V(x) with the increment h = F(z, u) − z simplified symbolically
  (so V's large values never cancel in floats), or ∇V·f(z, π(z)) in continuous time;
- discrete time: whether the successor z⁺ = z + h stays in the region's box;
- whether the cell lies in the local certificate's set {V_loc ≤ γ_loc} ∩ box_loc.

The network, the saturation and the plant (sin, cos and exp included: their ranges are
taken on each cell, no recast) are enclosed with values and gradients
(:mod:`certify.bounds.batched`), and each bound is the better of the interval bound and the
mean-value form around the cell's centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
from torch import nn

from certify.bounds.batched import Enclosure, network_enclosure
from certify.roa.refine.expressions import ExactPolynomial, compile_expression, run_tape

__all__ = ["CellBounds", "LoopBounds"]


@dataclass
class CellBounds:
    """Per cell (arrays of length N): ``v_lo``/``v_hi`` the range of V; ``dv_hi`` an upper
    bound of the decrease; ``plus_ok`` the successor stays in the region (always True in
    continuous time); ``loc_ok`` the cell lies in the local certificate's set; ``axis`` the
    side whose width contributes most to the decrease bound (where to split)."""

    v_lo: np.ndarray
    v_hi: np.ndarray
    dv_hi: np.ndarray
    plus_ok: np.ndarray
    loc_ok: np.ndarray
    axis: np.ndarray

    def intersect(self, parent: CellBounds) -> CellBounds:
        """Bounds of sub-cells, tightened by those of the cells that contain them."""
        return CellBounds(np.maximum(self.v_lo, parent.v_lo), np.minimum(self.v_hi, parent.v_hi),
                          np.minimum(self.dv_hi, parent.dv_hi), self.plus_ok | parent.plus_ok,
                          self.loc_ok | parent.loc_ok, self.axis)

    @staticmethod
    def concat(parts: list[CellBounds]) -> CellBounds:
        return CellBounds(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                            ("v_lo", "v_hi", "dv_hi", "plus_ok", "loc_ok", "axis")))

    def take(self, idx: np.ndarray) -> CellBounds:
        return CellBounds(*(getattr(self, f)[idx] for f in
                            ("v_lo", "v_hi", "dv_hi", "plus_ok", "loc_ok", "axis")))


class LoopBounds:
    """The closed loop ``plant`` + ``model`` with a fixed V (over x = z − z*, exact
    coefficients) and the local certificate ({V_loc ≤ γ_loc} ∩ ``local_box``, V_loc over
    x as well), ready to bound cells. Picklable (for process pools and Dask)."""

    def __init__(self, model: nn.Module, plant, V: ExactPolynomial,
                 region_box: dict[str, tuple[float, float]], V_loc: ExactPolynomial | None,
                 gamma_loc: float, local_box: dict[str, tuple[float, float]]):
        self.model = model
        self.states = tuple(plant.states)
        self.time = plant.time
        self.z_star = np.array([plant.equilibrium[s] for s in self.states])
        self.saturation = plant.input_saturation
        names = self.states + tuple(plant.inputs)
        syms = [sp.Symbol(s) for s in self.states]
        if plant.time == "discrete":
            incr = [sp.expand(f - z) for f, z in zip(plant.dynamics, syms, strict=True)]
            self.W = V.increment()
        else:
            incr = list(plant.dynamics)
            self.W = V.lie()
        self.tapes = [compile_expression(e, names, plant.parameters) for e in incr]
        self.V = V
        self.V_loc = V_loc
        self.gamma_loc = float(gamma_loc)
        self.region_lo = np.array([region_box[s][0] for s in self.states])
        self.region_hi = np.array([region_box[s][1] for s in self.states])
        self.local_lo = np.array([local_box[s][0] for s in self.states]) if local_box else None
        self.local_hi = np.array([local_box[s][1] for s in self.states]) if local_box else None

    def _pipeline(self, z: Enclosure) -> tuple[Enclosure, Enclosure, Enclosure | None,
                                                list[Enclosure]]:
        """V, the decrease, V_loc and the increment h (F − z, or f) on ``z``."""
        n = len(self.states)
        x = [z[i] - z[i].constant_like(self.z_star[i], self.z_star[i]) for i in range(n)]
        v = self.V.enclose(x)
        u = network_enclosure(self.model, z)
        us = [u[j] for j in range(u.lo.shape[-1])]
        if self.saturation is not None:
            us = [e.clip(a, b) for e, (a, b) in zip(us, self.saturation, strict=True)]
        zs = [z[i] for i in range(n)]
        h = [run_tape(t, zs + us) for t in self.tapes]
        dv = self.W.enclose(x + h)
        vloc = self.V_loc.enclose(x) if self.V_loc is not None else None
        return v, dv, vloc, h

    def __call__(self, cells: tuple[np.ndarray, np.ndarray]) -> CellBounds:
        lo, hi = cells
        c = 0.5 * (lo + hi)
        r = np.nextafter(np.maximum(hi - c, c - lo), np.inf)
        z = Enclosure.boxes(lo, hi)
        v, dv, vloc, h = self._pipeline(z)
        vc, dvc, vlocc, _ = self._pipeline(Enclosure.boxes(c, c, gradient=False))
        plus = [z[i] + h[i] for i in range(len(h))]
        g = np.maximum(np.abs(dv.glo), np.abs(dv.ghi)) * r
        if self.time == "discrete":
            plus_ok = np.ones(len(lo), dtype=bool)
            for i, p in enumerate(plus):
                plus_ok &= (p.lo >= self.region_lo[i]) & (p.hi <= self.region_hi[i])
        else:
            plus_ok = np.ones(len(lo), dtype=bool)
        if vloc is None:
            loc_ok = np.zeros(len(lo), dtype=bool)
        else:
            inside = np.all((lo >= self.local_lo) & (hi <= self.local_hi), axis=1)
            loc_ok = inside & (vloc.upper(vlocc, r) <= self.gamma_loc)
        return CellBounds(v.lower(vc, r), v.upper(vc, r), dv.upper(dvc, r), plus_ok, loc_ok,
                          np.argmax(g, axis=1))


def evaluate_cells(bounds: LoopBounds, cells: tuple[np.ndarray, np.ndarray]) -> CellBounds:
    """Module-level entry for executors: ``bounds(cells)``."""
    return bounds(cells)
