"""Cells of a refinement: a grid of root boxes over the region, each split in halves along
one side at a time (docs/certify.md, "Refinement").

:class:`CellTree` keeps every cell ever bounded (its box, its parent, how it was split and
its :class:`~certify.roa.refine.cell_bounds.CellBounds`, tightened by its ancestors').
A split halves a side at the float ``0.5·(lo + hi)``, so the two halves tile the cell
exactly and a tree is reproduced from its root grid and its split sides alone
(:meth:`CellTree.encode`, :meth:`CellTree.decode`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from certify.roa.refine.cell_bounds import CellBounds

__all__ = ["CellTree"]

_FIELDS = ("v_lo", "v_hi", "dv_hi", "plus_ok", "loc_ok", "axis")


class CellTree:
    """Cells as rows: ``lo``, ``hi`` (M, n), ``parent`` (−1 for roots), ``split`` (the side
    halved, −1 for a leaf), ``child`` (the first of the two halves), ``depth``."""

    def __init__(self, edges: Sequence[Sequence[float]]):
        self.edges = [tuple(float(v) for v in e) for e in edges]
        grids = np.meshgrid(*[np.arange(len(e) - 1) for e in self.edges], indexing="ij")
        idx = np.stack([g.ravel() for g in grids], axis=1)
        e = [np.asarray(v) for v in self.edges]
        # row buffers with spare capacity (views of the first ``size`` rows are the cells),
        # so that splitting cell by cell, as :meth:`decode` does, costs linear time
        self._lo = np.stack([e[i][idx[:, i]] for i in range(len(e))], axis=1)
        self._hi = np.stack([e[i][idx[:, i] + 1] for i in range(len(e))], axis=1)
        m = len(self._lo)
        self._parent = np.full(m, -1)
        self._split = np.full(m, -1)
        self._child = np.full(m, -1)
        self._depth = np.zeros(m, dtype=int)
        self._n = m
        self.bounds: CellBounds | None = None
        self.n_roots = m

    lo = property(lambda self: self._lo[: self._n])
    hi = property(lambda self: self._hi[: self._n])
    parent = property(lambda self: self._parent[: self._n])
    split = property(lambda self: self._split[: self._n])
    child = property(lambda self: self._child[: self._n])
    depth = property(lambda self: self._depth[: self._n])

    def _reserve(self, extra: int) -> None:
        need = self._n + extra
        if need <= len(self._lo):
            return
        cap = max(need, 2 * len(self._lo))
        for name in ("_lo", "_hi", "_parent", "_split", "_child", "_depth"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)
            new[: self._n] = old[: self._n]
            setattr(self, name, new)

    @classmethod
    def grid(cls, lo: np.ndarray, hi: np.ndarray, shape: Sequence[int]) -> CellTree:
        return cls([np.linspace(a, b, k + 1) for a, b, k in zip(lo, hi, shape, strict=True)])

    @property
    def size(self) -> int:
        return self._n

    def leaves(self) -> np.ndarray:
        return np.flatnonzero(self.split < 0)

    def evaluate(self, rows: np.ndarray, fn: Callable[[list], list[CellBounds]],
                 chunk: int = 4096) -> None:
        """Bound the cells ``rows`` (``fn`` maps a list of (lo, hi) chunks to their bounds,
        e.g. on an executor) and tighten them by their parents' bounds."""
        parts = [(self.lo[rows[k:k + chunk]], self.hi[rows[k:k + chunk]])
                 for k in range(0, len(rows), chunk)]
        new = CellBounds.concat(fn(parts))
        par = self.parent[rows]
        has = par >= 0
        if has.any():
            tight = new.take(np.flatnonzero(has)).intersect(self.bounds.take(par[has]))
            for f in _FIELDS:
                getattr(new, f)[has] = getattr(tight, f)
        if self.bounds is None:
            self.bounds = new
        else:
            for f in _FIELDS:
                arr = getattr(self.bounds, f)
                if len(arr) < self.size:
                    arr = np.concatenate([arr, np.zeros(self.size - len(arr), arr.dtype)])
                arr[rows] = getattr(new, f)
                setattr(self.bounds, f, arr)

    def halve(self, rows: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """Split the leaves ``rows`` along ``axes``; returns the rows of the new halves."""
        lo, hi = self.lo[rows], self.hi[rows]
        k = np.arange(len(rows))
        mid = 0.5 * (lo[k, axes] + hi[k, axes])
        left_hi, right_lo = hi.copy(), lo.copy()
        left_hi[k, axes] = mid
        right_lo[k, axes] = mid
        first = self.size + 2 * k
        a, b = self._n, self._n + 2 * len(rows)
        depth = self.depth[rows] + 1
        self._reserve(2 * len(rows))
        self._lo[a:b:2], self._hi[a:b:2] = lo, left_hi
        self._lo[a + 1:b:2], self._hi[a + 1:b:2] = right_lo, hi
        self._parent[a:b] = np.repeat(rows, 2)
        self._split[a:b] = -1
        self._child[a:b] = -1
        self._depth[a:b] = np.repeat(depth, 2)
        self._n = b
        self._split[rows] = axes
        self._child[rows] = first
        return np.arange(first[0], first[-1] + 2) if len(rows) else np.array([], dtype=int)

    # ------------------------------------------------------------ serialisation
    def encode(self, label: Callable[[int], str]) -> list[str]:
        """Per root, the preorder of its cells: a digit (the side halved) for a split cell,
        ``label(row)`` (one letter) for a leaf."""
        out = []
        for r in range(self.n_roots):
            tokens, stack = [], [r]
            while stack:
                i = stack.pop()
                if self.split[i] < 0:
                    tokens.append(label(i))
                else:
                    tokens.append(str(int(self.split[i])))
                    stack += [self.child[i] + 1, self.child[i]]
            out.append("".join(tokens))
        return out

    @classmethod
    def decode(cls, edges: Sequence[Sequence[float]], codes: Sequence[str]
               ) -> tuple[CellTree, dict[int, str]]:
        """The tree of :meth:`encode` and each leaf's label."""
        tree = cls(edges)
        if len(codes) != tree.n_roots:
            raise ValueError(f"{len(codes)} root codes for {tree.n_roots} root cells")
        labels: dict[int, str] = {}
        for r, code in enumerate(codes):
            stack, pos = [r], 0
            while stack:
                if pos >= len(code):
                    raise ValueError(f"root {r}: the cell code ends early")
                i, t = stack.pop(), code[pos]
                pos += 1
                if t.isdigit():
                    first = tree.halve(np.array([i]), np.array([int(t)]))[0]
                    stack += [first + 1, first]
                else:
                    labels[i] = t
            if pos != len(code):
                raise ValueError(f"root {r}: {len(code) - pos} extra tokens in the cell code")
        return tree, labels
