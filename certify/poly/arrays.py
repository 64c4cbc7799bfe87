"""Array kernels behind :mod:`certify.poly.polynomial`: exponent rows, their order, their reduction.

Polynomials are arrays: an int64 exponent matrix ``(T, n)`` plus coefficients,
either a float vector ``(T,)`` (data) or a sparse matrix ``(T, K)`` onto decision variables
(unknowns). Every kernel here is vectorised: rows are hashed into int64 keys by a mixed
radix when the radix fits, and handled by ``np.unique(axis=0)`` otherwise.
"""

from __future__ import annotations

from math import comb

import numpy as np
import scipy.sparse as sp

_KEY_LIMIT = 2**62


def grlex_perm(exps: np.ndarray) -> np.ndarray:
    """Permutation sorting rows into the shared graded-lex order (``torch_ratnn.monomials``):
    total degree ascending, then lexicographically descending."""
    n = exps.shape[1]
    keys = tuple(-exps[:, k] for k in reversed(range(n))) + (exps.sum(axis=1),)
    return np.lexsort(keys) if len(exps) else np.zeros(0, dtype=np.int64)


def radix_weights(max_exps: np.ndarray) -> np.ndarray | None:
    """Mixed-radix weights ``w`` with ``key = exps @ w`` injective for rows ``<= max_exps``,
    or ``None`` when the key would not fit in int64."""
    w = np.ones(len(max_exps), dtype=np.int64)
    total = 1
    for k, m in enumerate(max_exps.tolist()):
        w[k] = total
        total *= int(m) + 1
        if total > _KEY_LIMIT:
            return None
    return w


def decode(keys: np.ndarray, w: np.ndarray, max_exps: np.ndarray) -> np.ndarray:
    """Inverse of the mixed-radix key of :func:`radix_weights`."""
    return (keys[:, None] // w[None, :]) % (max_exps.astype(np.int64)[None, :] + 1)


def grlex_rank(exps: np.ndarray) -> np.ndarray | None:
    """Position of each row in the graded-lex enumeration of all monomials (an injective,
    order-preserving int64 key), or ``None`` when the count would overflow."""
    t, n = exps.shape
    deg = exps.sum(axis=1)
    top = int(deg.max()) if t else 0
    if comb(n + top, top) > _KEY_LIMIT:
        return None
    table = np.array([[comb(a + b, b) if b >= 0 else 0 for b in range(-1, top + 1)]
                      for a in range(n + 1)], dtype=np.int64)  # table[m, t+1] = C(m+t, t)
    rank = table[n, deg]  # monomials of degree < d: C(n + d − 1, d − 1) (0 for d = 0)
    rest = deg.copy()
    for k in range(n - 1):
        tk = rest - exps[:, k] - 1
        rank += table[n - k - 1, tk + 1]
        rest -= exps[:, k]
    return rank


def _keys(exps: np.ndarray) -> np.ndarray | None:
    """Injective int64 keys of exponent rows (mixed radix, else graded-lex rank)."""
    if exps.shape[1] == 0:
        return np.zeros(len(exps), dtype=np.int64)
    w = radix_weights(exps.max(axis=0))
    return exps @ w if w is not None else grlex_rank(exps)


def grlex_key_weights(max_exps: np.ndarray) -> np.ndarray | None:
    """Weights ``ℓ`` with ``key = e @ ℓ`` injective *and increasing in graded-lex order* on
    rows ``e <= max_exps``: ``key = deg(e)·D − Σ_k e_k w_k`` with the mixed radix ``w``
    (first variable most significant, ``D = Π(m_k + 1) > Σ e_k w_k``), so the degree
    decides first and, within a degree, a larger leading exponent comes first. ``None``
    when the key would not fit in int64. The key is linear, so the key of a sum of rows is
    the sum of their keys."""
    mx = [int(m) for m in max_exps.tolist()]
    w, total = [0] * len(mx), 1
    for k in reversed(range(len(mx))):
        w[k] = total
        total *= mx[k] + 1
    if (sum(mx) + 1) * total >= _KEY_LIMIT:
        return None
    return np.array([total - wk for wk in w], dtype=np.int64)


def unique_rows(exps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique rows in graded-lex order and the inverse map ``exps = uniq[inv]``."""
    if exps.shape[0] == 0:
        return exps.copy(), np.zeros(0, dtype=np.int64)
    if exps.shape[1]:
        lin = grlex_key_weights(exps.max(axis=0))
        if lin is not None:  # sorted keys are graded-lex order: no second sort
            _, inv, first = _unique_inverse(exps @ lin)
            return exps[first], inv
    keys = _keys(exps)
    if keys is not None:
        _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
        uniq = exps[first]
    else:
        uniq, inv = np.unique(exps, axis=0, return_inverse=True)
    perm = grlex_perm(uniq)
    rank = np.empty_like(perm)
    rank[perm] = np.arange(len(perm))
    return uniq[perm], rank[inv.reshape(-1)]


def reduce_rows(inv: np.ndarray, coeffs, n_out: int):
    """Sum coefficient rows that share an exponent (``inv`` from :func:`unique_rows`)."""
    if isinstance(coeffs, np.ndarray):
        return np.bincount(inv, weights=coeffs, minlength=n_out).astype(np.float64)
    rows, cols, data = triples(coeffs)
    return assemble(inv[rows], cols, data, n_out, coeffs.shape[1])[1]


def triples(m: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(row, column, value)`` of the stored entries of a CSR matrix, in storage order."""
    rows = np.repeat(np.arange(m.shape[0]), np.diff(m.indptr))
    return rows, m.indices, m.data


def matvec(m: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """``m @ x`` for a CSR matrix, each row summed in storage order from 0 (as scipy's
    ``csr_matvec`` sums, so bitwise its result), without the sparse-product dispatch."""
    rows = np.repeat(np.arange(m.shape[0]), np.diff(m.indptr))
    return np.bincount(rows, weights=m.data * x[m.indices], minlength=m.shape[0])


def assemble(rows: np.ndarray, cols: np.ndarray, data: np.ndarray, n_rows: int,
             width: int) -> tuple[np.ndarray, sp.csr_matrix]:
    """The CSR matrix ``(n_rows, width)`` summing ``data`` at ``(rows, cols)``, exact zeros
    dropped, and the mask of its nonzero rows. Each entry's contributions are added in their
    order in ``data`` from 0 (``np.bincount``), as a sparse product ``S @ C`` adds them, so
    the values are those of the scipy path, built without its per-call overhead."""
    key = rows.astype(np.int64) * max(width, 1) + cols
    ukey, inv, _ = _unique_inverse(key)
    vals = np.bincount(inv, weights=data, minlength=len(ukey)).astype(np.float64)
    nz = vals != 0
    ukey, vals = ukey[nz], vals[nz]
    r, c = np.divmod(ukey, max(width, 1))
    counts = np.bincount(r, minlength=n_rows)
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    return counts > 0, csr(vals, c, indptr, (n_rows, width))


def _unique_inverse(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(key, return_inverse=True)`` for a 1-d int64 array, in fewer steps, and
    the index of each unique key's first occurrence."""
    if not len(key):
        return key.copy(), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    new = np.empty(len(sk), dtype=bool)
    new[0] = True
    np.not_equal(sk[1:], sk[:-1], out=new[1:])
    inv = np.empty(len(sk), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return sk[new], inv, order[new]


def csr(data, indices, indptr, shape) -> sp.csr_matrix:
    """A CSR matrix from arrays already in canonical form (sorted column indices per row,
    no duplicates, one index dtype), without the constructor's format checks when this
    scipy's matrices carry exactly the attributes :func:`_fast_ok` verified."""
    return _compressed(sp.csr_matrix, _FAST_CSR, data, indices, indptr, shape)


def csc(data, indices, indptr, shape) -> sp.csc_matrix:
    """:func:`csr` for a CSC matrix (sorted row indices per column)."""
    return _compressed(sp.csc_matrix, _FAST_CSC, data, indices, indptr, shape)


def _compressed(cls, fast: bool, data, indices, indptr, shape):
    idx = np.int32 if max(shape[0], shape[1], len(data)) < 2**31 - 1 else np.int64
    indices, indptr = indices.astype(idx, copy=False), indptr.astype(idx, copy=False)
    if fast:
        m = object.__new__(cls)
        m.__dict__.update(_shape=(int(shape[0]), int(shape[1])), maxprint=_MAXPRINT,
                          data=data, indices=indices, indptr=indptr)
        return m
    return cls((data, indices, indptr), shape=shape)


def _fast_ok(cls) -> tuple[bool, int]:
    """Whether a ``cls`` matrix (CSR or CSC) made by setting ``_shape, maxprint, data,
    indices, indptr`` equals the constructor's (same attributes, same entries): checked once
    per format, at import."""
    d, i, p = np.array([1.0, -2.0]), np.array([0, 2], np.int32), np.array([0, 1, 2], np.int32)
    shape = (2, 3) if cls is sp.csr_matrix else (3, 2)
    ref = cls((d, i, p), shape=shape)
    want = {"_shape", "maxprint", "data", "indices", "indptr"}
    if set(vars(ref)) != want:
        return False, 50
    m = object.__new__(cls)
    m.__dict__.update(_shape=shape, maxprint=ref.maxprint, data=d, indices=i, indptr=p)
    x = np.arange(float(shape[1]))
    try:
        ok = m.shape == ref.shape and (m != ref).nnz == 0 and np.array_equal(
            m @ x, ref @ x) and m.has_canonical_format
    except Exception:  # noqa: BLE001 — any failure: use the constructor
        ok = False
    return bool(ok), ref.maxprint


_FAST_CSR, _MAXPRINT = _fast_ok(sp.csr_matrix)
_FAST_CSC = _fast_ok(sp.csc_matrix)[0]


def scaled(m: sp.csr_matrix, s: float) -> sp.csr_matrix:
    """``s · m`` for a nonzero finite ``s`` (no entry becomes zero; the pattern is kept)."""
    return csr(m.data * s, m.indices, m.indptr, m.shape)


def row_scaled(m: sp.csr_matrix, w: np.ndarray) -> sp.csr_matrix:
    """``diag(w) @ m`` (the products ``w_i · m_ij``, exact zeros dropped, as the sparse
    product gives them)."""
    rows, cols, data = triples(m)
    return assemble(rows, cols, w[rows] * data, m.shape[0], m.shape[1])[1]


def is_canonical(exps: np.ndarray, c) -> bool:
    """Whether ``(exps, c)`` is :func:`canonical`'s output already: distinct rows in
    graded-lex order, no zero coefficient (a vector's entry, a matrix's stored entry or
    empty row)."""
    return nonzero_coeffs(c) and sorted_rows(exps)


def nonzero_coeffs(c) -> bool:
    """No zero coefficient: a vector's entry, a matrix's stored entry or empty row."""
    if isinstance(c, np.ndarray):
        return bool((c != 0).all())
    return bool((c.data != 0).all() and (c.indptr[1:] > c.indptr[:-1]).all())


def sorted_rows(exps: np.ndarray) -> bool:
    """Whether the rows are distinct and in graded-lex order (``False`` also where no int64
    key fits, when :func:`is_canonical` cannot tell)."""
    if len(exps) < 2 or exps.shape[1] == 0:
        return len(exps) < 2
    lin = grlex_key_weights(exps.max(axis=0))
    if lin is None:
        return False
    keys = exps @ lin
    return bool(np.all(keys[1:] > keys[:-1]))


def take_scaled(c, keep: np.ndarray, w: np.ndarray):
    """Rows ``keep`` of the coefficients ``c`` (a vector or CSR matrix), row ``i`` times
    ``w[i]``: the products ``w_i · c_ij`` of :func:`row_scaled`, the pattern kept (callers
    pass factors that keep every entry nonzero)."""
    if isinstance(c, np.ndarray):
        return c[keep] * w
    starts = c.indptr[keep]
    counts = c.indptr[keep + 1] - starts
    indptr = np.zeros(len(keep) + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    idx = np.arange(indptr[-1]) - np.repeat(indptr[:-1] - starts, counts)
    return csr(c.data[idx] * np.repeat(w, counts), c.indices[idx], indptr,
               (len(keep), c.shape[1]))


def _keep_rows(m: sp.csr_matrix, keep: np.ndarray) -> sp.csr_matrix:
    """The rows ``keep`` (a mask) of ``m`` (the dropped rows are empty)."""
    return csr(m.data, m.indices, np.concatenate([[0], m.indptr[1:][keep]]),
                (int(keep.sum()), m.shape[1]))


def canonical(exps: np.ndarray, coeffs) -> tuple[np.ndarray, object]:
    """Merge duplicate rows, sort graded-lex, drop exact zeros."""
    uniq, inv = unique_rows(exps)
    if isinstance(coeffs, np.ndarray):
        c = np.bincount(inv, weights=coeffs, minlength=len(uniq)).astype(np.float64)
        keep = c != 0
        return (uniq, c) if keep.all() else (uniq[keep], c[keep])
    rows, cols, data = triples(coeffs)
    return finish(uniq, *assemble(inv[rows], cols, data, len(uniq), coeffs.shape[1]))


def finish(uniq: np.ndarray, keep: np.ndarray, c: sp.csr_matrix):
    if keep.all():
        return uniq, c
    return uniq[keep], _keep_rows(c, keep)


def stack_canonical(exps: list[np.ndarray], coeffs: list) -> tuple[np.ndarray, object]:
    """:func:`canonical` of the stacked rows (the sum of the polynomials): dense vectors and
    sparse matrices of any widths (a dense vector is the constant column)."""
    e = np.vstack(exps)
    if all(isinstance(c, np.ndarray) for c in coeffs):
        return canonical(e, np.concatenate(coeffs))
    uniq, inv = unique_rows(e)
    width, off, parts = 1, 0, []
    for c in coeffs:
        if isinstance(c, np.ndarray):
            r, k, d = np.arange(len(c)), np.zeros(len(c), dtype=np.int64), c
        else:
            r, k, d = triples(c)
            width = max(width, c.shape[1])
        parts.append((r + off, k, d))
        off += c.shape[0]
    rows, cols, data = (np.concatenate(x) for x in zip(*parts, strict=True))
    return finish(uniq, *assemble(inv[rows], cols, data, len(uniq), width))


def outer_coeffs(ca, cb):
    """Coefficients of all term pairs, row ``i·len(b) + j`` = ``ca[i]·cb[j]``. At most one of
    ``ca``, ``cb`` is sparse (a product of two unknowns is rejected upstream)."""
    if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray):
        return np.multiply.outer(ca, cb).reshape(-1)
    rows, cols, data = outer_triples(ca, cb)
    k = (cb if isinstance(ca, np.ndarray) else ca).shape[1]
    return assemble(rows, cols, data, len(ca) if isinstance(ca, np.ndarray) else ca.shape[0]
                    * (len(cb) if isinstance(cb, np.ndarray) else cb.shape[0]), k)[1]


def outer_triples(ca, cb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stored entries of :func:`outer_coeffs` (one factor sparse), ordered by pair row
    ``i·len(b) + j`` (products as ``sp.kron`` forms them)."""
    rows, cols, pick = outer_pattern(ca, cb)
    return rows, cols, outer_values(ca, cb, pick)


def outer_pattern(ca, cb) -> tuple[np.ndarray, np.ndarray, tuple | None]:
    """Rows and columns of :func:`outer_triples`, and what :func:`outer_values` needs to
    form their values: ``None`` (``ca`` dense) or the entries ``(k, j)`` of ``ca.data`` and
    ``cb`` multiplied. A function of the factors' lengths and sparsity patterns alone."""
    if isinstance(ca, np.ndarray):  # row i·Tb + r: ca[i] · cb[r, c]
        rb, cols, _ = triples(cb)
        tb = cb.shape[0]
        rows = (np.arange(len(ca))[:, None] * tb + rb[None, :]).reshape(-1)
        return rows, np.tile(cols, len(ca)), None
    ra, cols, da = triples(ca)  # row r·Tb + j: ca[r, c] · cb[j]
    tb = len(cb)
    k = np.repeat(np.arange(len(da)), tb)
    j = np.tile(np.arange(tb), len(da))
    p = ra[k] * tb + j
    order = np.lexsort((k, p))
    k, j, p = k[order], j[order], p[order]
    return p, cols[k], (k, j)


def outer_values(ca, cb, pick: tuple | None) -> np.ndarray:
    """The values of :func:`outer_triples` from :func:`outer_pattern`'s ``pick``."""
    if pick is None:
        return (ca[:, None] * cb.data[None, :]).reshape(-1)
    k, j = pick
    return ca.data[k] * cb[j]


def product(ea: np.ndarray, ca, eb: np.ndarray, cb) -> tuple[np.ndarray, object]:
    """Canonical product of two polynomials over the same variables."""
    if len(ea) == 0 or len(eb) == 0:
        n = ea.shape[1]
        zero = np.zeros(0) if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray) else None
        if zero is None:
            k = (cb if isinstance(ca, np.ndarray) else ca).shape[1]
            zero = sp.csr_matrix((0, k))
        return np.zeros((0, n), dtype=np.int64), zero
    rows = product_rows(ea, eb)
    if rows is None:
        e = (ea[:, None, :] + eb[None, :, :]).reshape(-1, ea.shape[1])
        return canonical(e, outer_coeffs(ca, cb))
    return _product_sums(*rows, ca, cb)


def product_rows(ea: np.ndarray, eb: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The unique exponent rows of a product (graded-lex) and the map from term pair
    ``i·len(eb) + j`` to its row, or ``None`` when no int64 key fits (huge exponents; the
    caller forms the pair rows). When the mixed-radix key of the sums fits, pair keys are
    an outer *sum* of row keys (the key is linear), so the ``(Ta·Tb, n)`` exponent array is
    never formed."""
    mx = ea.max(axis=0) + eb.max(axis=0) if ea.shape[1] else np.zeros(0, dtype=np.int64)
    lin = grlex_key_weights(mx) if ea.shape[1] else None
    if lin is not None:  # pair keys in graded-lex order: the sorted keys are the order
        tb = len(eb)
        _, inv, first = _unique_inverse(np.add.outer(ea @ lin, eb @ lin).reshape(-1))
        return ea[first // tb] + eb[first % tb], inv
    w = radix_weights(mx)
    if w is None:
        return None
    keys = (np.add.outer(ea @ w, eb @ w)).reshape(-1)
    ukeys, inv = np.unique(keys, return_inverse=True)
    uniq = decode(ukeys, w, mx)
    perm = grlex_perm(uniq)
    rank = np.empty_like(perm)
    rank[perm] = np.arange(len(perm))
    return uniq[perm], rank[inv.reshape(-1)]


def _product_sums(uniq: np.ndarray, inv: np.ndarray, ca, cb):
    """The canonical product from its unique exponents and the pair → row map."""
    if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray):
        c = np.bincount(inv, weights=np.multiply.outer(ca, cb).reshape(-1),
                        minlength=len(uniq)).astype(np.float64)
        keep = c != 0
        return (uniq, c) if keep.all() else (uniq[keep], c[keep])
    rows, cols, data = outer_triples(ca, cb)
    k = (cb if isinstance(ca, np.ndarray) else ca).shape[1]
    return finish(uniq, *assemble(inv[rows], cols, data, len(uniq), k))


def lift(exps: np.ndarray, src: tuple[str, ...], dst: tuple[str, ...]) -> np.ndarray:
    """Re-express exponent rows over ``src`` as rows over the superset ``dst``."""
    if src == dst:
        return exps
    pos = {v: i for i, v in enumerate(dst)}
    out = np.zeros((exps.shape[0], len(dst)), dtype=np.int64)
    out[:, [pos[v] for v in src]] = exps
    return out


def merged_vars(a: tuple[str, ...], b: tuple[str, ...]) -> tuple[str, ...]:
    """``a`` followed by the names of ``b`` not in ``a``."""
    if a == b:
        return a
    return tuple(dict.fromkeys(a + b))


def vstack(ca, cb):
    """Stack two coefficient containers (dense vectors or sparse matrices of any width)."""
    if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray):
        return np.concatenate([ca, cb])
    a, b = as_sparse(ca), as_sparse(cb)
    k = max(a.shape[1], b.shape[1])
    return sp.vstack([pad(a, k), pad(b, k)], format="csr")


def as_sparse(c, width: int = 1) -> sp.csr_matrix:
    """A data coefficient vector as the constant column of a sparse matrix."""
    if isinstance(c, np.ndarray):
        m = sp.csr_matrix((c, (np.arange(len(c)), np.zeros(len(c), dtype=np.int64))),
                          shape=(len(c), max(width, 1)))
        return m
    return pad(c, width)


def pad(m: sp.csr_matrix, k: int) -> sp.csr_matrix:
    """Widen a sparse coefficient matrix to ``k`` columns (new decision variables)."""
    if m.shape[1] >= k:
        return m
    return sp.csr_matrix((m.data, m.indices, m.indptr), shape=(m.shape[0], k))


def row_ids(*arrays: np.ndarray) -> list[np.ndarray]:
    """Consistent integer ids for the rows of several exponent arrays (equal rows, equal ids)."""
    stacked = np.vstack(arrays)
    keys = _keys(stacked) if len(stacked) else np.zeros(0, dtype=np.int64)
    if keys is not None:
        _, ids = np.unique(keys, return_inverse=True)
    else:
        _, ids = np.unique(stacked, axis=0, return_inverse=True)
    cuts = np.cumsum([len(a) for a in arrays])[:-1]
    return np.split(ids.reshape(-1), cuts)
