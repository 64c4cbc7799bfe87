"""Closed loops: the plant (:mod:`~certify.loops.plant`, shipped ones in
:mod:`~certify.loops.plants`), the Lyapunov and region-of-attraction programs
(:mod:`~certify.loops.lyapunov`, the paper's Propositions 1-2 and its ROA programs),
reachable sets (:mod:`~certify.loops.reach`) and the :class:`Certificate` they return."""

from certify.loops import plants
from certify.loops.certificate import Certificate
from certify.loops.lyapunov import certify
from certify.loops.plant import Plant, PolynomialModel
from certify.loops.reach import ReachResult, reach

__all__ = ["Certificate", "Plant", "PolynomialModel", "ReachResult", "certify", "plants", "reach"]
