"""Forward+backward time of the torch_ratnn activations against torch.tanh and a peer.

Usage (from the repository root; see bench/README.md)::

    .venv/bin/python bench/activations.py [--sizes 1e6 1e7] [--repeats 15] [--threads N]
        [--no-compile] [--json out.json] [--setup-peers]

Every time is the median of ``--repeats`` calls of ``f(x).backward(grad)`` on float32 CPU
tensors, after a warm-up that also compiles (``torch.compile`` once per function).
Ratios are to torch.tanh in the same mode and size, all measured in one run. The peer is
the Padé unit of ``rational-activations`` in the side venv ``.venv-peers-act``, timed
by bench/_peer_pade.py in a subprocess; the bench reports and skips it when missing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import torch
from _peer_pade import time_forward_backward  # bench/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # time the checkout this script belongs to

import torch_ratnn  # noqa: E402

PEER_VENV = ROOT / ".venv-peers-act"
PEER_PYTHON = PEER_VENV / "bin" / "python"
PEER_SETUP = [
    [sys.executable, "-m", "venv", str(PEER_VENV)],
    [str(PEER_PYTHON), "-m", "pip", "install", "torch==2.13.0", "numpy", "matplotlib"],
    [str(PEER_PYTHON), "-m", "pip", "install", "--no-deps", "rational-activations"],
]
PEER = "peer Padé(5,4)"  # rational-activations, version "B": P / (1 + |Q|), the same unit
PEER_A = "peer Padé(5,4) v.A"  # the peer's default version: P / (1 + sum |b_j x^j|)
BASE = "torch.tanh"
PADE = "PadeActivation(5,4)"

FUNCTIONS: dict[str, Callable[[], Callable[[torch.Tensor], torch.Tensor]]] = {
    BASE: lambda: torch.tanh,
    "torch.sigmoid": lambda: torch.sigmoid,
    "Rtanh": torch_ratnn.Rtanh,
    "Rsig": torch_ratnn.Rsig,
    "IReLU": torch_ratnn.IReLU,
    PADE: lambda: torch_ratnn.PadeActivation(num_degree=5, den_degree=4),
    "RationalActivation(3,2)": lambda: torch_ratnn.RationalActivation(num_degree=3, den_degree=2),
}

# (function, mode, bound, kind): kind "slower" means ms(function) <= bound * ms(torch.tanh);
# kind "faster" means ms(peer) >= bound * ms(function).
TARGETS: list[tuple[str, str, float, str]] = [
    ("Rtanh", "compile", 1.5, "slower"),
    ("Rtanh", "eager", 4.0, "slower"),
    ("Rsig", "compile", 1.5, "slower"),
    ("Rsig", "eager", 4.0, "slower"),
    (PADE, "eager", 5.0, "faster"),
    (PADE, "compile", 3.0, "slower"),
]

Results = dict[str, dict[str, dict[int, float | None]]]  # mode -> function -> size -> ms


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else what platform reports."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def setup_peers() -> None:
    """Create the side venv with the peer package (torch pinned, peer without its deps)."""
    for cmd in PEER_SETUP:
        print("$", " ".join(cmd), flush=True)
        if subprocess.run(cmd).returncode != 0:
            print("peer setup failed; the bench goes on without the peer", flush=True)
            return


def run_peer(sizes: list[int], repeats: int, threads: int) -> tuple[dict | None, str]:
    """Run bench/_peer_pade.py in the side venv; its JSON, or None and why not."""
    if not PEER_PYTHON.exists():
        return None, f"{PEER_VENV.name} missing (run with --setup-peers, see bench/README.md)"
    cmd = [str(PEER_PYTHON), str(Path(__file__).with_name("_peer_pade.py")), "--sizes"]
    cmd += [str(n) for n in sizes] + ["--repeats", str(repeats), "--threads", str(threads)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except subprocess.TimeoutExpired:
        return None, "peer run timed out after 1800 s"
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return None, f"peer failed to install or import/run: {last}"
    try:
        return json.loads(proc.stdout.strip().splitlines()[-1]), ""
    except (IndexError, json.JSONDecodeError):
        return None, f"peer printed no JSON: {proc.stdout[-200:]!r}"


def measure(sizes: list[int], repeats: int, modes: list[str]) -> tuple[Results, dict[str, str]]:
    """Time every function in every mode; a function that fails is reported, not timed."""
    results: Results = {mode: {name: {} for name in FUNCTIONS} for mode in modes}
    errors: dict[str, str] = {}
    for mode in modes:
        fns = {name: make() for name, make in FUNCTIONS.items()}
        if mode == "compile":  # once per function; the warm-up compiles for each size
            fns = {name: torch.compile(fn, dynamic=False) for name, fn in fns.items()}
        for n in sizes:
            ms, errs = time_forward_backward(fns, n, repeats)
            for name in FUNCTIONS:
                results[mode][name][n] = ms.get(name)
            errors.update({f"{name} {mode} n={size_label(n)}": e for name, e in errs.items()})
            print(f"  {mode} n={size_label(n)} done", file=sys.stderr, flush=True)
    return results, errors


def ratio(results: Results, mode: str, name: str, n: int) -> float | None:
    """ms(name) / ms(torch.tanh) in the same mode and size."""
    ms, base = results[mode].get(name, {}).get(n), results[mode][BASE].get(n)
    return ms / base if ms is not None and base else None


def size_label(n: int) -> str:
    """1000000 -> '1e6', 1500000 -> '1.5e6'."""
    mantissa, exponent = f"{n:e}".split("e")
    return f"{float(mantissa):g}e{int(exponent)}"


def table(results: Results, sizes: list[int]) -> str:
    """A markdown table: ms and ratio to torch.tanh for each size and mode."""
    modes = list(results)
    head = ["function"]
    for n in sizes:
        for mode in modes:
            head += [f"{mode} {size_label(n)} ms", "×tanh"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "--:|" * (len(head) - 1)]
    names = list(dict.fromkeys(name for mode in modes for name in results[mode]))
    for name in names:
        cells = [name]
        for n in sizes:
            for mode in modes:
                ms, r = results[mode].get(name, {}).get(n), ratio(results, mode, name, n)
                cells += ["—", "—"] if ms is None else [f"{ms:.2f}", f"{r:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def check_targets(results: Results, sizes: list[int], peer_reason: str) -> list[dict]:
    """Evaluate TARGETS for each size: PASS, MISS or SKIP, and by what factor."""
    verdicts = []
    for name, mode, bound, kind in TARGETS:
        for n in sizes:
            verdict = {"target": f"{name} {mode} n={size_label(n)}", "verdict": "SKIP"}
            verdicts.append(verdict)
            if mode not in results:
                verdict["why"] = f"no {mode} run"
                continue
            ms = results[mode][name].get(n)
            peer_ms = results[mode].get(PEER, {}).get(n)
            if kind == "faster" and peer_ms is None:
                verdict["why"] = peer_reason or "the peer has no time for this size"
                continue
            if ms is None:
                verdict.update(verdict="MISS", why="not measured (see ERROR above)")
                continue
            if kind == "slower":
                value = ratio(results, mode, name, n)
                factor = bound / value
                desc = f"{value:.2f}× torch.tanh (target ≤ {bound:g}×)"
            else:
                value = peer_ms / ms
                factor = value / bound
                desc = f"{value:.1f}× faster than {PEER} (target ≥ {bound:g}×)"
            ok = factor >= 1
            how = f"{factor:.2f}× to spare" if ok else f"misses by {1 / factor:.2f}×"
            verdict.update(verdict="PASS" if ok else "MISS", why=f"{desc}: {how}")
    return verdicts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e6, 1e7])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--no-compile", action="store_true", help="eager mode only")
    parser.add_argument("--json", type=Path, help="also write all numbers to this file")
    parser.add_argument("--setup-peers", action="store_true", help=f"create {PEER_VENV.name}")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes]
    modes = ["eager"] if args.no_compile else ["eager", "compile"]

    torch.set_num_threads(args.threads)
    meta = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpu": cpu_model(),
        "load_average_1min": os.getloadavg()[0],
        "repeats": args.repeats,
    }
    print(", ".join(f"{k}: {v}" for k, v in meta.items()), flush=True)

    if args.setup_peers:
        setup_peers()
    peer, peer_reason = run_peer(sizes, args.repeats, args.threads)
    if peer is None:
        print(f"SKIP peer: {peer_reason}", flush=True)
    else:
        print(f"peer: {peer['package']} (torch {peer['torch']}, threads {peer['threads']})")

    results, errors = measure(sizes, args.repeats, modes)
    if peer is not None:
        for label, version in ((PEER, "B"), (PEER_A, "A")):
            results["eager"][label] = {n: peer["ms"][version].get(str(n)) for n in sizes}
        errors.update({f"{PEER} {what}": err for what, err in peer["errors"].items()})
    for what, err in errors.items():
        print(f"ERROR {what}: {err}")

    print(table(results, sizes))
    verdicts = check_targets(results, sizes, peer_reason)
    for v in verdicts:
        print(f"{v['verdict']:<4}  {v['target']}: {v['why']}")

    if args.json:
        payload = {
            "meta": meta,
            "peer": peer and {k: peer[k] for k in ("package", "torch", "threads")},
            "peer_skipped": peer_reason or None,
            "ms": {
                m: {f: {str(n): t for n, t in row.items()} for f, row in r.items()}
                for m, r in results.items()
            },
            "errors": errors,
            "targets": verdicts,
        }
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
