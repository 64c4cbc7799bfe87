"""SOS engine benchmark: SOSTOOLS demos, a Lyapunov scaling series, and the Python peer
``sumofsquares`` (picos) on the same problems.

    .venv/bin/python bench/sos.py [--max-n 8] [--no-peer]

(b) For n = 2…N: the chain ẋ_i = −x_i + x_{i+1}² − x_i³ (ẋ_n = −x_n − x_n³), quartic
V = Σ_{2<=|β|<=4} c_β x^β with V − ε‖x‖² SOS and −∇V·f − ε‖x‖² SOS; timed for build,
compile and solve. (c) runs the same Lyapunov programs in ``sumofsquares`` from the side
venv ``.venv-peers`` (``python3 -m venv .venv-peers && .venv-peers/bin/pip install
sumofsquares``) as a subprocess, and is skipped with a message when that is missing.
(d) A structured program with tens of indeterminates: the smallest validated upper bound of
the published 2×32-neuron tanh controller of Yin et al. (``certify.benchmarks``) on a box,
as a quadratic S-procedure (``add_nonneg(..., degree=2)``) over the 69 variables of its
exported set; target: build + compile under 2 s.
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

import certify  # noqa: E402
from certify import SOSProgram, variables  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402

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


def network_bound() -> dict:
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
    sol = prog.solve()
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
            "sampled_max": sampled}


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=8)
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--peer-max-n", type=int, default=None, help="largest n for the peer")
    ap.add_argument("--peer-solve-max-n", type=int, default=5,
                    help="largest n at which the peer also solves (beyond: build only)")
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
    print("(d) upper bound of the Yin et al. 2x32 tanh controller (quadratic S-procedure)")
    r = network_bound()
    bc = r["build"] + r["compile"]
    print(f"  {r['variables']} indeterminates, {len(r['blocks'])} Gram blocks (largest "
          f"{max(r['blocks'])}); export {r['export']:.3f}s build {r['build']:.3f}s compile "
          f"{r['compile']:.3f}s solve {r['solve']:.2f}s (+ re-solves {r['resolve']:.2f}s)")
    print(f"  {r['status']}, validated={r['validated']}: u <= {r['bound']} "
          f"(sampled max {r['sampled_max']:.6f})")
    print(f"  build+compile {bc:.2f}s ({'meets' if bc < 2.0 else 'misses'} < 2 s)")
    if args.no_peer:
        return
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
        ours = r["build"] + r["compile"]
        their_solve = "not run" if p["solve"] is None else f"{p['solve']:.3f}"
        speed = p["build"] / ours
        print(f"  {r['n']:2d} {ours:11.4f} {p['build']:14.3f} {their_solve:>14s} {speed:10.0f}x")
    if speed is not None and r is rows[-1]:
        print(f"  largest (n={r['n']}): {speed:.0f}x faster than the peer's build "
              f"({'meets' if speed >= 10 else 'misses'} >= 10x)")


if __name__ == "__main__":
    main()
