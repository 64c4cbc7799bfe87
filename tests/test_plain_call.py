"""The plain call as a new user meets it: what ``print(cert)`` says, what is shown while it
works, and that it runs in a plain script."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from certify.roa.certificate import Certificate

ROOT = Path(__file__).resolve().parents[1]


def test_print_shows_the_certified_share_of_the_simulated_region():
    cert = Certificate(True, "by refinement", "roa", None, 1.0, ("x", "y"), None, area=2.5,
                       details={"simulated_area": 10.0})
    assert "area=2.5 of 10 simulated (25%)" in repr(cert)
    refused = Certificate(False, "no", "roa", None, None, ("x", "y"), None,
                          details={"simulated_area": 10.0})
    assert "simulated" not in repr(refused)


SCRIPT = """
import certify
from certify.benchmarks import load_controller
from certify.loops import plants
from certify.reachability import Greedy

plant = certify.Plant(("x0", "x1"), ("u",), ["x0 + x1 + u/2", "x1 + u"], time="discrete",
                      input_saturation=(-1.0, 1.0))
net = load_controller("nfl-veripy-double-integrator")
r = certify.reach(net, plant, [(2.5, 3.0), (-0.25, 0.25)], 1,
                  partition=Greedy(3, per_round=1, samples=500), progress=False)
print("REACH", len(r.cells), r.validated, r.options["executor"])
opts = certify.CertifyOptions(verbose=False, refine=certify.RefineOptions(grid=16, samples=500))
cert = certify.certify(load_controller("paper-pendulum-tanh"), plants.pendulum(), "roa",
                       region=[(-0.3, 0.3), (-0.6, 0.6)], options=opts)
print("ROA", cert.certified, cert.details.get("method"))
"""


def test_a_plain_script_without_a_main_guard_runs_reach_and_refinement(tmp_path):
    """The script run as a user runs it, ``python plain.py``, with no main guard: the default
    executors must not spawn workers that re-run it."""
    path = tmp_path / "plain.py"
    path.write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(path)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert out.count("REACH") == 1  # no worker re-ran the script
    assert "REACH 3 True serial" in out
    assert "ROA True refinement" in out


def test_spawn_refusal_reads_the_main_guard(tmp_path):
    from certify.sos.parallel import _under_main_guard

    path = tmp_path / "s.py"
    path.write_text("import x\nx.run()\nif __name__ == '__main__':\n    x.run()\n    y = 1\n")
    assert [_under_main_guard(str(path), n) for n in (1, 2, 3, 4, 5)] == \
        [False, False, False, True, True]


def _single(verbose):
    import certify
    from certify.benchmarks import load_controller
    from certify.loops import plants

    return certify.certify(load_controller("paper-pendulum-tanh"), plants.pendulum(), "roa",
                           region={"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)},
                           options=certify.CertifyOptions(method="single", verbose=verbose))


def test_the_default_shows_the_phase_in_a_terminal_and_false_silences_it(monkeypatch, capfd):
    from certify.loops import progress

    monkeypatch.setattr(progress, "interactive", lambda: True)
    monkeypatch.setattr(progress, "SHOW_AFTER", 0.0)
    assert _single(None).certified
    shown = capfd.readouterr().err.replace("\r", "\n")
    assert "certify: solving the Lyapunov program · variables" in shown
    assert "certify: certified, area" in shown
    assert _single(False).certified
    assert capfd.readouterr().err == ""


def test_the_default_prints_nothing_where_no_one_watches(capfd):
    # pytest's captured stderr is not a terminal: a log file or CI output stays clean
    assert _single(None).certified
    assert capfd.readouterr().err == ""


def test_refinement_reports_its_phases(monkeypatch):
    import certify
    from certify.benchmarks import load_controller
    from certify.loops import plants, progress

    seen = []
    monkeypatch.setattr(progress, "interactive", lambda: True)
    monkeypatch.setattr(progress._Status, "set",
                        lambda self, phase, fields: seen.append((phase, dict(fields))))
    opts = certify.CertifyOptions(refine=certify.RefineOptions(grid=16, samples=500))
    cert = certify.certify(load_controller("paper-pendulum-tanh"), plants.pendulum(), "roa",
                           region=[(-0.3, 0.3), (-0.6, 0.6)], options=opts)
    assert cert.certified
    phases = [p for p, _ in seen if p]
    for words in ("local certificate", "simulating", "proving cells"):
        assert any(words in p for p in phases), phases
    fitted = any(isinstance(r, dict) and r.get("candidate") == "fit"  # the local V may do
                 for r in cert.details.values())
    assert fitted == any("fitting a degree-6 V" in p for p in phases)
    assert any("cells" in f and "failing" in f for _, f in seen)


def _yin(dt: bool):
    """Yin et al.'s loop written as a user writes it: the Euler step (Δt 0.02) inside the
    dynamics, with or without ``dt=``."""
    import sympy

    import certify

    th, om, u = sympy.symbols("theta omega u")
    m, ln, mu, g, h = (sympy.Rational(v) for v in ("0.15", "0.5", "0.05", "10", "0.02"))
    acc = (m * g * ln * sympy.sin(th) - mu * om + u) / (m * ln**2)
    kw = {"dt": h} if dt else {}
    return certify.Plant((th, om), (u,), [th + h * om, om + h * sympy.expand(acc)],
                         time="discrete", region={"theta": (-4.0, 4.0), "omega": (-14.0, 14.0)},
                         input_saturation=(-0.7, 0.7), **kw)


def _numpy_converges(net, z, steps: int = 4000):
    """Whether each trajectory of the exact Euler map from the rows of ``z`` (numpy; the
    network only evaluated by torch) stays in the box and ends within 1e-2 of the origin
    (80 s of trajectory time)."""
    import numpy as np
    import torch

    z = np.array(z, dtype=np.float64)
    inside = np.ones(len(z), dtype=bool)
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -0.7, 0.7)
        acc = (0.15 * 10 * 0.5 * np.sin(z[:, 0]) - 0.05 * z[:, 1] + u) / (0.15 * 0.25)
        z = np.stack([z[:, 0] + 0.02 * z[:, 1], z[:, 1] + 0.02 * acc], 1)
        inside &= (np.abs(z[:, 0]) <= 4) & (np.abs(z[:, 1]) <= 14)
        z[~inside] = 0.0
    return inside & (np.abs(z).max(1) < 1e-2)


@pytest.mark.slow  # ~25 s: 1000 trajectories of 4000 steps, and the library's 2 × 1250
def test_the_simulated_truth_does_not_depend_on_an_unset_dt():
    import numpy as np

    from certify.benchmarks import load_controller
    from certify.roa.refine.candidate import simulate_samples

    net = load_controller("yin2021-pendulum")
    lo, hi = np.array([-4.0, -14.0]), np.array([4.0, 14.0])
    areas = {}
    for dt in (False, True):
        z0, _, conv, undecided = simulate_samples(net, _yin(dt), lo, hi, 1000, 0)
        areas[dt] = 224 * conv[:1000].mean()
        assert undecided == 0
    assert areas[False] == areas[True]  # dt=1 (unset) and dt=0.02 see the same trajectories
    truth = 224 * _numpy_converges(net, z0[:1000]).mean()  # the same states, numpy's map
    assert abs(areas[False] - truth) <= 0.1 * truth, (areas, truth)
    assert areas[False] > 50  # the truth is ≈ 70, not the 4 of a 200-step horizon


def test_a_refit_that_returns_the_same_v_gets_no_second_round_of_cells(monkeypatch):
    import certify
    from certify.benchmarks import load_controller
    from certify.loops import plants
    from certify.roa.refine import roa

    first = []
    fit = roa.fit_lyapunov

    def same_again(*args, **kwargs):  # as when the counterexamples change nothing
        if not first:
            first.append(fit(*args, **kwargs))
        return first[0][0], dict(first[0][1])

    monkeypatch.setattr(roa, "fit_lyapunov", same_again)
    opts = certify.CertifyOptions(verbose=False, refine=certify.RefineOptions(
        candidate="fit", lyapunov_degree=2, grid=16, max_depth=4, max_cells=20_000,
        samples=500, cegis_rounds=1, enough=1.0))  # shallow cells: round 0 leaves failures
    cert = certify.certify(load_controller("paper-pendulum-tanh"), plants.pendulum(), "roa",
                           region=[(-1.0, 1.0), (-2.0, 2.0)], options=opts)
    assert cert.details["round 0"]["failed"] > 0  # so a refit was asked for
    assert cert.details["round 1"].get("repeats") == 0 and "cells #1" not in cert.timings
    assert len(first) == 1
