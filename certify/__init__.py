"""Sum-of-Squares certificates for (rational) neural-network feedback loops."""

from certify import bounds, encode, errors, plants
from certify.certificate import Certificate
from certify.encode import export, register_encoding
from certify.lyapunov import certify
from certify.plant import Plant, PolynomialModel
from certify.poly import PolyExpr, Polynomial, jacobian, variables
from certify.reach import ReachResult, reach
from certify.semialgebraic import SemialgebraicSet
from certify.sos import Solution, SOSProgram
from certify.synthesis import synthesize

__all__ = ["errors"]
__all__ += ["Polynomial", "PolyExpr", "variables", "jacobian"]
__all__ += ["SOSProgram", "Solution"]
__all__ += ["SemialgebraicSet", "bounds", "encode", "export", "register_encoding"]
__all__ += ["Plant", "PolynomialModel", "plants"]
__all__ += ["Certificate", "certify"]
__all__ += ["reach", "ReachResult"]
__all__ += ["synthesize"]
