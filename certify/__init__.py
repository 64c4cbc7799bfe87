"""Sum-of-Squares certificates for (rational) neural-network feedback loops.

The layers, each importing only those below it (docs/api.md):
``poly`` → ``sets`` → ``sos`` (with ``sos.check``) → ``bounds`` → ``encode`` →
``loops`` → ``synthesis`` → ``experiments``, ``cli``.
"""

from certify import bounds, encode, errors
from certify.encode import export, register_encoding
from certify.loops import (
    Certificate,
    CertifyOptions,
    Plant,
    PolynomialModel,
    ReachResult,
    certify,
    plants,
    reach,
)
from certify.poly import PolyExpr, Polynomial, jacobian, variables
from certify.sets import SemialgebraicSet
from certify.sos import Solution, SOSProgram
from certify.synthesis import synthesize

__all__ = ["errors"]
__all__ += ["Polynomial", "PolyExpr", "variables", "jacobian"]
__all__ += ["SOSProgram", "Solution"]
__all__ += ["SemialgebraicSet", "bounds", "encode", "export", "register_encoding"]
__all__ += ["Plant", "PolynomialModel", "plants"]
__all__ += ["Certificate", "CertifyOptions", "certify"]
__all__ += ["reach", "ReachResult"]
__all__ += ["synthesize"]
