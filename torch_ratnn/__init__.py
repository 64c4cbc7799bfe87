"""Rational neural-network layers for PyTorch (Newton & Papachristodoulou)."""

from torch_ratnn.monomials import evaluate_monomials, monomial_exponents, n_monomials

__all__ = ["evaluate_monomials", "monomial_exponents", "n_monomials"]
