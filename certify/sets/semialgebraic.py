"""Semi-algebraic sets ``S = {x : g_i(x) ≥ 0, h_j(x) = 0}`` (paper, eq. (Sset)) with a box
``lo_k ≤ x_k ≤ hi_k`` on every named variable.

:func:`certify.export` turns a network into one; a plant's region and parameters are
others, combined with :meth:`SemialgebraicSet.intersect` and
:meth:`SemialgebraicSet.product`. The SOS engine reads ``variables``, ``equalities``,
``inequalities`` and ``boxes``; ``input_vars``, ``output_vars`` and ``layers`` (ordered
groups of variables, e.g. one per network layer, for sparse clique decompositions) say
which variable plays which part.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from certify.errors import DimensionError, EmptySetError, UndeclaredVariableError
from certify.poly.polynomial import Polynomial, Variables, _names, _var_name
from certify.poly.rounding import bracket

__all__ = ["SemialgebraicSet", "box_inequalities"]

_FORMAT = "certify.SemialgebraicSet"
_VERSION = 1
Interval = tuple[float, float]
_FREE: Interval = (-math.inf, math.inf)


def _used(p: Polynomial) -> tuple[str, ...]:
    """The variables that occur in ``p`` with a non-zero exponent, in ``p.vars`` order."""
    if not p.n_terms:
        return ()
    return tuple(v for v, used in zip(p.vars, p.exponents.any(axis=0), strict=True) if used)


def _interval(name: str, box: Sequence[float]) -> Interval:
    if isinstance(box, (str, bytes)) or not hasattr(box, "__len__") or len(box) != 2:
        raise DimensionError(
            f"variable {name!r} has the box {box!r}; a box is one (lo, hi) pair per variable"
            + (" (a flat list of bounds? pair them: [(-1, 1), (-1, 1)])"
               if isinstance(box, (int, float)) else ""))
    lo, hi = bracket(box[0])[0], bracket(box[1])[1]  # an exact rational rounded outward
    if math.isnan(lo) or math.isnan(hi):
        raise EmptySetError(f"variable {name!r} has a NaN bound in its box [{lo}, {hi}]")
    if lo > hi or lo == math.inf or hi == -math.inf:
        raise EmptySetError(f"variable {name!r} has the empty box [{lo}, {hi}]")
    return lo, hi


def box_inequalities(boxes: Mapping[str, tuple[float, float]]) -> list[Polynomial]:
    """Boxes as inequalities ``g ≥ 0``: ``(x − lo)(hi − x)`` for a finite box, ``x − lo`` or
    ``hi − x`` for a half-bounded one, nothing for ``(−inf, inf)``.

    The product ``−x² + (lo + hi) x − lo·hi`` is expanded exactly; where ``lo + hi`` or
    ``lo·hi`` is not a float64 number, the linear coefficient is rounded to nearest and the
    constant rounded up past the rounding error, so the encoded ``g̃ ≥ g`` on the box: the
    set ``g̃ ≥ 0`` contains the box (an assumption of a Psatz may only grow). Where
    ``lo + hi`` or ``lo·hi`` is past the float range the product is divided by a power of
    two (exactly) that brings both into it."""
    from fractions import Fraction

    from certify.poly.rounding import round_up

    out = []
    for v, (lo, hi) in boxes.items():
        x = Polynomial.variable(v)
        lo, hi = float(lo), float(hi)
        if math.isfinite(lo) and math.isfinite(hi):
            total, prod = Fraction(lo) + Fraction(hi), Fraction(lo) * Fraction(hi)
            big = max(abs(total), abs(prod))  # < 2^(e+1)
            e = big.numerator.bit_length() - big.denominator.bit_length()
            s = Fraction(1, 2 ** max(0, e - 1020))  # scaled below 2^1021, exactly
            near = float(total * s)
            err = abs(total * s - Fraction(near)) * Fraction(max(abs(lo), abs(hi)))
            const = round_up(-prod * s + err)
            out.append(Polynomial.from_terms([v], [[2], [1], [0]], [-float(s), near, const]))
        elif math.isfinite(lo):
            out.append(x - lo)
        elif math.isfinite(hi):
            out.append(hi - x)
    return out


class SemialgebraicSet:
    """``{x ∈ ℝⁿ : h_j(x) = 0, g_i(x) ≥ 0, lo ≤ x ≤ hi}`` over named variables.

    ``equalities`` are the ``h_j``, ``inequalities`` the ``g_i`` (``g ≥ 0``), ``boxes`` a
    mapping name → ``(lo, hi)`` (one end may be ±inf; a variable without a box is unbounded
    and absent from ``boxes``). Each constraint may
    carry a label (``equality_labels``, ``inequality_labels``) saying where it comes from,
    e.g. ``"layer1.neuron0: Rtanh"``. Variables are names or variable polynomials
    (``x, y = certify.variables("x y")``) everywhere; ``variables`` may be omitted, and is
    then every variable the constraints, boxes and roles mention, in that order. Raises
    :class:`UndeclaredVariableError` for a constraint or box that uses an undeclared
    variable, :class:`EmptySetError` for an empty box.
    """

    def __init__(
        self,
        variables: Variables | None = None,
        equalities: Iterable[Polynomial | float] = (),
        inequalities: Iterable[Polynomial | float] = (),
        boxes: Mapping[str | Polynomial, Sequence[float]] | None = None,
        *,
        input_vars: Variables = (),
        output_vars: Variables = (),
        layers: Mapping[str, Variables] | None = None,
        equality_labels: Iterable[str] | None = None,
        inequality_labels: Iterable[str] | None = None,
    ) -> None:
        equalities, inequalities = list(equalities), list(inequalities)
        boxes = {_var_name(k): v for k, v in (boxes or {}).items()}
        if variables is None:
            variables = _mentioned(equalities + inequalities,
                                   [boxes, input_vars, output_vars, *(layers or {}).values()])
        self.variables: tuple[str, ...] = _names(variables)
        self._index = {v: i for i, v in enumerate(self.variables)}
        self.equalities: list[Polynomial] = self._constraints(equalities, "equality")
        self.inequalities: list[Polynomial] = self._constraints(inequalities, "inequality")
        self.equality_labels = self._labels(equality_labels, self.equalities, "equality")
        self.inequality_labels = self._labels(inequality_labels, self.inequalities, "inequality")
        self.boxes: dict[str, Interval] = {}
        for name, box in boxes.items():
            self._declared(name, f"the box of {name!r}")
            interval = _interval(name, box)
            if interval != _FREE:
                self.boxes[name] = interval
        self.input_vars: tuple[str, ...] = self._subset(input_vars, "input_vars")
        self.output_vars: tuple[str, ...] = self._subset(output_vars, "output_vars")
        self.layers: dict[str, tuple[str, ...]] = {
            str(k): self._subset(v, f"layer {k!r}") for k, v in (layers or {}).items()}

    # ------------------------------------------------------------------ construction

    @classmethod
    def box(cls, bounds: Mapping[str | Polynomial, Sequence[float]] | Sequence[Sequence[float]],
            names: Variables | None = None) -> SemialgebraicSet:
        """The box ``{lo ≤ x ≤ hi}`` as a set whose variables are its ``input_vars``:
        ``bounds`` is a mapping variable (name or variable polynomial) → (lo, hi) or a
        sequence of pairs (named by ``names``, default ``x0, x1, …``)."""
        if isinstance(bounds, Mapping):
            pairs = {_var_name(k): v for k, v in bounds.items()}
        else:
            seq = list(bounds)
            if seq and all(isinstance(b, (int, float, np.integer, np.floating)) for b in seq):
                pairs_hint = [tuple(seq[i:i + 2]) for i in range(0, len(seq), 2)]
                raise DimensionError(
                    f"a box is a sequence of (lo, hi) pairs, one per variable, got the flat "
                    f"list {seq}; write e.g. {pairs_hint} (or a mapping name → (lo, hi))")
            keys = _names(names) if names is not None else tuple(f"x{i}" for i in range(len(seq)))
            if len(keys) != len(seq):
                raise DimensionError(f"{len(keys)} names for {len(seq)} intervals")
            pairs = dict(zip(keys, seq, strict=True))
        return cls(tuple(pairs), boxes=pairs, input_vars=tuple(pairs))

    def _declared(self, name: str, where: str) -> None:
        if name not in self._index:
            shown = ", ".join(self.variables[:8]) + (", …" if len(self.variables) > 8 else "")
            raise UndeclaredVariableError(
                f"{where} uses the variable {name!r}, which is not declared (variables: {shown})")

    def _constraints(self, polys: Iterable[Polynomial | float], kind: str) -> list[Polynomial]:
        out = []
        for j, p in enumerate(polys):
            if not isinstance(p, Polynomial):
                if isinstance(p, (int, float, np.floating, np.integer)):
                    p = Polynomial.constant(float(p))
                else:
                    raise TypeError(f"{kind} {j} must be a certify.Polynomial, got {type(p)}")
            used = _used(p)
            for v in used:
                if v not in self._index:
                    self._declared(v, f"{kind} {j} ({p!r})")
            order = tuple(sorted(used, key=self._index.__getitem__))
            out.append(p.with_vars(order))
        return out

    @staticmethod
    def _labels(labels: Iterable[str] | None, polys: list[Polynomial], kind: str) -> list[str]:
        out = [""] * len(polys) if labels is None else [str(s) for s in labels]
        if len(out) != len(polys):
            raise DimensionError(f"{len(out)} {kind} labels for {len(polys)} {kind} constraints")
        return out

    def _subset(self, names: Variables, what: str) -> tuple[str, ...]:
        out = _names(names)
        for v in out:
            self._declared(v, what)
        return out

    # ------------------------------------------------------------------ combination

    def intersect(self, other: SemialgebraicSet) -> SemialgebraicSet:
        """``self ∩ other``, variables merged by name, boxes intersected (an empty one raises
        :class:`EmptySetError` naming the variable), constraints and metadata concatenated."""
        variables = self.variables + tuple(v for v in other.variables if v not in self._index)
        boxes = dict(self.boxes)
        for v, (lo, hi) in other.boxes.items():
            a, b = boxes.get(v, _FREE)
            if max(a, lo) > min(b, hi):
                raise EmptySetError(
                    f"variable {v!r}: the boxes [{a}, {b}] and [{lo}, {hi}] do not intersect")
            boxes[v] = (max(a, lo), min(b, hi))
        layers = {k: tuple(v) for k, v in self.layers.items()}
        for k, v in other.layers.items():
            layers[k] = _merge(layers.get(k, ()), v)
        return SemialgebraicSet(
            variables,
            self.equalities + other.equalities,
            self.inequalities + other.inequalities,
            boxes,
            input_vars=_merge(self.input_vars, other.input_vars),
            output_vars=_merge(self.output_vars, other.output_vars),
            layers=layers,
            equality_labels=self.equality_labels + other.equality_labels,
            inequality_labels=self.inequality_labels + other.inequality_labels,
        )

    def product(self, other: SemialgebraicSet) -> SemialgebraicSet:
        """The Cartesian product ``self × other``; the variables must be disjoint (else
        :class:`DimensionError` naming the shared ones)."""
        shared = [v for v in other.variables if v in self._index]
        if shared:
            raise DimensionError(
                f"a product needs disjoint variables, but both sets have {shared}; "
                "use intersect() to identify them, or rename (e.g. export's name_prefix)")
        return self.intersect(other)

    # ------------------------------------------------------------------ size and points

    @property
    def n_vars(self) -> int:
        return len(self.variables)

    @property
    def inputs(self) -> tuple[Polynomial, ...]:
        """The inputs as variable polynomials (``input_vars`` are their names)."""
        return tuple(Polynomial.variable(v) for v in self.input_vars)

    @property
    def outputs(self) -> tuple[Polynomial, ...]:
        """The outputs as variable polynomials: ``gamma - S.outputs[0]``."""
        return tuple(Polynomial.variable(v) for v in self.output_vars)

    def size(self) -> dict[str, int]:
        """Counts and maximal degrees: variables, boxed variables (a finite bound),
        equalities, inequalities, equality_degree, inequality_degree."""
        return {
            "variables": self.n_vars,
            "boxed_variables": len(self.boxes),
            "equalities": len(self.equalities),
            "inequalities": len(self.inequalities),
            "equality_degree": max((p.degree for p in self.equalities), default=0),
            "inequality_degree": max((p.degree for p in self.inequalities), default=0),
        }

    def summary(self) -> str:
        """One line: ``"9 variables (9 boxed), 4 equalities (degree ≤ 3), 0 inequalities"``."""
        s = self.size()
        eq = f"{s['equalities']} equalities" + (
            f" (degree ≤ {s['equality_degree']})" if s["equalities"] else "")
        ineq = f"{s['inequalities']} inequalities" + (
            f" (degree ≤ {s['inequality_degree']})" if s["inequalities"] else "")
        return f"{s['variables']} variables ({s['boxed_variables']} boxed), {eq}, {ineq}"

    def box_polynomials(self) -> list[Polynomial]:
        """The boxes as inequalities ``g ≥ 0`` (:func:`box_inequalities`)."""
        return box_inequalities(self.boxes)

    def _columns(self, points: Any) -> dict[str, np.ndarray]:
        if isinstance(points, Mapping):
            points = {_var_name(k): v for k, v in points.items()}
            missing = [v for v in self.variables if v not in points]
            if missing:
                raise UndeclaredVariableError(f"no values given for the variables {missing}")
            cols = {v: _array(points[v]).reshape(-1) for v in self.variables}
            n = {c.size for c in cols.values()}
            if len(n) > 1:
                raise DimensionError(f"variables have different numbers of points: {sorted(n)}")
            return cols
        x = _array(points)
        x = x.reshape(1, -1) if x.ndim == 1 else x
        if x.ndim != 2 or x.shape[1] != self.n_vars:
            raise DimensionError(
                f"points must have shape (N, {self.n_vars}) in the order of .variables, "
                f"got {x.shape}")
        return {v: x[:, i] for i, v in enumerate(self.variables)}

    def residuals(self, points: Any) -> dict[str, np.ndarray]:
        """Constraint violations at a batch of points (a mapping name → values, or an array
        ``(N, n_vars)`` in the order of ``variables``): ``"equalities"`` ``|h_j|`` (N, q₂),
        ``"inequalities"`` ``max(−g_i, 0)`` (N, q₁), ``"boxes"`` distance outside each
        variable's box (N, n_vars)."""
        cols = self._columns(points)
        n = next(iter(cols.values())).size if cols else 1

        def values(polys: list[Polynomial]) -> np.ndarray:
            out = [np.broadcast_to(p.evaluate({v: cols[v] for v in p.vars}) if p.vars
                                   else p.coeffs.sum(), (n,)) for p in polys]
            return np.stack(out, axis=1) if out else np.zeros((n, 0))

        lo = np.array([self.boxes.get(v, _FREE)[0] for v in self.variables])
        hi = np.array([self.boxes.get(v, _FREE)[1] for v in self.variables])
        x = np.stack([cols[v] for v in self.variables], axis=1) if cols else np.zeros((n, 0))
        return {
            "equalities": np.abs(values(self.equalities)),
            "inequalities": np.maximum(-values(self.inequalities), 0.0),
            "boxes": np.maximum(np.maximum(lo - x, x - hi), 0.0),
        }

    def contains(self, points: Any, tol: float = 1e-8) -> np.ndarray:
        """Boolean array (N,): each point satisfies every equality, inequality and box to
        the absolute tolerance ``tol``."""
        r = self.residuals(points)
        return np.all(np.concatenate([r["equalities"], r["inequalities"], r["boxes"]], axis=1)
                      <= tol, axis=1)

    # ------------------------------------------------------------------ printing

    def to_sympy(self, boxes: bool = True) -> list[Any]:
        """The constraints as sympy relations: ``Eq(h_j, 0)``, then ``g_i >= 0``, then
        (``boxes=True``) ``x >= lo`` / ``x <= hi`` for each finite bound."""
        import sympy

        syms = {v: sympy.Symbol(v) for v in self.variables}
        out: list[Any] = [sympy.Eq(p.to_sympy(syms), 0, evaluate=False) for p in self.equalities]
        out += [sympy.GreaterThan(p.to_sympy(syms), 0, evaluate=False) for p in self.inequalities]
        if boxes:
            for v, (lo, hi) in self.boxes.items():
                if math.isfinite(lo):
                    out.append(sympy.GreaterThan(syms[v], _sympy_number(lo), evaluate=False))
                if math.isfinite(hi):
                    out.append(sympy.LessThan(syms[v], _sympy_number(hi), evaluate=False))
        return out

    def __str__(self) -> str:
        import sympy

        syms = {v: sympy.Symbol(v) for v in self.variables}

        def show(p: Polynomial) -> str:
            e = p.to_sympy(syms)
            return str(e.xreplace({f: sympy.Float(f, 6) for f in e.atoms(sympy.Float)}))

        def labelled(label: str, body: str) -> str:
            return f"    [{label}]  {body}" if label else f"    {body}"

        lines = [f"SemialgebraicSet: {self.summary()}"]
        lines.append("  variables: " + ", ".join(self.variables))
        if self.input_vars:
            lines.append("  inputs: " + ", ".join(self.input_vars))
        if self.output_vars:
            lines.append("  outputs: " + ", ".join(self.output_vars))
        if self.equalities:
            lines.append("  equalities (h = 0):")
            lines += [labelled(lab, f"{show(p)} = 0")
                      for lab, p in zip(self.equality_labels, self.equalities, strict=True)]
        if self.inequalities:
            lines.append("  inequalities (g >= 0):")
            lines += [labelled(lab, f"{show(p)} >= 0")
                      for lab, p in zip(self.inequality_labels, self.inequalities, strict=True)]
        if self.boxes:
            lines.append("  boxes:")
            lines += [f"    {lo:.6g} <= {v} <= {hi:.6g}" for v, (lo, hi) in self.boxes.items()]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"SemialgebraicSet({self.summary()})"

    def __eq__(self, other: object) -> bool:
        """Same variables, constraints (coefficients exactly equal), labels, boxes, metadata."""
        if not isinstance(other, SemialgebraicSet):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; floats are written as ``float.hex`` strings, so exact."""
        def poly(p: Polynomial, label: str) -> dict[str, Any]:
            return {"label": label, "vars": list(p.vars), "exponents": p.exponents.tolist(),
                    "coeffs": [float(c).hex() for c in p.coeffs]}

        return {
            "format": _FORMAT,
            "version": _VERSION,
            "variables": list(self.variables),
            "equalities": [poly(p, s) for p, s in
                           zip(self.equalities, self.equality_labels, strict=True)],
            "inequalities": [poly(p, s) for p, s in
                             zip(self.inequalities, self.inequality_labels, strict=True)],
            "boxes": {v: [lo.hex(), hi.hex()] for v, (lo, hi) in self.boxes.items()},
            "input_vars": list(self.input_vars),
            "output_vars": list(self.output_vars),
            "layers": {k: list(v) for k, v in self.layers.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SemialgebraicSet:
        """Inverse of :meth:`to_dict`."""
        if data.get("format") != _FORMAT or data.get("version") != _VERSION:
            raise ValueError(
                f"not a {_FORMAT} version {_VERSION} document "
                f"(format={data.get('format')!r}, version={data.get('version')!r})")

        def poly(d: Mapping[str, Any]) -> Polynomial:
            n = len(d["vars"])
            exps = np.asarray(d["exponents"], dtype=np.int64).reshape(len(d["coeffs"]), n)
            return Polynomial.from_terms(d["vars"], exps, [float.fromhex(c) for c in d["coeffs"]])

        return cls(
            data["variables"],
            [poly(d) for d in data["equalities"]],
            [poly(d) for d in data["inequalities"]],
            {v: (float.fromhex(lo), float.fromhex(hi)) for v, (lo, hi) in data["boxes"].items()},
            input_vars=data["input_vars"],
            output_vars=data["output_vars"],
            layers=data["layers"],
            equality_labels=[d["label"] for d in data["equalities"]],
            inequality_labels=[d["label"] for d in data["inequalities"]],
        )

    def to_json(self, indent: int | None = None) -> str:
        """:meth:`to_dict` as a JSON string."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_json(cls, text: str) -> SemialgebraicSet:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_json` to ``path``."""
        Path(path).write_text(self.to_json(indent=1))

    @classmethod
    def load(cls, path: str | Path) -> SemialgebraicSet:
        """Read a set written by :meth:`save`."""
        return cls.from_json(Path(path).read_text())


def _mentioned(polys: list[Any], groups: list[Any]) -> tuple[str, ...]:
    """Every variable the constraints, then the groups of names mention, in that order."""
    out: list[str] = []
    for p in polys:
        out += [v for v in (_used(p) if isinstance(p, Polynomial) else ()) if v not in out]
    for group in groups:
        out += [v for v in _names(group) if v not in out]
    return tuple(out)


def _merge(a: Iterable[str], b: Iterable[str]) -> tuple[str, ...]:
    out = list(a)
    out += [v for v in b if v not in out]
    return tuple(out)


def _array(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _sympy_number(x: float) -> Any:
    import sympy

    return sympy.Integer(int(x)) if float(x).is_integer() else sympy.Float(x)
