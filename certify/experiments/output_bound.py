"""Certified output range of a small Rtanh network: export + SOS (paper, eq. (psatz)).

A fixed-seed network ``2 → 4 → 1`` with Rtanh activations is exported to a semi-algebraic
set (its Rtanh neurons are exact equalities, eq. (rtanheq)) and the smallest upper and
largest lower bounds of its output over a box are proved with Putinar multipliers of
degree 4. Both are compared with dense sampling (which they must enclose) and with plain
interval bound propagation (which they should beat).
"""

from __future__ import annotations

import json
import time
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal
from pathlib import Path

import torch
from matplotlib.figure import Figure
from torch import nn

import certify
import torch_ratnn
from certify.experiments.report import Row

BOX = [(-1.0, 1.0), (-1.0, 1.0)]


def network() -> nn.Sequential:
    """The demo network, reproducible from its seed."""
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(2, 4), torch_ratnn.Rtanh(), nn.Linear(4, 1)).double()


def certified_bound(S: certify.SemialgebraicSet, upper: bool) -> certify.Solution:
    """Smallest γ with ``γ − u ≥ 0`` on ``S`` (upper) or largest with ``u − γ ≥ 0``."""
    (u,) = S.outputs
    prog = certify.SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_nonneg(gamma - u if upper else u - gamma, on=S, degree=4)
    (prog.minimize if upper else prog.maximize)(gamma)
    return prog.solve()


def run(out: Path, quick: bool = False) -> list[Row]:
    """The certified range against sampling and interval propagation: two rows (upper and
    lower bound), ``output_bound.png`` and ``output_bound.json``."""
    start = time.perf_counter()
    model = network()
    S = certify.export(model, BOX)
    hi, lo = certified_bound(S, upper=True), certified_bound(S, upper=False)
    ibp = certify.bounds.interval.interval_bounds(model, BOX)[-1].post
    n = 20_000 if quick else 200_000
    x = torch.rand(n, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        u = model(2 * x - 1).squeeze(-1)
    result = {
        "set": S.summary(),
        "certified": [lo.validated_bound, hi.validated_bound],
        "validated": [lo.validated, hi.validated],
        "sampled": [float(u.min()), float(u.max())],
        "interval_bound_propagation": [float(ibp[0][0]), float(ibp[1][0])],
        "solve_seconds": hi.timings["solve"] + lo.timings["solve"],
    }
    (out / "output_bound.json").write_text(json.dumps(result, indent=2))
    _plot(out / "output_bound.png", u.numpy(), result)
    seconds = (time.perf_counter() - start) / 2
    rows = []
    for side, sol, k in (("upper", hi, 1), ("lower", lo, 0)):
        sampled, ibp_k = result["sampled"][k], result["interval_bound_propagation"][k]
        if sol.validated:  # printed rounded outward, so the digits stay a proven bound
            ours, status, note = _outward(sol.validated_bound, side), "validated", ""
        else:
            ours, status = f"{sol.value('gamma'):.6f} (solver value)", "not certified"
            note = f"{sol.status}: {sol.validation.reason if sol.validation else 'no check'}"
        rows.append(Row(
            "output_bound", f"{side} bound of a 2-4-1 Rtanh network's output on [−1, 1]²",
            "— (eqs. rtanheq, psatz)", ours, status, seconds, figure="output_bound.png",
            note=note or f"sampled {sampled:.6f} ({n} points), interval propagation "
                         f"{ibp_k:.3f}; {S.summary()}"))
    return rows


def _outward(bound: float, side: str, digits: int = 6) -> str:
    """``bound`` in ``digits`` decimals, rounded up for an upper bound, down for a lower."""
    rounding = ROUND_CEILING if side == "upper" else ROUND_FLOOR
    return str(Decimal(bound).quantize(Decimal(10) ** -digits, rounding=rounding))


def _plot(path: Path, u, result: dict) -> None:
    fig = Figure(figsize=(7, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.hist(u, bins=200, color="tab:blue", alpha=0.6, label="sampled outputs")
    for (a, b), style, label in (
        (result["certified"], "k-", "SOS certified range"),
        (result["interval_bound_propagation"], "r--", "interval bound propagation"),
    ):
        if a is None or b is None:
            continue
        ax.axvline(a, color=style[0], ls=style[1:], label=label)
        ax.axvline(b, color=style[0], ls=style[1:])
    ax.set_xlabel("network output u over the box [-1, 1]²")
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(path, dpi=120)
