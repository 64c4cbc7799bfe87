"""Regions of attraction of the paper's pendulum with tanh and with Rtanh controllers (paper,
section "Rational Approximation of Tanh", Figs. ROATanhAF and ROARationalAF: areas 0.94
for tanh and 58 for Rtanh with a quartic V).

Controllers: ``load_controller("paper-pendulum-tanh" | "paper-pendulum-rtanh" |
"paper-pendulum-rtanh-swap")`` (5 × 5 neurons, trained by ``examples/train_pendulum.py``;
the paper's own network is not published). Plant: ``certify.loops.plants.pendulum()`` (Euler,
Δt = 0.2, μ = 0.5, u_max = 1). Each is certified by ``certify.certify(task="roa")`` on the
boxes below (the largest certified area is reported); ``quick=True`` uses one box and a
quadratic V, the full run also tries more boxes, ``expand=2`` for quadratic V and a
quartic V with ``network_degree=2`` (the network's constraints keep constant multipliers;
the paper's full degree-4 Psatz with ``cliques="auto"`` does not finish in 25 minutes
here, docs/certify.md).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

import certify
from certify import plants
from certify.benchmarks import load_controller
from certify.experiments.report import Row

log = logging.getLogger(__name__)

KINDS = {"rtanh": ("Rtanh controller", "58 (Fig. ROARationalAF)"),
         "tanh": ("tanh controller", "0.94 (Fig. ROATanhAF)"),
         "rtanh-swap": ("tanh weights with Rtanh swapped in", "—")}
QUICK_BOXES = [(0.3, 0.6)]
FULL_BOXES = [(0.3, 0.6), (0.45, 0.9), (0.5, 1.0), (0.6, 1.2)]


def true_area(net: torch.nn.Module, n: int = 61) -> float:
    """Area of a simulated grid over [−π, π] × [−8, 8] whose trajectories converge."""
    th, om = np.linspace(-np.pi, np.pi, n), np.linspace(-8, 8, n)
    tt, ww = np.meshgrid(th, om)
    z0 = torch.tensor(np.column_stack([tt.ravel(), ww.ravel()]))
    tr = plants.pendulum().simulate(net, z0, 300)
    ok = (tr[:, -1].abs().max(dim=1).values < 1e-3).numpy()
    return float(ok.sum() * (th[1] - th[0]) * (om[1] - om[0]))


def best_certificate(net: torch.nn.Module, boxes: list[tuple[float, float]],
                     degrees: tuple[int, ...], expand: int = 0
                     ) -> tuple[certify.Certificate | None, list]:
    """The certified ROA with the largest area over ``boxes`` × ``degrees``, and a log."""
    best, tried = None, []
    for a, b in boxes:
        for d in degrees:
            t0, c0 = time.perf_counter(), time.process_time()
            c = certify.certify(net, plants.pendulum(), task="roa",
                                region={"theta": (-a, a), "omega": (-b, b)},
                                options=certify.CertifyOptions(
                                    lyapunov_degree=d, network_degree=2 if d > 2 else None,
                                    expand=expand if d == 2 else 0))
            tried.append({"box": (a, b), "degree": d, "certified": c.certified,
                          "area": c.area, "seconds": time.perf_counter() - t0,
                          "cpu_seconds": time.process_time() - c0, "reason": c.reason})
            log.info("roa %s: %s", tried[-1]["box"], c)
            if c.certified and (best is None or c.area > best.area):
                best = c
    return best, tried


def run(out: Path, quick: bool = False) -> list[Row]:
    """One row per controller (certified area beside the paper's), ``roa.png`` and
    ``roa.json``."""
    out.mkdir(parents=True, exist_ok=True)
    boxes = QUICK_BOXES if quick else FULL_BOXES
    degrees = (2,) if quick else (2, 4)
    kinds = ["rtanh", "tanh"] if quick else list(KINDS)
    rows, record = [], {}
    fig = Figure(figsize=(4.5 * len(kinds), 4))
    axes = fig.subplots(1, len(kinds))
    for ax, kind in zip(np.atleast_1d(axes), kinds, strict=True):
        t0 = time.perf_counter()
        net = load_controller(f"paper-pendulum-{kind}")
        cert, tried = best_certificate(net, boxes, degrees, expand=0 if quick else 2)
        secs = time.perf_counter() - t0
        simulated = None if quick else true_area(net)
        what, paper = KINDS[kind]
        record[kind] = {"tried": tried, "simulated_area": simulated}
        if cert is None:
            rows.append(Row("roa", f"region of attraction area, {what}", paper, "—",
                            "not certified", secs, "roa.png", tried[-1]["reason"]))
            ax.set_title(f"{kind}: not certified")
            continue
        d = cert.V.degree
        cert.plot(ax=ax, trajectories=12, label=f"{{V ≤ γ}}, area {cert.area:.3g}")
        ax.set_title(f"{kind}: degree-{d} V, box ±{cert.box['theta'][1]:g} × "
                     f"±{cert.box['omega'][1]:g}", fontsize=9)
        note = (f"degree-{d} V on the box θ ∈ ±{cert.box['theta'][1]:g}, "
                f"ω ∈ ±{cert.box['omega'][1]:g}; paper: quartic V, its own network")
        if simulated is not None:
            note += f"; simulated ROA ≈ {simulated:.3g}"
        rows.append(Row("roa", f"region of attraction area, {what}", paper,
                        f"{cert.area:.3g}", "validated", secs, "roa.png", note))
    fig.tight_layout()
    fig.savefig(out / "roa.png", dpi=120)
    (out / "roa.json").write_text(json.dumps(record, indent=1, default=str))
    return rows
