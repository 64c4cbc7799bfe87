"""Sound bounds through networks and on univariate functions: interval bound propagation
(:mod:`~certify.bounds.interval`), CROWN-style linear bounds (:mod:`~certify.bounds.linear`),
rigorous univariate ranges (:mod:`~certify.bounds.rigorous`) and valid neuron cuts
(:mod:`~certify.bounds.neuron_cuts`). Everything here is rounded outward."""

from certify.bounds.interval import (
    BUILTIN_BOUNDERS,
    Bounder,
    Box,
    LayerBounds,
    affine_bounds,
    as_numpy,
    batchnorm_affine,
    check_finite,
    denominator_bounds,
    describe,
    flatten,
    in_features,
    input_box,
    interval_bounds,
    interval_step,
    monomial_bounds,
    per_feature,
    polynomial_bounds,
    register_bounder,
    unsupported,
    widen,
)
from certify.bounds.linear import Relaxation, linear_bounds, relaxation

__all__ = [
    "BUILTIN_BOUNDERS", "Bounder", "Box", "LayerBounds", "Relaxation", "affine_bounds",
    "as_numpy", "batchnorm_affine", "check_finite", "denominator_bounds", "describe",
    "flatten", "in_features", "input_box", "interval_bounds", "interval_step",
    "linear_bounds", "monomial_bounds", "per_feature", "polynomial_bounds",
    "register_bounder", "relaxation", "unsupported", "widen",
]
