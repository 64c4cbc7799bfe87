"""Reproduce the paper's results into one folder: the entry point of ``make demo``.

    python -m examples.demo --out out [--only NAME]

Each step is a function of the output folder; add new results to ``STEPS``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from examples import activations, output_bound


@dataclass(frozen=True)
class Step:
    """One named result of the demo."""

    name: str
    description: str
    run: Callable[[Path], object]


STEPS: tuple[Step, ...] = (
    Step("activations", "Rtanh, Rsig, IReLU against tanh, sigmoid, ReLU", activations.run),
    Step("output-bound", "certified output range of an Rtanh network (export + SOS)",
         output_bound.run),
)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="output folder")
    parser.add_argument("--only", choices=[s.name for s in STEPS], help="run one step")
    args = parser.parse_args(argv)

    steps = [s for s in STEPS if args.only in (None, s.name)]
    args.out.mkdir(parents=True, exist_ok=True)
    for i, step in enumerate(steps, 1):
        print(f"[{i}/{len(steps)}] {step.name}: {step.description}", flush=True)
        start = time.perf_counter()
        step.run(args.out)
        print(f"[{i}/{len(steps)}] {step.name} done in {time.perf_counter() - start:.1f} s")
    print(f"results in {args.out}/")


if __name__ == "__main__":
    main()
