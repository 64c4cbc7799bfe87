"""SOS programming: Gram bases, conic compilation, solvers and checked certificates."""

from certify.sos.check import Validation, check_sos, validate
from certify.sos.parallel import solve_many
from certify.sos.program import GramBlock, PsatzMultipliers, SOSConstraint, SOSProgram
from certify.sos.solution import Solution

__all__ = ["SOSProgram", "Solution", "GramBlock", "SOSConstraint", "PsatzMultipliers",
           "Validation", "check_sos", "validate", "solve_many"]
