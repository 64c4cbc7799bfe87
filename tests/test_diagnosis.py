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
from certify.roa.diagnosis import UNSTABLE_HINT

README = Path(__file__).resolve().parent.parent / "README.md"

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


@pytest.mark.slow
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
    # and fresh samples of it all converge under the independent numpy map (the next
    # diagnosis, on that region, would not refuse it for a failing sample)
    box = np.array([d.region["theta"], d.region["omega"]])
    fresh = np.random.default_rng(7).uniform(box[:, 0], box[:, 1], (2000, 2))
    z, _ = paper_pendulum.euler(scope["net"], fresh, 3000, (1e9, 1e9))
    assert np.abs(z).max() < 1e-3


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
    assert "unstable (eigenvalues [1.3" in d.explanation and d.region is None
    # no smaller region, degree or bound can help an unstable equilibrium
    assert d.suggestions == [UNSTABLE_HINT]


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


def test_slow_convergence_is_not_failure_and_cycles_are() -> None:
    from types import SimpleNamespace

    from certify.roa.diagnosis import _by_simulation

    x, u = sympy.symbols("x u")
    slow = certify.Plant((x,), (u,), [sympy.Rational(199, 200) * x + u], time="discrete")
    zero = nn.Sequential(nn.Linear(1, 1, bias=False)).double()
    with torch.no_grad():
        zero[0].weight.zero_()
    z0 = np.linspace(-1.0, 1.0, 41)[:, None]  # 0.995ᵏ: ~900 steps to 1e-2 (400 were used)
    lo, hi = np.array([-1.0]), np.array([1.0])
    cert = SimpleNamespace(plant=slow, controller=zero)
    assert _by_simulation(cert, z0, np.zeros(1), lo, hi) is None
    flip = certify.Plant((x,), (u,), [-x + u], time="discrete")  # x, −x, x, ...: a 2-cycle
    found = _by_simulation(SimpleNamespace(plant=flip, controller=zero), z0, np.zeros(1), lo,
                           hi)
    assert found is not None and "40 of 41" in found["explanation"]
    assert "cycle" in found["evidence"]


def test_refusal_hints_fit_the_refusal() -> None:
    from types import SimpleNamespace

    from certify.roa.diagnosis import _setup_hints

    def hints(reason: str) -> str:
        return " ".join(_setup_hints(SimpleNamespace(reason=reason)))

    local = ("no local certificate: the linearisation's Lyapunov function does not decrease "
             "on any box around the equilibrium (Lemma L) — the equilibrium is unstable")
    assert "equilibrium input" not in hints(local) and "unstable" in hints(local)
    output = ("the controller's output at the equilibrium {'x': 0.0} is 0.5 (after the "
              "plant's saturation), not the equilibrium input 0, so the equilibrium is not")
    assert "equilibrium input" in hints(output)
    bias = "refinement needs an exact equilibrium: layer 2 has a non-zero bias, so π(0) = 0"
    assert "bias" in hints(bias) and "method='single'" in hints(bias)
    budget = "no level of V was proved (γ = 0, counts {}): the cell budget was spent"
    assert "max_cells" in hints(budget)
