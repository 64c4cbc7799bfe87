"""The level-set program of eq. (sosroa) (``task="roa"``): with V fixed, maximise γ with
|z|^{2m}(V − γ) + p_k d_k SOS, p_k SOS, for each face (z_i − lo_i)(hi_i − z_i) of B and each
region inequality d_k (:func:`certify.roa.obligations.level_set_faces`: none dropped).
At a point z ≠ z* with d_k(z) < 0 the identity gives |z|^{2m}(V − γ) ≥ −p_k d_k ≥ 0, so
{V < γ} ⊆ B ∩ region; V decreases there, so it is invariant and a region of attraction.
m = 1 as in the paper, larger where d_k's degree exceeds deg V + 2 (so that p_k exists).
γ = 1 is already proved by the Lyapunov program when the region is a box."""

from __future__ import annotations

import math

import numpy as np

from certify.loops.loop import Loop
from certify.poly.polynomial import Polynomial
from certify.roa.lyapunov import on_state_equalities
from certify.roa.obligations import level_set_faces
from certify.sos import SOSProgram

__all__ = ["ellipse_area", "level_program", "quadratic_area"]


def level_program(loop: Loop, V: Polynomial, degree: int):
    """Eq. (sosroa) (module docstring): maximise γ with |z|^{2m}(V − γ) + p_k d_k SOS for
    every face of :func:`~certify.roa.obligations.level_set_faces`."""
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    zc = {s: Polynomial.variable(s) for s in loop.states}
    norm = sum((zc[s] * zc[s] for s in loop.states), start=Polynomial.zero())
    for d, lab in level_set_faces(loop):
        m = max(1, -(-(d.degree - degree) // 2))  # 2m + deg V ≥ deg d_k
        top = degree + 2 * m
        k = top - d.degree
        k -= k % 2
        expr = norm ** m * (V - gamma) + prog.sos_poly(loop.states, k) * d
        prog.add_sos(on_state_equalities(prog, loop, expr, top), label=f"level set in {lab}")
    prog.maximize(gamma)
    return prog, gamma


def ellipse_area(Vc: Polynomial, loop: Loop, gamma: float) -> float | None:
    """πγ/√det P when the centred V is a quadratic form zᵀPz in two user states (then
    {V ≤ γ}, proved inside the box, is that ellipse); None otherwise."""
    if len(loop.states) != 2 or tuple(loop.states) != tuple(loop.plant.states):
        return None
    return quadratic_area(Vc, tuple(loop.states), gamma)


def quadratic_area(Vc: Polynomial, states: tuple[str, ...], gamma: float) -> float | None:
    """πγ/√det P of a quadratic form V = zᵀPz in the two ``states``; None otherwise."""
    q = Vc.with_vars(states)
    if not q.n_terms or np.any(q.exponents.sum(axis=1) != 2):
        return None
    p00, p11 = q.coefficient([2, 0]), q.coefficient([0, 2])
    p01 = 0.5 * q.coefficient([1, 1])
    det = p00 * p11 - p01 * p01
    return float(math.pi * gamma / math.sqrt(det)) if p00 > 0 and det > 0 else None
