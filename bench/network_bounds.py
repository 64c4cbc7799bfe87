"""Validated output bounds of seeded random networks (issue "SOS engine at network scale").

Every network is ``Linear → act → … → Linear`` with 2 inputs and 1 output, the activation
one of Rtanh, Rsig, IReLU, Padé (3, 2), ReLU, tanh, 1–3 hidden layers of width 3–6, on a box
of half-width 0.5–3 (all drawn from ``--seed``). For each network and degree, the upper
bound ``min γ : γ − u ≥ 0 on S`` and the lower bound ``max γ : u − γ ≥ 0 on S`` go through
``add_nonneg(..., on=export(net, box))`` (cliques="auto", the default for exported sets).
Each bound is compared with the max / min of the network over ``--samples`` uniform
points: a validated bound below the sampled max (above the min) would be a false
certificate, and the script says FALSE for it. Reported: % validated (of the bounds the
degree applies to: degree 2 is below the cubic equalities of Rtanh and Rsig, so those raise
DegreeError and are listed "n/a"), the gap to the sampled range, and the time of each solve.

    .venv/bin/python bench/network_bounds.py                    # 24 networks, degrees 2 4
    .venv/bin/python bench/network_bounds.py --networks 6 --degrees 2 --json out/nb.json
    .venv/bin/python bench/network_bounds.py --degrees 4 --only net00 net18   # a subset
    .venv/bin/python bench/network_bounds.py --degrees 4 --only mixed   # Rtanh>Rsig>ReLU, 14 vars
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

import certify
import torch_ratnn
from certify import Polynomial, SOSProgram
from certify.errors import DegreeError, ProgramTooLargeError

KINDS = ("Rtanh", "Rsig", "IReLU", "Pade", "ReLU", "tanh")


def activation(kind: str) -> nn.Module:
    return {"Rtanh": torch_ratnn.Rtanh, "Rsig": torch_ratnn.Rsig, "IReLU": torch_ratnn.IReLU,
            "Pade": lambda: torch_ratnn.PadeActivation(3, 2, init="tanh"),
            "ReLU": nn.ReLU, "tanh": nn.Tanh}[kind]()


@dataclass
class Case:
    name: str
    kind: str
    widths: tuple[int, ...]
    half_width: float
    seed: int

    def build(self) -> tuple[nn.Sequential, list[tuple[float, float]]]:
        torch.manual_seed(self.seed)
        sizes = (2, *self.widths, 1)
        layers: list[nn.Module] = []
        kinds = self.kind.split(">")  # one kind, or one per hidden layer ("Rtanh>Rsig>ReLU")
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layers += [nn.Linear(a, b), activation(kinds[min(i, len(kinds) - 1)])]
        net = nn.Sequential(*layers[:-1]).double().eval()
        return net, [(-self.half_width, self.half_width)] * 2


MIXED = Case("mixed", "Rtanh>Rsig>ReLU", (2, 2, 3), 1.0, 0)
"""A 14-variable Rtanh → Rsig → ReLU network, as in an earlier degree-4 timing that named
only the activations and the variable count: 2 → Rtanh(2) → Rsig(2) → ReLU(3) → 1 on
[−1, 1]², 14 variables (inputs, pre- and post-activations of the rational units, ReLU
outputs, output). ``--only mixed``; not one of the ``--networks`` suite."""


def cases(n: int, seed: int) -> list[Case]:
    """``n`` networks: the activations in turn, 1–3 hidden layers, widths 3–6."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        depth = 1 + (i // len(KINDS)) % 3
        widths = tuple(int(w) for w in rng.integers(3, 7, size=depth))
        half = float(np.round(rng.uniform(0.5, 3.0), 2))
        out.append(Case(f"net{i:02d}", kind, widths, half, int(rng.integers(2**31))))
    return out


def sampled_range(net: nn.Module, box, samples: int, seed: int) -> tuple[float, float]:
    lo = torch.tensor([b[0] for b in box], dtype=torch.float64)
    hi = torch.tensor([b[1] for b in box], dtype=torch.float64)
    g = torch.Generator().manual_seed(seed)
    x = lo + (hi - lo) * torch.rand(samples, len(box), dtype=torch.float64, generator=g)
    corners = torch.cartesian_prod(*[torch.tensor(b, dtype=torch.float64) for b in box])
    with torch.no_grad():
        u = net(torch.cat([x, corners]))
    return float(u.min()), float(u.max())


def bound(S, sense: str, degree: int, solver: str) -> dict:
    """One bound: ``sense`` is "upper" or "lower"."""
    t0, c0 = time.perf_counter(), time.process_time()
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    u = Polynomial.variable(S.output_vars[0])
    try:
        prog.add_nonneg(gamma - u if sense == "upper" else u - gamma, on=S, degree=degree)
    except DegreeError:
        return {"status": "n/a", "validated": False, "bound": None, "time": 0.0, "blocks": 0}
    except ProgramTooLargeError as e:
        return {"status": "too large", "validated": False, "bound": None,
                "time": time.perf_counter() - t0, "blocks": 0, "note": str(e)[:120]}
    (prog.minimize if sense == "upper" else prog.maximize)(gamma)
    try:
        sol = prog.solve(solver=solver)
    except ProgramTooLargeError as e:
        return {"status": "too large", "validated": False, "bound": None,
                "time": time.perf_counter() - t0, "blocks": max(prog.block_sizes, default=0),
                "note": str(e)[:120]}
    return {"status": sol.status, "validated": bool(sol.validated), "solver": sol.solver,
            "cpu": time.process_time() - c0,
            "bound": sol.validated_bound, "value": sol.value(gamma) if sol.status == "optimal"
            else None, "time": time.perf_counter() - t0,
            "blocks": max(prog.block_sizes, default=0)}


def run(n: int, degrees: list[int], seed: int, samples: int, solver: str,
        out: Path | None, only: list[str] | None = None) -> list[dict]:
    rows = []
    chosen = cases(n, seed)
    if only:
        chosen = sorted((c for c in [*chosen, MIXED] if c.name in only),
                        key=lambda c: only.index(c.name))
    for case in chosen:
        net, box = case.build()
        S = certify.export(net, box)
        lo, hi = sampled_range(net, box, samples, case.seed)
        for degree in degrees:
            for sense in ("upper", "lower"):
                r = bound(S, sense, degree, solver)
                b = r["bound"]
                gap = None if b is None else (b - hi if sense == "upper" else lo - b)
                r.update(asdict(case), degree=degree, sense=sense, variables=S.n_vars,
                         sampled=hi if sense == "upper" else lo, gap=gap,
                         false=gap is not None and gap < 0)
                rows.append(r)
                print(_line(r), flush=True)
                if out is not None:
                    out.write_text(json.dumps(rows, indent=1))
    return rows


def _line(r: dict) -> str:
    b = "—" if r["bound"] is None else f"{r['bound']:+.5f}"
    gap = "" if r["gap"] is None else f"gap {r['gap']:.2e}"
    flag = " FALSE" if r["false"] else ""
    return (f"{r['name']} {r['kind']:5s} {str(r['widths']):10s} ±{r['half_width']:<4} "
            f"{r['variables']:3d} vars {r.get('solver', ''):8s} d={r['degree']} {r['sense']:5s} "
            f"{r['status']:10s} "
            f"valid={r['validated']!s:5s} bound {b} sampled {r['sampled']:+.5f} {gap} "
            f"block {r['blocks']:3d} {r['time']:6.1f}s{_cpu(r)}{flag}")


def _cpu(r: dict) -> str:
    return f" ({r['cpu']:.1f}s CPU)" if "cpu" in r else ""


def summary(rows: list[dict]) -> str:
    lines = []
    for degree in sorted({r["degree"] for r in rows}):
        rs = [r for r in rows if r["degree"] == degree and r["status"] != "n/a"]
        na = sum(r["degree"] == degree and r["status"] == "n/a" for r in rows)
        if not rs:
            lines.append(f"degree {degree}: no applicable bound ({na} n/a)")
            continue
        ok = [r for r in rs if r["validated"]]
        gaps = [r["gap"] for r in ok]
        times = [r["time"] for r in rs]
        lines.append(
            f"degree {degree}: {len(ok)}/{len(rs)} validated ({100 * len(ok) / len(rs):.0f} %),"
            f" {na} n/a, {sum(r['false'] for r in rs)} false; median gap "
            f"{statistics.median(gaps) if gaps else math.nan:.3g}, median time "
            f"{statistics.median(times):.1f} s, total {sum(times):.0f} s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--networks", type=int, default=24)
    ap.add_argument("--degrees", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--solver", default="auto")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--only", nargs="+", default=None, help="these networks, in this order")
    args = ap.parse_args(argv)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"{args.networks} networks, degrees {args.degrees}, seed {args.seed}")
    rows = run(args.networks, args.degrees, args.seed, args.samples, args.solver, args.json,
               args.only)
    print(summary(rows))
    return 1 if any(r["false"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
