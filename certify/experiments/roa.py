"""Regions of attraction of the paper's pendulum with tanh and with Rtanh controllers (paper,
section "Rational Approximation of Tanh", Figs. ROATanhAF and ROARationalAF: areas 0.94
for tanh and 58 for Rtanh with a quartic V).

Controllers: ``load_controller("paper-pendulum-tanh" | "paper-pendulum-rtanh" |
"paper-pendulum-rtanh-swap")`` (5 × 5 neurons, trained by ``examples/train_pendulum.py``;
the paper's own network is not published). Plant: ``certify.loops.plants.pendulum()`` (Euler,
Δt = 0.2, μ = 0.5, u_max = 1). Each loop is certified by ``certify.certify(net, plant,
task="roa", region=BOX, options=CertifyOptions(refine=...))`` (the plain call) on the box of
the simulated grid (:func:`true_area`), which proves the region of attraction by refinement
(docs/certify.md, "Refinement"), no hand-tuned box: every controller with the same options —
the same V degree and the same cell budget — so the areas compare Rtanh with tanh on equal
terms. ``quick=True`` uses smaller :data:`QUICK` options; the full run also keeps, per
controller, the former single SOS program (quadratic V on the box ±0.45 × ±0.9, ``expand=2``)
as a second row.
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
from certify.experiments.report import Row, v_degree

log = logging.getLogger(__name__)

KINDS = {"rtanh": ("Rtanh controller", "58 (Fig. ROARationalAF)"),
         "tanh": ("tanh controller", "0.94 (Fig. ROATanhAF)"),
         "rtanh-swap": ("tanh weights with Rtanh swapped in", "—")}
BOX = {"theta": (-float(np.pi), float(np.pi)), "omega": (-8.0, 8.0)}  # the simulated grid's
# quick: tanh 6.29, Rtanh 7.63 in about 28 s each on one core (22 Dec 2026)
QUICK = certify.RefineOptions(grid=16, max_cells=150_000, samples=1500, cegis_rounds=0)
FULL = certify.RefineOptions()  # the defaults: degree-6 V, 400 000 cells, one refit
SINGLE_BOX = {"theta": (-0.45, 0.45), "omega": (-0.9, 0.9)}


def true_area(net: torch.nn.Module, n: int = 61) -> float:
    """Area of a simulated grid over [−π, π] × [−8, 8] whose trajectories converge."""
    th, om = np.linspace(-np.pi, np.pi, n), np.linspace(-8, 8, n)
    tt, ww = np.meshgrid(th, om)
    z0 = torch.tensor(np.column_stack([tt.ravel(), ww.ravel()]))
    tr = plants.pendulum().simulate(net, z0, 300)
    ok = (tr[:, -1].abs().max(dim=1).values < 1e-3).numpy()
    return float(ok.sum() * (th[1] - th[0]) * (om[1] - om[0]))


def refined(net: torch.nn.Module, options: certify.RefineOptions, n_check: int
            ) -> tuple[certify.Certificate, dict]:
    """The plain refinement call on :data:`BOX` and a record (area, γ, timings, check)."""
    t0, c0 = time.perf_counter(), time.process_time()
    c = certify.certify(net, plants.pendulum(), task="roa", region=BOX,
                        options=certify.CertifyOptions(refine=options))
    rec = {"certified": c.certified, "area": c.area, "gamma": c.gamma, "reason": c.reason,
           "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
           "cells": (c.details.get("cells") or {}).get("cells"),
           "lyapunov_degree": options.lyapunov_degree, "max_cells": options.max_cells}
    if c.certified:
        bad = c.check(n_check)
        rec.update(check_samples=n_check, check_failures=int(len(bad)))
        if len(bad):
            raise RuntimeError(f"check() found {len(bad)} trajectories that leave the certified "
                               "set: a soundness bug, please report it")
    log.info("roa refined: %s", rec)
    return c, rec


def single_program(net: torch.nn.Module) -> tuple[certify.Certificate, dict]:
    """The former result: one SOS program, quadratic V, box ±0.45 × ±0.9, ``expand=2``."""
    t0 = time.perf_counter()
    c = certify.certify(net, plants.pendulum(), task="roa", region=SINGLE_BOX,
                        options=certify.CertifyOptions(method="single", expand=2))
    return c, {"certified": c.certified, "area": c.area, "reason": c.reason,
               "seconds": time.perf_counter() - t0}


def run(out: Path, quick: bool = False) -> list[Row]:
    """Rows per controller (certified area beside the paper's, with the simulated area and
    the ratio certified / simulated), ``roa.png`` and ``roa.json``."""
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    options = QUICK if quick else FULL
    kinds = ["rtanh", "tanh"] if quick else list(KINDS)
    rows, record = [], {}
    fig = Figure(figsize=(4.5 * len(kinds), 4))
    axes = fig.subplots(1, len(kinds))
    setting = (f"refinement on θ ∈ ±π, ω ∈ ±8: ≤ {options.max_cells} cells, "
               f"{options.cegis_rounds} refits")
    for ax, kind in zip(np.atleast_1d(axes), kinds, strict=True):
        t0 = time.perf_counter()
        net = load_controller(f"paper-pendulum-{kind}")
        simulated = true_area(net)
        cert, rec = refined(net, options, 500 if quick else 2000)
        secs = time.perf_counter() - t0
        what, paper = KINDS[kind]
        record[kind] = {"refined": rec, "simulated_area": simulated}
        why = ("the paper's network is not published (ours: 5×5, trained by "
               "examples/train_pendulum.py); its 58 and 0.94 come from quartic V of two "
               "networks whose regions differ, ours from one V class on one box")
        if not cert.certified:
            rows.append(Row("roa", f"region of attraction area, {what}", paper, "—",
                            "not certified", secs, "roa.png", rec["reason"]))
            ax.set_title(f"{kind}: not certified")
            continue
        ratio = cert.area / simulated
        record[kind]["ratio"] = ratio
        cert.plot(ax=ax, trajectories=12, label=f"{{V ≤ γ}}, area {cert.area:.3g}")
        ax.set_title(f"{kind}: degree-{cert.V.degree} V, certified {cert.area:.3g} of "
                     f"{simulated:.3g}", fontsize=9)
        note = (f"{setting}; {v_degree(cert, options.lyapunov_degree)}; simulated ROA "
                f"{simulated:.3g} (grid 61²), certified / simulated = {ratio:.2f}; "
                f"check({rec['check_samples']}): 0 failures")
        rows.append(Row("roa", f"region of attraction area, {what}", paper, f"{cert.area:.3g}",
                        "validated", secs, "roa.png", note, match_reason=why))
        if not quick and kind != "rtanh-swap":
            c1, r1 = single_program(net)
            record[kind]["single"] = r1
            rows.append(Row(
                "roa", f"region of attraction area, {what}, one SOS program", paper,
                f"{c1.area:.3g}" if c1.certified else "—",
                "validated" if c1.certified else "not certified", r1["seconds"], None,
                "quadratic V, box θ ±0.45, ω ±0.9, expand=2 (method='single')"
                + ("" if c1.certified else f": {c1.reason}"), match_reason=why))
    if {"rtanh", "tanh"} <= record.keys() and all(
            "ratio" in record[k] for k in ("rtanh", "tanh")):
        a, b = record["rtanh"]["refined"]["area"], record["tanh"]["refined"]["area"]
        sa, sb = record["rtanh"]["simulated_area"], record["tanh"]["simulated_area"]
        record["rtanh_over_tanh"] = a / b
        ra, rb = record["rtanh"]["ratio"], record["tanh"]["ratio"]
        rows.append(Row(
            "roa", "certified area Rtanh / tanh (same V degree, same cell budget)",
            "62 (ratio of the paper's areas)", f"{a / b:.3g}", "validated", 0.0, "roa.png",
            f"simulated ROAs {sa:.3g} (Rtanh) and {sb:.3g} (tanh); certified / simulated "
            f"{ra:.2f} (Rtanh) and {rb:.2f} (tanh)",
            match_reason="the two loops' true regions are about equal here, so on equal "
                         "terms the ratio of certified areas is how well one fitted V of the "
                         "same degree proves each loop; the paper's 62 compares one quartic "
                         "SOS program per network (its own, unpublished networks), the tanh "
                         "one only through tanh's sector bounds"))
    fig.tight_layout()
    fig.savefig(out / "roa.png", dpi=120)
    (out / "roa.json").write_text(json.dumps(record, indent=1, default=str))
    return rows
