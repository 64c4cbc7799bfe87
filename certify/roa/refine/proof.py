"""``RefinementProof``: what a refined region of attraction rests on, in a form that can be
saved (JSON) and re-checked from scratch (docs/certify.md, "Refinement").

It holds V (exact rationals), γ₀, γ, ε, the local certificate (V_loc, γ_loc and its box),
the root grid's edges and, per root cell, the preorder code of its cells (a digit for a
split side, a letter for a leaf: "o" outside {V ≤ γ}, "i" inside {V ≤ γ₀} and the local
certificate, "b" decrease proved by bounds). :meth:`RefinementProof.verify` rebuilds the
cells from the codes (so they tile the region's box by construction), bounds every cell
again and checks Theorem A's conditions on every leaf and Lemma L for the local certificate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from certify.loops.faces import open_sides
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import is_float, round_down
from certify.roa.refine.annulus import leaf_boundary, leaf_holds
from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.cells import CellTree
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.local import (
    _decrease_margin,
    _inverse_diagonal,
    _jacobian,
    exact_equilibrium,
    offset_holds,
)
from certify.roa.refine.piece_level import KIND as PIECE
from certify.roa.refine.piece_level import piece_holds
from certify.roa.refine.s_procedure import ellipsoid_inside, ellipsoid_volume

__all__ = ["RefinementProof", "cell_sampled_size"]

SAMPLES = 200_000


def cell_sampled_size(V: Any, gamma: float, lo: np.ndarray, hi: np.ndarray,
                      n: int = SAMPLES) -> float:
    """The volume of {V ≤ γ} within the cells [lo, hi] (rows; those that can meet it) by
    ``n`` samples of seed 0, each cell drawn in proportion to its volume. The cells are
    taken in lexicographic order, so the number depends on the set of cells, not on the
    order a refinement produced them: a saved proof's size is recomputed exactly."""
    if not len(lo):
        return 0.0
    order = np.lexsort(np.hstack([lo, hi]).T[::-1])
    lo, hi = lo[order], hi[order]
    vol = np.prod(hi - lo, axis=1)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(lo), size=n, p=vol / vol.sum())
    z = rng.uniform(lo[pick], hi[pick])
    return float(vol.sum() * np.mean(V.evaluate(z) <= gamma))

_COLOURS = {"b": ("tab:green", "decrease by bounds"), "i": ("tab:blue", "local certificate"),
            "o": ("0.85", "outside {V ≤ γ}")}


@dataclass
class RefinementProof:
    V: ExactPolynomial
    gamma0: float
    gamma: float
    epsilon: float
    V_loc: ExactPolynomial
    gamma_loc: float
    local_box: dict[str, tuple[float, float]]
    region_box: dict[str, tuple[float, float]]
    edges: list[tuple[float, ...]]
    codes: list[str]
    counts: dict[str, int] = field(default_factory=dict)
    local_kind: str = "Lemma L"  # how the local certificate is proved (or "affine piece")

    def polynomial(self) -> Polynomial:
        """V as the float :class:`Polynomial` a certificate's claim {V ≤ γ} is evaluated with:
        the same polynomial, since every coefficient of the proof's V is a float64 number
        (else ValueError: the claim would not be the proved set). A user's module V
        (:class:`~certify.roa.refine.user_candidate.ModuleV`) is returned as it is."""
        if not isinstance(self.V, ExactPolynomial):
            return self.V
        if not self.V.terms:
            return Polynomial.zero(self.V.vars)
        if not all(is_float(c) for _, c in self.V.terms):  # (past the float range too)
            raise ValueError("the proof's V has coefficients that are not float64 numbers: "
                             "{V ≤ γ} evaluated in floats would not be the proved set")
        return Polynomial.from_terms(self.V.vars, [a for a, _ in self.V.terms],
                                     [float(c) for _, c in self.V.terms])

    # ------------------------------------------------------------ JSON
    def to_json(self) -> dict[str, Any]:
        return {"kind": "refinement", "V": self.V.to_json(), "gamma0": self.gamma0.hex(),
                "gamma": self.gamma.hex(), "epsilon": self.epsilon.hex(),
                "V_loc": self.V_loc.to_json(), "gamma_loc": self.gamma_loc.hex(),
                "local_box": {k: [a.hex(), b.hex()] for k, (a, b) in self.local_box.items()},
                "region_box": {k: [a.hex(), b.hex()] for k, (a, b) in self.region_box.items()},
                "edges": [[v.hex() for v in e] for e in self.edges], "codes": self.codes,
                "counts": self.counts, "local_kind": self.local_kind}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RefinementProof:
        h = float.fromhex
        return cls(ExactPolynomial.from_json(d["V"]), h(d["gamma0"]), h(d["gamma"]),
                   h(d["epsilon"]), ExactPolynomial.from_json(d["V_loc"]), h(d["gamma_loc"]),
                   {k: (h(a), h(b)) for k, (a, b) in d["local_box"].items()},
                   {k: (h(a), h(b)) for k, (a, b) in d["region_box"].items()},
                   [tuple(h(v) for v in e) for e in d["edges"]], list(d["codes"]),
                   dict(d.get("counts", {})), str(d.get("local_kind", "Lemma L")))

    def size(self) -> float:
        """The area (volume) the certificate reports: that of the ellipsoid {V ≤ γ} when V is
        a positive definite quadratic form and the ellipsoid lies in the region's box (checked
        exactly), else :func:`cell_sampled_size` over the proof's cells that can meet
        {V ≤ γ} (every leaf not labelled "o")."""
        if ellipsoid_inside(self.V, self.gamma, self.region_box):
            return ellipsoid_volume(self.V, self.gamma)
        tree, labels = CellTree.decode(self.edges, self.codes)
        rows = np.array(sorted(i for i, t in labels.items() if t != "o"), dtype=np.int64)
        return cell_sampled_size(self.V, self.gamma, tree.lo[rows], tree.hi[rows])

    # ------------------------------------------------------------ re-checking
    def bounds(self, model, plant) -> LoopBounds:
        return LoopBounds(model, plant, self.V, self.region_box, self.V_loc, self.gamma_loc,
                          self.local_box)

    def verify(self, model, plant) -> tuple[bool, str]:
        """Re-check the proof from scratch on ``model`` + ``plant``: (holds, why)."""
        states = tuple(plant.states)
        lo = np.array([self.region_box[s][0] for s in states])
        hi = np.array([self.region_box[s][1] for s in states])
        if any(e[0] != a or e[-1] != b or any(x >= y for x, y in zip(e, e[1:], strict=False))
               for e, a, b in zip(self.edges, lo, hi, strict=True)):
            return False, "the root grid does not tile the region's box"
        if not (self.epsilon > 0 and self.gamma >= 0):
            return False, f"ε = {self.epsilon} must be positive and γ = {self.gamma} ≥ 0"
        bounds = self.bounds(model, plant)
        if bounds.inner is not None and not self.gamma0 <= bounds.inner:
            return False, (f"γ₀ = {self.gamma0} exceeds the level {bounds.inner} whose set of V "
                           "(within its cube, for a V of higher degree) lies in the local "
                           "certificate's ellipsoid")
        if self.local_kind == PIECE:
            ok, why = piece_holds(model, plant, self.V_loc, self.gamma_loc, self.region_box)
            why = f"the local certificate on the affine piece: {why}"
        elif self.local_kind == "Lemma L":
            ok, why = self._local(bounds, exact_equilibrium(model, plant) is None)
        else:
            ok, why = False, f"unknown kind of local certificate {self.local_kind!r}"
        if not ok:
            return False, why
        tree, labels = CellTree.decode(self.edges, self.codes)
        for d in range(int(tree.depth.max()) + 1):
            tree.evaluate(np.flatnonzero(tree.depth == d), lambda parts: [bounds(p) for p in
                                                                          parts])
        leaves = tree.leaves()
        b = tree.bounds.take(leaves)
        edge = leaf_boundary(tree, leaves, lo, hi, open_sides(plant, self.region_box))
        a, cond_b = leaf_holds(b, self.gamma0, self.gamma, self.epsilon, edge)
        bad = ~(a & cond_b)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            return False, (f"{int(bad.sum())} of {len(leaves)} cells fail, e.g. "
                           f"{tree.lo[leaves[k]]}..{tree.hi[leaves[k]]} (V ∈ [{b.v_lo[k]:.6g}, "
                           f"{b.v_hi[k]:.6g}], decrease ≤ {b.dv_hi[k]:.3g})")
        return True, (f"{len(leaves)} cells re-checked (Theorem A), local certificate "
                      f"re-checked ({self.local_kind})")

    def _local(self, bounds: LoopBounds, exact: bool) -> tuple[bool, str]:
        """Lemma L for (V_loc, γ_loc, local box): V_loc quadratic, positive definite, its
        decrease matrix negative definite on the box, the ellipsoid inside the box, and
        invariant under the fixed point's offset unless it is ``exact``ly the origin."""
        states = bounds.states
        n = len(states)
        if any(sum(a) != 2 for a, _ in self.V_loc.terms):
            return False, "the local V is not a quadratic form"
        q = self.V_loc.as_dict()
        P = [[Fraction(0)] * n for _ in range(n)]
        for a, c in q.items():
            idx = [i for i in range(n) for _ in range(a[i])]
            i, j = idx
            if i == j:
                P[i][i] = c
            else:
                P[i][j] = P[j][i] = c / 2
        inv = _inverse_diagonal(P)
        if inv is None:
            return False, "the local V is not positive definite"
        b = np.array([min(-self.local_box[s][0], self.local_box[s][1]) for s in states])
        if any(self.gamma_loc > round_down(Fraction(float(bi)) ** 2 / d) for bi, d in
               zip(b, inv, strict=True)) or any(self.local_box[s][0] != -self.local_box[s][1]
                                                for s in states):
            return False, "the local ellipsoid is not inside the local box"
        if not all(is_float(v) for row in P for v in row):  # (past the float range too)
            return False, "the local V's coefficients are not floats"
        Pf = np.array([[float(v) for v in row] for row in P])
        jlo, jhi = _jacobian(bounds, -b, b)
        margin = _decrease_margin(Pf, jlo, jhi, bounds.time)
        if not margin < 0:
            return False, f"Lemma L fails on the local box (margin {margin:.3g})"
        if offset_holds(bounds, Pf, margin, self.gamma_loc, exact) is None:
            return False, "the fixed point's offset from the origin breaks the local ellipsoid"
        return True, ""

    # ------------------------------------------------------------ pictures
    def plot_cells(self, ax: Any) -> list[Any]:
        """Leaves as rectangles coloured by how each was proved (first two states); returns
        legend handles."""
        from matplotlib.collections import PolyCollection
        from matplotlib.patches import Patch

        tree, labels = CellTree.decode(self.edges, self.codes)
        handles = []
        for code, (colour, text) in _COLOURS.items():
            rows = np.array([r for r, v in labels.items() if v == code], dtype=np.int64)
            if not len(rows):
                continue
            lo, hi = tree.lo[rows, :2], tree.hi[rows, :2]
            verts = np.stack([lo, np.column_stack([hi[:, 0], lo[:, 1]]), hi,
                              np.column_stack([lo[:, 0], hi[:, 1]])], axis=1)
            ax.add_collection(PolyCollection(verts, facecolors=colour, edgecolors="none",
                                             alpha=0.5, zorder=0))
            handles.append(Patch(color=colour, alpha=0.5, label=f"{text} ({len(rows)} cells)"))
        return handles
