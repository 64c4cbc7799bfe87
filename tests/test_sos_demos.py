"""SOSTOOLS demos and classic examples, each with a checked certificate (docs/sos.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from certify import SOSProgram, variables
from certify.poly.polynomial import Polynomial


@dataclass
class StandInSet:
    """Duck-typed stand-in for certify.SemialgebraicSet."""

    variables: tuple[str, ...]
    inequalities: list[Polynomial] = field(default_factory=list)
    equalities: list[Polynomial] = field(default_factory=list)
    boxes: dict[str, tuple[float, float]] = field(default_factory=dict)


def goldstein_price():
    x, y = variables("x y")
    return (1 + (x + y + 1) ** 2 * (19 - 14 * x + 3 * x**2 - 14 * y + 6 * x * y + 3 * y**2)) * (
        30 + (2 * x - 3 * y) ** 2 * (18 - 32 * x + 12 * x**2 + 48 * y - 36 * x * y + 27 * y**2))


@pytest.mark.parametrize("solver", ["clarabel", "scs"])
def test_sosdemo1_is_sos(solver):
    x1, x2 = variables("x1 x2")
    prog = SOSProgram("x1 x2")
    prog.add_sos(2 * x1**4 + 2 * x1**3 * x2 - x1**2 * x2**2 + 5 * x2**4)
    sol = prog.solve(solver=solver)
    assert sol.status == "optimal" and sol.validated
    assert sol.block_sizes == [3]  # Newton polytope: x1², x1x2, x2²
    assert sol.validation.sos[0].method == "float" and sol.validation.sos[0].min_margin > 0


def test_sosdemo2_lyapunov():
    x1, x2, x3 = variables("x1 x2 x3")
    f = [(-x1**3 - x1 * x3**2) * (x3**2 + 1),
         (-x2 - x1**2 * x2) * (x3**2 + 1),
         (-x3 + 3 * x1**2 * x3) * (x3**2 + 1) - 3 * x3]
    prog = SOSProgram("x1 x2 x3")
    V = prog.poly("x1 x2 x3", monomials=[x1**2, x2**2, x3**2])
    prog.add_sos(V - (x1**2 + x2**2 + x3**2))
    vdot = sum(g * fi for g, fi in zip(V.grad(["x1", "x2", "x3"]), f, strict=False))
    prog.add_sos(-vdot)
    sol = prog.solve()
    assert sol.validated, sol.validation
    v = sol.value(V)
    assert v.n_terms == 3 and (v.coeffs > 1).all()
    assert (v - (x1**2 + x2**2 + x3**2)).coeffs.min() > 0


def test_goldstein_price_validated_bound_on_its_box():
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    on = StandInSet(("x", "y"), boxes={"x": (-2, 2), "y": (-2, 2)})
    mult = prog.add_nonneg(goldstein_price() - gamma, on=on, degree=8)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.validated, sol.attempts
    assert 2.99 <= sol.validated_bound <= 3.0
    assert abs(sol.value(gamma) - 3.0) < 1e-3
    assert len(mult.sos) == 2 and sol.value(mult.sos[0]).degree == 6


def test_goldstein_price_global_lower_bound_is_validated():
    # SOSTOOLS sosdemo3: maximise γ with GP − γ SOS over all of R²; the minimum is 3 at
    # (0, −1). The degree-8 form 9(x+y)⁴(2x−3y)⁴ vanishes on two lines, so every Gram matrix
    # is singular and Clarabel stops at AlmostSolved with γ ≈ 3.00009 > 3. Facial reduction
    # finds the forced kernel (15 → 9 monomial combinations) and the certificate on that face
    # is proved exactly; the validated bound never exceeds the minimum.
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    prog.add_sos(goldstein_price() - gamma)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.validated, sol.attempts
    assert 2.99 <= sol.validated_bound <= 3.0
    assert sol.validation.sos[0].method == "exact"
    assert [len(w) for w in sol.faces.values()] == [9]
    assert sol.value(gamma, certificate=True) == sol.validated_bound


def test_motzkin_is_not_sos_but_times_x2_plus_y2_is():
    x, y = variables("x y")
    motzkin = x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1
    prog = SOSProgram("x y")
    prog.add_sos(motzkin)
    sol = prog.solve()
    assert not sol.validated
    assert sol.status in ("infeasible", "inaccurate")
    prog = SOSProgram("x y")
    prog.add_sos((x**2 + y**2) * motzkin)
    sol = prog.solve()
    assert sol.validated, sol.validation
    # zeros at (±1, ±1) force a singular Gram matrix: proved by the exact rational check
    assert sol.validation.sos[0].method == "exact"


@pytest.mark.parametrize("rhs", ["linear", "cubic"])
def test_unstable_system_has_no_lyapunov_certificate(rhs):
    (x,) = variables("x")
    f = x if rhs == "linear" else x - x**3
    prog = SOSProgram("x")
    V = prog.poly("x", monomials=[x**2, x**4])
    prog.add_sos(V - 0.01 * x**2)
    prog.add_sos(-V.diff("x") * f - 0.01 * x**2)
    sol = prog.solve()
    assert not sol.validated
    assert sol.status != "optimal"


def test_putinar_with_equalities_and_inequalities():
    # x + y >= -sqrt(2) - tiny on the circle x² + y² = 1: needs the free multiplier
    x, y = variables("x y")
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    on = StandInSet(("x", "y"), inequalities=[1 - x], equalities=[x**2 + y**2 - 1])
    mult = prog.add_nonneg(x + y - gamma, on=on, degree=2)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.validated, sol.attempts
    assert -2**0.5 - 1e-4 <= sol.validated_bound <= -2**0.5 + 1e-9
    assert len(mult.free) == 1 and len(mult.sos) == 1
