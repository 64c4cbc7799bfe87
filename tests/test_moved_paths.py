"""The 0.2 layout (docs/api.md, "Layers"): the old ``certify.loops`` paths of what moved to
``certify.roa`` and ``certify.reachability`` still work, with a DeprecationWarning."""

import importlib
import sys

import pytest

import certify
import certify.reachability
import certify.roa


@pytest.mark.parametrize(("old", "new"), [
    ("certify.loops.reach", "certify.reachability.reach"),
    ("certify.loops.reach_step", "certify.reachability.step"),
    ("certify.loops.refine.annulus", "certify.roa.refine.annulus"),
    ("certify.loops.certificate", "certify.roa.certificate"),
    ("certify.loops.stability", "certify.roa.stability"),
])
def test_old_module_path_is_the_new_module_with_a_warning(old, new):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=new.replace(".", r"\.")):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)


def test_old_from_import_of_the_partitions():
    sys.modules.pop("certify.loops.reach", None)
    with pytest.warns(DeprecationWarning):
        from certify.loops.reach import Greedy, Uniform
    assert Greedy is certify.reachability.Greedy and Uniform is certify.reachability.Uniform


@pytest.mark.parametrize(("name", "new"), [
    ("certify", certify.roa.certify), ("Certificate", certify.roa.Certificate),
    ("CertifyOptions", certify.roa.CertifyOptions), ("RefineOptions", certify.roa.RefineOptions),
    ("load", certify.roa.load), ("ReachResult", certify.reachability.ReachResult),
])
def test_old_attribute_of_loops_warns(name, new):
    import certify.loops
    with pytest.warns(DeprecationWarning):
        assert getattr(certify.loops, name) is new


def test_public_names_unchanged():
    assert certify.certify is certify.roa.certify
    assert certify.reach is certify.reachability.reach
    assert certify.load is certify.roa.load
    assert certify.Plant is certify.loops.Plant
    assert certify.loops.plants.pendulum is not None


def test_an_unknown_name_is_still_an_attribute_error():
    import certify.loops
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        certify.loops.nope  # noqa: B018
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("certify.loops.nope")
