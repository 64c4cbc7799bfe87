"""Exceptions of ``certify``: each names the offending piece. Add a new class here rather
than raising a bare ValueError."""

from __future__ import annotations


class CertifyError(Exception):
    """Base class of every error raised by ``certify``."""


class NotPolynomialError(CertifyError, TypeError):
    """An expression that must be polynomial is not (e.g. ``sin(x)``, ``1/x``, ``x**0.5``)."""


class UndeclaredVariableError(CertifyError, KeyError):
    """An expression uses a variable that was not declared to the program or set."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class DegreeError(CertifyError, ValueError):
    """A degree or monomial basis cannot match the expression it must represent."""


class DimensionError(CertifyError, ValueError):
    """Shapes, variable counts or dimensions do not agree."""


class NonlinearInDecisionVariablesError(CertifyError, TypeError):
    """A product of two unknown polynomials: SOS programs are linear in their unknowns."""


class SolverError(CertifyError, RuntimeError):
    """A solver failed to run or returned a status that cannot be used."""


class UnsupportedModuleError(CertifyError, TypeError):
    """``certify.export`` met a module it has no encoding for."""


class InvalidParameterError(CertifyError, ValueError):
    """A network or plant parameter is NaN, infinite or otherwise unusable."""


class EmptySetError(CertifyError, ValueError):
    """A region or box is empty or unbounded where a bounded one is needed."""


class SynthesisError(CertifyError, ValueError):
    """A plant or controller that controller synthesis cannot handle, or a synthesis that
    found no certified controller where one was required."""


class SolutionWarning(UserWarning):
    """Values read from a solution that is not ``optimal`` (or not validated) prove nothing."""


class ProgramTooLargeError(CertifyError, MemoryError):
    """An SOS program whose Gram blocks or solver data would not fit in memory; the message
    names its size and what to change (cliques, a lower degree)."""


class PlantError(CertifyError, ValueError):
    """A plant does not fit the analysis asked of it (e.g. a continuous-time plant given to
    ``certify.reach``, which needs z⁺ = F(z, u))."""
