"""A verdict is a function of the inputs and the seed, not of the clock (docs/sos.md, "From
proof to claim"). The loaded machine is simulated: the solver back ends run at their
quiet speed (their own timings are real), but every other read of ``time.perf_counter``
in ``certify`` jumps ahead 1000 s, as when other jobs take the cores between two solves.
``synthesize`` (without ``time_limit``) and ``certify`` must return the verdict of the
quiet run."""

from __future__ import annotations

import sys
import time
import types

import numpy as np
import pytest
import sympy

import certify
from certify import plants


class _LoadedClock:
    """``perf_counter`` of a machine where every measured interval is ≥ 1000 s."""

    def __init__(self) -> None:
        self.now = time.perf_counter()

    def __call__(self) -> float:
        self.now += 1000.0
        return self.now


def _verdicts(run, monkeypatch):
    quiet = run()
    clock = types.SimpleNamespace(perf_counter=_LoadedClock(), process_time=time.process_time)
    with monkeypatch.context() as m:
        for name, module in list(sys.modules.items()):
            if name.startswith("certify.") and not name.startswith("certify.sos.backends") \
                    and getattr(module, "time", None) is time:
                m.setattr(module, "time", clock)
        loaded = run()
    return quiet, loaded


def test_synthesis_verdict_does_not_depend_on_the_clock(monkeypatch):
    def run():
        _, cert = certify.synthesize(plants.one_dimensional(), region={"z": (-9.5, 9.5)},
                                     samples=500, simulations=10, progress=False)
        return cert.certified, cert.gamma, cert.reason

    quiet, loaded = _verdicts(run, monkeypatch)
    assert quiet[0], quiet[2]
    assert loaded[:2] == quiet[:2], f"quiet: {quiet[2]}; loaded: {loaded[2]}"


@pytest.mark.parametrize("task", ["stability", "roa"])
def test_certify_verdict_does_not_depend_on_the_clock(monkeypatch, task):
    """z⁺ = A z with a zero controller (the spectral radius 0.9 < 1)."""
    import torch

    x, y, u = sympy.symbols("x y u")
    half = sympy.Rational(1, 2)
    plant = certify.Plant((x, y), (u,), [half * x + half * y + u, -sympy.Rational(2, 5) * x
                                         + sympy.Rational(9, 10) * y], time="discrete",
                          region={"x": (-1.0, 1.0), "y": (-1.0, 1.0)})
    net = torch.nn.Linear(2, 1).double()
    with torch.no_grad():
        net.weight.zero_()
        net.bias.zero_()

    def run():
        cert = certify.certify(net, plant, task=task)
        return cert.certified, None if cert.gamma is None else round(cert.gamma, 9), cert.reason

    quiet, loaded = _verdicts(run, monkeypatch)
    assert quiet[0], quiet[2]
    assert loaded[:2] == quiet[:2], f"quiet: {quiet[2]}; loaded: {loaded[2]}"
    assert np.isfinite(quiet[1] if quiet[1] is not None else 0.0)
