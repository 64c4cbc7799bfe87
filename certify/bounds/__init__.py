"""Sound bounds through networks and on univariate functions: the model walking and the
bounder registry (:mod:`~certify.bounds.model`), interval bound propagation
(:mod:`~certify.bounds.interval`), CROWN-style linear bounds (:mod:`~certify.bounds.linear`),
rigorous univariate ranges (:mod:`~certify.bounds.rigorous`) and valid neuron cuts
(:mod:`~certify.bounds.neuron_cuts`). Everything here is rounded outward."""

from certify.bounds.interval import (
    BUILTIN_BOUNDERS,
    affine_bounds,
    as_numpy,
    batchnorm_affine,
    denominator_bounds,
    interval_bounds,
    interval_step,
    monomial_bounds,
    per_feature,
    polynomial_bounds,
)
from certify.bounds.linear import Relaxation, linear_bounds, relaxation
from certify.bounds.model import (
    Bounder,
    Box,
    LayerBounds,
    check_finite,
    describe,
    flatten,
    in_features,
    input_box,
    register_bounder,
    unsupported,
    widen,
)
from certify.bounds.rules import builtin as _builtin  # noqa: F401  (the table's rows)

__all__ = [
    "BUILTIN_BOUNDERS", "Bounder", "Box", "LayerBounds", "Relaxation", "affine_bounds",
    "as_numpy", "batchnorm_affine", "check_finite", "denominator_bounds", "describe",
    "flatten", "in_features", "input_box", "interval_bounds", "interval_step",
    "linear_bounds", "monomial_bounds", "per_feature", "polynomial_bounds",
    "register_bounder", "relaxation", "unsupported", "widen",
]
