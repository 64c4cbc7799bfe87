"""Small errors a newcomer meets: each is specific and names the offending piece."""

from __future__ import annotations

import pytest
import torch
from torch import nn

import certify
import torch_ratnn as tr
from certify import SemialgebraicSet
from certify.errors import DegreeError, DimensionError


def test_flat_box_is_refused_with_the_pairs_it_meant() -> None:
    with pytest.raises(DimensionError, match=r"\(lo, hi\) pairs.*\[\(-1, 1\), \(-1, 1\)\]"):
        SemialgebraicSet.box([-1, 1, -1, 1])
    model = nn.Sequential(nn.Linear(2, 1)).double()
    with pytest.raises(DimensionError, match="pairs"):
        certify.export(model, [-1, 1, -1, 1])


@pytest.mark.parametrize(
    "make",
    [
        lambda: tr.RationalActivation(3, 3),
        lambda: tr.RationalLayer(2, 2, 3, 3),
        lambda: tr.RefinedRationalController(2, 1, 3, 2, 3),
    ],
    ids=["RationalActivation", "RationalLayer", "RefinedRationalController"],
)
def test_odd_sos_denominator_degree_is_refused(make) -> None:
    with pytest.raises(ValueError, match="den_degree must be even.*got 3"):
        make()


@pytest.mark.parametrize(
    "module",
    [tr.Rtanh(), tr.Rsig(), tr.IReLU(), tr.PadeActivation(), tr.RationalActivation(),
     tr.RationalLayer(1, 1, 2, 2), tr.RefinedRationalController(1, 1, 1, 1, 2)],
    ids=lambda m: type(m).__name__,
)
def test_complex_input_raises_instead_of_dropping_the_imaginary_part(module) -> None:
    z = torch.tensor([[1.0 + 2.0j]], dtype=torch.complex128)
    with pytest.raises(TypeError, match="complex"):
        module(z)


def test_odd_multiplier_degree_is_refused_as_the_docs_promise() -> None:
    x, y = certify.variables("x y")
    box = SemialgebraicSet.box({x: (-1, 1), y: (-1, 1)})
    with pytest.raises(DegreeError, match="even.*3"):
        certify.SOSProgram().add_nonneg(x * y + 2, on=box, degree=3)
    with pytest.raises(DegreeError, match="even"):
        certify.SOSProgram().sos_poly([x, y], 3)


@pytest.mark.parametrize("solver", ["CLARABEL", "Clarabel", "SCS", "Auto"])
def test_solver_names_are_case_insensitive(solver: str) -> None:
    (x,) = certify.variables("x")
    prog = certify.SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_sos(x**2 - 2 * x + 3 - gamma)
    prog.maximize(gamma)
    sol = prog.solve(solver=solver)
    assert sol.status == "optimal" and sol.value("gamma") == pytest.approx(2.0, abs=1e-4)


def test_reach_on_a_continuous_plant_says_to_discretise_with_euler() -> None:
    import sympy

    x, u = sympy.symbols("x u")
    plant = certify.Plant((x,), (u,), [-x + u], region={"x": (-1.0, 1.0)})
    model = nn.Sequential(nn.Linear(1, 1)).double()
    with pytest.raises(certify.errors.PlantError, match=r"plant\.euler\(dt\)"):
        certify.reach(model, plant, {"x": (-0.1, 0.1)}, 1)
