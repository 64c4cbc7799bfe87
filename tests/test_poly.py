"""certify.poly.polynomial: polynomials as arrays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from certify.errors import (
    DimensionError,
    NonlinearInDecisionVariablesError,
    NotPolynomialError,
    UndeclaredVariableError,
)
from certify.poly.polynomial import DecisionSpace, PolyExpr, Polynomial, jacobian, variables
from torch_ratnn.monomials import monomial_exponents


def test_layout_is_shared_graded_lex_order():
    x, y = variables("x y")
    p = (1 + x + y) ** 2
    assert p.vars == ("x", "y")
    assert p.exponents.dtype == np.int64 and p.coeffs.dtype == np.float64
    assert [tuple(r) for r in p.exponents] == list(monomial_exponents(2, 2))
    assert p.coeffs.tolist() == [1, 2, 2, 1, 2, 1]
    assert p.degree == 2 and p.n_terms == 6


def test_constructors_and_repr():
    p = Polynomial.from_terms("x y", [[4, 0], [1, 1], [0, 0], [1, 1]], [2, 0.5, -3, 0.5])
    assert repr(p) == "2*x^4 + x*y - 3"
    assert Polynomial.zero("x").is_zero() and Polynomial.zero().n_terms == 0
    assert Polynomial.constant(2.5, "x y").vars == ("x", "y")
    assert repr(Polynomial.variable("z")) == "z"
    with pytest.raises(DimensionError):
        Polynomial.from_terms("x", [[1], [2]], [1.0])
    with pytest.raises(NotPolynomialError):
        Polynomial.from_terms("x", [[-1]], [1.0])


def test_arithmetic_scalars_and_merge_by_name():
    x, y, z = variables("x y z")
    p = x * y + 2
    q = z - y
    s = p + q
    assert s.vars == ("x", "y", "z")
    assert (q + p).vars == ("z", "y", "x")
    assert (np.float64(2.0) * x).allclose(2 * x)
    assert (3 - x).allclose(-(x - 3))
    assert ((x + y) ** 2 - x**2 - 2 * x * y - y**2).is_zero()
    assert (x / 2).allclose(0.5 * x)
    with pytest.raises(NotPolynomialError):
        x**-1
    with pytest.raises(NotPolynomialError):
        x**0.5
    with pytest.raises(NotPolynomialError):
        1.0 / x


def test_diff_grad_jacobian_subs():
    x, y = variables("x y")
    p = x**3 * y + 2 * y**2
    assert p.diff("x").allclose(3 * x**2 * y)
    assert p.diff(y).allclose(x**3 + 4 * y)
    assert p.diff("w").is_zero()
    g = p.grad()
    assert len(g) == 2 and g[1].allclose(x**3 + 4 * y)
    J = jacobian([x * y, x + y], [x, y])
    assert J[0][0].allclose(y) and J[1][1].allclose(Polynomial.constant(1))
    assert p.subs({"x": y + 1}).allclose((y + 1) ** 3 * y + 2 * y**2)
    assert p.subs({x: 2, y: 3}).allclose(Polynomial.constant(8 * 3 + 18))
    swapped = p.subs({"x": y, "y": x})  # simultaneous, not sequential
    assert swapped.allclose(y**3 * x + 2 * x**2)


def test_evaluate_numpy_torch_dict():
    x, y = variables("x y")
    p = 2 * x**4 + x * y - 3
    pts = np.array([[1.0, 2.0], [0.0, 0.0], [-1.0, 0.5]])
    want = 2 * pts[:, 0] ** 4 + pts[:, 0] * pts[:, 1] - 3
    assert np.allclose(p.evaluate(pts), want)
    t = p(torch.tensor(pts))
    assert isinstance(t, torch.Tensor) and torch.allclose(t, torch.tensor(want))
    assert np.allclose(p({"x": pts[:, 0], "y": pts[:, 1]}), want)
    assert float(p(np.array([1.0, 2.0]))) == 1.0
    with pytest.raises(DimensionError):
        p(np.zeros((3, 3)))
    with pytest.raises(UndeclaredVariableError):
        p({"x": 1.0})


def test_sympy_round_trip_and_errors():
    sympy = pytest.importorskip("sympy")
    x, y = sympy.symbols("x y")
    e = 2 * x**4 + x * y - sympy.Rational(3, 2) + (x + y) ** 3
    p = Polynomial.from_sympy(e)
    assert sympy.expand(p.to_sympy() - e) == 0
    assert Polynomial.from_sympy("x*y", vars="y x z").vars == ("y", "x", "z")
    for bad, term in [("sin(x) + x", "sin(x)"), ("1/x + 1", "1/x"), ("x**0.5", "x**0.5")]:
        with pytest.raises(NotPolynomialError, match=term.replace("(", r"\(").replace(")", r"\)")
                           .replace("*", r"\*")):
            Polynomial.from_sympy(bad)
    with pytest.raises(UndeclaredVariableError, match="y"):
        Polynomial.from_sympy("x + y", vars="x")


def test_with_vars_newton_polytope_allclose():
    x, y = variables("x y")
    p = x**2 * y + 1
    q = p.with_vars(["z", "y", "x"])
    assert q.vars == ("z", "y", "x") and q.allclose(p)
    with pytest.raises(UndeclaredVariableError):
        p.with_vars(["x"])
    motzkin = x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1
    verts = {tuple(r) for r in motzkin.newton_polytope()}
    assert verts == {(4, 2), (2, 4), (0, 0)}
    assert p.max_abs_coeff == 1.0 and not p.allclose(p + 1e-6) and p.allclose(p + 1e-12)


def test_unknown_polynomials_are_affine():
    space = DecisionSpace()
    x, y = variables("x y")
    V = PolyExpr.decision(space, ("x", "y"), np.array([[2, 0], [1, 1], [0, 2]]),
                          space.new(3, "V"))
    c = np.array([1.0, 2.0, 3.0])
    Vd = x**2 + 2 * x * y + 3 * y**2
    expr = V * (x + 1) - 2 * V + x**2
    assert expr.value(c).allclose(Vd * (x + 1) - 2 * Vd + x**2)
    assert V.diff("x").value(c).allclose(Vd.diff("x"))
    assert V.subs({"x": x + y}).value(c).allclose(Vd.subs({"x": x + y}))
    assert (V * 3 + V).value(c).allclose(4 * Vd)
    with pytest.raises(NonlinearInDecisionVariablesError):
        V * V
    g = PolyExpr.decision(space, (), np.zeros((1, 0), dtype=np.int64), space.new(1, "g"))
    con = g >= 0.1
    assert con.sense == ">=" and con.row.shape[1] == 1 + space.n
    with pytest.raises(DimensionError):
        prog_con = V >= 0  # noqa: F841
