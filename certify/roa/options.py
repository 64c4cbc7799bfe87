"""``CertifyOptions``: *how* :func:`certify.certify` proves a loop stable (the degrees, the
decrease margin, the export's bounds, the sparsity, the solver). The caller states *what*
to prove (model, plant, task, region); every option has an automatic default.

The parameters that define the claim are checked here, before any work: ε > 0 finite and
not below :data:`MIN_EPSILON` (the decrease ΔV ≤ −ε‖z‖² of Prop. nflstability is strict
only for ε > 0), even Lyapunov and Psatz degrees (an SOS polynomial has even degree)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields, replace
from typing import Any

from certify.errors import DegreeError, InvalidParameterError
from certify.roa.refine.annulus import RefineOptions

__all__ = ["MIN_EPSILON", "SINGLE_LYAPUNOV_DEGREE", "SINGLE_PROGRAM", "CertifyOptions",
           "resolve_options"]

MIN_EPSILON = 1e-12
"""The smallest decrease margin ε accepted: below it ε‖z‖² is beneath the float64 rounding
of the decrease polynomial's O(1) coefficients, so the margin would mean nothing."""

_BOUNDS = ("interval", "linear")
_LINEAR = ("substitute", "equality")
_TERMS = ("full", "sparse")
_METHODS = ("auto", "refine", "single")
SINGLE_LYAPUNOV_DEGREE = 2  # the degree of V of one SOS program when none is given
SINGLE_PROGRAM = ("multiplier_degree", "epsilon", "taylor_degree", "bounds", "linear", "cliques",
                  "network_degree", "terms", "expand", "solver")
"""The options that only the single SOS program reads (refinement has its own, ``refine``)."""


@dataclass(frozen=True)
class CertifyOptions:
    """How to prove it (docs/certify.md, "Options").

    ``lyapunov_degree``: even degree of V (≥ 2; None: 2 for one SOS program, the
    refinement's ``RefineOptions.lyapunov_degree`` (6) when refining).
    ``multiplier_degree``: the Psatz degree D of the decrease condition, even (None: the
    decrease polynomial's degree, rounded up to even). ``epsilon``: the decrease margin
    ΔV ≤ −ε‖z‖² (finite, ≥ :data:`MIN_EPSILON`).
    ``taylor_degree``: degree of the plant's Taylor enclosures. ``bounds``: the export's
    neuron bounds (``"interval"`` or ``"linear"``). ``linear``: the export's mode
    (``"equality"`` gives pre-activation variables, and tanh neurons local sectors that
    quadratic programs can use). ``cliques``: the decrease constraint's Gram blocks
    (None: one dense block; ``"auto"``: correlative sparsity; or explicit cliques).
    ``network_degree``: the Psatz degree of the constraints over network-internal
    variables (e.g. 2 with ``lyapunov_degree=4``). ``terms="sparse"``: the decrease
    constraint's Gram blocks split by term sparsity (a sound restriction). ``expand``:
    rounds of the log-det re-weighting that enlarges {V ≤ 1} (``task="roa"``).
    ``solver``: the SOS engine's solver (``"auto"`` picks by size). ``verbose``: None (the
    default) a status line in a terminal or notebook once a call takes over 2 s (phase,
    cells, level, time); False nothing; True (or 1) a summary of each stage on stderr, with
    a line every 15 s of a long solve; 2 also the solvers' own output
    (:mod:`certify.loops.progress`). ``method`` (``task="roa"``):
    ``"auto"`` (the default) refines whenever that applies (a box region, an exact
    equilibrium, no disturbances) and no option of the single program
    (:data:`SINGLE_PROGRAM`) was changed from its default, else one SOS program;
    ``"refine"`` always cell by cell (docs/certify.md, "Refinement"; its options in
    ``refine``, a :class:`~certify.roa.refine.RefineOptions`); ``"single"`` one SOS
    program on the region's box (Prop. nflstability)."""

    lyapunov_degree: int | None = None
    multiplier_degree: int | None = None
    epsilon: float = 1e-6
    taylor_degree: int = 2
    bounds: str = "interval"
    linear: str = "substitute"
    cliques: Any = None
    network_degree: int | None = None
    terms: str = "full"
    expand: int = 0
    solver: str = "auto"
    verbose: bool | int | None = None
    method: str = "auto"
    refine: RefineOptions = field(default_factory=RefineOptions)

    def single_program_options(self) -> list[str]:
        """The options of :data:`SINGLE_PROGRAM` changed from their defaults."""
        default = CertifyOptions()
        return [n for n in SINGLE_PROGRAM if getattr(self, n) != getattr(default, n)]

    def __post_init__(self) -> None:
        if self.lyapunov_degree is not None:
            _degree("lyapunov_degree", self.lyapunov_degree, even=True)
        if self.multiplier_degree is not None:
            _degree("multiplier_degree", self.multiplier_degree, even=True)
        if self.network_degree is not None:
            _degree("network_degree", self.network_degree, even=True)
        _degree("taylor_degree", self.taylor_degree, even=False, least=1)
        _epsilon(self.epsilon)
        for name, value, allowed in (("bounds", self.bounds, _BOUNDS),
                                     ("linear", self.linear, _LINEAR),
                                     ("terms", self.terms, _TERMS)):
            if value not in allowed:
                raise InvalidParameterError(
                    f"CertifyOptions({name}={value!r}): must be one of {allowed}")
        if self.method not in _METHODS:
            raise InvalidParameterError(
                f"CertifyOptions(method={self.method!r}): must be one of {_METHODS}")
        if not isinstance(self.refine, RefineOptions):
            raise InvalidParameterError("CertifyOptions(refine=...): a certify.roa.refine."
                                        "RefineOptions")
        if isinstance(self.expand, bool) or not isinstance(self.expand, int) or self.expand < 0:
            raise InvalidParameterError(
                f"CertifyOptions(expand={self.expand!r}): a number of rounds, an int >= 0")


def _degree(name: str, value: Any, even: bool, least: int = 2) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DegreeError(f"CertifyOptions({name}={value!r}): a degree is an int")
    if value < least:
        raise DegreeError(f"CertifyOptions({name}={value}): must be >= {least}")
    if even and value % 2:
        raise DegreeError(
            f"CertifyOptions({name}={value}): must be even (an SOS polynomial has even "
            f"degree); use {value + 1}")


def _epsilon(eps: Any) -> None:
    try:
        value = float(eps)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"CertifyOptions(epsilon={eps!r}): the decrease margin is a positive number"
        ) from None
    if isinstance(eps, bool) or not math.isfinite(value) or not value > 0:
        raise InvalidParameterError(
            f"CertifyOptions(epsilon={eps!r}): the decrease margin ΔV ≤ −ε‖z‖² must be a "
            "finite ε > 0; with ε ≤ 0 a non-increasing V proves no asymptotic stability")
    if value < MIN_EPSILON:
        raise InvalidParameterError(
            f"CertifyOptions(epsilon={eps!r}): below {MIN_EPSILON:g} the margin ε‖z‖² is "
            "beneath the float64 rounding of the decrease condition and means nothing")


_NAMES = tuple(f.name for f in fields(CertifyOptions))


def resolve_options(options: CertifyOptions | None, legacy: dict[str, Any]) -> CertifyOptions:
    """``options`` with the deprecated keywords of ``certify()`` applied on top, each with a
    :class:`DeprecationWarning` that names the new spelling."""
    if options is None:
        options = CertifyOptions()
    elif not isinstance(options, CertifyOptions):
        raise TypeError(f"options must be a certify.CertifyOptions, got {type(options).__name__}")
    unknown = [k for k in legacy if k not in _NAMES]
    if unknown:
        raise TypeError(f"certify() got an unexpected keyword argument {unknown[0]!r}")
    if legacy:
        spelled = ", ".join(f"{k}={v!r}" for k, v in legacy.items())
        warnings.warn(
            f"certify(..., {spelled}) is deprecated and will be removed in the next release; "
            f"pass options=certify.CertifyOptions({spelled})", DeprecationWarning, stacklevel=3)
        options = replace(options, **legacy)
    return options
