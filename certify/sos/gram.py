"""Gram bases and the Gram-to-coefficient map (paper, Theorem 1: ``p = (x^𝔹)ᵀ Q x^𝔹``).

Basis selection for an SOS constraint on ``p`` (docs/sos.md, "Programs"):

* **Newton polytope** — every square ``q_i²`` of an SOS decomposition of ``p`` has
  ``New(q_i) ⊆ ½ New(p)`` (Reznick), so 𝔹 can be limited to ``β`` with ``2β ∈ conv(supp p)``.
  For a ``p`` with unknown coefficients the support is every monomial that *may* be nonzero,
  whose hull contains the hull of every actual support: the reduction stays sound.
* **Diagonal consistency** — if ``x^{2β}`` is not in the support of ``p`` and ``2β`` is not
  ``β' + β''`` for two *distinct* basis elements of one block, the diagonal entries ``Q_ββ``
  must sum to zero, so (being ``≥ 0``) they vanish with their rows: drop ``β`` and repeat.
* **Cliques** (correlative sparsity) — one Gram block per clique of variables, each over the
  monomials of that clique only.
* **Term sparsity** (opt-in, ``terms="sparse"``; the first step of TSSOS, Wang, Magron and
  Lasserre 2021) — within each block, the graph joining ``β, γ`` when ``β + γ`` is in the
  support (or ``β = γ``); one block per connected component. This is a *restriction*: a
  certificate over the split blocks is one over the whole block with zeros between the
  components, so whatever validates is still proved; the relaxation may only get weaker.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from certify.errors import DegreeError, UndeclaredVariableError
from certify.poly import arrays as A
from certify.poly.hull import in_hull


def all_monomials(n_vars: int, max_deg: int, min_deg: int = 0) -> np.ndarray:
    """Exponents ``min_deg <= |β| <= max_deg`` in graded-lex order, shape ``(M, n_vars)``
    (the order of ``torch_ratnn.monomials``: within a degree, the sorted index tuples of
    ``itertools.combinations_with_replacement`` come lexicographically descending).
    Cached; the array is read-only."""
    return _all_monomials(int(n_vars), int(max_deg), int(min_deg))


@functools.lru_cache(maxsize=256)
def _all_monomials(n_vars: int, max_deg: int, min_deg: int) -> np.ndarray:
    parts = [np.zeros((0, n_vars), dtype=np.int64)]
    for d in range(max(min_deg, 0), max_deg + 1):
        if n_vars == 0:
            if d == 0:
                parts.append(np.zeros((1, 0), dtype=np.int64))
            continue
        idx = np.fromiter(itertools.chain.from_iterable(
            itertools.combinations_with_replacement(range(n_vars), d)), dtype=np.int64)
        m = len(idx) // d if d else 1
        flat = np.repeat(np.arange(m) * n_vars, d) + idx
        parts.append(np.bincount(flat, minlength=m * n_vars).reshape(m, n_vars))
    out = np.vstack(parts).astype(np.int64)
    out.setflags(write=False)
    return out


def candidate_blocks(vars: tuple[str, ...], support: np.ndarray,
                     cliques: Sequence[Sequence[str]] | None) -> list[np.ndarray]:
    """Full bases ``|β| <= ⌊deg/2⌋`` (per clique when given), lifted to ``vars``."""
    degs = support.sum(axis=1)
    hi, lo = int(degs.max()) // 2, (int(degs.min()) + 1) // 2
    if cliques is None:
        return [all_monomials(len(vars), hi, lo)]
    blocks = []
    for clique in cliques:
        clique = tuple(clique)
        unknown = [v for v in clique if v not in vars]
        if unknown:
            raise UndeclaredVariableError(
                f"clique {list(clique)} names {unknown}, which the expression does not use "
                f"(its variables are {vars})")
        blocks.append(A.lift(all_monomials(len(clique), hi, lo), clique, vars))
    return blocks


def newton_filter(blocks: list[np.ndarray], support: np.ndarray) -> list[np.ndarray]:
    """Keep ``β`` with ``2β`` in the convex hull of the support."""
    return [b[in_hull(2 * b, support)] if len(b) else b for b in blocks]


def diagonal_filter(blocks: list[np.ndarray], support: np.ndarray) -> list[np.ndarray]:
    """Iteratively drop ``β`` whose ``2β`` is neither in the support nor a cross term."""
    while True:
        sums = []
        for b in blocks:
            i, j = np.triu_indices(len(b), k=1)
            sums.append(b[i] + b[j])
        cross = np.vstack(sums) if sums else np.zeros((0, support.shape[1]), dtype=np.int64)
        doubles = [2 * b for b in blocks]
        ids = A.row_ids(support, cross, *doubles)
        ok = np.zeros(int(max(x.max(initial=-1) for x in ids)) + 1, dtype=bool)
        ok[ids[0]] = True
        ok[ids[1]] = True
        keep = [ok[d] for d in ids[2:]]
        if all(k.all() for k in keep):
            return blocks
        blocks = [b[k] for b, k in zip(blocks, keep, strict=False)]


def term_filter(blocks: list[np.ndarray], support: np.ndarray) -> list[np.ndarray]:
    """Split each block along the connected components of its term-sparsity graph: ``β ~ γ``
    when ``β + γ`` is in the support or is ``2δ`` for a basis element ``δ`` (module
    docstring)."""
    from scipy.sparse.csgraph import connected_components

    doubles = [2 * b for b in blocks]
    pairs = [np.triu_indices(len(b), k=1) for b in blocks]
    sums = [b[i] + b[j] for b, (i, j) in zip(blocks, pairs, strict=True)]
    ids = A.row_ids(support, *doubles, *sums)
    known = np.zeros(int(max(x.max(initial=-1) for x in ids)) + 1, dtype=bool)
    for x in ids[: 1 + len(blocks)]:
        known[x] = True
    out = []
    for b, (i, j), sid in zip(blocks, pairs, ids[1 + len(blocks):], strict=True):
        hit = known[sid]
        graph = sp.coo_matrix((np.ones(int(hit.sum())), (i[hit], j[hit])),
                              shape=(len(b), len(b)))
        n, label = connected_components(graph, directed=False)
        out += [b[label == c] for c in range(n)]
    return out


def select_blocks(vars: tuple[str, ...], support: np.ndarray, basis, cliques,
                  newton: bool = True, diagonal: bool = True, guard=None,
                  terms: str = "full") -> list[np.ndarray]:
    """Gram bases for an SOS constraint on a polynomial with the given (possible) support;
    ``guard(size)`` is called on each block size before the quadratic diagonal step;
    ``terms="sparse"``: split by term sparsity (:func:`term_filter`)."""
    if terms not in ("full", "sparse"):
        raise DegreeError(f"terms must be 'full' or 'sparse', got {terms!r}")
    if len(support) == 0:
        return []
    key = None
    if basis is None or isinstance(basis, str):  # a function of these contents: remembered
        key = (vars, support.shape, support.dtype.str, support.tobytes(), basis,
               None if cliques is None else tuple(map(tuple, cliques)), newton, diagonal, terms)
        hit = _BLOCKS.get(key)
        if hit is not None:
            for k in hit[0] if guard is not None else ():
                guard(k)
            return list(hit[1])
    sizes, blocks = _select(vars, support, basis, cliques, newton, diagonal, guard, terms)
    if key is not None:
        if len(_BLOCKS) >= _BLOCKS_MAX:
            _BLOCKS.clear()
        for b in blocks:
            b.setflags(write=False)
        _BLOCKS[key] = (sizes, tuple(blocks))
    return blocks


_BLOCKS: dict = {}  # the arguments of select_blocks (by content) → (guarded sizes, bases)
_BLOCKS_MAX = 256


def _select(vars, support, basis, cliques, newton, diagonal, guard, terms
            ) -> tuple[list[int], list[np.ndarray]]:
    """:func:`select_blocks`, and the block sizes it passed to ``guard``."""
    if basis is not None and not isinstance(basis, str):
        blocks = [_explicit(basis, vars)]
        newton = diagonal = False
    else:
        if isinstance(basis, str) and basis not in ("newton", "full"):
            raise DegreeError(f"basis must be None, 'newton', 'full' or monomials, got {basis!r}")
        if basis == "full":
            newton = diagonal = False
        blocks = candidate_blocks(vars, support, cliques)
    if newton:
        blocks = newton_filter(blocks, support)
    sizes = [len(b) for b in blocks]
    if guard is not None:
        for k in sizes:
            guard(k)
    if diagonal:
        blocks = diagonal_filter(blocks, support)
    if terms == "sparse":
        blocks = term_filter([b for b in blocks if len(b)], support)
        if diagonal:
            blocks = diagonal_filter(blocks, support)
    return sizes, [b for b in blocks if len(b)]


def _explicit(basis, vars: tuple[str, ...]) -> np.ndarray:
    from certify.poly.polynomial import Polynomial

    if isinstance(basis, np.ndarray) or (isinstance(basis, Sequence) and basis
                                         and not isinstance(basis[0], Polynomial)):
        e = np.asarray(basis, dtype=np.int64)
        if e.ndim != 2 or e.shape[1] != len(vars):
            raise DegreeError(
                f"an explicit basis of exponents needs shape (m, {len(vars)}) over {vars}, "
                f"got {e.shape}")
        return A.unique_rows(e)[0]
    rows = []
    for m in basis:
        if not isinstance(m, Polynomial) or m.n_terms != 1:
            raise DegreeError(f"basis element {m!r} is not a monomial")
        rows.append(m.with_vars(vars).exponents[0])
    return A.unique_rows(np.asarray(rows, dtype=np.int64).reshape(-1, len(vars)))[0]


def triangle(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the upper-triangle entries, column by column (Clarabel's svec
    order): ``(0,0), (0,1), (1,1), (0,2), ...``."""
    hit = _TRIANGLES.get(n)
    if hit is None:
        c, r = np.tril_indices(n)
        r.setflags(write=False)
        c.setflags(write=False)
        hit = (r, c)
        if n <= 4096:
            _TRIANGLES[n] = hit
    return hit


_TRIANGLES: dict = {}  # n → triangle(n), read only


def gram_map(basis: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
    """The map ``svec-free triangle entries q → coefficients of (x^𝔹)ᵀ Q x^𝔹``.

    Returns the exponents ``𝔹 + 𝔹`` (graded-lex) and a sparse ``(|𝔹+𝔹|, n(n+1)/2)`` matrix
    ``G``: ``coeff_α = Σ G[α, t] q_t`` with weight 1 on the diagonal and 2 off it (the
    paper's ``⟨Q, A_α⟩``). Built by index arithmetic, no loop over entries; remembered by
    the basis' content, its arrays read only (callers copy what they change).
    """
    key = (basis.shape, basis.dtype.str, basis.tobytes())
    hit = _GRAM_MAPS.get(key)
    if hit is None:
        if len(_GRAM_MAPS) >= 512:
            _GRAM_MAPS.clear()
        i, j = triangle(len(basis))
        exps = basis[i] + basis[j]
        uniq, inv = A.unique_rows(exps)
        w = np.where(i == j, 1.0, 2.0)
        g = sp.csr_matrix((w, (inv, np.arange(len(i)))), shape=(len(uniq), len(i)))
        for a in (uniq, g.data, g.indices, g.indptr):
            a.setflags(write=False)
        hit = _GRAM_MAPS[key] = (uniq, g)
    return hit


_GRAM_MAPS: dict = {}  # basis bytes → (exponents, G), read only (remembered by content)
