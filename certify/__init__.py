"""Sum-of-Squares certificates for (rational) neural-network feedback loops.

The layers, each importing only those below it (docs/api.md):
``poly`` → ``sets`` → ``sos`` (with ``sos.check``) → ``bounds`` → ``encode`` →
``loops`` → ``roa``, ``reachability`` → ``synthesis`` → ``experiments``, ``cli``.

The polynomial, set and SOS layers load with ``import certify``; the layers from
``bounds`` up (which load torch) load on first use of one of their names
(``certify.export``, ``certify.certify``, ...).
"""

import importlib

from certify import errors
from certify.poly import PolyExpr, Polynomial, jacobian, variables
from certify.sets import SemialgebraicSet
from certify.sos import Solution, SOSProgram

_LAZY = {  # name → (module, attribute or None for the module itself)
    **{m: (f"certify.{m}", None) for m in ("bounds", "encode", "loops", "roa", "reachability",
                                           "synthesis", "benchmarks", "experiments", "cli")},
    "export": ("certify.encode", "export"),
    "register_encoding": ("certify.encode", "register_encoding"),
    "Certificate": ("certify.roa", "Certificate"),
    "CertifyOptions": ("certify.roa", "CertifyOptions"),
    "RefineOptions": ("certify.roa", "RefineOptions"),
    "Plant": ("certify.loops", "Plant"),
    "PolynomialModel": ("certify.loops", "PolynomialModel"),
    "ReachResult": ("certify.reachability", "ReachResult"),
    "certify": ("certify.roa", "certify"),
    "load": ("certify.roa", "load"),
    "plants": ("certify.loops", "plants"),
    "reach": ("certify.reachability", "reach"),
    "synthesize": ("certify.synthesis", "synthesize"),
}

__all__ = ["errors"]
__all__ += ["Polynomial", "PolyExpr", "variables", "jacobian"]
__all__ += ["SOSProgram", "Solution"]
__all__ += ["SemialgebraicSet", "bounds", "encode", "export", "register_encoding"]
__all__ += ["Plant", "PolynomialModel", "plants"]
__all__ += ["Certificate", "CertifyOptions", "RefineOptions", "certify", "load"]
__all__ += ["reach", "ReachResult"]
__all__ += ["synthesize"]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'certify' has no attribute {name!r}")
    module, attr = _LAZY[name]
    value = importlib.import_module(module)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
