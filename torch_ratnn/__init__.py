"""Rational neural-network layers for PyTorch (Newton & Papachristodoulou).

Activations of the paper (``Rtanh``, ``Rsig``, ``IReLU``), trainable rational units
(``PadeActivation``, ``RationalActivation``), the general rational layer
(``RationalLayer``, eq. newrationalnn), the refined rational controller
(``RefinedRationalController``, eq. modifitedrationalNNcont), their functional forms
(:mod:`torch_ratnn.functional`) and the shared monomial order.
"""

from torch_ratnn import functional
from torch_ratnn.activations import IReLU, PadeActivation, RationalActivation, Rsig, Rtanh
from torch_ratnn.monomials import evaluate_monomials, monomial_exponents, n_monomials
from torch_ratnn.rational_layer import RationalLayer
from torch_ratnn.refined import RefinedRationalController

__all__ = [
    "IReLU",
    "PadeActivation",
    "RationalActivation",
    "RationalLayer",
    "RefinedRationalController",
    "Rsig",
    "Rtanh",
    "evaluate_monomials",
    "functional",
    "monomial_exponents",
    "n_monomials",
]
