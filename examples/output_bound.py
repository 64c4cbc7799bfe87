"""Certified output range of a small Rtanh network: export + SOS (paper, eq. (psatz)).

A fixed-seed network ``2 → 4 → 1`` with Rtanh activations is exported to a semi-algebraic
set (its Rtanh neurons are exact equalities, eq. (rtanheq)) and the smallest upper and
largest lower bounds of its output over a box are proved with Putinar multipliers of
degree 4. Both are compared with dense sampling (which they must enclose) and with plain
interval bound propagation (which they should beat).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from matplotlib.figure import Figure
from torch import nn

import certify
import torch_ratnn

BOX = [(-1.0, 1.0), (-1.0, 1.0)]


def network() -> nn.Sequential:
    """The demo network, reproducible from its seed."""
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(2, 4), torch_ratnn.Rtanh(), nn.Linear(4, 1)).double()


def certified_bound(S: certify.SemialgebraicSet, upper: bool) -> certify.Solution:
    """Smallest γ with ``γ − u ≥ 0`` on ``S`` (upper) or largest with ``u − γ ≥ 0``."""
    prog = certify.SOSProgram()
    gamma = prog.scalar("gamma")
    u = certify.Polynomial.variable(S.output_vars[0])
    prog.add_nonneg(gamma - u if upper else u - gamma, on=S, degree=4)
    (prog.minimize if upper else prog.maximize)(gamma)
    return prog.solve()


def run(out: Path) -> dict:
    model = network()
    S = certify.export(model, BOX)
    hi, lo = certified_bound(S, upper=True), certified_bound(S, upper=False)
    for name, sol in (("upper", hi), ("lower", lo)):
        if not sol.validated:
            raise RuntimeError(f"{name} bound not validated: {sol.validation}")
    ibp = certify.bounds.interval_bounds(model, BOX)[-1].post
    x = torch.rand(200_000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        u = model(2 * x - 1).squeeze(-1)
    result = {
        "set": S.summary(),
        "certified": [lo.validated_bound, hi.validated_bound],
        "sampled": [float(u.min()), float(u.max())],
        "interval_bound_propagation": [float(ibp[0][0]), float(ibp[1][0])],
        "solve_seconds": hi.timings["solve"] + lo.timings["solve"],
    }
    (out / "output_bound.json").write_text(json.dumps(result, indent=2))
    fig = Figure(figsize=(7, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.hist(u.numpy(), bins=200, color="tab:blue", alpha=0.6, label="sampled outputs")
    for (a, b), style, label in (
        (result["certified"], "k-", "SOS certified range"),
        (result["interval_bound_propagation"], "r--", "interval bound propagation"),
    ):
        ax.axvline(a, color=style[0], ls=style[1:], label=label)
        ax.axvline(b, color=style[0], ls=style[1:])
    ax.set_xlabel("network output u over the box [-1, 1]²")
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(out / "output_bound.png", dpi=120)
    print(f"  {result['set']}")
    print(f"  certified u in [{lo.validated_bound:.6f}, {hi.validated_bound:.6f}]; sampled "
          f"[{result['sampled'][0]:.6f}, {result['sampled'][1]:.6f}]; interval propagation "
          f"[{result['interval_bound_propagation'][0]:.3f}, "
          f"{result['interval_bound_propagation'][1]:.3f}]")
    return result
