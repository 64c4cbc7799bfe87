"""SOS programs shared by the engine's tests (not a test module)."""

from __future__ import annotations

from certify import SOSProgram, variables


def lyapunov_chain(n: int, sign: float = 1.0) -> SOSProgram:
    """The chain of bench/sos.py, ẋ_i = −x_i + x_{i+1}² − x_i³: a quartic V with V − ε‖x‖²
    and −∇V·f − ε‖x‖² SOS (``sign=-1``: ẋ = −f, unstable, so the program is infeasible)."""
    names = [f"x{i}" for i in range(1, n + 1)]
    xs = variables(names)
    f = [sign * (-xs[i] + (xs[i + 1] ** 2 if i + 1 < n else 0) - xs[i] ** 3) for i in range(n)]
    prog = SOSProgram(names)
    V = prog.poly(names, 4, min_degree=2)
    norm = sum(x**2 for x in xs)
    prog.add_sos(V - 0.01 * norm)
    prog.add_sos(-sum(g * fi for g, fi in zip(V.grad(names), f, strict=True)) - 0.01 * norm)
    return prog
