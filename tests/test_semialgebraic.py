"""certify.SemialgebraicSet: eq. (Sset) with boxes, combination, membership, printing, JSON."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from certify.errors import DimensionError, EmptySetError, UndeclaredVariableError
from certify.poly.polynomial import Polynomial, variables
from certify.sets.semialgebraic import SemialgebraicSet


def disc() -> SemialgebraicSet:
    x, y = variables("x y")
    return SemialgebraicSet(
        "x y", equalities=[x * y - 0.25], inequalities=[1 - x**2 - y**2],
        boxes={"x": (0, 1), "y": (-math.inf, 2)}, input_vars=["x"], output_vars=["y"],
        layers={"all": ["x", "y"]}, equality_labels=["hyperbola"], inequality_labels=["disc"])


def test_attributes_and_size():
    s = disc()
    assert s.variables == ("x", "y") and s.n_vars == 2
    assert [repr(p) for p in s.equalities] == ["x*y - 0.25"]
    assert s.boxes == {"x": (0.0, 1.0), "y": (-math.inf, 2.0)}
    assert s.input_vars == ("x",) and s.output_vars == ("y",) and s.layers == {"all": ("x", "y")}
    assert s.size() == {"variables": 2, "boxed_variables": 2, "equalities": 1,
                        "inequalities": 1, "equality_degree": 2, "inequality_degree": 2}
    assert s.summary() == ("2 variables (2 boxed), 1 equalities (degree ≤ 2), "
                           "1 inequalities (degree ≤ 2)")
    assert "SemialgebraicSet(2 variables" in repr(s)


def test_unbounded_variables_have_no_box():
    s = SemialgebraicSet("a b", boxes={"a": (-math.inf, math.inf)})
    assert s.boxes == {}


def test_undeclared_variable_names_variable_and_constraint():
    x, z = variables("x z")
    with pytest.raises(UndeclaredVariableError, match=r"inequality 1 .*'z'"):
        SemialgebraicSet("x", inequalities=[x, x * z])
    with pytest.raises(UndeclaredVariableError, match="'q'"):
        SemialgebraicSet("x", boxes={"q": (0, 1)})
    with pytest.raises(UndeclaredVariableError, match="output_vars"):
        SemialgebraicSet("x", output_vars=["y"])


def test_variables_declared_by_polynomials_and_zero_coefficient_vars_allowed():
    x, y = variables("x y")
    s = SemialgebraicSet([x], equalities=[x + y - y])
    assert s.variables == ("x",) and s.equalities[0].vars == ("x",)


def test_bad_boxes_and_names():
    with pytest.raises(EmptySetError, match="'x'.*empty"):
        SemialgebraicSet("x", boxes={"x": (1, 0)})
    with pytest.raises(EmptySetError, match="NaN"):
        SemialgebraicSet("x", boxes={"x": (math.nan, 0)})
    with pytest.raises(DimensionError, match="repeat"):
        SemialgebraicSet("x x")
    with pytest.raises(DimensionError, match="labels"):
        SemialgebraicSet("x", equalities=[Polynomial.variable("x")], equality_labels=["a", "b"])


def test_box_constructor():
    s = SemialgebraicSet.box([(-1, 1), (0, 2)])
    assert s.variables == s.input_vars == ("x0", "x1")
    assert s.boxes == {"x0": (-1.0, 1.0), "x1": (0.0, 2.0)}
    assert SemialgebraicSet.box({"a": (0, 1)}).variables == ("a",)
    assert SemialgebraicSet.box([(0, 1)], names="t").variables == ("t",)
    with pytest.raises(DimensionError):
        SemialgebraicSet.box([(0, 1)], names="a b")


def test_intersect_merges_by_name_and_intersects_boxes():
    x, y, p = variables("x y p")
    region = SemialgebraicSet("x p", inequalities=[p - x], boxes={"x": (-0.5, 3), "p": (0, 1)},
                              inequality_labels=["plant"], layers={"all": ["p"]})
    s = disc().intersect(region)
    assert s.variables == ("x", "y", "p")
    assert s.boxes["x"] == (0.0, 1.0) and s.boxes["p"] == (0.0, 1.0)
    assert len(s.inequalities) == 2 and s.inequality_labels == ["disc", "plant"]
    assert s.layers == {"all": ("x", "y", "p")}
    with pytest.raises(EmptySetError, match="'x'"):
        disc().intersect(SemialgebraicSet("x", boxes={"x": (2, 3)}))


def test_product_needs_disjoint_variables():
    other = SemialgebraicSet("u", boxes={"u": (0, 1)}, input_vars=["u"])
    s = disc().product(other)
    assert s.variables == ("x", "y", "u") and s.input_vars == ("x", "u")
    with pytest.raises(DimensionError, match=r"\['x'\]"):
        disc().product(SemialgebraicSet("x"))


def test_contains_batches_dicts_arrays_and_tolerance():
    s = disc()
    pts = np.array([[0.5, 0.5], [0.25, 1.0], [0.5, 0.6], [-0.1, -2.5]])
    assert s.contains(pts).tolist() == [True, False, False, False]
    as_dict = {"x": torch.tensor(pts[:, 0]), "y": pts[:, 1]}
    assert s.contains(as_dict).tolist() == [True, False, False, False]
    assert s.contains(np.array([0.5, 0.5 + 1e-10])).tolist() == [True]
    assert s.contains(np.array([0.5, 0.5 + 1e-6])).tolist() == [False]
    assert s.contains(np.array([0.5, 0.5 + 1e-6]), tol=1e-5).tolist() == [True]
    r = s.residuals(pts)
    assert r["equalities"].shape == (4, 1) and r["boxes"].shape == (4, 2)
    assert r["boxes"][3, 0] == pytest.approx(0.1)
    with pytest.raises(DimensionError):
        s.contains(np.zeros((3, 3)))
    with pytest.raises(UndeclaredVariableError, match="'y'"):
        s.contains({"x": [0.5]})


def test_constant_constraints():
    s = SemialgebraicSet("x", equalities=[0.0], inequalities=[-1.0])
    assert s.contains(np.zeros((2, 1))).tolist() == [False, False]


def test_box_polynomials():
    x, y = variables("x y")
    polys = disc().box_polynomials()
    assert polys[0] == x * (1 - x) and polys[1] == 2 - y


def test_to_sympy_and_str():
    rel = disc().to_sympy()
    x, y = sympy.symbols("x y")
    assert rel[0] == sympy.Eq(x * y - sympy.Float(0.25), 0)
    assert rel[1] == sympy.GreaterThan(-(x**2) - y**2 + 1, 0)
    assert set(rel[2:]) == {x >= 0, x <= 1, y <= 2}
    assert len(disc().to_sympy(boxes=False)) == 2
    text = str(disc())
    assert "[hyperbola]  x*y - 0.25 = 0" in text
    assert "[disc]  -x**2 - y**2 + 1 >= 0" in text
    assert "0 <= x <= 1" in text and "-inf <= y <= 2" in text


def test_json_round_trip_is_exact(tmp_path):
    x, y = variables("x y")
    s = SemialgebraicSet("x y", equalities=[x * (1 / 3) - y * math.pi],
                         boxes={"x": (-0.1, 1 / 7)}, input_vars="x")
    back = SemialgebraicSet.from_json(s.to_json())
    assert back == s
    assert back.equalities[0].coeffs.tolist() == s.equalities[0].coeffs.tolist()
    assert back.boxes["x"][1] == 1 / 7
    path = tmp_path / "set.json"
    disc().save(path)
    assert SemialgebraicSet.load(path) == disc()
    with pytest.raises(ValueError, match="not a certify.SemialgebraicSet"):
        SemialgebraicSet.from_dict({"format": "other"})


def test_equality_compares_everything():
    assert disc() == disc()
    other = disc()
    other.equality_labels = ["renamed"]
    assert disc() != other
    assert disc() != "set"


coef = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3), coef), min_size=1, max_size=6),
       st.floats(-1e3, 1e3), st.floats(0, 1e3))
def test_json_round_trip_property(terms, lo, width):
    e = np.array([[a, b] for a, b, _ in terms])
    p = Polynomial.from_terms("x y", e, [c for *_, c in terms])
    s = SemialgebraicSet("x y", [p], [p * p], {"y": (lo, lo + width)})
    back = SemialgebraicSet.from_json(s.to_json())
    assert back == s and back.boxes == s.boxes
