"""Data parameters of an :class:`~certify.sos.program.SOSProgram`: build and compile once,
re-solve for new data (docs/sos.md, "Parametric programs").

A parameter is a decision scalar pinned by the linear equality ``θ = value``; a parametric
polynomial ``Σ_β θ_β x^β`` pins one scalar per coefficient. The program stores every pin
as an ordinary equality row, so the solver, the conic form and the independent check see
the data exactly as they see any other linear equality: changing the data changes the
right-hand side of those rows only (the structure, the Gram bases and the compiled
matrix ``A`` stay), and the check of a re-solve reads the rows with the new values. A
parameter enters wherever a decision scalar may — constant terms, coefficients of data
polynomials, a level, an objective offset — but not multiplied by an unknown (a product
of two affine expressions is not affine).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from certify.errors import DimensionError, InvalidParameterError, UndeclaredVariableError
from certify.poly import arrays as A
from certify.poly.polynomial import PolyExpr, Polynomial, _is_scalar, _names


@dataclass
class Parameter:
    """A named block of pinned scalars: decision indices ``index``, their ``values`` and,
    for a parametric polynomial, its variables and exponent rows. ``rows`` is the pin
    matrix ``[−value | e_index]`` held (the same object) by the program's equality rows."""

    name: str
    index: np.ndarray
    values: np.ndarray
    rows: sp.csr_matrix
    vars: tuple[str, ...] = ()
    exponents: np.ndarray | None = None

    def set(self, value: Any) -> None:
        """New values in place (the pin rows' constant column)."""
        v = self._coerce(value)
        self.values = v
        self.rows.data[0::2] = -v

    def _coerce(self, value: Any) -> np.ndarray:
        k = len(self.index)
        if self.exponents is not None and isinstance(value, Polynomial):
            return _coefficients(self, value)
        if isinstance(value, PolyExpr):
            raise InvalidParameterError(f"parameter {self.name!r}: a value is data, not an "
                                        "expression with unknowns")
        v = np.array([float(value)] if _is_scalar(value) else value, dtype=np.float64)
        if v.ndim != 1 or v.shape[0] != k:
            raise DimensionError(f"parameter {self.name!r} takes {k} value(s), got shape "
                                 f"{np.shape(value)}")
        if not np.all(np.isfinite(v)):
            raise InvalidParameterError(f"parameter {self.name!r}: non-finite value {value!r}")
        return v


def _coefficients(par: Parameter, p: Polynomial) -> np.ndarray:
    """The coefficients of ``p`` on the parametric polynomial's monomials (every term of
    ``p`` must be one of them)."""
    extra = [v for v in p.vars if v not in par.vars]
    used = p.exponents.any(axis=0) if p.n_terms else np.zeros(len(p.vars), dtype=bool)
    if any(u for v, u in zip(p.vars, used, strict=True) if v in extra):
        raise DimensionError(f"parameter {par.name!r} is a polynomial in {par.vars}; the value "
                             f"uses {extra}")
    q = p.with_vars(par.vars) if p.vars != par.vars else p
    ids = A.row_ids(par.exponents, q.exponents)
    pos = {int(t): i for i, t in enumerate(ids[0])}
    out = np.zeros(len(par.index))
    coeffs = np.asarray(q.coeffs, dtype=np.float64).ravel()
    for t, c in zip(ids[1], coeffs, strict=True):
        if c == 0:
            continue
        if int(t) not in pos:
            raise DimensionError(f"parameter {par.name!r}: the value has a term outside the "
                                 "declared monomials")
        out[pos[int(t)]] += c
    if not np.all(np.isfinite(out)):
        raise InvalidParameterError(f"parameter {par.name!r}: non-finite coefficient")
    return out


class ParametricMixin:
    """The parameter methods of :class:`~certify.sos.program.SOSProgram`."""

    def parameter(self, name: str, value: float = 0.0) -> PolyExpr:
        """A scalar data parameter ``θ`` (an affine expression, pinned to ``value``); new
        values by :meth:`set_parameters` re-solve without rebuilding or recompiling."""
        idx = self._pin(name, np.array([float(value)]), (), None)
        return PolyExpr.decision(self.space, (), np.zeros((1, 0), dtype=np.int64), idx)

    def parameter_poly(self, name: str, vars: str | Iterable[str], degree: int | None = None,
                       monomials: Any = None, min_degree: int = 0,
                       value: Polynomial | np.ndarray | None = None) -> PolyExpr:
        """A data polynomial ``Σ_β θ_β x^β`` over the given monomials (as :meth:`poly`), its
        coefficients parameters; a value is a :class:`~certify.Polynomial` over those
        monomials or the coefficient array in their order."""
        names = self._declared(_names(vars))
        exps = self._monomials(names, degree, monomials, min_degree)
        idx = self._pin(name, np.zeros(len(exps)), names, exps)
        if value is not None:
            self.parameters[name].set(value)
        return PolyExpr.decision(self.space, names, exps, idx)

    def set_parameters(self, values: Mapping[str, Any] | None = None, **kw: Any) -> None:
        """New data: ``prog.set_parameters(lo=0.1, V=poly)``; every name must be declared.
        The next :meth:`solve` reuses the compiled program and validates with these values."""
        given = {**(values or {}), **kw}
        bad = [k for k in given if k not in self.parameters]
        if bad:
            raise UndeclaredVariableError(f"no parameter named {bad[0]!r} (parameters: "
                                          f"{sorted(self.parameters)})")
        for k, v in given.items():
            self.parameters[k].set(v)

    def parameter_values(self) -> dict[str, np.ndarray]:
        """The current data: name → values (copies)."""
        return {k: p.values.copy() for k, p in self.parameters.items()}

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_compiled"] = {}  # keyed by object identities, which do not survive pickling
        return state

    def pin(self, y: np.ndarray) -> np.ndarray:
        """``y`` with every parameter's entries set to its exact value (a solver returns
        them only to its tolerance; the check then sees exactly the data)."""
        if not self.parameters:
            return y
        y = np.array(y, dtype=np.float64, copy=True)
        for p in self.parameters.values():
            y[p.index] = p.values
        return y

    def _pin(self, name: str, values: np.ndarray, vars, exps) -> np.ndarray:
        if not isinstance(name, str) or not name:
            raise InvalidParameterError(f"a parameter needs a name, got {name!r}")
        if name in self.parameters:
            raise InvalidParameterError(f"parameter {name!r} is declared twice")
        if not np.all(np.isfinite(values)):
            raise InvalidParameterError(f"parameter {name!r}: non-finite value")
        self._touch()
        idx = self.space.new(len(values), name)
        k = len(idx)
        data = np.empty(2 * k)
        data[0::2], data[1::2] = -values, 1.0
        cols = np.empty(2 * k, dtype=np.int64)
        cols[0::2], cols[1::2] = 0, 1 + idx
        rows = sp.csr_matrix((data, cols, np.arange(0, 2 * k + 1, 2)),
                             shape=(k, 1 + self.space.n))
        self.eq_rows.add(rows)
        self.linear_eq_rows.append(rows)
        self.parameters[name] = Parameter(name, idx, values.copy(), rows, tuple(vars), exps)
        return idx
