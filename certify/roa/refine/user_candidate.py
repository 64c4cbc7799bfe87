"""A user's Lyapunov candidate for refinement, ``RefineOptions(candidate=V)`` (docs/certify.md,
"A user's V"): a :class:`~certify.Polynomial` over the states (its float coefficients read as
exact rationals) or a torch module, bounded per cell by the same enclosures as the
controller (:mod:`certify.bounds.batched`): an ``nn.Sequential`` of the supported layers
with one output, or any module with a method ``enclosure(x: Enclosure) -> Enclosure`` that
encloses its value (one per box) — e.g. ``certify.benchmarks.NeuralLyapunov``. The decrease
V(z⁺) − V(z) is enclosed as the difference of the two enclosures, whose gradients (the
mean-value form) keep it tight on small cells; a module V is for discrete-time loops.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.bounds.batched import Enclosure, network_enclosure
from certify.errors import InvalidParameterError
from certify.poly.polynomial import Polynomial
from certify.roa.refine.expressions import ExactPolynomial

__all__ = ["ModuleV", "user_candidate"]


class ModuleV:
    """V(x) = ``module``(x) over ``vars`` (x = z − z*), with enclosures for the cells."""

    def __init__(self, module: nn.Module, vars: Sequence[str]):
        self.module, self.vars = module, tuple(vars)

    def __repr__(self) -> str:
        return f"ModuleV({type(self.module).__name__}, vars={self.vars})"

    def _value(self, x: Enclosure) -> Enclosure:
        if hasattr(self.module, "enclosure"):
            return self.module.enclosure(x)
        e = network_enclosure(self.module, x, "candidate")
        return e[0]

    def enclose(self, xs: Sequence[Enclosure]) -> Enclosure:
        return self._value(Enclosure.stack(list(xs)))

    def increment(self) -> _Increment:
        return _Increment(self)

    def lie(self) -> None:
        raise InvalidParameterError("RefineOptions(candidate=<torch module>) is for "
                                    "discrete-time loops; give a Polynomial V in continuous "
                                    "time")

    def evaluate(self, x: Any) -> np.ndarray:
        """Float values at states ``x`` ((N, n) array or mapping name → column)."""
        if isinstance(x, Mapping):
            x = np.stack([np.asarray(x[v], np.float64) for v in self.vars], axis=-1)
        z = torch.from_numpy(np.atleast_2d(np.asarray(x, np.float64)))
        with torch.no_grad():
            return self.module(z).numpy().reshape(len(z))

    def to_json(self) -> dict[str, Any]:
        raise InvalidParameterError("a refinement proof with a torch-module V cannot be "
                                    "saved (re-check it with Certificate.verify())")


class _Increment:
    """W(x, h) = V(x + h) − V(x) for a :class:`ModuleV`."""

    def __init__(self, V: ModuleV):
        self.V = V

    def enclose(self, xh: Sequence[Enclosure]) -> Enclosure:
        n = len(self.V.vars)
        x, h = list(xh[:n]), list(xh[n:])
        return self.V.enclose([a + b for a, b in zip(x, h, strict=True)]) - self.V.enclose(x)


def user_candidate(V: Any, states: Sequence[str]) -> ExactPolynomial | ModuleV:
    """The user's V as refinement uses it; a clear error for anything else."""
    if isinstance(V, Polynomial):
        extra = [v for v in V.vars if v not in states and V.degree_in(v)]
        if extra:
            raise InvalidParameterError(f"RefineOptions(candidate=...): the polynomial uses "
                                        f"{extra}, which are not the states {tuple(states)}")
        terms: dict[tuple[int, ...], Fraction] = {}
        for row, c in zip(V.exponents.tolist(), V.coeffs.tolist(), strict=True):
            a = tuple(int(row[V.vars.index(s)]) if s in V.vars else 0 for s in states)
            terms[a] = terms.get(a, Fraction(0)) + Fraction(c)
        return ExactPolynomial.from_dict(states, terms)
    if isinstance(V, nn.Module):
        if any(p.dtype != torch.float64 for p in list(V.parameters()) + list(V.buffers())
               if p.is_floating_point()):
            raise InvalidParameterError("RefineOptions(candidate=<module>): the module must be "
                                        "float64 (V.double())")
        if type(V) is not nn.Sequential and not hasattr(V, "enclosure"):
            raise InvalidParameterError(
                f"RefineOptions(candidate=<{type(V).__name__}>): a module V must be an "
                "nn.Sequential of supported layers or define enclosure(x) -> Enclosure")
        return ModuleV(V.eval(), states)
    raise InvalidParameterError(f"RefineOptions(candidate={type(V).__name__}): 'auto', 'fit', "
                                "'local', a Polynomial or a torch module")
