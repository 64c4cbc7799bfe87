"""A refused closed-loop certificate says which condition failed, where, and what to try
(certify.roa.diagnosis)."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import paper_pendulum
import pytest
import sympy
import torch
from torch import nn

import certify
from certify.benchmarks import load_controller
from certify.loops import plants
from certify.loops.progress import reporting

README = Path(__file__).resolve().parent.parent / "README.md"

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def test_readme_example_with_a_too_large_region_explains_itself() -> None:
    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[1]
    scope: dict = {"certify": certify}
    exec(compile(code, str(README), "exec"), scope)
    cert, refused = scope["cert"], scope["single"]
    assert cert.certified and not refused.certified
    # the plain call refined; its set, simulated by an independent numpy Euler map, converges
    assert cert.details["method"] == "refinement" and cert.verify()
    assert cert.area >= 0.5 * cert.details["simulated_area"]
    z, stayed = paper_pendulum.euler(scope["net"], cert.sample(500, seed=1), 400, (1.0, 2.0))
    assert stayed and np.abs(z).max() < 1e-3
    d = refused.diagnosis
    text = str(refused)
    assert d is not None and d.constraint == "decrease" and "failed: decrease" in text
    assert "counterexample: z = (" in text and "try: a smaller region" in text
    # the counterexample is a state of the box whose true trajectory does not converge
    z0 = torch.tensor(d.counterexample).reshape(1, 2)
    assert refused.box["theta"][0] <= z0[0, 0] <= refused.box["theta"][1]
    end = plants.pendulum().simulate(scope["net"], z0, 400)[0, -1]
    assert end.abs().max() > 1e-3
    # the suggested region is smaller than the refused one and holds the equilibrium
    for s, (lo, hi) in d.region.items():
        assert refused.box[s][0] < lo < 0.0 < hi < refused.box[s][1]


def test_a_region_that_certifies_has_nothing_to_explain() -> None:
    net = load_controller("paper-pendulum-tanh")
    cert = certify.certify(net, plants.pendulum(), task="roa",
                           region={"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}, options=SINGLE)
    assert cert.certified and cert.diagnosis is None


def test_an_unstable_loop_is_explained_by_its_linearisation() -> None:
    x, u = sympy.symbols("x u")
    plant = certify.Plant((x,), (u,), [sympy.Rational(6, 5) * x + sympy.Rational(1, 10) * u],
                          time="discrete", region={"x": (-0.5, 0.5)})
    gain = nn.Linear(1, 1, bias=False, dtype=torch.float64)
    with torch.no_grad():
        gain.weight.fill_(1.0)  # x⁺ = 1.3 x: unstable
    cert = certify.certify(nn.Sequential(gain), plant, task="roa", options=SINGLE)
    d = cert.explain()
    assert not cert.certified and d.constraint == "decrease"
    assert d.counterexample is not None and len(d.suggestions) >= 1
    assert "do not reach the equilibrium" in d.explanation or "unstable" in d.explanation


def test_disturbances_are_a_setup_refusal_with_a_pointer_to_reach() -> None:
    x, u, w = sympy.symbols("x u w")
    plant = certify.Plant((x,), (u,), [x / 2 + u + w], time="discrete",
                          disturbances={"w": (-0.1, 0.1)}, region={"x": (-1.0, 1.0)})
    cert = certify.certify(nn.Sequential(nn.Linear(1, 1, bias=False)).double(), plant)
    d = cert.explain()
    assert d.constraint == "setup" and "disturbances" in d.explanation
    assert any("certify.reach" in s for s in d.suggestions)


def test_verbose_is_a_summary_and_the_solver_log_needs_verbose_2(
    capfd: pytest.CaptureFixture,
) -> None:
    net, plant = load_controller("paper-pendulum-tanh"), plants.pendulum()
    box = {"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}
    certify.certify(net, plant, task="roa", region=box,
                    options=certify.CertifyOptions(method="single", verbose=True))
    short = capfd.readouterr().err.splitlines()
    assert 2 <= len(short) <= 20 and any("certify: certified in" in s for s in short)
    assert any("lyapunov program: clarabel" in s for s in short)
    certify.certify(net, plant, task="roa", region=box,
                    options=certify.CertifyOptions(method="single", verbose=2))
    captured = capfd.readouterr()
    assert len((captured.out + captured.err).splitlines()) > 3 * len(short)


def test_a_long_call_reports_that_it_is_still_working(capfd: pytest.CaptureFixture) -> None:
    with reporting(True, "a slow solve", every=0.05):
        time.sleep(0.3)
    assert "a slow solve: still working" in capfd.readouterr().err
    with reporting(False, "silent", every=0.05):
        time.sleep(0.1)
    assert capfd.readouterr().err == ""
