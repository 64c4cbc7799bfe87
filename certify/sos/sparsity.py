"""Correlative sparsity (Waki, Kim, Kojima and Muramatsu 2006): the cliques of
``cliques="auto"`` in :meth:`certify.sos.program.SOSProgram.add_nonneg`.

The *correlative sparsity graph* of a Positivstellensatz constraint (paper, eq. (psatz))
has one node per indeterminate and an edge between two indeterminates that occur together
in a term of the expression, or anywhere in one constraint ``g_i ≥ 0`` / ``h_j = 0`` (its
multiplier multiplies the whole constraint). A chordal extension of that graph has few
maximal cliques (found here by minimum-degree elimination); each becomes one Gram block,
and each multiplier lives on the smallest clique that contains its constraint's variables.
For an exported network the cliques are consecutive layers: a neuron's equality couples
its layer's variable with the previous layer's (paper, eq. (nnconstab)).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["constraint_groups", "chordal_cliques", "smallest_clique"]


def _used(vars: tuple[str, ...], exps: np.ndarray, rows: np.ndarray | None = None) -> list:
    """Per term (or all terms together when ``rows`` is None): the variables it uses."""
    if not len(vars) or not len(exps):
        return []
    mask = exps > 0 if rows is None else exps[rows] > 0
    names = np.asarray(vars, dtype=object)
    return [tuple(names[m]) for m in mask]


def constraint_groups(expr_vars: tuple[str, ...], expr_exps: np.ndarray,
                      constraints: Iterable) -> list[tuple[str, ...]]:
    """The groups of co-occurring variables: each term of the expression, each constraint."""
    groups = list(dict.fromkeys(_used(expr_vars, expr_exps)))
    for p in constraints:
        if p.n_terms:
            used = tuple(v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u)
            if used:
                groups.append(used)
    return groups


def chordal_cliques(nodes: Sequence[str], groups: Iterable[Sequence[str]]
                    ) -> list[tuple[str, ...]]:
    """Maximal cliques of a chordal extension of the sparsity graph on ``nodes`` (every group
    a complete subgraph), by minimum-degree elimination: eliminating ``v`` makes its
    remaining neighbours a clique (the fill), and ``{v} ∪ neighbours`` is a clique of the
    extension; the maximal ones are all of its maximal cliques. Each clique is listed in the
    order of ``nodes``, largest first."""
    order = {v: i for i, v in enumerate(nodes)}
    adj: dict[str, set[str]] = {v: set() for v in nodes}
    for group in dict.fromkeys(tuple(g) for g in groups):
        members = set(group)
        for v in group:
            adj.setdefault(v, set()).update(members)
    for v, nb in adj.items():
        nb.discard(v)
    cliques: list[set[str]] = []
    while adj:
        v = min(adj, key=lambda u: (len(adj[u]), order.get(u, len(order))))
        nb = adj.pop(v)
        for u in nb:
            adj[u].discard(v)
            adj[u].update(nb - {u})
        c = nb | {v}
        if not any(c <= d for d in cliques):
            cliques.append(c)
    cliques = [c for c in cliques if not any(c < d for d in cliques)]
    out = [tuple(sorted(c, key=lambda u: order.get(u, len(order)))) for c in cliques]
    return sorted(out, key=lambda c: (-len(c), [order.get(u, 0) for u in c]))


def smallest_clique(need: Iterable[str], cliques: Sequence[Sequence[str]]
                    ) -> tuple[str, ...] | None:
    """The smallest clique containing every variable of ``need`` (None if there is none)."""
    need = set(need)
    best = None
    for c in cliques:
        if need <= set(c) and (best is None or len(c) < len(best)):
            best = tuple(c)
    return best
