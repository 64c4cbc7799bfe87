"""Controller synthesis, the paper's three examples: the sound synthesis beside the paper's
programs (section "Numerical Examples": 1-D, 3-D and the inverted pendulum; Figs.
OneDSymsStates, 3DSymsStates, IPrationalSymsStates)."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from certify import plants
from certify.experiments.report import Row
from certify.synthesis import synthesize
from torch_ratnn import RefinedRationalController

__all__ = ["run", "CASES"]

log = logging.getLogger(__name__)

PENDULUM_REGION = {"theta": (-1.0, 1.0), "omega": (-2.0, 2.0)}


@dataclass(frozen=True)
class Case:
    """One synthesis: the example, the method and its arguments, what the paper reports."""

    example: str
    label: str
    plant: str
    kwargs: dict
    paper: str
    quick: bool = True
    refined: tuple | None = None  # (hidden widths, num_degree, den_degree) for the paper's NN


ONE_D = "stabilising controller (Figs. OneDSymsStates, OneDSymsControl)"
CASES = [
    Case("1-D", "sound, rational (3, 2)", "one_dimensional",
         {"region": {"z": (-9.5, 9.5)}}, ONE_D),
    Case("1-D", "paper, rational, q − ε SOS", "one_dimensional", {"method": "paper"},
         ONE_D),
    Case("1-D", "paper, refined 1×1, q free", "one_dimensional",
         {"method": "paper", "denominators": "free"},
         ONE_D, refined=((1,), 3, 2)),
    Case("1-D", "paper, refined 1×1, q − ε SOS", "one_dimensional", {"method": "paper"},
         ONE_D, quick=False, refined=((1,), 3, 2)),
    Case("3-D", "sound, rational (3, 2)", "three_dimensional", {"max_iterations": 2},
         "stabilising controller (Fig. 3DSymsStates)"),
    Case("3-D", "paper, rational, q − ε SOS", "three_dimensional", {"method": "paper"},
         "stabilising controller (Fig. 3DSymsStates)"),
    Case("3-D", "paper, refined 2×3 (degree 1), q free", "three_dimensional",
         {"method": "paper", "denominators": "free"},
         "stabilising controller (Fig. 3DSymsStates)", quick=False, refined=((3, 3), 1, 2)),
    Case("pendulum", "sound, linear (1, 0), ±l, |w| ≤ 0.1", "pendulum_synthesis",
         {"region": PENDULUM_REGION, "recast": False, "num_degree": 1, "den_degree": 0,
          "max_iterations": 2}, "stabilising controller (Fig. IPrationalSymsStates)",
         quick=False),
]


def _run_case(case: Case, quick: bool) -> tuple[Any, Any, float]:
    plant = getattr(plants, case.plant)()
    kwargs = {"samples": 2000 if quick else 10_000, "simulations": 50 if quick else 200,
              "progress": False, **case.kwargs}
    controller: Any = "rational"
    if case.refined is not None:
        widths, nd, dd = case.refined
        controller = RefinedRationalController(plant.n_states, plant.n_inputs, list(widths),
                                               nd, dd, denominator="free")
    t0 = time.perf_counter()
    module, cert = synthesize(plant, controller, **kwargs)
    return module, cert, time.perf_counter() - t0


def _ours(cert, seconds: float) -> str:
    report = cert.details["synthesis"]
    a = report.analysis
    region = ", ".join(f"{v} ∈ [{lo:g}, {hi:g}]" for v, (lo, hi) in cert.box.items())
    head = f"certified on {{V ≤ {cert.gamma:.3g}}} ∩ ({region})" if cert.certified else \
        "not certified"
    if a is None:
        return f"{head}; no controller; {seconds:.1f} s"
    return (f"{head}; max |u| {a.max_abs_u:.3g}, min denominator {a.min_denominator:.3g}, "
            f"{a.converged}/{a.simulated} simulations converge; {seconds:.1f} s")


def _plot(example: str, results: list, out: Path) -> str:
    """The state trajectories of each case's controller (and, for the 1-D example, its
    saturated input u(t) below them, as the paper's Fig. OneDSymsControl)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    inputs = example == "1-D"
    fig, axes = plt.subplots(2 if inputs else 1, len(results),
                             figsize=(4 * len(results), 5.6 if inputs else 3.2), squeeze=False)
    for j, (case, module, cert) in enumerate(results):
        ax = axes[0, j]
        ax.set_title(f"{case.label}\n{'certified' if cert.certified else 'not certified'}",
                     fontsize=8)
        ax.set_xlabel("t [s]")
        if module is None:
            ax.text(0.5, 0.5, "no controller", ha="center", transform=ax.transAxes)
            continue
        plant = cert.plant
        rng = np.random.default_rng(0)
        lo = np.array([cert.box[s][0] for s in plant.states])
        hi = np.array([cert.box[s][1] for s in plant.states])
        z0 = lo + (hi - lo) * rng.random((400, len(lo)))
        if cert.certified:  # trajectories from the certified set
            x = cert.model.lift(z0)
            cols = {v: x[:, i] for i, v in enumerate(cert.model.states)}
            z0 = z0[np.asarray(cert.V.evaluate({v: cols[v] for v in cert.V.vars}))
                    <= cert.gamma]
        z0 = z0[:8]
        traj = plant.simulate(module, torch.as_tensor(z0), 1000, dt=0.01).numpy()
        t = np.arange(traj.shape[1]) * 0.01
        for k in range(traj.shape[2]):
            ax.plot(t, traj[:, :, k].T, lw=0.8, color=f"C{k}", alpha=0.7)
        ax.set_ylim(np.clip(np.nanmin(traj), lo.min() * 2, None),
                    np.clip(np.nanmax(traj), None, hi.max() * 2))
        if inputs:
            with torch.no_grad():
                flat = torch.as_tensor(traj.reshape(-1, traj.shape[2]))
                u = plant.saturate(module(flat)).numpy().reshape(traj.shape[0], traj.shape[1], -1)
            axes[1, j].plot(t, u[:, :, 0].T, lw=0.8, color="C1", alpha=0.7)
            axes[1, j].set_xlabel("t [s]")
            axes[1, j].set_ylabel("u")
    fig.tight_layout()
    name = f"synthesis_{example.lower().replace(' ', '_')}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def run(out: Path, quick: bool) -> list[Row]:
    """Every case of :data:`CASES` (``quick``: the fast ones), one figure per example."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    by_example: dict[str, list] = {}
    for case in CASES:
        if quick and not case.quick:
            continue
        try:
            module, cert, seconds = _run_case(case, quick)
        except Exception as exc:  # an experiment that raises is a row, not a crash
            log.exception("synthesis case %s / %s failed", case.example, case.label)
            rows.append(Row("synthesis", f"{case.example}: {case.label}", case.paper,
                            f"raised {type(exc).__name__}", "failed", 0.0, note=str(exc)))
            continue
        by_example.setdefault(case.example, []).append((case, module, cert))
        rows.append(Row("synthesis", f"{case.example}: {case.label}", case.paper,
                        _ours(cert, seconds), "validated" if cert.certified else "not certified",
                        seconds, note=cert.reason))
    figures = {ex: _plot(ex, res, out) for ex, res in by_example.items()}
    return [Row(r.experiment, r.result, r.paper, r.ours, r.status, r.runtime_s,
                figures.get(r.result.split(":")[0]), r.note) for r in rows]
