"""Quadratic programs over Rtanh networks without the pre-activation variables.

The exact Rtanh equality (v² + 4)φ − 4v = 0 (eq. (rtanheq)) is cubic, so :func:`certify.export`
binds each Rtanh neuron's affine input ℓ(x) = w·x + b to a variable ``….pre`` by the exact
equality pre − ℓ(x) = 0. A program of Psatz degree 2 cannot use the cubic equality (no
multiplier fits) nor the boxes (they are positive at the equilibrium); what it uses of a
pre-activation is the linear equality and the derived local sector
(φ − a·pre)(pre − φ) ≥ 0. Substituting pre = ℓ(x) into the sector removes the variable,
its equality and its box: the loop's Gram basis loses one linear monomial per neuron, and
the decrease program shrinks from the tanh network's size plus the pre-activations to the
tanh network's size (a block of k(k+1)/2 scaling entries costs ~k⁶ per interior-point
iteration). The substituted sector holds wherever the forward pass does (pre = ℓ(x) there),
so the program's hypotheses still hold on the network's graph: sound. It is expanded in
exact rationals and rounded to float64; the rounding goes to the decrease certificate's
margin like every other derived sector's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from certify.loops.sectors import exact_sector
from certify.poly.polynomial import Polynomial
from certify.roa.options import SINGLE_LYAPUNOV_DEGREE

__all__ = ["eliminate_rtanh_pre", "network_psatz_degree", "reduce_quadratic"]


def network_psatz_degree(loop: Any, lyapunov_degree: int, multiplier_degree: int | None,
                         network_degree: int | None) -> int:
    """The Psatz degree that the decrease program gives constraints over network-internal
    variables: ``multiplier_degree``, else the decrease polynomial's degree (V composed with
    the dynamics) rounded up to even; capped by ``network_degree``."""
    if multiplier_degree is not None:
        D = multiplier_degree
    else:
        f = max((p.degree for p in loop.dynamics()), default=1)
        need = max(2, lyapunov_degree * f if loop.model.time == "discrete"
                   else lyapunov_degree - 1 + f)
        D = need + need % 2
    return D if network_degree is None else min(D, network_degree)


def _used(p: Polynomial) -> tuple[str, ...]:
    if not p.n_terms:
        return ()
    return tuple(v for v, u in zip(p.vars, p.exponents.any(axis=0), strict=True) if u)


def _definitions(loop: Any) -> dict[str, tuple[Polynomial, str]]:
    """pre name → (ℓ, φ name) for every Rtanh neuron whose pre-activation is bound by an
    exact linear equality pre − ℓ = 0 and whose variables are all centred at 0."""
    S = loop.S
    posts = {}
    for lab in S.equality_labels:
        if lab.endswith(": Rtanh"):
            stem = lab.removesuffix(": Rtanh")
            posts[f"{stem}.pre"] = f"{stem}.post"
    out = {}
    for h, lab in zip(S.equalities, S.equality_labels, strict=True):
        if not lab.endswith(": pre-activation"):
            continue
        pre = lab.split(":")[0] + ".pre"
        if pre not in posts or pre not in h.vars or h.degree != 1:
            continue
        if h.coefficient([1 if v == pre else 0 for v in h.vars]) != 1.0:
            continue
        ell = Polynomial.variable(pre) - h  # h = pre − ℓ, exact (float coefficients)
        if pre in _used(ell):
            continue
        if any(loop.center.get(v, 0.0) != 0.0 for v in [pre, posts[pre], *_used(ell)]):
            continue
        if ell.n_terms and np.any(ell.exponents.sum(axis=1) == 0) and \
                ell.coefficient([0] * len(ell.vars)) != 0.0:
            continue
        out[pre] = (ell, posts[pre])
    return out


def eliminate_rtanh_pre(loop: Any) -> list[str]:
    """Remove from the loop's constraint lists every eligible Rtanh pre-activation
    (:func:`_definitions`): its equality, its box, its cubic Rtanh equality and its derived
    sector, which comes back with pre = ℓ(x) substituted (module docstring). Only for
    programs of Psatz degree ≤ 2 over the network (the caller checks). Returns the removed
    variables."""
    defs = _definitions(loop)
    if not defs:
        return []
    gone = set(defs)

    def keep(g: Polynomial) -> bool:
        return not gone.intersection(_used(g))

    sectors = []
    for pre, (ell, post) in defs.items():
        lo, hi = loop.S.boxes[pre]
        m = max(abs(lo), abs(hi))
        a = math.nextafter(4.0 / (m * m + 4.0), 0.0) * (1 - 1e-12)
        g, err = exact_sector(Polynomial.variable(post), ell, a, 1.0)
        stem = pre.removesuffix(".pre")
        sectors.append((g, err, f"{stem}: Rtanh sector [{a:.3g}, 1] over w·x + b (derived)"))
    loop.equalities = [c for c in loop.equalities if keep(c[0])]
    loop.inequalities = [c for c in loop.inequalities if keep(c[0])] + sectors
    loop.box_ineqs = [c for c in loop.box_ineqs if keep(c[0])]
    loop.vars = tuple(v for v in loop.vars if v not in gone)
    return sorted(gone)


def reduce_quadratic(loop: Any, options: Any) -> list[str]:
    """:func:`eliminate_rtanh_pre` when the decrease program gives the network's constraints
    Psatz degree ≤ 2 (``options``: a :class:`~certify.roa.options.CertifyOptions`);
    returns the removed variables (none otherwise)."""
    D = network_psatz_degree(loop, options.lyapunov_degree or SINGLE_LYAPUNOV_DEGREE,
                             options.multiplier_degree, options.network_degree)
    return eliminate_rtanh_pre(loop) if D <= 2 else []
