"""SOS engine benchmark: SOSTOOLS demos, a Lyapunov scaling series per back end, SOSTOOLS'
findbound, a network bound, and the Python peer ``sumofsquares`` (picos) on the same problems.

    .venv/bin/python bench/sos.py [--max-n 8] [--solvers auto,qics,clarabel] [--no-peer]

(a) SOSTOOLS demos 1 and 2 with the default back end. (b) For n = 2…N: the chain
ẋ_i = −x_i + x_{i+1}² − x_i³ (ẋ_n = −x_n − x_n³), quartic V = Σ_{2<=|β|<=4} c_β x^β with
V − ε‖x‖² SOS and −∇V·f − ε‖x‖² SOS; build, compile, and per back end the time of
``prog.solve()`` (solve + validation + any re-solve). Target: at n = N the ``auto`` path at
least 10× faster than Clarabel's, in the same run. (e) SOSTOOLS' findbound: the largest γ
with (a⁴+1)(b⁴+1)(c⁴+1)(d⁴+1) + 2a + 3b + 4c + 5d − γ SOS (one Gram block of 81), per back
end, end to end (build + solve + validation + re-solves); target < 5 s for ``auto``.
(c) runs the same Lyapunov programs in ``sumofsquares`` from the side venv ``.venv-peers``
(``python3 -m venv .venv-peers && .venv-peers/bin/pip install sumofsquares``) as a
subprocess, and is skipped with a message when that is missing. (d) A structured program
with tens of indeterminates: the smallest validated upper bound of the published
2×32-neuron tanh controller of Yin et al. (``certify.benchmarks``) on a box, as a quadratic
S-procedure (``add_nonneg(..., degree=2)``) over the 69 variables of its exported set;
target: build + compile under 2 s. Wall times, with the process CPU time beside them where
the machine is shared (run with ``OMP_NUM_THREADS=1``: the back ends are then single-threaded).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import certify  # noqa: E402
from certify import SOSProgram, variables  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402

EPS = 1e-2


def chain(n: int):
    xs = variables([f"x{i}" for i in range(1, n + 1)])
    f = [-xs[i] + (xs[i + 1] ** 2 if i + 1 < n else 0) - xs[i] ** 3 for i in range(n)]
    return xs, f


def lyapunov_program(n: int) -> SOSProgram:
    xs, f = chain(n)
    names = [f"x{i}" for i in range(1, n + 1)]
    prog = SOSProgram(names)
    V = prog.poly(names, 4, min_degree=2)
    norm = sum(x**2 for x in xs)
    prog.add_sos(V - EPS * norm)
    vdot = sum(g * fi for g, fi in zip(V.grad(names), f, strict=False))
    prog.add_sos(-vdot - EPS * norm)
    return prog


def timed_solve(prog: SOSProgram, solver: str) -> dict:
    """``prog.solve(solver)``: wall and CPU seconds of solve + validation + re-solves."""
    t0, c0 = time.perf_counter(), time.process_time()
    sol = prog.solve(solver=solver)
    return {"solver": sol.solver, "seconds": time.perf_counter() - t0,
            "cpu": time.process_time() - c0, "status": sol.status, "validated": sol.validated,
            "solve": sol.timings["solve"], "compile": sol.timings["compile"],
            "resolve": sol.timings.get("resolve", 0.0) + sol.timings.get("facial", 0.0),
            "bound": sol.validated_bound}


def lyapunov(n: int, solvers: list[str] = ()) -> dict:
    t0 = time.perf_counter()
    prog = lyapunov_program(n)
    row = {"n": n, "build": time.perf_counter() - t0, "blocks": prog.block_sizes}
    for s in solvers:
        row[s] = timed_solve(lyapunov_program(n) if s != solvers[0] else prog, s)
    return row


def findbound(solver: str) -> dict:
    """SOSTOOLS' findbound example, end to end."""
    t0, c0 = time.perf_counter(), time.process_time()
    a, b, c, d = variables("a b c d")
    prog = SOSProgram("a b c d")
    gamma = prog.scalar("gamma")
    p = (a**4 + 1) * (b**4 + 1) * (c**4 + 1) * (d**4 + 1) + 2 * a + 3 * b + 4 * c + 5 * d
    prog.add_sos(p - gamma)
    prog.maximize(gamma)
    sol = prog.solve(solver=solver)
    return {"solver": sol.solver, "seconds": time.perf_counter() - t0,
            "cpu": time.process_time() - c0, "status": sol.status, "validated": sol.validated,
            "objective": sol.objective, "bound": sol.validated_bound,
            "blocks": prog.block_sizes, "solve": sol.timings["solve"],
            "resolve": sol.timings.get("resolve", 0.0) + sol.timings.get("facial", 0.0)}


def demos() -> list[dict]:
    out = []
    x1, x2, x3 = variables("x1 x2 x3")
    t0 = time.perf_counter()
    prog = SOSProgram("x1 x2")
    prog.add_sos(2 * x1**4 + 2 * x1**3 * x2 - x1**2 * x2**2 + 5 * x2**4)
    out.append(("sosdemo1", t0, prog))
    t0 = time.perf_counter()
    f = [(-x1**3 - x1 * x3**2) * (x3**2 + 1), (-x2 - x1**2 * x2) * (x3**2 + 1),
         (-x3 + 3 * x1**2 * x3) * (x3**2 + 1) - 3 * x3]
    prog = SOSProgram("x1 x2 x3")
    V = prog.poly("x1 x2 x3", monomials=[x1**2, x2**2, x3**2])
    prog.add_sos(V - (x1**2 + x2**2 + x3**2))
    prog.add_sos(-sum(g * fi for g, fi in zip(V.grad(["x1", "x2", "x3"]), f, strict=False)))
    out.append(("sosdemo2", t0, prog))
    rows = []
    for name, t0, prog in out:
        build = time.perf_counter() - t0
        sol = prog.solve()
        rows.append({"problem": name, "build": build, "compile": sol.timings["compile"],
                     "solve": sol.timings["solve"], "validated": sol.validated})
    return rows


def network_bound(solver: str = "auto") -> dict:
    import torch

    model = load_controller("yin2021-pendulum")
    box = [(-0.1, 0.1), (-0.2, 0.2)]  # inside it the saturation is not reached everywhere
    t0 = time.perf_counter()
    S = certify.export(model, box)
    t1 = time.perf_counter()
    prog = SOSProgram()
    gamma = prog.scalar("gamma")
    prog.add_nonneg(gamma - certify.Polynomial.variable(S.output_vars[0]), on=S, degree=2)
    prog.minimize(gamma)
    t2 = time.perf_counter()
    sol = prog.solve(solver=solver)
    lo = torch.tensor([b[0] for b in box], dtype=torch.float64)
    hi = torch.tensor([b[1] for b in box], dtype=torch.float64)
    x = lo + (hi - lo) * torch.rand(200_000, 2, dtype=torch.float64,
                                    generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        sampled = float(model(x).max())
    return {"variables": len(S.variables), "export": t1 - t0, "build": t2 - t1,
            "compile": sol.timings["compile"], "solve": sol.timings["solve"],
            "resolve": sol.timings.get("resolve", 0.0), "blocks": prog.block_sizes,
            "status": sol.status, "validated": sol.validated, "bound": sol.validated_bound,
            "sampled_max": sampled, "solver": sol.solver}


PEER = r'''
import json, sys, time
import picos, SumOfSquares as sos, sympy
n = int(sys.argv[1])
t0 = time.perf_counter()
xs = sympy.symbols(" ".join(f"x{i}" for i in range(1, n + 1)))
xs = xs if isinstance(xs, tuple) else (xs,)
f = [-xs[i] + (xs[i + 1] ** 2 if i + 1 < n else 0) - xs[i] ** 3 for i in range(n)]
prob = sos.SOSProblem()
V = sos.poly_variable("c", list(xs), 4)
norm = sum(x**2 for x in xs)
prob.add_sos_constraint(sympy.expand(V - 0.01 * norm), list(xs))
vdot = sum(sympy.diff(V, x) * fi for x, fi in zip(xs, f))
prob.add_sos_constraint(sympy.expand(-vdot - 0.01 * norm), list(xs))
build = time.perf_counter() - t0
solve = None
if sys.argv[2] == "solve":
    t1 = time.perf_counter()
    prob.solve(solver="cvxopt" if "cvxopt" in picos.available_solvers() else None)
    solve = time.perf_counter() - t1
print(json.dumps({"n": n, "build": build, "solve": solve}))
'''


def peer(n: int, solve: bool) -> dict | str:
    py = ROOT / ".venv-peers" / "bin" / "python"
    if not py.exists():
        return "skipped: .venv-peers missing (python3 -m venv .venv-peers && " \
               ".venv-peers/bin/pip install sumofsquares)"
    try:
        mode = "solve" if solve else "build"
        res = subprocess.run([str(py), "-c", PEER, str(n), mode], capture_output=True,
                             text=True, timeout=1800)
    except subprocess.TimeoutExpired:
        return "skipped: sumofsquares took more than 30 min"
    if res.returncode != 0:
        return "skipped: sumofsquares failed: " + res.stderr.strip().splitlines()[-1][:200]
    return json.loads(res.stdout.strip().splitlines()[-1])


def machine() -> str:
    vers = []
    for pkg in ("clarabel", "qics", "scs"):
        try:
            vers.append(f"{pkg} {importlib.metadata.version(pkg)}")
        except importlib.metadata.PackageNotFoundError:
            vers.append(f"{pkg} missing")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"cores: {os.cpu_count()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
            f"load average (1 min) at start: {load:.2f}; " + ", ".join(vers))


def cell(r: dict | None) -> str:
    if r is None:
        return f"{'—':>22s}"
    ok = "✓" if r["validated"] else ("?" if r["status"] == "optimal" else "✗")
    return f"{r['seconds']:9.2f} ({r['cpu']:7.2f}) {ok}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=8)
    ap.add_argument("--min-n", type=int, default=2)
    ap.add_argument("--solvers", default="auto,qics,clarabel",
                    help="back ends of the (b) and (e) columns, comma separated (also scs; "
                    "sdpa when sdpa-python is importable)")
    ap.add_argument("--clarabel-max-n", type=int, default=None,
                    help="largest n for the clarabel column (default: --max-n)")
    ap.add_argument("--scs-max-n", type=int, default=5, help="largest n for an scs column")
    ap.add_argument("--parts", default="a,b,e,d,c", help="which parts to run (a,b,c,d,e)")
    ap.add_argument("--network-solvers", default="auto", help="back ends for (d)")
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--peer-max-n", type=int, default=None, help="largest n for the peer")
    ap.add_argument("--peer-solve-max-n", type=int, default=5,
                    help="largest n at which the peer also solves (beyond: build only)")
    ap.add_argument("--json", type=Path, default=None, help="also write every number here")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    solvers = [s.strip().lower() for s in args.solvers.split(",") if s.strip()]
    if "sdpa" in solvers:
        try:
            import sdpap  # noqa: F401  (GPL-2: measured here, never a dependency)
            from _sdpa_backend import run_sdpa

            from certify.sos.backends import register

            register("sdpa", run_sdpa)
        except ImportError:
            print("SKIP sdpa: `import sdpap` failed (pip install sdpa-python)")
            solvers.remove("sdpa")
    caps = {"clarabel": args.clarabel_max_n or args.max_n, "scs": args.scs_max_n}
    out: dict = {"machine": machine(), "argv": sys.argv[1:]}
    print(out["machine"])
    lyapunov(2, ["clarabel"])  # warm up imports
    findbound("qics") if "qics" in solvers else None  # and qics' compiled kernels
    if "a" in parts:
        print("(a) SOSTOOLS demos")
        out["demos"] = demos()
        for r in out["demos"]:
            print(f"  {r['problem']:9s} build {r['build']:.4f}s compile {r['compile']:.4f}s "
                  f"solve {r['solve']:.4f}s validated={r['validated']}")
    rows = []
    if "b" in parts:
        print("(b) quartic Lyapunov, chain system: seconds of prog.solve() = solve + "
              "validation + re-solves, wall (CPU); ✓ validated")
        print("   n  blocks    build[s] " + " ".join(f"{s:>22s}" for s in solvers))
        for n in range(args.min_n, args.max_n + 1):
            use = [s for s in solvers if n <= caps.get(s, args.max_n)]
            r = lyapunov(n, use)
            rows.append(r)
            auto = r.get("auto")
            note = f"  auto -> {auto['solver']}" if auto else ""
            print(f"  {n:2d} {str(r['blocks']):10s} {r['build']:8.4f} "
                  + " ".join(cell(r.get(s)) for s in solvers) + note, flush=True)
        out["chain"] = rows
        big = rows[-1]
        if "auto" in big and "clarabel" in big:
            ratio = big["clarabel"]["seconds"] / big["auto"]["seconds"]
            cpu = big["clarabel"]["cpu"] / big["auto"]["cpu"]
            ok = ratio >= 10 and big["auto"]["validated"]
            print(f"  {'PASS' if ok else 'MISS'}  n={big['n']}: auto ({big['auto']['solver']}) "
                  f"{ratio:.1f}x faster than clarabel, wall ({cpu:.1f}x CPU; target >= 10x), "
                  f"validated={big['auto']['validated']}")
    if "e" in parts:
        print("(e) SOSTOOLS findbound, end to end (build + solve + validation + re-solves)")
        out["findbound"] = {}
        for s in solvers:
            r = findbound(s)
            out["findbound"][s] = r
            print(f"  {s:9s} ({r['solver']}) {r['seconds']:7.2f}s wall ({r['cpu']:.2f}s CPU): "
                  f"solve {r['solve']:.2f}s + re-solves {r['resolve']:.2f}s; {r['status']}, "
                  f"validated={r['validated']}, gamma >= {r['bound']}")
        if "auto" in out["findbound"]:
            r = out["findbound"]["auto"]
            ok = r["seconds"] < 5.0 and r["validated"]
            print(f"  {'PASS' if ok else 'MISS'}  findbound auto end to end {r['seconds']:.2f}s "
                  f"(target < 5 s), validated={r['validated']}")
    if "d" in parts:
        print("(d) upper bound of the Yin et al. 2x32 tanh controller (quadratic S-procedure)")
        for s in args.network_solvers.split(","):
            out.setdefault("network", {})[s] = print_network(network_bound(s))
    if "c" in parts and not args.no_peer and rows:
        peer_part(rows, args)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=str))


def print_network(r: dict) -> dict:
    bc = r["build"] + r["compile"]
    print(f"  {r['variables']} indeterminates, {len(r['blocks'])} Gram blocks (largest "
          f"{max(r['blocks'])}); export {r['export']:.3f}s build {r['build']:.3f}s "
          f"compile {r['compile']:.3f}s solve [{r['solver']}] {r['solve']:.2f}s "
          f"(+ re-solves {r['resolve']:.2f}s)")
    print(f"  {r['status']}, validated={r['validated']}: u <= {r['bound']} "
          f"(sampled max {r['sampled_max']:.6f})")
    print(f"  build+compile {bc:.2f}s ({'meets' if bc < 2.0 else 'misses'} < 2 s)")
    return r


def peer_part(rows: list[dict], args) -> None:
    print("(c) sumofsquares (picos) on the same Lyapunov programs")
    print("   n  ours b+c[s]  peer build[s]  peer solve[s]  speed-up (build+compile)")
    speed = None
    for r in rows:
        if args.peer_max_n is not None and r["n"] > args.peer_max_n:
            break
        p = peer(r["n"], solve=r["n"] <= args.peer_solve_max_n)
        if isinstance(p, str):
            print(f"  {r['n']:2d} {p}")
            break
        first = next(v for v in r.values() if isinstance(v, dict))
        ours = r["build"] + first["compile"]
        their_solve = "not run" if p["solve"] is None else f"{p['solve']:.3f}"
        speed = p["build"] / ours
        print(f"  {r['n']:2d} {ours:11.4f} {p['build']:14.3f} {their_solve:>14s} {speed:10.0f}x")
    if speed is not None and r is rows[-1]:
        print(f"  largest (n={r['n']}): {speed:.0f}x faster than the peer's build "
              f"({'meets' if speed >= 10 else 'misses'} >= 10x)")


if __name__ == "__main__":
    main()
