"""The reproduction report: one row per result of the paper, ours beside it."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

STATUSES = ("validated", "not certified", "no certificate", "failed")

# Every figure and number of the paper's results: (what, the paper's label or value that a
# row's ``paper`` field names when it reproduces it). The report says which are covered.
PAPER_RESULTS: tuple[tuple[str, str], ...] = (
    ("sector constraints of ReLU and tanh", "sectorconstraints"),
    ("Rtanh against tanh", "RtanhCompare"),
    ("error Rtanh − tanh", "RtanhDiff"),
    ("reachable sets, tanh controller (ReachSparsePsatz)", "ReachTanhAF"),
    ("reachable sets, Rtanh controller (ReachSparsePsatz)", "ReachRationalAF"),
    ("region of attraction, tanh controller", "ROATanhAF"),
    ("region of attraction, Rtanh controller", "ROARationalAF"),
    ("region of attraction area, Rtanh controller: 58", "58"),
    ("region of attraction area, tanh controller: 0.94", "0.94"),
    ("Rsig against sigmoid", "RsigCompare"),
    ("error Rsig − sigmoid", "RsigDiff"),
    ("IReLU against ReLU", "IReLUCompare"),
    ("error IReLU − ReLU", "IReLUDiff"),
    ("1-D system: state trajectories of the synthesised controller", "OneDSymsStates"),
    ("1-D system: controller input", "OneDSymsControl"),
    ("3-D system: state trajectories of the synthesised controller", "3DSymsStates"),
    ("pendulum with uncertainty and noise: trajectories", "IPrationalSymsStates"),
)


@dataclass(frozen=True)
class Row:
    """A result of the paper and ours.

    ``status``: ``"validated"`` only when every certificate behind ``ours`` passed the
    independent check; ``"not certified"`` when a certificate was sought and refused (say
    why in ``note``); ``"no certificate"`` for results that are not proofs (figures of
    activations, sampled quantities); ``"failed"`` when the experiment raised.
    """

    experiment: str
    result: str  # what is measured, e.g. "region of attraction area, Rtanh controller"
    paper: str  # the paper's value or figure, e.g. "58" or "Fig. ROARationalAF"
    ours: str
    status: str
    runtime_s: float
    figure: str | None = None  # file name inside the output folder
    note: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Row.status must be one of {STATUSES}, got {self.status!r}")


def write_report(rows: list[Row], out: Path, *, quick: bool, seconds: float) -> Path:
    """Write ``out/report.md`` (the results table: ours beside the paper's) and
    ``out/report.json`` (the same rows, machine-readable); returns the Markdown path."""
    out.mkdir(parents=True, exist_ok=True)
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    lines = [
        "# Reproduction report",
        "",
        f"`ratnn reproduce{' --quick' if quick else ''}`: {len(rows)} results in "
        f"{seconds:.1f} s. " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + ".",
        "",
        "Status: *validated* — every certificate behind the value passed the independent "
        "check; *not certified* — a certificate was sought and refused; *no certificate* — a "
        "figure or sampled quantity, not a proof; *failed* — the experiment raised (see "
        "`ratnn.log`).",
        "",
        "| experiment | result | paper | ours | status | runtime [s] | figure | note |",
        "|---|---|---|---|---|---:|---|---|",
    ]
    for r in rows:
        figure = f"[{r.figure}]({r.figure})" if r.figure else ""
        cells = [r.experiment, r.result, r.paper, r.ours, r.status, f"{r.runtime_s:.2f}",
                 figure, r.note]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    lines += ["", "## The paper's results", "",
              "| the paper's | what | reproduced by |", "|---|---|---|"]
    for what, label in PAPER_RESULTS:
        by = sorted({r.experiment for r in rows if label in r.paper and r.status != "failed"})
        lines.append(f"| {label} | {_cell(what)} | "
                     f"{', '.join(by) if by else 'not reproduced in this run'} |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "report.json").write_text(json.dumps([asdict(r) for r in rows], indent=1))
    return path


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")
