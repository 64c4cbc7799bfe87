"""The independent check of an SOS solution (docs/sos.md, "Checked certificates"): one
entry, :func:`check` (``check(program, y)``), and the records it returns. Nothing here
imports the solve path: a certificate is checked without the solver that produced it."""

from certify.sos.check.core import check_sos, validate
from certify.sos.check.records import BlockCheck, Residual, SOSCheck, Validation

check = validate

__all__ = ["BlockCheck", "Residual", "SOSCheck", "Validation", "check", "check_sos", "validate"]
