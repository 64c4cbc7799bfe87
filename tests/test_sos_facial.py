"""Facial reduction (certify.sos.boundary.facial): the face is a heuristic, the exact check is the
proof — wrong claims, wrong faces and tampered face certificates must all fail."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from certify import SOSProgram, variables
from certify.sos import validate
from certify.sos.boundary.facial import Reduced, integer_columns, slice_kernels
from certify.sos.gram import triangle


def goldstein_price():
    x, y = variables("x y")
    return (1 + (x + y + 1) ** 2 * (19 - 14 * x + 3 * x**2 - 14 * y + 6 * x * y + 3 * y**2)) * (
        30 + (2 * x - 3 * y) ** 2 * (18 - 32 * x + 12 * x**2 + 48 * y - 36 * x * y + 27 * y**2))


@pytest.fixture(scope="module")
def gp():
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    prog.add_sos(goldstein_price() - gamma)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.validated and sol.faces is not None, sol.attempts
    return prog, gamma, sol


def _with_gamma(sol, gamma, value):
    y = sol.certificate_y.copy()
    y[gamma.matrix.indices[0] - 1] = value
    return y


@pytest.mark.parametrize("value", [3 + 2.0**-30, 3.0 + 1e-12, 3.001])
def test_face_certificate_never_proves_gamma_above_the_minimum(gp, value):
    prog, gamma, sol = gp
    assert not validate(prog, _with_gamma(sol, gamma, value), faces=sol.faces).ok


def test_face_certificate_proves_smaller_gamma(gp):
    prog, gamma, sol = gp
    assert validate(prog, _with_gamma(sol, gamma, 2.9), faces=sol.faces).ok
    # γ = 3 is SOS, but only with a singular Gram matrix on this face: not strictly proved
    assert not validate(prog, _with_gamma(sol, gamma, 3.0), faces=sol.faces).ok


def test_wrong_face_fails(gp):
    prog, _gamma, sol = gp
    (k, w), = sol.faces.items()
    assert not validate(prog, sol.certificate_y, faces={k: w[:-1]}).ok  # top degree lost
    # forcing the zero m(0, −1) of GP − 3 into the kernel: only γ = 3 fits that face
    basis = prog.blocks[k].basis
    m0 = [Fraction((-1) ** int(b[1])) if b[0] == 0 else Fraction(0) for b in basis]
    ker = [[sum((a * c for a, c in zip(col, m0, strict=True)), Fraction(0))] for col in w]
    sub = integer_columns([[r[0] for r in ker]], len(w))  # combinations G with G·(Wᵀm0) = 0
    w2 = [[sum((s[j] * w[j][i] for j in range(len(w))), Fraction(0)) for i in range(len(m0))]
          for s in sub]
    assert not validate(prog, sol.certificate_y, faces={k: w2}).ok


def test_tampered_face_gram_fails(gp):
    prog, _gamma, sol = gp
    (k, w), = sol.faces.items()
    red = Reduced(prog, {k: np.array([[float(x) for x in c] for c in w]).T})
    z = np.linalg.lstsq(red.T.toarray()[1:, 1:], sol.certificate_y, rcond=None)[0]
    g_idx = red.blocks[k].index
    r = len(w)
    g = np.zeros((r, r))
    i, j = triangle(r)
    g[i, j] = z[g_idx]
    g[j, i] = z[g_idx]
    val, vec = np.linalg.eigh(g)
    bad = g - (val[0] + 1.0) * np.outer(vec[:, 0], vec[:, 0])  # smallest eigenvalue now −1
    z_bad = z.copy()
    z_bad[g_idx] = bad[i, j]
    assert not validate(prog, red.lift(z_bad), faces=sol.faces).ok
    assert validate(prog, red.lift(z), faces=sol.faces).ok


def test_infeasible_claim_is_never_validated():
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    prog.add_sos(goldstein_price() - gamma)
    prog.add(gamma >= 3.001)
    prog.maximize(gamma)
    sol = prog.solve()
    assert not sol.validated and sol.validated_bound is None


def test_another_zero_at_infinity_is_reduced_and_stays_below_the_minimum():
    # top form ((x+y)²(2x−3y))² has real zeros: Gram rank 1 on the top degree, and the
    # degree-2 part is forced too (10 → 5)
    x, y = variables("x y")
    p = (x + y) ** 4 * (2 * x - 3 * y) ** 2 + (x - 1) ** 2 + y**2
    prog = SOSProgram("x y")
    gamma = prog.scalar("gamma")
    prog.add_sos(p - gamma)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.validated, sol.attempts
    assert [len(w) for w in sol.faces.values()] == [5]
    g = np.linspace(-2, 2, 401)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    assert sol.validated_bound <= float(np.min(p(pts)))


def test_slice_kernels_find_the_top_degree_kernel(gp):
    prog, _gamma, sol = gp
    q = prog.blocks[0].matrix(sol.y)  # the solver's (AlmostSolved) Gram matrix
    cands = slice_kernels(q, prog.blocks[0].basis)
    assert cands, "no kernel candidate"
    top = prog.blocks[0].basis.sum(axis=1) == 4
    u = np.array([4, -4, -11, 6, 9], dtype=float)  # (x+y)²(2x−3y)² in x⁴, x³y, …, y⁴
    ker = np.array([[float(v) for v in row] for row in cands[0]])
    assert np.allclose(ker[:, ~top], 0) and np.allclose(ker[:, top] @ u, 0)
