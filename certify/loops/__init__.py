"""Closed loops: the plant (:mod:`~certify.loops.plant`, its polynomial model
:mod:`~certify.loops.polynomial_model` and Taylor enclosures :mod:`~certify.loops.enclosure`,
shipped plants in :mod:`~certify.loops.plants`, the faces of a box its flow cannot cross
:mod:`~certify.loops.faces`) and the centred closed loop the proofs are
about (:mod:`~certify.loops.loop`, :mod:`~certify.loops.sectors`,
:mod:`~certify.loops.centring`), with the cell executor and progress reporting that
:mod:`certify.roa` and :mod:`certify.reachability` share (docs/api.md, "Layers").

The proofs moved to their own packages in 0.2: :mod:`certify.roa` (stability, regions of
attraction, certificates) and :mod:`certify.reachability` (reachable sets). Their old paths
here (``certify.loops.certify``, ``certify.loops.reach``, ``certify.loops.refine.annulus``,
...) still work for one release and warn with a :class:`DeprecationWarning`.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

from certify.loops import plants
from certify.loops.plant import Plant, PolynomialModel

__all__ = ["Plant", "PolynomialModel", "plants"]

_MOVED_NAMES = {  # old attribute of certify.loops → (new module, attribute)
    "Certificate": ("certify.roa", "Certificate"),
    "CertifyOptions": ("certify.roa", "CertifyOptions"),
    "RefineOptions": ("certify.roa", "RefineOptions"),
    "certify": ("certify.roa", "certify"),
    "load": ("certify.roa", "load"),
    "ReachResult": ("certify.reachability", "ReachResult"),
    "reach": ("certify.reachability", "reach"),
}
_MOVED_MODULES = {  # old submodule of certify.loops → its new path
    **{m: f"certify.roa.{m}" for m in (
        "certificate", "diagnosis", "elimination", "enlarge", "level_set", "lyapunov",
        "margin", "obligations", "options", "refine", "saved", "stability")},
    "reach": "certify.reachability.reach",
    "reach_step": "certify.reachability.step",
    "reach_model": "certify.reachability.model",
    "reach_result": "certify.reachability.result",
    "partition": "certify.reachability.partition",
    "polytope": "certify.reachability.polytope",
}


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}; the old path will be removed in the next release",
                  DeprecationWarning, stacklevel=3)


def __getattr__(name: str):
    if name not in _MOVED_NAMES:
        raise AttributeError(f"module 'certify.loops' has no attribute {name!r}")
    module, attr = _MOVED_NAMES[name]
    _warn(f"certify.loops.{name}", f"{module}.{attr}")
    return getattr(importlib.import_module(module), attr)


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old ``certify.loops.<module>`` path as the module at its new path."""

    def find_spec(self, fullname: str, path=None, target=None):
        head, _, rest = fullname.partition("certify.loops.")
        if head or not rest or rest.split(".")[0] not in _MOVED_MODULES:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec) -> ModuleType:
        first, _, tail = spec.name.removeprefix("certify.loops.").partition(".")
        new = _MOVED_MODULES[first] + (f".{tail}" if tail else "")
        _warn(spec.name, new)
        return importlib.import_module(new)

    def exec_module(self, module: ModuleType) -> None:
        """The module is the new one, already executed."""


if not any(isinstance(f, _Alias) for f in sys.meta_path):
    sys.meta_path.insert(0, _Alias())
