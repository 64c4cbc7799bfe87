"""Valid per-neuron inequalities for the exact Rtanh encoding of an exported network, so that
a low-degree Positivstellensatz can use them (:func:`certify.reach` at degree 2).

:func:`certify.export` encodes an Rtanh neuron by its equality (v² + 4)φ − 4v = 0
(eq. (rtanheq)), which is cubic: at Psatz degree 2 its multiplier can only be zero, and the
neuron would be bounded by its box alone. On the exported box ``v ∈ [l, u]`` of the
pre-activation, two kinds of inequalities hold on that graph and are at most quadratic:

1. **lines** ``φ − (a_lo v + b_lo) ≥ 0`` and ``(a_hi v + b_hi) − φ ≥ 0``: the neuron's
   CROWN relaxation (:func:`certify.bounds.linear.relaxation`, whose Rtanh intercepts are
   computed rigorously); the coefficients ``1, a, b`` enter as they are, so the polynomials
   are exact.
2. **local sector** ``(φ − α v)(β v − φ) ≥ 0`` with ``α ≤ 4/(M² + 4)``, ``β ≥ 4/(m² + 4)``,
   ``M = max |v|`` and ``m = min |v|`` on ``[l, u]`` (``m = 0`` if ``l ≤ 0 ≤ u``): since
   ``φ/v = 4/(v² + 4)`` is even and decreasing in ``|v|``, ``α ≤ φ/v ≤ β``, and the product
   equals ``v²(φ/v − α)(β − φ/v) ≥ 0``. Expanded, it is ``−φ² + (α + β) vφ − αβ v²``; the
   polynomial used has ``α + β`` rounded up and ``αβ`` rounded down, which only adds
   ``δ₁ vφ + δ₂ v²`` with ``δ₁, δ₂ ≥ 0`` and ``vφ = 4v²/(v² + 4) ≥ 0``, so it is still
   non-negative on the graph.

Both hold at every point of the exported set (the pre-activation's box is sound), so adding
them changes no certificate's validity, only its tightness. The same sector is derived for
Lyapunov programs in :mod:`certify.roa.lyapunov`.
"""

from __future__ import annotations

import math

import numpy as np

from certify.bounds.linear import relaxation
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet
from torch_ratnn import Rtanh

__all__ = ["rtanh_cuts"]


def _pre_variable(h: Polynomial, phi: str) -> str | None:
    """The pre-activation of ``h = (v² + 4)φ − 4v`` when ``v`` is one variable (``.pre``)."""
    v = h.subs({phi: 0.0}) * (-0.25)  # exact: a power of two
    if v.degree != 1:
        return None
    used = [x for x, e in zip(v.vars, v.exponents.any(axis=0), strict=True) if e]
    if len(used) != 1 or v.n_terms != 1:
        return None
    name = used[0]
    return name if v == Polynomial.variable(name) else None


def rtanh_cuts(S: SemialgebraicSet) -> SemialgebraicSet | None:
    """The lines and local sector (module docstring) of every Rtanh neuron of ``S`` whose
    pre-activation is a boxed variable, as a set over those variables; ``None`` if none."""
    ineq, labels, used = [], [], []
    for h, label in zip(S.equalities, S.equality_labels, strict=True):
        if not label.endswith(": Rtanh"):
            continue
        phi_name = label.removesuffix(": Rtanh") + ".post"
        if phi_name not in h.vars:
            continue
        v_name = _pre_variable(h, phi_name)
        if v_name is None or v_name not in S.boxes:
            continue
        lo, hi = (float(x) for x in S.boxes[v_name])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        phi, v = Polynomial.variable(phi_name), Polynomial.variable(v_name)
        r = relaxation(Rtanh(), np.array([lo]), np.array([hi]))
        ineq += [phi - float(r.slope_lo[0]) * v - float(r.icpt_lo[0]),
                 float(r.slope_hi[0]) * v + float(r.icpt_hi[0]) - phi]
        big = max(abs(lo), abs(hi))
        small = 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))
        a = math.nextafter(4.0 / math.nextafter(big * big + 4.0, math.inf), 0.0) * (1 - 1e-12)
        b = min(1.0, math.nextafter(4.0 / math.nextafter(small * small + 4.0, 0.0), math.inf)
                * (1 + 1e-12))
        ineq.append(math.nextafter(a + b, math.inf) * v * phi - phi * phi
                    - math.nextafter(a * b, 0.0) * v * v)
        stem = label.removesuffix(": Rtanh")
        labels += [f"{stem}: Rtanh line, lower", f"{stem}: Rtanh line, upper",
                   f"{stem}: Rtanh sector [{a:.4g}, {b:.4g}]"]
        used += [v_name, phi_name]
    if not ineq:
        return None
    return SemialgebraicSet(list(dict.fromkeys(used)), inequalities=ineq,
                            inequality_labels=labels)


def without_cut_equalities(S: SemialgebraicSet, degree: int) -> SemialgebraicSet:
    """``S`` without the Rtanh equalities of degree above ``degree`` whose neuron has the
    cuts of :func:`rtanh_cuts` in ``S`` (a Psatz of that degree cannot use them). Dropping a
    constraint only enlarges the set, so every bound over the result holds over ``S``."""
    cut = {lab.split(": Rtanh line")[0] for lab in S.inequality_labels if ": Rtanh line" in lab}
    keep = [k for k, (h, lab) in enumerate(zip(S.equalities, S.equality_labels, strict=True))
            if not (h.degree > degree and lab.endswith(": Rtanh")
                    and lab.removesuffix(": Rtanh") in cut)]
    if len(keep) == len(S.equalities):
        return S
    return SemialgebraicSet(S.variables, [S.equalities[k] for k in keep], S.inequalities,
                            S.boxes, equality_labels=[S.equality_labels[k] for k in keep],
                            inequality_labels=S.inequality_labels)
