"""The reproduction report: one row per result of the paper, ours beside it, and whether
ours matches it.

A row *matches* when both are numbers within :data:`TOLERANCE` (relative), or when the
experiment states that ours makes the *same claim* as the paper (e.g. "Rtanh sets are
tighter"); it *does not match* otherwise, with the reason; a figure of the paper that no
claim was checked against, or a row without a paper value, is *not compared*.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

STATUSES = ("validated", "not certified", "no certificate", "failed")
MATCHES = ("matches", "same claim", "does not match", "not compared")
TOLERANCE = 0.05  # two numbers match when |ours − paper| ≤ 5 % of |paper|

def v_degree(cert: Any, fitted: int) -> str:
    """The degree of the certificate's own V, as a report states it: refinement keeps the V
    of the larger proved set, the local quadratic one or the one fitted at degree ``fitted``
    (docs/certify.md, "Refinement")."""
    d = cert.V.degree
    return f"degree-{d} V" + ("" if d == fitted else f" (kept over the degree-{fitted} fit)")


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

    ``match`` (one of :data:`MATCHES`, or empty: judged by :func:`judge`) says whether
    ours agrees with the paper, ``match_reason`` why (or, with ``match`` empty, what to add
    to the judged reason, e.g. how the setting differs from the paper's).
    """

    experiment: str
    result: str  # what is measured, e.g. "region of attraction area, Rtanh controller"
    paper: str  # the paper's value or figure, e.g. "58" or "Fig. ROARationalAF"
    ours: str
    status: str
    runtime_s: float
    figure: str | None = None  # file name inside the output folder
    note: str = ""
    match: str = ""
    match_reason: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Row.status must be one of {STATUSES}, got {self.status!r}")
        if self.match and self.match not in MATCHES:
            raise ValueError(f"Row.match must be one of {MATCHES} or empty, got {self.match!r}")


_NUMBER = re.compile(r"^\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)(?:\s|$|\()")


def _number(text: str) -> float | None:
    m = _NUMBER.match(str(text))
    return float(m.group(1)) if m else None


def judge(row: Row) -> Row:
    """``row`` with ``match`` and ``match_reason`` filled in (kept when the experiment set
    ``match``): a failed experiment does not match; two numbers are compared within
    :data:`TOLERANCE`; anything else is not compared."""
    if row.match:
        return row
    extra = f"; {row.match_reason}" if row.match_reason else ""
    if row.status == "failed":
        return replace(row, match="does not match", match_reason="the experiment failed")
    paper, ours = _number(row.paper), _number(row.ours)
    if paper is not None and ours is None:
        return replace(row, match="does not match",
                       match_reason=f"no number of ours beside the paper's {paper:g}" + extra)
    if paper is not None:
        if abs(ours - paper) <= TOLERANCE * abs(paper):
            return replace(row, match="matches", match_reason=f"ours {ours:g}, the paper's "
                           f"{paper:g}: within {TOLERANCE:.0%}" + extra)
        return replace(row, match="does not match",
                       match_reason=f"ours {ours:g}, the paper's {paper:g} (×{ours / paper:.3g}"
                       f"; tolerance {TOLERANCE:.0%})" + extra)
    what = "no value of the paper" if row.paper.strip() in ("", "—") or \
        row.paper.startswith("—") else "a figure or claim of the paper, not checked here"
    return replace(row, match="not compared", match_reason=what + extra)


def write_report(rows: list[Row], out: Path, *, quick: bool, seconds: float) -> Path:
    """Write ``out/report.md`` (the results table: ours beside the paper's) and
    ``out/report.json`` (the same rows, machine-readable); returns the Markdown path."""
    out.mkdir(parents=True, exist_ok=True)
    rows = [judge(r) for r in rows]
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    agree = {m: sum(r.match == m for r in rows) for m in MATCHES}
    lines = [
        "# Reproduction report",
        "",
        f"`ratnn reproduce{' --quick' if quick else ''}`: {len(rows)} results in "
        f"{seconds:.1f} s. " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + "; "
        + ", ".join(f"{n} {m}" for m, n in agree.items() if n) + " the paper.",
        "",
        "Status: *validated* — every certificate behind the value passed the independent "
        "check; *not certified* — a certificate was sought and refused; *no certificate* — a "
        "figure or sampled quantity, not a proof; *failed* — the experiment raised (see "
        "`ratnn.log`).",
        "",
        f"Matches the paper: *matches* — the same number within {TOLERANCE:.0%}; *same claim* "
        "— the paper's qualitative claim holds for ours; *does not match* — the reason is "
        "given; *not compared* — a figure or a row without a value of the paper.",
        "",
        "| experiment | result | paper | ours | matches the paper | status | runtime [s] | "
        "figure | note |",
        "|---|---|---|---|---|---|---:|---|---|",
    ]
    for r in rows:
        figure = f"[{r.figure}]({r.figure})" if r.figure else ""
        cells = [r.experiment, r.result, r.paper, r.ours, f"{r.match}: {r.match_reason}",
                 r.status, f"{r.runtime_s:.2f}", figure, r.note]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    lines += ["", "## The paper's results", "",
              "| the paper's | what | attempted by | matches |", "|---|---|---|---|"]
    for what, label in PAPER_RESULTS:
        hits = [r for r in rows if label in r.paper]
        by = sorted({r.experiment for r in hits})
        verdict = "; ".join(sorted({r.match for r in hits})) or "—"
        lines.append(f"| {label} | {_cell(what)} | "
                     f"{', '.join(by) if by else 'not attempted in this run'} | {verdict} |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "report.json").write_text(json.dumps([asdict(r) for r in rows], indent=1))
    return path


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")
