"""SOS engine benchmark: SOSTOOLS demos, a Lyapunov scaling series, and the Python peer
``sumofsquares`` (picos) on the same problems.

    .venv/bin/python bench/sos.py [--max-n 8] [--no-peer]

(b) For n = 2…N: the chain ẋ_i = −x_i + x_{i+1}² − x_i³ (ẋ_n = −x_n − x_n³), quartic
V = Σ_{2<=|β|<=4} c_β x^β with V − ε‖x‖² SOS and −∇V·f − ε‖x‖² SOS; timed for build,
compile and solve. (c) runs the same Lyapunov programs in ``sumofsquares`` from the side
venv ``.venv-peers`` (``python3 -m venv .venv-peers && .venv-peers/bin/pip install
sumofsquares``) as a subprocess, and is skipped with a message when that is missing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from certify import SOSProgram, variables  # noqa: E402

EPS = 1e-2


def chain(n: int):
    xs = variables([f"x{i}" for i in range(1, n + 1)])
    f = [-xs[i] + (xs[i + 1] ** 2 if i + 1 < n else 0) - xs[i] ** 3 for i in range(n)]
    return xs, f


def lyapunov(n: int, solve: bool = True) -> dict:
    t0 = time.perf_counter()
    xs, f = chain(n)
    names = [f"x{i}" for i in range(1, n + 1)]
    prog = SOSProgram(names)
    V = prog.poly(names, 4, min_degree=2)
    norm = sum(x**2 for x in xs)
    prog.add_sos(V - EPS * norm)
    vdot = sum(g * fi for g, fi in zip(V.grad(names), f, strict=False))
    prog.add_sos(-vdot - EPS * norm)
    build = time.perf_counter() - t0
    row = {"n": n, "build": build, "blocks": prog.block_sizes}
    if solve:
        sol = prog.solve()
        row.update(compile=sol.timings["compile"], solve=sol.timings["solve"],
                   validate=sol.timings.get("validate", 0.0), status=sol.status,
                   validated=sol.validated)
    return row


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
t1 = time.perf_counter()
prob.solve(solver="cvxopt" if "cvxopt" in picos.available_solvers() else None)
print(json.dumps({"n": n, "build": build, "solve": time.perf_counter() - t1}))
'''


def peer(n: int) -> dict | str:
    py = ROOT / ".venv-peers" / "bin" / "python"
    if not py.exists():
        return "skipped: .venv-peers missing (python3 -m venv .venv-peers && " \
               ".venv-peers/bin/pip install sumofsquares)"
    try:
        res = subprocess.run([str(py), "-c", PEER, str(n)], capture_output=True, text=True,
                             timeout=1800)
    except subprocess.TimeoutExpired:
        return "skipped: sumofsquares took more than 30 min"
    if res.returncode != 0:
        return "skipped: sumofsquares failed: " + res.stderr.strip().splitlines()[-1][:200]
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=8)
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--peer-max-n", type=int, default=None, help="largest n for the peer")
    args = ap.parse_args()
    lyapunov(2)  # warm up imports
    print("(a) SOSTOOLS demos")
    for r in demos():
        print(f"  {r['problem']:9s} build {r['build']:.4f}s compile {r['compile']:.4f}s "
              f"solve {r['solve']:.4f}s validated={r['validated']}")
    print("(b) quartic Lyapunov, chain system")
    print("   n  max block  build[s] compile[s]  solve[s]  (b+c)/solve  status validated")
    rows = []
    for n in range(2, args.max_n + 1):
        r = lyapunov(n)
        rows.append(r)
        ratio = (r["build"] + r["compile"]) / r["solve"]
        print(f"  {n:2d} {max(r['blocks']):9d} {r['build']:9.4f} {r['compile']:10.4f} "
              f"{r['solve']:9.3f} {ratio:11.1%}  {r['status']} {r['validated']}")
    big = rows[-1]
    ratio = (big["build"] + big["compile"]) / big["solve"]
    verdict = "meets" if ratio <= 0.10 else "misses"
    print(f"  largest (n={big['n']}): build+compile = {ratio:.1%} of solve ({verdict} <= 10%)")
    if args.no_peer:
        return
    print("(c) sumofsquares (picos) on the same Lyapunov programs")
    print("   n  ours b+c[s]  peer build[s]  peer solve[s]  speed-up (build+compile)")
    for r in rows:
        if args.peer_max_n is not None and r["n"] > args.peer_max_n:
            break
        p = peer(r["n"])
        if isinstance(p, str):
            print(f"  {r['n']:2d} {p}")
            break
        ours = r["build"] + r["compile"]
        print(f"  {r['n']:2d} {ours:11.4f} {p['build']:14.3f} {p['solve']:14.3f} "
              f"{p['build'] / ours:10.0f}x")


if __name__ == "__main__":
    main()
