"""Stability and regions of attraction of a network in feedback (the paper's Prop.
nflstability and eq. (sosroa)).

:func:`certify` (:mod:`~certify.roa.stability`, options :class:`CertifyOptions`) proves a
Lyapunov function by one SOS program (:mod:`~certify.roa.lyapunov`, with the rounding
margin :mod:`~certify.roa.margin`, the enlargement :mod:`~certify.roa.enlarge`, the level
set :mod:`~certify.roa.level_set` and the claim's obligations
:mod:`~certify.roa.obligations`) or, for a region of attraction, by refinement over cells
(:mod:`~certify.roa.refine`, options :class:`RefineOptions`). The result is a
:class:`Certificate`; :func:`load` re-proves a saved one (:mod:`~certify.roa.saved`), and a
refused call carries a :mod:`~certify.roa.diagnosis`. Imports :mod:`certify.loops` and the
layers below it; never :mod:`certify.reachability`.
"""

from certify.roa.certificate import Certificate
from certify.roa.options import CertifyOptions
from certify.roa.refine import RefineOptions
from certify.roa.saved import load
from certify.roa.stability import certify

__all__ = ["Certificate", "CertifyOptions", "RefineOptions", "certify", "load"]
