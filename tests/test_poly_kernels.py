"""The numpy kernels of certify.poly.arrays give bitwise the results of the scipy route
they replaced (sparse products S @ C, sp.kron, sp.vstack, np.unique + grlex_perm)."""

import numpy as np
import scipy.sparse as sp

from certify.poly import arrays as A


def _ref_unique(exps):
    uniq, inv = np.unique(exps, axis=0, return_inverse=True)
    perm = A.grlex_perm(uniq)
    rank = np.empty_like(perm)
    rank[perm] = np.arange(len(perm))
    return uniq[perm], rank[inv.reshape(-1)]


def _ref_canonical(exps, coeffs):
    uniq, inv = _ref_unique(exps)
    if isinstance(coeffs, np.ndarray):
        c = np.bincount(inv, weights=coeffs, minlength=len(uniq))
        keep = c != 0
        return uniq[keep], c[keep]
    s = sp.csr_matrix((np.ones(len(inv)), (inv, np.arange(len(inv)))),
                      shape=(len(uniq), len(inv)))
    c = (s @ coeffs).tocsr()
    c.eliminate_zeros()
    keep = np.diff(c.indptr) > 0
    return uniq[keep], c[np.flatnonzero(keep)]


def _ref_product(ea, ca, eb, cb):
    e = (ea[:, None, :] + eb[None, :, :]).reshape(-1, ea.shape[1])
    if isinstance(ca, np.ndarray) and isinstance(cb, np.ndarray):
        return _ref_canonical(e, np.multiply.outer(ca, cb).reshape(-1))
    if isinstance(ca, np.ndarray):
        return _ref_canonical(e, sp.kron(sp.csr_matrix(ca[:, None]), cb, format="csr"))
    return _ref_canonical(e, sp.kron(ca, sp.csr_matrix(cb[:, None]), format="csr"))


def _same(got, want):
    (e1, c1), (e2, c2) = got, want
    assert np.array_equal(e1, e2)
    if isinstance(c2, np.ndarray):
        assert isinstance(c1, np.ndarray) and np.array_equal(c1, c2)
        return
    c2 = c2.copy()
    c2.sort_indices()
    assert c1.shape == c2.shape and c1.has_canonical_format
    assert np.array_equal(c1.indptr, c2.indptr) and np.array_equal(c1.indices, c2.indices)
    assert np.array_equal(c1.data, c2.data)


def _coeffs(rng, t, sparse, k):
    if not sparse:
        return rng.choice([0.0, 1.0, -1.0, 0.1, 1 / 3], t) if rng.random() < 0.5 else \
            rng.standard_normal(t)
    m = sp.random(t, k, density=rng.uniform(0.1, 0.9), format="csr",
                  random_state=int(rng.integers(1 << 30)))
    m.data = rng.choice([1.0, -1.0, 0.5, 1 / 3], len(m.data)) if rng.random() < 0.5 else \
        rng.standard_normal(len(m.data))
    return m


def test_kernels_match_the_scipy_route():
    rng = np.random.default_rng(7)
    for _ in range(600):
        n, k = int(rng.integers(1, 4)), int(rng.integers(1, 10))
        ta, tb = (int(x) for x in rng.integers(1, 8, 2))
        ea, eb = rng.integers(0, 3, (ta, n)), rng.integers(0, 3, (tb, n))
        sa = rng.random() < 0.5
        sb = not sa and rng.random() < 0.5
        ca, cb = _coeffs(rng, ta, sa, k), _coeffs(rng, tb, sb, k)
        _same(A.product(ea, ca, eb, cb), _ref_product(ea, ca, eb, cb))
        _same(A.canonical(ea, ca), _ref_canonical(ea, ca))
        u1, i1 = A.unique_rows(ea)
        u2, i2 = _ref_unique(ea)
        assert np.array_equal(u1, u2) and np.array_equal(i1, i2)
        if sa:
            stacked = sp.vstack([ca, A.pad(A.as_sparse(cb), ca.shape[1]) if not sb else cb],
                                format="csr")
            _same(A.stack_canonical([ea, eb], [ca, cb]),
                  _ref_canonical(np.vstack([ea, eb]), stacked))


def test_unique_rows_with_large_exponents_falls_back():
    e = np.array([[2**40, 0], [0, 2**40], [1, 1], [1, 1]])
    u1, i1 = A.unique_rows(e)
    u2, i2 = _ref_unique(e)
    assert np.array_equal(u1, u2) and np.array_equal(i1, i2)
