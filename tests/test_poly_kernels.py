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


def _random_case(rng):
    n, k = int(rng.integers(1, 4)), int(rng.integers(1, 10))
    ta, tb = (int(x) for x in rng.integers(1, 8, 2))
    ea, eb = rng.integers(0, 3, (ta, n)), rng.integers(0, 3, (tb, n))
    sa = rng.random() < 0.5
    sb = not sa and rng.random() < 0.5
    return ea, eb, _coeffs(rng, ta, sa, k), _coeffs(rng, tb, sb, k)


def _revalued(rng, c):
    """The same pattern, new values (some of them cancelling ones of the first)."""
    if isinstance(c, np.ndarray):
        return rng.choice([1.0, -1.0, 0.5, 0.0], len(c))
    m = c.copy()
    m.data = rng.choice([1.0, -1.0, 0.5, 1 / 3], len(m.data))
    return m


def test_remembered_plans_match_the_scipy_route():
    """Sums and products whose structure is remembered (a second call with the same
    pattern, new values, cancellations included) give bitwise the reference results."""
    from certify.poly import plans

    plans.clear()
    rng = np.random.default_rng(11)
    for _ in range(400):
        ea, eb, ca, cb = _random_case(rng)
        for _ in range(3):
            _same(plans.product(ea, ca, eb, cb), _ref_product(ea, ca, eb, cb))
            if not isinstance(ca, np.ndarray):
                stacked = sp.vstack([ca, cb if not isinstance(cb, np.ndarray) else
                                     A.pad(A.as_sparse(cb), ca.shape[1])], format="csr")
                _same(plans.add([ea, eb], [ca, cb]),
                      _ref_canonical(np.vstack([ea, eb]), stacked))
            elif isinstance(cb, np.ndarray):
                _same(plans.add([ea, eb], [ca, cb]),
                      _ref_canonical(np.vstack([ea, eb]), np.concatenate([ca, cb])))
            ca, cb = _revalued(rng, ca), _revalued(rng, cb)
        assert plans.is_canonical(ea, ca) == A.is_canonical(ea, ca)
        u1, i1 = plans.unique_rows(ea)
        u2, i2 = A.unique_rows(ea)
        assert np.array_equal(u1, u2) and np.array_equal(i1, i2)


def test_remembered_structure_is_read_only_and_values_are_new():
    """A caller cannot change a remembered structure through a result, and changing a
    result's values changes no later result."""
    import pytest

    from certify.poly import plans

    plans.clear()
    e = np.array([[0, 1], [1, 0], [1, 1]])
    c = np.array([1.0, 2.0, 3.0])
    e1, c1 = plans.product(e, c, e, c)
    with pytest.raises(ValueError):
        e1[0, 0] = 7
    c1[:] = 0.0
    e2, c2 = plans.product(e, c, e, c)
    assert e2 is e1 and np.array_equal(c2, _ref_product(e, c, e, c)[1])
    m = sp.csr_matrix(np.array([[0.0, 1.0, 0.0], [2.0, 0.0, 3.0], [0.0, 0.0, 4.0]]))
    _, s1 = plans.add([e, e], [m, c])
    s1.data[:] = 0.0
    with pytest.raises(ValueError):
        s1.indices[0] = 2
    _same(plans.add([e, e], [m, c]), _ref_canonical(np.vstack([e, e]), sp.vstack(
        [m, A.pad(A.as_sparse(c), 3)], format="csr")))


def test_remembered_keys_do_not_collide():
    """Inputs with the same bytes but another shape, or the same exponents with other
    coefficient patterns, are different structures."""
    from certify.poly import plans

    plans.clear()
    flat = np.array([[1, 0, 0, 1]])
    square = flat.reshape(2, 2)
    one = np.ones(1)
    assert plans.product(flat, one, flat, one)[0].shape == (1, 4)
    assert plans.product(square, np.ones(2), square, np.ones(2))[0].shape == (3, 2)
    e = np.array([[0], [1]])
    m1 = sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 1.0]]))
    m2 = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    for m in (m1, m2, m1):
        _same(plans.add([e, e], [m, m]), _ref_canonical(np.vstack([e, e]),
                                                        sp.vstack([m, m], format="csr")))
    _same(plans.add([e, e], [np.ones(2), np.ones(2)]), (e, np.full(2, 2.0)))


def test_plan_budget_forgets_everything(monkeypatch):
    from certify.poly import plans

    plans.clear()
    monkeypatch.setattr(plans, "BUDGET", 40)
    e = np.array([[0, 1], [1, 0], [2, 2]])
    for t in range(1, 4):
        plans.product(e[:t], np.ones(t), e, np.ones(3))
        assert plans._HELD[0] <= 40 and len(plans._PLANS) <= 2
    plans.clear()
    assert plans._HELD[0] == 0 and not plans._PLANS


def test_fast_compressed_matrices_and_matvec_match_scipy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        m = sp.random(6, 5, density=0.4, format="csr", random_state=int(rng.integers(1 << 30)))
        x = rng.standard_normal(5)
        assert np.array_equal(A.matvec(m, x), m @ x)
        c = m.tocsc()
        c.sort_indices()
        fast = A.csc(c.data, c.indices, c.indptr, c.shape)
        assert isinstance(fast, sp.csc_matrix) and (fast != c).nnz == 0
        assert np.array_equal(fast @ x, c @ x)
