"""Reachable sets of a network in feedback (the paper's Section on reachability analysis).

:func:`reach` (:mod:`~certify.reachability.reach`) bounds the states after each step by
template facets, each one SOS program (:mod:`~certify.reachability.step`) over the step's
polynomial model with Taylor remainders (:mod:`~certify.reachability.model`), optionally
over a partition of the initial set (:mod:`~certify.reachability.partition`: :class:`Greedy`,
:class:`Uniform`); the facets form a :class:`~certify.reachability.polytope.Polytope` and the
steps a :class:`ReachResult` (:mod:`~certify.reachability.result`). Imports
:mod:`certify.loops` and the layers below it; never :mod:`certify.roa`.
"""

from certify.reachability.partition import Greedy, Uniform
from certify.reachability.reach import propagate, reach
from certify.reachability.result import ReachResult

__all__ = ["Greedy", "ReachResult", "Uniform", "propagate", "reach"]
