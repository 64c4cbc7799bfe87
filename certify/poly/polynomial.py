"""Polynomials as arrays, not expression trees.

A :class:`Polynomial` is ``p = Σ_β p_β x^β`` (paper, section "Sum of Squares Programming")
stored as an int64 exponent matrix ``exponents`` (one row β per term, unique, in the shared
graded-lex order of :mod:`torch_ratnn.monomials`) and a float64 vector ``coeffs``. A
:class:`PolyExpr` is a polynomial whose coefficients are *affine in decision variables*: the
same exponent matrix with a sparse matrix ``matrix`` of shape ``(T, 1 + n_decision)``, so that
``coeffs = matrix @ [1, y]`` for decision values ``y``. Sums, products, powers, derivatives and
substitution are vectorised numpy; sympy is imported only by :meth:`Polynomial.to_sympy` and
:meth:`Polynomial.from_sympy`.

One piece: :class:`Polynomial` and :class:`PolyExpr` share one base class whose arithmetic
returns either kind (data times an expression is an expression, an expression without
decision columns is data again, comparisons of expressions are :class:`LinearConstraint`),
so the classes construct each other and a split would be an import circle.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Number
from typing import Any, TypeAlias

import numpy as np
import scipy.sparse as sp

from certify.errors import (
    DimensionError,
    InvalidParameterError,
    NonlinearInDecisionVariablesError,
    NotPolynomialError,
    UndeclaredVariableError,
)
from certify.poly import arrays as A
from certify.poly import plans

__all__ = [
    "Polynomial",
    "PolyExpr",
    "DecisionSpace",
    "LinearConstraint",
    "variables",
    "jacobian",
]


Variables: TypeAlias = "str | Polynomial | Iterable[str | Polynomial]"
"""What every function of :mod:`certify` accepts as variables: names or variable
polynomials."""


def _names(vars: Variables) -> tuple[str, ...]:
    """Variable names from ``"x y"`` / ``"x, y"``, one variable polynomial, or an iterable
    of names and variable polynomials (``[x, "y"]``); the one reading of "variables" that
    every function of :mod:`certify` accepts."""
    if isinstance(vars, str):
        items: Iterable[Any] = vars.replace(",", " ").split()
    elif isinstance(vars, _Base):
        items = (vars,)
    else:
        items = vars
    names = tuple(_var_name(v) for v in items)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DimensionError(f"variable names repeat: {dup}")
    return names


def _cliques(cliques: Any) -> Any:
    """Cliques given as lists of names or variable polynomials, as tuples of names
    (``None``, booleans and strategy names such as ``"auto"`` pass through)."""
    if cliques is None or isinstance(cliques, (str, bool)):
        return cliques
    return [_names(c) for c in cliques]


def variables(names: Variables) -> tuple[Polynomial, ...]:
    """Degree-1 polynomials, one per name: ``x, y = variables("x y")``."""
    return tuple(Polynomial.variable(v) for v in _names(names))


def _is_scalar(x: Any) -> bool:
    return isinstance(x, Number) and not isinstance(x, complex) or (
        isinstance(x, np.ndarray) and x.ndim == 0
    )


class _Base:
    """What data polynomials and unknown polynomials share: variables and exponent rows."""

    __slots__ = ("vars", "exponents", "_c")
    __array_ufunc__ = None  # numpy scalars defer to our reflected operators

    vars: tuple[str, ...]
    exponents: np.ndarray

    @property
    def n_terms(self) -> int:
        return int(self.exponents.shape[0])

    @property
    def degree(self) -> int:
        """Total degree (0 for the zero polynomial)."""
        return int(self.exponents.sum(axis=1).max()) if self.n_terms else 0

    def degree_in(self, var: str | Polynomial) -> int:
        """Degree in one variable."""
        name = _var_name(var)
        if name not in self.vars or not self.n_terms:
            return 0
        return int(self.exponents[:, self.vars.index(name)].max())

    def with_vars(self, vars: Iterable[str]) -> _Base:
        """The same polynomial over ``vars`` (a superset or reordering of the used variables)."""
        dst = _names(vars)
        used = set(np.asarray(self.vars)[self.exponents.sum(axis=0) > 0].tolist()) if (
            self.vars and self.n_terms) else set()
        missing = sorted(used - set(dst))
        if missing:
            raise UndeclaredVariableError(
                f"{self!r} uses {missing}, which are not among the target variables {dst}")
        if dst == self.vars and plans.is_canonical(self.exponents, self._c):
            return self  # canonical over these variables already
        keep = [i for i, v in enumerate(self.vars) if v in dst]
        src = tuple(self.vars[i] for i in keep)
        e = A.lift(self.exponents[:, keep], src, dst)
        return _make(dst, *A.canonical(e, self._c), space=getattr(self, "space", None))

    def _coerce(self, other: Any) -> _Base | None:
        if isinstance(other, _Base):
            return other
        if _is_scalar(other):
            return Polynomial.constant(float(other))
        return None

    def _align(self, other: _Base) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        vars = A.merged_vars(self.vars, other.vars)
        return (vars, A.lift(self.exponents, self.vars, vars),
                A.lift(other.exponents, other.vars, vars))

    def __add__(self, other: Any) -> _Base:
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        space = _space(self, o)
        vars, ea, eb = self._align(o)
        e, c = plans.add([ea, eb], [self._c, o._c])
        return _make(vars, e, c, space=space)

    def __radd__(self, other: Any) -> _Base:
        if _is_scalar(other) and other == 0:  # sum(...) starts at 0: p + 0 is p, canonical
            return self
        return self.__add__(other)

    def __neg__(self) -> _Base:
        c = self._c
        neg = -c if isinstance(c, np.ndarray) else A.scaled(c, -1.0)
        return _make(self.vars, self.exponents, neg, space=getattr(self, "space", None))

    def __pos__(self) -> _Base:
        return self

    def __sub__(self, other: Any) -> _Base:
        o = self._coerce(other)
        return NotImplemented if o is None else self + (-o)

    def __rsub__(self, other: Any) -> _Base:
        o = self._coerce(other)
        return NotImplemented if o is None else o + (-self)

    def __mul__(self, other: Any) -> _Base:
        if _is_scalar(other):
            s = float(other)
            if s == 0:
                return _make(self.vars, *A.canonical(self.exponents[:0], self._c[:0]),
                             space=getattr(self, "space", None))
            c = self._c
            return _make(self.vars, self.exponents,
                         c * s if isinstance(c, np.ndarray) else A.scaled(c, s),
                         space=getattr(self, "space", None))
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        space = _space(self, o)
        a, b = _as_data_if_possible(self), _as_data_if_possible(o)
        if not isinstance(a._c, np.ndarray) and not isinstance(b._c, np.ndarray):
            raise NonlinearInDecisionVariablesError(
                f"product of two unknown polynomials ({_short(self)}) * ({_short(o)}) is not "
                "linear in the decision variables; fix one factor (e.g. alternate) or use a "
                "data polynomial")
        vars, ea, eb = a._align(b)
        e, c = plans.product(ea, a._c, eb, b._c)
        return _make(vars, e, c, space=space)

    def __rmul__(self, other: Any) -> _Base:
        return self.__mul__(other)

    def __truediv__(self, other: Any) -> _Base:
        if _is_scalar(other):
            return self * (1.0 / float(other))
        raise NotPolynomialError(
            f"division by {other!r} is not polynomial; multiply the constraint through instead")

    def __rtruediv__(self, other: Any) -> _Base:
        raise NotPolynomialError(
            f"{other!r}/({_short(self)}) is not polynomial; clear the denominator instead")

    def __pow__(self, k: Any) -> _Base:
        if isinstance(k, (bool, float)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise NotPolynomialError(
                f"({_short(self)})**{k!r}: only non-negative integer powers are polynomial")
        out: _Base | None = None
        base: _Base = self
        k = int(k)
        if k == 0:
            return Polynomial.constant(1.0, self.vars)
        while k:
            if k & 1:
                out = base if out is None else out * base
            k >>= 1
            if k:
                base = base * base
        return out

    def diff(self, var: str | Polynomial) -> _Base:
        """Partial derivative ``∂p/∂var``."""
        name = _var_name(var)
        space = getattr(self, "space", None)
        if name not in self.vars:
            return _make(self.vars, self.exponents[:0], self._c[:0], space=space)
        k = self.vars.index(name)
        mult = self.exponents[:, k].astype(np.float64)
        keep = np.flatnonzero(mult > 0)
        e = self.exponents[keep].copy()
        e[:, k] -= 1
        if plans.is_canonical(self.exponents, self._c):  # lowering one exponent keeps the
            # order, the rows distinct and (factors >= 1) every coefficient nonzero
            return _make(self.vars, e, A.take_scaled(self._c, keep, mult[keep]), space=space)
        c = self._c[keep]
        c = c * mult[keep] if isinstance(c, np.ndarray) else A.row_scaled(c, mult[keep])
        return _make(self.vars, *A.canonical(e, c), space=space)

    def grad(self, vars: Iterable[str | Polynomial] | None = None) -> list[_Base]:
        """Gradient ``[∂p/∂v for v in vars]`` (default: ``self.vars``)."""
        names = self.vars if vars is None else [_var_name(v) for v in vars]
        return [self.diff(v) for v in names]

    def subs(self, mapping: Mapping[str | Polynomial, Any]) -> _Base:
        """Simultaneous substitution ``x_k ← q_k`` (polynomials or numbers). Result variables:
        the used names of ``self`` in order, then the substitutes' new names. Vectorised per
        variable and per power: ``p = Σ_j x^j p_j ↦ Σ_j q^j p_j`` with ``q^j`` built once."""
        subst = {}
        for key, val in mapping.items():
            name = _var_name(key)
            q = self._coerce(val)
            if q is None:
                raise NotPolynomialError(f"cannot substitute {val!r} for {name}: not polynomial")
            if name in self.vars:
                subst[name] = q
        if not subst:
            return self
        fresh = {v: f"\0{v}" for v in subst}
        cur: _Base = _make(tuple(fresh.get(v, v) for v in self.vars), self.exponents, self._c,
                           space=getattr(self, "space", None))
        for name, q in subst.items():
            cur = _subs_one(cur, fresh[name], q)
        new = A.merged_vars((), tuple(v for q in subst.values() for v in q.vars))
        kept = [v for v in self.vars if v not in subst or v in new]
        order = tuple(kept) + tuple(v for v in new if v not in kept)
        return cur.with_vars(order)

    def _terms_repr(self, coeffs: np.ndarray) -> str:
        if not self.n_terms:
            return "0"
        parts = []
        order = np.argsort(-self.exponents.sum(axis=1), kind="stable")
        for row, c in zip(self.exponents[order], coeffs[order], strict=False):
            mono = "*".join(
                v if e == 1 else f"{v}^{e}"
                for v, e in zip(self.vars, row.tolist(), strict=True) if e)
            mag = abs(c)
            cs = f"{mag:.6g}"
            body = cs if not mono else (mono if cs == "1" else f"{cs}*{mono}")
            parts.append(("- " if c < 0 else "+ ") + body)
        s = " ".join(parts)
        return s[2:] if s.startswith("+ ") else "-" + s[2:]


def _var_name(var: str | Polynomial) -> str:
    """The name of one variable: a non-empty string, or a polynomial equal to one variable
    (``x`` of ``x, y = variables("x y")``)."""
    if isinstance(var, str):
        if var:
            return var
    elif isinstance(var, Polynomial) and var.n_terms == 1 and var.degree == 1 \
            and var.coeffs[0] == 1:
        return var.vars[int(np.flatnonzero(var.exponents[0])[0])]
    raise DimensionError(
        f"expected a variable: a non-empty name or a variable polynomial such as x of "
        f"`x, y = certify.variables('x y')`, got {var!r}")


def _short(p: _Base) -> str:
    s = repr(p)
    return s if len(s) <= 60 else s[:57] + "..."


def _space(a: _Base, b: _Base) -> DecisionSpace | None:
    sa, sb = getattr(a, "space", None), getattr(b, "space", None)
    if sa is not None and sb is not None and sa is not sb:
        raise DimensionError("unknown polynomials of two different SOS programs were combined")
    return sa if sa is not None else sb


def _as_data_if_possible(p: _Base) -> _Base:
    """A PolyExpr with no decision-variable entries, as a Polynomial."""
    if isinstance(p._c, np.ndarray):
        return p
    m = p._c
    if m.nnz == 0 or m.indices.max() == 0:
        return Polynomial._raw(p.vars, p.exponents, np.asarray(m[:, 0].todense()).ravel())
    return p


def _make(vars, exps, c, space=None) -> _Base:
    if isinstance(c, np.ndarray):
        return Polynomial._raw(vars, exps, c)
    return PolyExpr._raw(vars, exps, c, space)


def _subs_one(cur: _Base, name: str, q: _Base) -> _Base:
    k = cur.vars.index(name)
    col = cur.exponents[:, k]
    rest = tuple(v for v in cur.vars if v != name)
    keep_cols = [i for i in range(len(cur.vars)) if i != k]
    space = getattr(cur, "space", None)
    acc: _Base = _make(rest, *A.canonical(cur.exponents[:0, keep_cols], cur._c[:0]), space=space)
    power: _Base = Polynomial.constant(1.0)
    for j in range(int(col.max()) + 1 if len(col) else 0):
        if j:
            power = power * q
        idx = np.flatnonzero(col == j)
        if len(idx):
            part = _make(rest, *A.canonical(cur.exponents[idx][:, keep_cols], cur._c[idx]),
                         space=space)
            acc = acc + part * power
    return acc


class Polynomial(_Base):
    """A real polynomial ``Σ_β p_β x^β``: ``exponents`` (T, n) int64, ``coeffs`` (T,) float64."""

    __slots__ = ()

    @classmethod
    def _raw(cls, vars: tuple[str, ...], exps: np.ndarray, coeffs: np.ndarray) -> Polynomial:
        p = object.__new__(cls)
        p.vars, p.exponents, p._c = vars, exps, coeffs
        return p

    @property
    def coeffs(self) -> np.ndarray:
        return self._c

    @classmethod
    def from_terms(cls, vars: Variables, exponents: Any, coeffs: Any) -> Polynomial:
        """Build from exponent rows and coefficients (duplicates are summed, zeros dropped)."""
        names = _names(vars)
        e = np.asarray(exponents, dtype=np.int64).reshape(-1, len(names)) if len(names) else \
            np.zeros((np.asarray(coeffs).size, 0), dtype=np.int64)
        try:
            c = np.asarray(coeffs, dtype=np.float64).reshape(-1)
        except OverflowError:  # an exact number (Fraction, int) past the float64 range
            raise InvalidParameterError("polynomial coefficients must be finite (one is past "
                                        "the float64 range)") from None
        if e.shape[0] != c.shape[0]:
            raise DimensionError(f"{e.shape[0]} exponent rows but {c.shape[0]} coefficients")
        if (e < 0).any():
            raise NotPolynomialError(f"negative exponent in {e[(e < 0).any(axis=1)][0].tolist()}")
        if not np.isfinite(c).all():
            raise InvalidParameterError("polynomial coefficients must be finite")
        return cls._raw(names, *A.canonical(e, c))

    @classmethod
    def constant(cls, c: float, vars: Variables = ()) -> Polynomial:
        names = _names(vars)
        try:
            c = float(c)
        except OverflowError:  # an exact number past the float64 range
            c = np.inf
        if not np.isfinite(c):
            raise InvalidParameterError("polynomial coefficients must be finite")
        k = 1 if c != 0 else 0  # from_terms' canonical form: a zero has no terms
        return cls._raw(names, np.zeros((k, len(names)), dtype=np.int64),
                        np.full(k, c, dtype=np.float64))

    @classmethod
    def zero(cls, vars: Variables = ()) -> Polynomial:
        return cls.constant(0.0, vars)

    @classmethod
    def variable(cls, name: str | Polynomial) -> Polynomial:
        """The degree-1 polynomial ``x`` of one variable (a name or a variable polynomial)."""
        return cls.from_terms(_names([name]), [[1]], [1.0])

    @classmethod
    def monomials(cls, vars: Variables, exponents: Any) -> list[Polynomial]:
        """The monomials ``x^β`` for each row β."""
        names = _names(vars)
        e = np.asarray(exponents, dtype=np.int64).reshape(-1, len(names))
        return [cls._raw(names, e[i:i + 1].copy(), np.ones(1)) for i in range(len(e))]

    @property
    def max_abs_coeff(self) -> float:
        return float(np.abs(self._c).max()) if self.n_terms else 0.0

    def is_zero(self, tol: float = 0.0) -> bool:
        return self.max_abs_coeff <= tol

    def allclose(self, other: Any, tol: float = 1e-9) -> bool:
        """All coefficients of ``self − other`` at most ``tol`` in absolute value."""
        d = self - other
        return isinstance(d, Polynomial) and d.is_zero(tol)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, PolyExpr):
            return NotImplemented
        o = self._coerce(other)
        return o is not None and isinstance(o, Polynomial) and self.allclose(o, 0.0)

    def __hash__(self) -> int:  # coarse, consistent with == across variable orders
        used = self.exponents.any(axis=0) if self.n_terms else np.zeros(len(self.vars), bool)
        return hash((frozenset(np.asarray(self.vars)[used].tolist()), self.n_terms))

    def coefficient(self, exponent: Sequence[int]) -> float:
        """The coefficient of ``x^exponent`` (0 if absent)."""
        hit = np.flatnonzero((self.exponents == np.asarray(exponent)).all(axis=1))
        return float(self._c[hit[0]]) if len(hit) else 0.0

    def newton_polytope(self) -> np.ndarray:
        """Vertices (exponent rows) of the convex hull of the support."""
        from certify.poly.hull import hull_vertices

        return self.exponents[hull_vertices(self.exponents)]

    def evaluate(self, points: Any) -> Any:
        """Values at ``points``: an array ``(..., len(vars))`` in the order of ``vars`` (numpy
        or torch; torch in gives torch out) or a dict name → array. Returns shape ``(...)``."""
        if isinstance(points, Mapping):
            points = {_var_name(k): v for k, v in points.items()}
            missing = [v for v in self.vars if v not in points]
            if missing:
                raise UndeclaredVariableError(f"no values given for {missing}")
            cols = [points[v] for v in self.vars]
            if cols and _is_torch(cols[0]):
                import torch

                points = torch.stack(torch.broadcast_tensors(*cols), dim=-1)
            else:
                points = np.stack(np.broadcast_arrays(*[np.asarray(c, float) for c in cols]),
                                  axis=-1) if cols else np.zeros(0)
        if _is_torch(points):
            return self._evaluate_torch(points)
        x = np.asarray(points, dtype=np.float64)
        if x.shape[-1:] != (len(self.vars),) and not (len(self.vars) == 0):
            raise DimensionError(
                f"points have last dimension {x.shape[-1:]}, polynomial has {len(self.vars)} "
                f"variables {self.vars}")
        lead = x.shape[:-1] if self.vars else x.shape
        mon = np.ones(lead + (self.n_terms,))
        for k in range(len(self.vars)):
            e = self.exponents[:, k]
            if e.any():
                pw = x[..., k:k + 1] ** np.arange(int(e.max()) + 1)
                mon *= pw[..., e]
        return mon @ self._c

    def _evaluate_torch(self, x: Any) -> Any:
        import torch

        if x.shape[-1] != len(self.vars):
            raise DimensionError(
                f"points have last dimension {x.shape[-1]}, polynomial has {len(self.vars)}")
        dtype = x.dtype if x.is_floating_point() else torch.float64
        x = x.to(dtype)
        mon = torch.ones(x.shape[:-1] + (self.n_terms,), dtype=dtype, device=x.device)
        for k in range(len(self.vars)):
            e = self.exponents[:, k]
            if e.any():
                pows = [torch.ones_like(x[..., k])]
                for _ in range(int(e.max())):
                    pows.append(pows[-1] * x[..., k])
                table = torch.stack(pows, dim=-1)
                mon = mon * table[..., torch.tensor(e, device=x.device)]
        return mon @ torch.as_tensor(self._c, dtype=dtype, device=x.device)

    __call__ = evaluate

    def to_sympy(self, symbols: Any = None) -> Any:
        """A sympy expression; ``symbols``: a dict name → Symbol or a sequence aligned with
        ``vars`` (default ``sympy.Symbol(name)``)."""
        from certify.poly.sympy_edge import to_sympy

        return to_sympy(self, symbols)

    @classmethod
    def from_sympy(cls, expr: Any, vars: Variables | None = None) -> Polynomial:
        """Read a sympy expression (or string); raises :class:`NotPolynomialError` naming the
        first non-polynomial sub-term, :class:`UndeclaredVariableError` for a symbol outside
        ``vars``."""
        from certify.poly.sympy_edge import from_sympy

        return from_sympy(expr, None if vars is None else _names(vars), cls)

    def __repr__(self) -> str:
        return self._terms_repr(self._c)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "dtype")


def jacobian(polys: Sequence[_Base], vars: Iterable[str | Polynomial]) -> list[list[_Base]]:
    """``J[i][j] = ∂polys[i]/∂vars[j]``."""
    names = [_var_name(v) for v in vars]
    return [[p.diff(v) for v in names] for p in polys]


class DecisionSpace:
    """The decision variables of one SOS program; column ``1 + i`` of a PolyExpr is ``y_i``."""

    def __init__(self) -> None:
        self.n = 0
        self.labels: list[str] = []

    def new(self, count: int, label: str) -> np.ndarray:
        """Allocate ``count`` decision variables; returns their indices."""
        idx = np.arange(self.n, self.n + count)
        self.n += count
        self.labels.extend([label] * count)
        return idx

    def named(self, name: str) -> PolyExpr:
        """The scalar decision variable created under ``name`` (``prog.scalar("gamma")``)."""
        hits = [i for i, label in enumerate(self.labels) if label == name]
        if len(hits) != 1:
            raise UndeclaredVariableError(
                f"no scalar decision variable is named {name!r}" if not hits else
                f"{name!r} names {len(hits)} decision variables; pass the expression itself")
        return PolyExpr.decision(self, (), np.zeros((1, 0), dtype=np.int64), np.array(hits))


class PolyExpr(_Base):
    """A polynomial with coefficients affine in decision variables: ``coeffs = matrix @ [1, y]``.

    A scalar affine expression (a decision variable, an objective) is a PolyExpr over no
    variables; ``>=``, ``<=`` and ``==`` on such expressions give :class:`LinearConstraint`.
    """

    __slots__ = ("space",)

    @classmethod
    def _raw(cls, vars, exps, matrix: sp.csr_matrix, space: DecisionSpace | None) -> PolyExpr:
        p = object.__new__(cls)
        p.vars, p.exponents, p._c, p.space = vars, exps, matrix.tocsr(), space
        return p

    @classmethod
    def decision(cls, space: DecisionSpace, vars: tuple[str, ...], exponents: np.ndarray,
                 index: np.ndarray) -> PolyExpr:
        """``Σ_t y_{index[t]} x^{exponents[t]}``: a polynomial with fresh coefficients."""
        uniq, inv = plans.unique_rows(np.asarray(exponents, dtype=np.int64))
        cols = 1 + np.asarray(index, dtype=np.int64)
        if len(uniq) == len(inv):  # distinct rows: one entry each, the column of its term
            at = np.empty_like(inv)
            at[inv] = np.arange(len(inv))
            m = A.csr(np.ones(len(inv)), cols[at], np.arange(len(inv) + 1),
                      (len(uniq), 1 + space.n))
            return cls._raw(vars, uniq, m, space)
        keep, m = A.assemble(inv, cols, np.ones(len(inv)), len(uniq), 1 + space.n)
        return cls._raw(vars, *A.finish(uniq, keep, m), space)

    @property
    def matrix(self) -> sp.csr_matrix:
        """``(n_terms, 1 + n_decision)``: row t gives the coefficient of ``x^exponents[t]``."""
        return self._c

    @property
    def is_constant(self) -> bool:
        """No indeterminate appears: a scalar affine expression."""
        return not self.exponents.any()

    def scalar_row(self) -> sp.csr_matrix:
        """The ``(1, 1 + n)`` row of a scalar affine expression."""
        if not self.is_constant:
            raise DimensionError(
                f"expected a scalar expression, got a polynomial in {self.vars}; use "
                "SOSProgram.add_sos / add_eq for polynomial constraints")
        m = self._c
        width = m.shape[1]
        if not self.n_terms:
            return sp.csr_matrix((1, width))
        _, cols, data = A.triples(m)
        return A.assemble(np.zeros(len(cols), dtype=np.int64), cols, data, 1, width)[1]

    def value(self, y: np.ndarray) -> Polynomial:
        """The data polynomial at decision values ``y``."""
        m = self._c
        full = np.concatenate([[1.0], np.asarray(y, dtype=np.float64)])[: m.shape[1]]
        if len(full) < m.shape[1]:
            raise DimensionError(f"{len(full) - 1} decision values for {m.shape[1] - 1} columns")
        values = A.matvec(m, full)  # canonical form: the one-term sum (rows remembered)
        return Polynomial._raw(self.vars, *plans.add([self.exponents], [values]))

    def _compare(self, other: Any, sense: str, flip: bool = False) -> LinearConstraint:
        diff = (other - self) if flip else (self - other)
        if isinstance(diff, Polynomial):
            diff = PolyExpr._raw(diff.vars, diff.exponents, A.as_sparse(diff.coeffs), None)
        return LinearConstraint(diff.scalar_row(), sense)

    def __ge__(self, other: Any) -> LinearConstraint:
        return self._compare(other, ">=")

    def __le__(self, other: Any) -> LinearConstraint:
        return self._compare(other, ">=", flip=True)

    def __eq__(self, other: Any) -> LinearConstraint:  # type: ignore[override]
        return self._compare(other, "==")

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        unknown = int((np.diff(self._c[:, 1:].tocsr().indptr) > 0).sum())
        vs = self.vars if len(self.vars) <= 6 else f"{len(self.vars)} variables {self.vars[:3]}…"
        return (f"PolyExpr(degree {self.degree} in {vs}, {self.n_terms} terms, "
                f"{unknown} with unknown coefficients)")


@dataclass(frozen=True)
class LinearConstraint:
    """``row @ [1, y] >= 0`` or ``== 0`` (``sense`` is ``">="`` or ``"=="``)."""

    row: sp.csr_matrix
    sense: str
