"""Back ends of SOSProgram.solve: the standard-form qics path, solver="auto", status mapping,
memory estimates and solve_many (certify.sos.backends, certify.sos.parallel)."""

from __future__ import annotations

import logging
import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from sos_programs import lyapunov_chain

import certify
import certify.sos.solve as solve_mod
from certify import SOSProgram, variables
from certify.errors import SolverError
from certify.sos import solve_many
from certify.sos.backends import Raw, choose, estimate_memory, flops, normalize
from certify.sos.backends.primal import standard, to_standard
from certify.sos.backends.qics import block_schur, status_of
from certify.sos.check.core import validate
from certify.sos.compile import compile_program

pytest.importorskip("qics")


def bound_program():
    x1, x2 = variables("x1 x2")
    prog = SOSProgram("x1 x2")
    g = prog.scalar("g")
    prog.add_sos(2 * x1**4 + 2 * x1**3 * x2 - x1**2 * x2**2 + 5 * x2**4 + x1 - g)
    prog.maximize(g)
    return prog, g


def scalar_program():
    """Nonnegative scalars, scalar inequalities and a bound row: every kind of row."""
    (x,) = variables("x")
    prog = SOSProgram("x")
    a, b = prog.scalar("a", nonneg=True), prog.scalar("b")
    prog.add_sos(x**4 - a * x**2 + b)
    prog.add(a <= 2)
    prog.add(b + a >= 0.5)
    prog.minimize(b - 0.1 * a)
    return prog, a, b


def test_qics_agrees_with_clarabel_and_validates():
    prog, g = bound_program()
    ref, got = prog.solve(solver="clarabel"), prog.solve(solver="qics")
    assert got.solver == "qics" and got.status == "optimal" and got.validated
    assert abs(got.value(g) - ref.value(g)) < 1e-6
    assert abs(got.validated_bound - ref.validated_bound) < 1e-5
    prog, a, b = scalar_program()
    ref, got = prog.solve(solver="clarabel"), prog.solve(solver="qics")
    assert ref.validated and got.validated
    assert abs(got.value(a) - ref.value(a)) < 1e-5 and abs(got.value(b) - ref.value(b)) < 1e-5


def psatz_program():
    """A Psatz bound with many small multiplier blocks, each touching a few rows, and a
    nonnegative scalar (a cone of the nonnegative orthant)."""
    x, y, z = variables("x y z")
    prog = SOSProgram("x y z")
    g = prog.scalar("g")
    lam = prog.scalar("lam", nonneg=True)
    S = certify.SemialgebraicSet.box({"x": (-1, 2), "y": (-1, 1), "z": (0, 1)})
    prog.add_nonneg(x**3 - x * y**2 + y * z - g - lam * (1 - x * y), on=S, degree=4)
    prog.add(lam <= 1)
    prog.maximize(g)
    return prog


def _qics_pair(std, iters: int):
    import qics

    out = []
    for block in (False, True):
        cones = ([qics.cones.NonNegOrthant(std.n_nonneg)] if std.n_nonneg else []) + \
            [qics.cones.PosSemidefinite(k) for k in std.psd]
        model = qics.Model(c=std.c.reshape(-1, 1), A=std.A, b=std.b.reshape(-1, 1),
                           cones=cones, offset=std.offset)
        solver = qics.Solver(model, verbose=0, max_iter=iters)
        if block:
            assert block_schur(solver)
        solver.solve()
        out.append((model, solver))
    return out


def test_block_schur_complement_equals_qics_own_assembly():
    from qics._stepper.kktsolver import blk_invhess_congruence

    std = to_standard(compile_program(psatz_program()))
    assert len(std.psd) > 3 and std.n_nonneg
    (ma, sa), (mb, sb) = _qics_pair(std, iters=4)
    full = blk_invhess_congruence(ma.A_invG_views, ma)
    ours = sb.stepper.kktsolver.schur(mb)
    assert np.allclose(np.triu(ours), np.triu(full), rtol=1e-9, atol=1e-9 * abs(full).max())
    groups = sb.stepper.kktsolver.blocks
    assert any(flat is not None and len(flat) < std.n_eq**2 for flat, _ in groups)


def test_block_schur_solves_like_qics_and_validates():
    prog = psatz_program()
    sol = prog.solve(solver="qics")
    assert sol.status == "optimal" and sol.validated
    ref = prog.solve(solver="clarabel")
    assert abs(sol.value("g") - ref.value("g")) < 1e-5


def test_qics_lyapunov_certificate_validates():
    sol = lyapunov_chain(3).solve(solver="QICS")
    assert sol.solver == "qics" and sol.validated, sol.validation


def test_standard_form_recovers_conic_feasible_point():
    prog, _, _ = scalar_program()
    conic = compile_program(prog)
    std = to_standard(conic)
    from certify.sos.backends.qics import run

    raw = run(conic, False)
    assert raw.status == "optimal"
    s = conic.b - conic.A @ raw.x  # slacks of A y + s = b
    assert np.abs(s[: conic.n_zero]).max() < 1e-7
    assert s[conic.n_zero: conic.n_zero + conic.n_nonneg].min() > -1e-7
    assert std.A.shape[1] == std.n_nonneg + sum(k * k for k in std.psd)


def test_auto_picks_clarabel_for_small_and_qics_for_large_blocks():
    small, _ = bound_program()
    sol = small.solve()
    assert sol.solver == "clarabel" and sol.validated
    big = lyapunov_chain(5)  # Gram blocks of 20 and 55
    conic = compile_program(big)
    assert flops(conic, solver="qics") < flops(conic, solver="clarabel")
    m = standard(conic).n_eq  # the estimate counts the rows left after eliminations
    assert m < conic.n_zero and flops(conic, solver="qics") < flops(
        list(conic.psd), conic.n_zero, solver="qics")
    assert choose(conic) == "qics"
    sol = big.solve(solver="Auto")  # a feasibility program: the first-order attempt first
    assert sol.solver == "scs" and sol.tried == ["scs"] and sol.validated
    sol = big.solve(solver="Auto", max_iter=100)  # back-end options: no cascade
    assert sol.solver == "qics" and sol.validated


def test_resolves_use_the_back_end_that_solved(monkeypatch):
    used = []
    real = solve_mod.run

    def spy(conic, solver, verbose, **options):
        used.append(solver)
        return real(conic, solver, verbose, **options)

    monkeypatch.setattr(solve_mod, "run", spy)
    prog, _ = bound_program()  # the optimum is on the PSD boundary: a re-solve is needed
    sol = prog.solve(solver="qics")  # the shifted solve validates at once
    assert sol.validated and used == ["qics"] and sol.attempts[0].startswith("shifted")
    used.clear()
    monkeypatch.setattr(solve_mod, "shift_first", lambda *a: False)  # the unshifted path
    sol = prog.solve(solver="qics")
    assert sol.validated and len(used) > 1 and set(used) == {"qics"}


def test_auto_falls_back_to_clarabel_when_qics_fails(monkeypatch):
    real = solve_mod.run

    def broken(conic, solver, verbose, **options):
        if solver == "qics":
            return Raw("failed", "unknown/step_failure", None, 0.0)
        return real(conic, solver, verbose, **options)

    monkeypatch.setattr(solve_mod, "run", broken)
    monkeypatch.setattr(solve_mod, "choose", lambda conic: "qics")
    sol = bound_program()[0].solve()
    assert sol.solver == "clarabel" and sol.validated


def test_qics_statuses():
    (x,) = variables("x")
    prog = SOSProgram("x")
    prog.add_sos(-(x**2) - 1)
    sol = prog.solve(solver="qics")
    assert sol.status == "infeasible" and not sol.validated
    prog = SOSProgram("x")
    g = prog.scalar("g")
    prog.add_sos(x**2 + g)
    prog.maximize(g)
    sol = prog.solve(solver="qics")
    assert sol.status == "unbounded" and not sol.validated
    prog, _ = bound_program()
    sol = prog.solve(solver="qics", max_iter=2)  # stopped early: never optimal
    assert sol.status in ("inaccurate", "failed") and not sol.validated
    assert status_of("optimal", "solved") == "optimal"
    assert status_of("optimal", "max_iter") == "inaccurate"
    assert status_of("near_optimal", "slow_progress") == "inaccurate"
    assert status_of("pinfeas", "solved") == "infeasible"
    assert status_of("pinfeas", "max_time") == "failed"
    assert status_of("illposed", "solved") == "failed"
    assert status_of("whatever", "solved") == "failed"


def test_solver_names_and_options_are_checked():
    assert normalize("CLARABEL") == "clarabel"
    prog, _ = bound_program()
    with pytest.raises(SolverError, match="unknown solver"):
        prog.solve(solver="sdpa-nope")
    with pytest.raises(SolverError, match="qics has no setting"):
        prog.solve(solver="qics", no_such_setting=1)


def test_memory_estimates():
    big = compile_program(lyapunov_chain(5))
    assert estimate_memory(big, solver="qics") < estimate_memory(big, solver="clarabel")
    assert estimate_memory(big) == estimate_memory(big, solver="qics")
    by_size = estimate_memory([164, 164], n_eq=12_000, solver="clarabel")
    assert by_size > estimate_memory([82, 82], n_eq=3_000, solver="clarabel") > 0
    assert estimate_memory([1000], n_eq=10**5, solver="qics") > 1.6e11  # the Schur matrix
    with pytest.raises(SolverError, match="n_eq"):
        estimate_memory([10, 10])


def test_long_solves_are_logged_with_their_size(caplog):
    caplog.set_level(logging.DEBUG, logger="certify.sos.backends")
    bound_program()[0].solve()
    assert any("PSD blocks 1 (largest 6)" in r.getMessage() for r in caplog.records)
    assert any(r.getMessage().startswith("solved in") for r in caplog.records)


def test_programs_and_solutions_pickle():
    prog, g = bound_program()
    sol = pickle.loads(pickle.dumps(prog)).solve()
    back = pickle.loads(pickle.dumps(sol))
    assert back.validated and abs(back.value(g) - sol.value(g)) == 0


class SubmitOnly:
    """An executor with only .submit (a Dask client or similar)."""

    def __init__(self):
        self.pool = ThreadPoolExecutor(2)

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)


@pytest.mark.parametrize("executor", [None, "threads", "submit"])
def test_solve_many(executor):
    progs, gs = [], []
    for shift in (0.0, 1.0, 2.0):
        (x,) = variables("x")
        prog = SOSProgram("x")
        g = prog.scalar("g")
        prog.add_sos(x**4 - x**2 + shift - g)
        prog.maximize(g)
        progs.append(prog)
        gs.append(g)
    ex = {"threads": ThreadPoolExecutor(2), "submit": SubmitOnly(), None: None}[executor]
    sols = solve_many(progs, executor=ex, solver="clarabel")
    assert [s.program for s in sols] == progs
    assert all(s.validated for s in sols)
    vals = [s.value(g) for s, g in zip(sols, gs, strict=True)]
    assert np.allclose(vals, [-0.25, 0.75, 1.75], atol=1e-6)
    assert solve_many([]) == []
    with pytest.raises(TypeError, match="executor"):
        solve_many(progs, executor=object())


def test_validation_is_independent_of_the_back_end():
    prog, g = bound_program()
    sol = prog.solve(solver="qics")
    assert validate(prog, sol.certificate_y).ok
    y = sol.certificate_y.copy()
    y[prog.blocks[0].index[0]] -= 1.0  # a tampered Gram diagonal breaks the identity
    assert not validate(prog, y).ok


def test_auto_passes_over_a_back_end_that_does_not_fit():
    conic = compile_program(lyapunov_chain(4))  # small enough for Clarabel by time
    need_qics = estimate_memory(conic, solver="qics")
    need_cl = estimate_memory(conic, solver="clarabel")
    assert choose(conic) == "clarabel" and need_qics < need_cl
    assert choose(conic, max_memory=(need_qics + need_cl) / 2) == "qics"


def test_a_registered_back_end_is_used_and_validated():
    from certify.sos.backends import _EXTRA, register
    from certify.sos.backends.qics import run as qics_run

    calls = []

    def mine(conic, verbose, **options):
        calls.append(conic.n)
        return qics_run(conic, verbose, **options)

    register("Mine", mine)
    try:
        prog, g = bound_program()
        sol = prog.solve(solver="MINE")
        assert sol.solver == "mine" and sol.validated and calls
        with pytest.raises(SolverError, match="built-in"):
            register("clarabel", mine)
    finally:
        _EXTRA.pop("mine", None)
