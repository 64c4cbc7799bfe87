"""Time the CPU Padé activation unit of the peer package ``rational-activations``.

Run inside the side venv ``.venv-peers-act`` (see bench/README.md) by
bench/activations.py; prints one JSON object on stdout. It imports only torch and
the peer, so :func:`time_forward_backward` is also the timer of bench/activations.py.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from importlib.metadata import version

import torch


def time_forward_backward(
    fns: dict[str, Callable[[torch.Tensor], torch.Tensor]], n: int, repeats: int, warmup: int = 3
) -> tuple[dict[str, float], dict[str, str]]:
    """Median wall time in ms of ``fn(x).backward(grad)`` on ``n`` float32 elements.

    The functions take turns in every repeat, so that load from other processes falls on
    all of them alike. A function that raises is dropped, with its error in the second dict.
    """
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(n, generator=gen, requires_grad=True)
    grad = torch.randn(n, generator=gen)
    times: dict[str, list[float]] = {name: [] for name in fns}
    errors: dict[str, str] = {}
    for i in range(warmup + repeats):
        for name, fn in fns.items():
            if name in errors:
                continue
            x.grad = None
            try:
                start = time.perf_counter()
                fn(x).backward(grad)
                elapsed = time.perf_counter() - start
            except Exception as exc:  # report it; a benchmark must not crash
                errors[name] = f"{type(exc).__name__}: {exc}"
                continue
            if i >= warmup:
                times[name].append(elapsed)
    ms = {name: 1e3 * statistics.median(t) for name, t in times.items() if name not in errors}
    return ms, errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", required=True)
    parser.add_argument("--repeats", type=int, required=True)
    parser.add_argument("--threads", type=int, required=True)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from rational.torch import Rational  # here, so that bench/activations.py can import this

    # Version "B" is the Padé unit P(x) / (1 + |b_1 x + ... + b_n x^n|) of Molina et al.;
    # "A" (the peer's default) sums the absolute values of the terms instead.
    units = {
        v: Rational(approx_func="leaky_relu", degrees=(5, 4), cuda=False, version=v)
        for v in ("B", "A")
    }
    results: dict[str, dict[str, float]] = {v: {} for v in units}
    errors: dict[str, str] = {}
    for n in args.sizes:
        ms, errs = time_forward_backward(units, n, args.repeats)
        for v, t in ms.items():
            results[v][str(n)] = t
        errors.update({f"version {v} n={n}": e for v, e in errs.items()})
    print(
        json.dumps(
            {
                "package": f"rational-activations {version('rational-activations')}",
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "ms": results,
                "errors": errors,
            }
        )
    )


if __name__ == "__main__":
    main()
