"""Sums and products of polynomials, their structure remembered.

A sum or product splits into a *structure*, fixed by the exponent rows and the sparsity
patterns of the coefficients (the result's exponent rows, the entry each stored term
adds into, the result's sparsity pattern), and *values*, the coefficient arithmetic. The
structure is remembered by exact content (:data:`BUDGET` array elements at most), so a
repeat (the next round of an alternation, a program rebuilt for new data) does only the
values, each entry summed in the order of :mod:`certify.poly.arrays` (``np.bincount``):
the results are bitwise the kernels'. A sum that cancels to an exact zero changes the
pattern and takes the kernel. The remembered arrays are read only and shared by the
results (exponent rows, sparse index arrays); the values are always new arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certify.poly import arrays as A

BUDGET = 1 << 22  # array elements (keys and plans) remembered before all are forgotten
LARGEST = 1 << 15  # stored entries above which a sum or product is not remembered


@dataclass(frozen=True)
class Plan:
    """Where the values of a sum or product go: value ``t`` adds into entry ``inv[t]`` of
    ``n``; the result has the rows ``exps`` and, for sparse coefficients (``width`` columns),
    the pattern ``indices, indptr`` when no entry cancels. ``pick``: the factor entries
    multiplied (:func:`certify.poly.arrays.outer_pattern`) of a product with one sparse
    factor."""

    inv: np.ndarray
    n: int
    exps: np.ndarray
    indices: np.ndarray | None = None
    indptr: np.ndarray | None = None
    width: int = 0
    pick: tuple | None = None

    def apply(self, data: np.ndarray) -> tuple[np.ndarray, object] | None:
        """The canonical result for these values, or ``None`` when a sparse entry cancels."""
        vals = np.bincount(self.inv, weights=data, minlength=self.n).astype(np.float64)
        if self.indices is None:
            keep = vals != 0
            return (self.exps, vals) if keep.all() else (self.exps[keep], vals[keep])
        if not vals.all():
            return None
        return self.exps, A.csr(vals, self.indices, self.indptr, (len(self.exps), self.width))

    def arrays(self) -> list[np.ndarray]:
        return [a for a in (self.inv, self.exps, self.indices, self.indptr, *(self.pick or ()))
                if a is not None]


_PLANS: dict = {}  # content key → Plan (or the flag of is_canonical)
_HELD = [0]  # array elements held by _PLANS (keys and plans)


def add(exps: list[np.ndarray], coeffs: list) -> tuple[np.ndarray, object]:
    """:func:`certify.poly.arrays.stack_canonical` (the sum of the polynomials)."""
    if not _small(coeffs):
        return A.stack_canonical(exps, coeffs)
    key = ("+", *map(_exps_key, exps), *map(_coeffs_key, coeffs))
    plan = _PLANS.get(key)
    if plan is None:
        plan = _remember(key, _sum_plan(exps, coeffs))
    out = plan.apply(np.concatenate([_values(c) for c in coeffs]))
    return out if out is not None else A.stack_canonical(exps, coeffs)


def product(ea: np.ndarray, ca, eb: np.ndarray, cb) -> tuple[np.ndarray, object]:
    """:func:`certify.poly.arrays.product` (at most one factor sparse)."""
    if not len(ea) or not len(eb) or not _small([ca, cb], len(ea) * len(eb)):
        return A.product(ea, ca, eb, cb)
    key = ("*", _exps_key(ea), _exps_key(eb), _coeffs_key(ca), _coeffs_key(cb))
    plan = _PLANS.get(key)
    if plan is None:
        rows = A.product_rows(ea, eb)
        if rows is None:  # huge exponents: the kernel's own route
            return A.product(ea, ca, eb, cb)
        plan = _remember(key, _product_plan(*rows, ca, cb))
    if plan.indices is None:
        out = plan.apply(np.multiply.outer(ca, cb).reshape(-1))
    else:
        out = plan.apply(A.outer_values(ca, cb, plan.pick))
    return out if out is not None else A.product(ea, ca, eb, cb)


def unique_rows(exps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`certify.poly.arrays.unique_rows` (both arrays read only)."""
    if exps.size > LARGEST:
        return A.unique_rows(exps)
    key = ("rows", _exps_key(exps))
    plan = _PLANS.get(key)
    if plan is None:
        uniq, inv = A.unique_rows(exps)
        plan = _remember(key, Plan(inv, len(uniq), uniq))
    return plan.exps, plan.inv


def is_canonical(exps: np.ndarray, c) -> bool:
    """:func:`certify.poly.arrays.is_canonical`, the order of the rows remembered."""
    if not A.nonzero_coeffs(c):
        return False
    if exps.size > LARGEST:
        return A.sorted_rows(exps)
    key = ("sorted", _exps_key(exps))
    hit = _PLANS.get(key)
    if hit is None:
        hit = _remember(key, A.sorted_rows(exps))
    return hit


def clear() -> None:
    """Forget every remembered structure."""
    _PLANS.clear()
    _HELD[0] = 0


def _small(coeffs: list, pairs: int = 0) -> bool:
    """Few enough stored entries (and term pairs) to remember."""
    entries = sum(len(c) if isinstance(c, np.ndarray) else c.nnz for c in coeffs)
    return max(entries, pairs) <= LARGEST


def _exps_key(e: np.ndarray) -> tuple:
    return e.shape, e.dtype.str, e.tobytes()


def _coeffs_key(c) -> tuple:
    if isinstance(c, np.ndarray):
        return ("dense", len(c))
    return ("csr", c.shape, c.indptr.dtype.str, c.indptr.tobytes(), c.indices.dtype.str,
            c.indices.tobytes())


def _values(c) -> np.ndarray:
    return c if isinstance(c, np.ndarray) else c.data


def _remember(key: tuple, value):
    """Keep ``value`` (a :class:`Plan`, its arrays made read only, or a flag) under ``key``;
    forget everything first when :data:`BUDGET` would be passed."""
    held = sum(len(x) for k in key[1:] for x in k if isinstance(x, bytes)) // 8
    if isinstance(value, Plan):
        for a in value.arrays():
            a.setflags(write=False)
        held += sum(a.size for a in value.arrays())
    if _HELD[0] + held > BUDGET:
        clear()
    _PLANS[key] = value
    _HELD[0] += held
    return value


def _sum_plan(exps: list[np.ndarray], coeffs: list) -> Plan:
    """The structure of :func:`certify.poly.arrays.stack_canonical`."""
    uniq, inv = A.unique_rows(np.vstack(exps))
    if all(isinstance(c, np.ndarray) for c in coeffs):
        return Plan(inv, len(uniq), uniq)
    width, off, rows, cols = 1, 0, [], []
    for c in coeffs:
        if isinstance(c, np.ndarray):
            r, k = np.arange(len(c)), np.zeros(len(c), dtype=np.int64)
        else:
            r, k, _ = A.triples(c)
            width = max(width, c.shape[1])
        rows.append(r + off)
        cols.append(k)
        off += c.shape[0]
    return _sparse_plan(uniq, inv[np.concatenate(rows)], np.concatenate(cols), width)


def _product_plan(uniq: np.ndarray, inv: np.ndarray, ca, cb) -> Plan:
    """The structure of a product from its rows and pair map
    (:func:`certify.poly.arrays.product_rows`)."""
    if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray):
        return Plan(inv, len(uniq), uniq)
    rows, cols, pick = A.outer_pattern(ca, cb)
    width = (cb if isinstance(ca, np.ndarray) else ca).shape[1]
    plan = _sparse_plan(uniq, inv[rows], cols, width)
    return Plan(plan.inv, plan.n, plan.exps, plan.indices, plan.indptr, width, pick)


def _sparse_plan(uniq: np.ndarray, rows: np.ndarray, cols: np.ndarray, width: int) -> Plan:
    """The structure of :func:`certify.poly.arrays.assemble` ``(rows, cols, ·, len(uniq),
    width)`` followed by :func:`certify.poly.arrays.finish`, when no entry cancels."""
    w = max(width, 1)
    ukey, inv, _ = A._unique_inverse(rows.astype(np.int64) * w + cols)
    r, c = np.divmod(ukey, w)
    counts = np.bincount(r, minlength=len(uniq))
    keep = counts > 0
    exps = uniq if keep.all() else uniq[keep]
    idx = np.int32 if max(len(exps), width, len(ukey)) < 2**31 - 1 else np.int64
    indptr = np.zeros(len(exps) + 1, dtype=idx)
    np.cumsum(counts[keep], out=indptr[1:])
    return Plan(inv, len(ukey), exps, c.astype(idx), indptr, width)
