"""Closed loops: the plant (:mod:`~certify.loops.plant`, its polynomial model
:mod:`~certify.loops.polynomial_model` and Taylor enclosures :mod:`~certify.loops.enclosure`,
shipped plants in :mod:`~certify.loops.plants`); :func:`certify` (:mod:`~certify.loops.stability`,
options :class:`CertifyOptions`) built from the loop model (:mod:`~certify.loops.loop`,
:mod:`~certify.loops.sectors`, :mod:`~certify.loops.centring`), the Lyapunov program
(:mod:`~certify.loops.lyapunov`, Prop. nflstability), the rounding margin
(:mod:`~certify.loops.margin`), the enlargement (:mod:`~certify.loops.enlarge`) and the
level set (:mod:`~certify.loops.level_set`, eq. (sosroa)) or, for a region of attraction,
refinement over cells (:mod:`~certify.loops.refine`, options :class:`RefineOptions`);
reachable sets
(:mod:`~certify.loops.reach`), the :class:`Certificate` and the cell executor."""

from certify.loops import plants
from certify.loops.certificate import Certificate
from certify.loops.options import CertifyOptions
from certify.loops.plant import Plant, PolynomialModel
from certify.loops.reach import ReachResult, reach
from certify.loops.refine import RefineOptions
from certify.loops.saved import load
from certify.loops.stability import certify

__all__ = ["Certificate", "CertifyOptions", "Plant", "PolynomialModel", "ReachResult",
           "RefineOptions", "certify", "load", "plants", "reach"]
