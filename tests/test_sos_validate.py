"""The independent check can fail: tampered certificates, bad statuses, residuals."""

from __future__ import annotations

import numpy as np

from certify import SOSProgram, variables
from certify.sos import check_sos
from certify.sos.validate import EIG_C, EPS


def _demo1():
    x1, x2 = variables("x1 x2")
    prog = SOSProgram("x1 x2")
    con = prog.add_sos(2 * x1**4 + 2 * x1**3 * x2 - x1**2 * x2**2 + 5 * x2**4)
    return prog, con, prog.solve()


def test_tampered_non_psd_gram_fails():
    prog, con, sol = _demo1()
    q = sol.gram(0)
    assert check_sos(con, prog.blocks, sol.y).ok
    w, v = np.linalg.eigh(q)
    bad = q - (w[0] + 1e-3) * np.outer(v[:, 0], v[:, 0])  # smallest eigenvalue now −1e-3
    chk = check_sos(con, prog.blocks, sol.y, grams=[bad])
    assert not chk.ok and chk.blocks[0].min_eig < 0


def test_tampered_gram_with_residual_fails():
    prog, con, sol = _demo1()
    q = sol.gram(0).copy()
    q[0, 0] += 1.0  # still PD, but no longer matches p: the residual must show it
    chk = check_sos(con, prog.blocks, sol.y, grams=[q])
    assert chk.residual_max >= 1.0 - 1e-9
    assert not chk.ok


def test_margin_accounts_for_eigenvalue_error_and_residual():
    prog, con, sol = _demo1()
    chk = sol.validation.sos[0]
    b = chk.blocks[0]
    q = sol.gram(0)
    assert b.eig_error == EIG_C * len(q) * EPS * np.linalg.norm(q)
    assert np.isclose(b.margin, b.min_eig - b.eig_error - b.residual_norm)
    assert b.residual_norm > 0  # rounding of the residual is always charged


def test_non_optimal_status_is_never_validated():
    x, y = variables("x y")
    prog = SOSProgram("x y")
    prog.add_sos(x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1)
    sol = prog.solve()
    assert sol.status != "optimal" and not sol.validated and sol.validation is None


def test_residual_outside_gram_basis_fails():
    x, y = variables("x y")
    prog = SOSProgram("x y")
    a = prog.scalar("a")
    con = prog.add_sos(x**2 + y**2 + a * x**3)  # odd unknown term: forced to zero
    sol = prog.solve()
    assert sol.status == "optimal" and abs(sol.value(a)) < 1e-8
    y_bad = sol.y.copy()
    y_bad[0] = 1e-6  # a ≠ 0: the x³ term lies outside 𝔹 + 𝔹
    chk = check_sos(con, prog.blocks, y_bad)
    assert not chk.ok and chk.outside_max > 0
