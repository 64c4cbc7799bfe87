"""One way to name a variable: a name ("x") and a variable polynomial (x) are the same."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import certify
import torch_ratnn
from certify import Polynomial, SemialgebraicSet, SOSProgram, variables
from certify.errors import DimensionError, UndeclaredVariableError

x, y = variables("x y")


def test_polynomial_variable_accepts_a_variable() -> None:
    assert Polynomial.variable(x) == Polynomial.variable("x") == x
    assert Polynomial.constant(2.0, [x, "y"]).vars == ("x", "y")
    with pytest.raises(DimensionError, match="variable"):
        Polynomial.variable(x + y)
    with pytest.raises(DimensionError, match="repeat"):
        Polynomial.constant(1.0, [x, "x"])


def test_program_unknowns_over_variable_polynomials() -> None:
    prog = SOSProgram()
    p, q = prog.poly(x, 2), prog.poly("x", 2)
    assert p.vars == q.vars == ("x",) and p.n_terms == q.n_terms == 3
    s = prog.sos_poly([x, y], 4)
    assert s.vars == ("x", "y") and s.degree == 4
    assert SOSProgram([x, y]).vars == ("x", "y")


def test_box_keyed_by_variables() -> None:
    by_var = SemialgebraicSet.box({x: (-1, 1), y: (0, 2)})
    by_name = SemialgebraicSet.box({"x": (-1, 1), "y": (0, 2)})
    assert by_var == by_name and by_var.boxes == {"x": (-1.0, 1.0), "y": (0.0, 2.0)}
    assert SemialgebraicSet.box([(-1, 1)], names=[x]).variables == ("x",)
    assert by_var.contains({x: [0.5, 0.5], y: [1.0, 3.0]}).tolist() == [True, False]
    assert (x * y)({x: 2.0, y: 3.0}) == 6.0


def test_set_infers_its_variables() -> None:
    S = SemialgebraicSet(equalities=[x * y - 1], inequalities=[1 - x**2 - y**2])
    assert S.variables == ("x", "y")
    T = SemialgebraicSet(inequalities=[x], boxes={y: (0, 1)}, output_vars=["z"])
    assert T.variables == ("x", "y", "z") and T.boxes == {"y": (0.0, 1.0)}
    with pytest.raises(UndeclaredVariableError, match="'y'"):
        SemialgebraicSet([x], inequalities=[y])


def test_cliques_of_variables() -> None:
    x1, x2, x3 = variables("x1 x2 x3")
    p = x1**2 + x1 * x2 + x2**2 + x2 * x3 + x3**2
    sizes = []
    for cliques in ([[x1, x2], [x2, x3]], [["x1", "x2"], ["x2", "x3"]]):
        prog = SOSProgram()
        prog.add_sos(p, cliques=cliques)
        sizes.append(prog.block_sizes)
    assert sizes[0] == sizes[1] == [2, 2]
    prog = SOSProgram()
    S = SemialgebraicSet.box({x1: (-1, 1), x2: (-1, 1), x3: (-1, 1)})
    m = prog.add_nonneg(p + 1, on=S, cliques=[[x1, x2], [x2, x3]])
    assert all(len(s.vars) == 2 for s in m.sos)


def test_value_of_a_scalar_by_name() -> None:
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_sos(x**2 - 2 * x + 3 - gamma)
    prog.maximize(gamma)
    sol = prog.solve()
    assert sol.value("gamma") == sol.value(gamma) == pytest.approx(2.0, abs=1e-6)
    with pytest.raises(UndeclaredVariableError, match="beta"):
        sol.value("beta")
    prog.scalar("twice")
    prog.scalar("twice")
    with pytest.raises(UndeclaredVariableError, match="names 2"):
        SOSProgram.solve(prog).value("twice")


def test_exported_set_gives_inputs_and_outputs_as_polynomials() -> None:
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(2, 3), torch_ratnn.Rtanh(), nn.Linear(3, 1)).double()
    S = certify.export(model, [(-1, 1), (-1, 1)])
    assert [str(v) for v in S.inputs] == list(S.input_vars)
    assert [str(v) for v in S.outputs] == list(S.output_vars)
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    (u,) = S.outputs
    prog.add_nonneg(gamma - u, on=S, degree=4)  # `gamma - S.outputs[0]` is an expression
    prog.minimize(gamma)
    sol = prog.solve()
    assert sol.validated and np.isfinite(sol.validated_bound)
    xs = torch.rand(20_000, 2, dtype=torch.float64) * 2 - 1
    with torch.no_grad():
        assert model(xs).max().item() <= sol.validated_bound
