"""certify(model, plant, task, region, options): the options object, its checks, and the
keywords of the previous release (working for one release, with a DeprecationWarning)."""

from __future__ import annotations

import inspect
import warnings

import pytest
import sympy
import torch
from torch import nn

import certify
from certify import CertifyOptions, Plant
from certify.errors import DegreeError, InvalidParameterError

x, u = sympy.symbols("x u")


def gain(k: float) -> nn.Sequential:
    m = nn.Linear(1, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        m.weight.fill_(k)
    return nn.Sequential(m)


def plant() -> Plant:
    """x⁺ = 1.2 x + 0.1 u; with u = −5x, x⁺ = 0.7 x (stable), with u = 5x, 1.7 x."""
    return Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                 time="discrete", region={"x": (-2.0, 2.0)})


def test_signature_states_what_and_options_say_how():
    params = inspect.signature(certify.certify).parameters
    named = [p for p in params.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    assert len(named) <= 8
    assert [p.name for p in named[:4]] == ["model", "plant", "task", "region"]
    assert certify.roa.certify is certify.certify
    assert certify.roa.CertifyOptions is CertifyOptions


def test_old_keywords_warn_with_the_new_spelling_and_mean_the_same():
    new = certify.certify(gain(-5.0), plant(), task="roa",
                          options=CertifyOptions(lyapunov_degree=4, epsilon=1e-5))
    with pytest.warns(DeprecationWarning,
                      match=r"CertifyOptions\(lyapunov_degree=4, epsilon=1e-05\)"):
        old = certify.certify(gain(-5.0), plant(), task="roa", lyapunov_degree=4,
                              epsilon=1e-5)
    assert new.certified and old.certified, (new.reason, old.reason)
    assert old.details["options"] == new.details["options"]
    assert old.V.degree == new.V.degree == 4
    with pytest.warns(DeprecationWarning):
        refused = certify.certify(gain(5.0), plant(), task="roa", lyapunov_degree=4)
    assert not refused.certified and refused.reason


def test_new_spelling_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        c = certify.certify(gain(-5.0), plant(), options=CertifyOptions())
    assert c.certified, c.reason


def test_unknown_keyword_and_old_positional_degree_are_refused():
    with pytest.raises(TypeError, match="lyapunov_degre"):
        certify.certify(gain(-5.0), plant(), lyapunov_degre=4)
    with pytest.raises(InvalidParameterError, match=r"CertifyOptions\(lyapunov_degree=4\)"):
        certify.certify(gain(-5.0), plant(), "roa", 4)
    with pytest.raises(TypeError, match="CertifyOptions"):
        certify.certify(gain(-5.0), plant(), options={"epsilon": 1e-3})


@pytest.mark.parametrize("field, value, error", [
    ("lyapunov_degree", 3, DegreeError), ("lyapunov_degree", 0, DegreeError),
    ("multiplier_degree", 5, DegreeError), ("network_degree", 3, DegreeError),
    ("taylor_degree", 0, DegreeError), ("bounds", "exact", InvalidParameterError),
    ("terms", "dense", InvalidParameterError), ("expand", -1, InvalidParameterError),
])
def test_bad_options_name_the_field(field, value, error):
    with pytest.raises(error, match=field):
        CertifyOptions(**{field: value})
