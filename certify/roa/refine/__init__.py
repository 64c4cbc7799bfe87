"""Refinement: regions of attraction proved cell by cell (docs/certify.md, "Refinement").

:func:`refined_roa` is the driver; :class:`RefineOptions` its options.
"""

from certify.roa.refine.annulus import RefineOptions
from certify.roa.refine.roa import refined_roa

__all__ = ["RefineOptions", "refined_roa"]
