"""Non-finite data never reaches a proof (docs/sos.md, "The rigour argument"): every
coefficient an SOS program takes in, and every decision value it checks, must be finite."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import InvalidParameterError


def _values(obj: Any) -> np.ndarray:
    if sp.issparse(obj):
        return np.asarray(obj.tocsr().data, dtype=np.float64)
    for attr in ("_c", "coeffs", "row"):  # PolyExpr, Polynomial, LinearConstraint
        v = getattr(obj, attr, None)
        if v is not None:
            return _values(v)
    if isinstance(obj, (list, tuple)):
        return np.concatenate([_values(o) for o in obj]) if obj else np.zeros(0)
    try:
        return np.asarray(obj, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return np.zeros(0)  # not numeric data (e.g. a sympy expression): checked once built


def require_finite(obj: Any, what: str) -> Any:
    """Raise :class:`InvalidParameterError` naming ``what`` when ``obj`` (a polynomial, an
    unknown polynomial, a linear constraint, a sparse row, an array or a number) holds a NaN
    or infinite coefficient; returns ``obj``."""
    v = _values(obj)
    bad = ~np.isfinite(v)
    if bad.any():
        raise InvalidParameterError(
            f"{what} has {int(bad.sum())} non-finite coefficient(s) (first: {v[bad][0]!r}); "
            "NaN and inf cannot enter a certificate")
    return obj


def require_finite_values(y: np.ndarray, what: str = "decision values y") -> None:
    """Raise :class:`InvalidParameterError` when a decision value is NaN or infinite."""
    y = np.asarray(y, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(y))
    if len(bad):
        raise InvalidParameterError(
            f"{what}: {len(bad)} non-finite value(s), first y[{bad[0]}] = {y[bad[0]]!r}; "
            "a certificate is checked only at finite values")
