"""The independent check can fail: tampered certificates, bad statuses, residuals."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from certify import SOSProgram, variables
from certify.errors import InvalidParameterError
from certify.sos import check_sos, validate
from certify.sos.check.core import EIG_C, EPS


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


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_grams_are_refused(value):
    prog, con, sol = _demo1()
    q = sol.gram(0).copy()
    q[1, 2] = q[2, 1] = value
    with pytest.raises(InvalidParameterError, match="non-finite"):
        check_sos(con, prog.blocks, sol.y, grams=[q])
    with pytest.raises(InvalidParameterError, match="shape"):
        check_sos(con, prog.blocks, sol.y, grams=[q[:2, :2]])
    with pytest.raises(InvalidParameterError, match="matrices"):
        check_sos(con, prog.blocks, sol.y, grams=[])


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


def _halfline(c: float):
    from certify import SemialgebraicSet

    (x,) = variables("x")
    s = SemialgebraicSet(["x"], boxes={"x": (1.0, float("inf"))})
    prog = SOSProgram()
    prog.add_nonneg(x - c, on=s, degree=2)  # x − c − s·(x − 1) SOS: needs s = 1 exactly
    return prog


def test_exact_support_repair_validates():
    prog = _halfline(0.5)
    sol = prog.solve()
    assert sol.validated, sol.validation
    methods = [c.method for c in sol.validation.sos]
    assert "exact-support" in methods
    assert sol.validation.y is sol.certificate_y
    assert np.abs(sol.certificate_y - sol.y).max() < 1e-12
    assert sol.validated_bound is None  # no objective
    assert not validate(prog, sol.y, support=False, exact=False).ok  # y needs the repair
    # the repaired certificate checks as it stands, without another repair
    again = validate(prog, sol.certificate_y, support=False)
    assert again.ok and again.y is None


def test_exact_support_false_claim_never_validates():
    prog = _halfline(1.5)  # x − 1.5 ≥ 0 on x ≥ 1 is false
    sol = prog.solve()
    assert not sol.validated
    for y in ([1.0, 0.5], [1.0 + 2**-50, 0.0], [1.0, 0.0], [0.5, 0.25]):
        v = validate(prog, np.array(y))
        assert not v.ok, v


def test_exact_support_tampered_repair_fails(monkeypatch):
    support = importlib.import_module("certify.sos.check.support")

    prog = _halfline(0.5)
    sol = prog.solve()
    y2 = sol.certificate_y.copy()
    y2[0] = np.nextafter(y2[0], 2.0)  # one ulp off: the x coefficient is no longer 0
    assert not validate(prog, y2, support=False, exact=False).ok
    psatz = prog.sos[-1]
    chk = check_sos(psatz, prog.blocks, y2)
    assert not chk.ok and not chk.support_ok
    real = support.repair
    monkeypatch.setattr(support, "repair", lambda p, y: y2)  # a repair that lies
    v = validate(prog, sol.y, exact=False)  # (the whole-program exact check is another proof)
    assert not v.ok and "exact-support" in v.reason
    monkeypatch.setattr(support, "repair", real)
    assert validate(prog, sol.y).ok


def test_outside_term_rounding_to_zero_is_not_accepted():
    x, y = variables("x y")
    prog = SOSProgram("x y")
    a, b = prog.scalar("a"), prog.scalar("b")
    con = prog.add_sos(x**2 + y**2 + (1 + a + b) * x**3)
    sol = prog.solve()
    assert sol.validated
    y_bad = sol.y.copy()
    y_bad[0], y_bad[1] = 1e-20, -1.0  # 1 + 1e-20 − 1 is 0 in float64, 1e-20 exactly
    chk = check_sos(con, prog.blocks, y_bad)
    assert not chk.ok and not chk.support_ok
    assert not validate(prog, y_bad, support=False, exact=False).ok
    y_bad[0] = np.nan  # non-finite values: the check fails, validate refuses them
    assert not check_sos(con, prog.blocks, y_bad).ok
    with pytest.raises(InvalidParameterError, match=r"y\[0\]"):
        validate(prog, y_bad)


def _bilinear_bound():
    """``min γ s.t. γ − z − x ≥ 0`` on ``z = xy`` in the unit box, Psatz degree 4 with an
    affine multiplier of the equality: its products ``x²y, xy², xyz`` lie outside the Gram
    basis ``{1, x, y, z}`` (term sparsity), so only the box argument can absorb their
    rounding."""
    from certify import SemialgebraicSet

    x, y, z = variables("x y z")
    box = {v: (-1.0, 1.0) for v in "xyz"}
    s = SemialgebraicSet(["x", "y", "z"], equalities=[z - x * y], boxes=box)
    prog = SOSProgram()
    g = prog.scalar("g")
    prog.add_nonneg(g - z - x, on=s, degree=4, terms="sparse",
                    multiplier_degrees={"boxes": 0, "equalities": 1})
    prog.minimize(g)
    return prog, prog.sos[-1]


def test_residual_outside_gram_basis_is_charged_on_the_box():
    prog, con = _bilinear_bound()
    sol = prog.solve(solver="clarabel")
    assert check_sos(con, prog.blocks, sol.y).outside_max > 0  # float dust outside 𝔹+𝔹
    assert sol.validated, sol.attempts
    assert 2.0 <= sol.validated_bound < 2.0 + 1e-6  # max of x + xy on the box is 2
    # a tampered multiplier puts real mass outside 𝔹+𝔹: the box charge pays for it with the
    # objective, so whatever validates still bounds the true maximum
    from certify.sos.outcome import objective

    gram = np.zeros(prog.space.n, dtype=bool)
    for b in prog.blocks:
        gram[b.index] = True
    y_dust = sol.certificate_y.copy()
    y_dust[1:][~gram[1:]] += 1e-9
    assert not check_sos(con, prog.blocks, y_dust).support_ok
    v = validate(prog, y_dust, support=False, exact=False)  # no repair: the box pays
    assert v.ok and v.argument.startswith("box-charge"), v.reason
    assert 2.0 <= objective(prog, v.y) < 2.0 + 1e-6
    for eps in (1e-9, 1e-4, 1e-1):
        y_bad = sol.certificate_y.copy()
        y_bad[1:][~gram[1:]] += eps
        v = validate(prog, y_bad)
        if v.ok:
            assert objective(prog, v.y if v.y is not None else y_bad) >= 2.0
