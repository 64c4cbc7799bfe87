"""Ours against Drake's MathematicalProgram on the same SOS programs, runs interleaved.

    OMP_NUM_THREADS=1 .venv/bin/python bench/drake_compare.py [--repeats 3] [--cells 1000]

Drake is optional and bench-only (``.venv/bin/pip install drake``, pydrake 1.51 from PyPI;
never a dependency of certify): without it, our side runs alone. Programs
(bench/vdp_programs.py, bench/drake_programs.py): the reversed Van der Pol level-set ρ of
a quadratic V; three rounds of the V–multiplier alternation (quadratic V); six rounds of
the degree-4 V search (level, V step, level per round); the quartic Lyapunov chain of
bench/sos.py for n = 4…8 (ours: the default ``solver="auto"``; Drake: SCS, its fastest
there); SOSTOOLS' findbound (Drake: CSDP and SCS). Every one of our programs is solved and
validated (the time includes the check); Drake's are solved only. Each repeat runs every
program once on each side, the order of the two sides alternating; min and median of wall
and CPU (``time.process_time``) seconds are printed. Last, ``--cells`` parametric cell
programs (the decrease condition ``−V̇ > 0`` on small cells of a 2-state loop, one
program re-solved for each cell's data, every answer validated) on one core: programs per
second, beside freshly built programs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import vdp_programs as ours  # noqa: E402
from sos import lyapunov_program  # noqa: E402

try:
    import drake_programs as drake
except ImportError as e:  # pydrake missing
    drake, WHY = None, str(e)


def _ours_chain(n: int) -> bool:
    return lyapunov_program(n).solve().validated


def _ours_findbound() -> bool:
    from sos import findbound

    return findbound("auto")["validated"]


def cases(max_n: int) -> list[tuple[str, object, dict]]:
    """(name, our callable, {drake label: callable})."""
    out = [
        ("VdP level ρ, quadratic V",
         lambda: ours.level(ours.quadratic_v())[0].validated,
         {"clarabel": lambda: drake.level(drake.quadratic_v, "clarabel")[0] is not None}),
        ("V–multiplier alternation, 3 rounds",
         lambda: ours.alternation(3)["validated"] == 6,
         {"clarabel": lambda: drake.alternation("clarabel", 3)["solved"] == 6}),
        ("six-round V search, degree 4",
         lambda: ours.alternation(6, v_degree=4, level_after=True)["validated"] == 18,
         {"clarabel": lambda: drake.alternation("clarabel", 6, 4, True)["solved"] == 18}),
    ]
    for n in range(4, max_n + 1):
        out.append((f"quartic chain n = {n}", lambda n=n: _ours_chain(n),
                    {"scs": lambda n=n: drake.chain(n, "scs")}))
    out.append(("findbound", _ours_findbound,
                {"csdp": lambda: drake.findbound("csdp") is not None,
                 "scs": lambda: drake.findbound("scs") is not None}))
    return out


def timed(f) -> tuple[float, float, bool]:
    t0, c0 = time.perf_counter(), time.process_time()
    ok = bool(f())
    return time.perf_counter() - t0, time.process_time() - c0, ok


def stats(xs: list[float]) -> str:
    return f"{min(xs):8.4f} {statistics.median(xs):7.4f}"


def compare(repeats: int, max_n: int) -> None:
    rows = cases(max_n)
    got: dict[tuple[str, str], list[tuple[float, float, bool]]] = {}
    for f in (ours.level, ours.alternation):  # warm up imports and caches on both sides
        f(ours.quadratic_v()) if f is ours.level else f(1)
    if drake is not None:
        drake.level(drake.quadratic_v, "clarabel")
    for r in range(repeats):
        for name, mine, theirs in rows:
            sides = [("ours", mine)] + ([(k, v) for k, v in theirs.items()] if drake else [])
            if r % 2:
                sides.reverse()
            for label, f in sides:
                got.setdefault((name, label), []).append(timed(f))
    print(f"{'program':38s} {'side':9s} {'wall min':>9s} {'median':>7s} {'CPU min':>8s} "
          f"{'median':>7s}  ok")
    for name, _, theirs in rows:
        for label in ["ours"] + (list(theirs) if drake else []):
            res = got[(name, label)]
            ok = all(x[2] for x in res)
            side = "ours" if label == "ours" else f"D+{label}"
            print(f"{name:38s} {side:9s} {stats([x[0] for x in res])} "
                  f"{stats([x[1] for x in res])}  {'✓' if ok else '✗'}")


def cell_rate(count: int, fresh: int) -> None:
    cs = ours.cells(count)
    datas = [ours.cell_data(*c) for c in cs]
    prog = ours.cell_program()
    prog.set_parameters(p=datas[0])
    prog.solve()
    t0, c0 = time.perf_counter(), time.process_time()
    verdicts = []
    for d in datas:
        prog.set_parameters(p=d)
        verdicts.append(prog.solve().validated)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"{count} cell programs, one parametric program re-solved: {count / wall:.1f}/s wall, "
          f"{count / cpu:.1f}/s CPU; {sum(verdicts)} validated, {count - sum(verdicts)} "
          "refused")
    t0, c0 = time.perf_counter(), time.process_time()
    same = [ours.cell_fresh(d).validated for d in datas[:fresh]]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    agree = sum(a == b for a, b in zip(same, verdicts, strict=False))
    print(f"{fresh} of them freshly built: {fresh / wall:.1f}/s wall, {fresh / cpu:.1f}/s CPU; "
          f"verdicts agree on {agree}/{fresh}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-n", type=int, default=8)
    ap.add_argument("--cells", type=int, default=1000)
    ap.add_argument("--fresh", type=int, default=100, help="cells also built fresh")
    ap.add_argument("--parts", default="compare,cells")
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"cores: {os.cpu_count()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
          f"load (1 min) {load:.2f}; seconds, {args.repeats} interleaved repeats")
    if drake is None:
        print(f"pydrake missing ({WHY}): our side alone (.venv/bin/pip install drake)")
    if "compare" in args.parts:
        compare(args.repeats, args.max_n)
    if "cells" in args.parts:
        cell_rate(args.cells, args.fresh)


if __name__ == "__main__":
    main()
