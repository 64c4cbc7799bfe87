"""Polynomials as arrays (the lowest layer): exponent matrices with float coefficients or
linear maps onto decision variables, outward-rounded arithmetic on single numbers, the
Newton-polytope hulls, and the sympy edge for reading and printing."""

from certify.poly.polynomial import (
    DecisionSpace,
    LinearConstraint,
    PolyExpr,
    Polynomial,
    Variables,
    jacobian,
    variables,
)

__all__ = ["Polynomial", "PolyExpr", "DecisionSpace", "LinearConstraint", "Variables",
           "variables", "jacobian"]
