"""``ratnn reproduce`` end to end, and its experiments' numbers, figures and statuses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from certify import cli
from certify.experiments import EXPERIMENTS, output_bound
from certify.experiments.report import STATUSES, Row, judge, write_report
from certify.sos.solution import Solution

X = np.linspace(-3.0, 3.0, 600_001)
ERRORS = {  # activation minus reference, from the paper's formulas, independently of torch
    "Rtanh": 4 * X / (X**2 + 4) - np.tanh(X),
    "Rsig": (X + 4) ** 2 / (2 * (X**2 + 16)) - 1 / (1 + np.exp(-X)),
    "IReLU": np.sqrt(X**2 + 1) + X - 1 - np.maximum(X, 0.0),
}
PNG = b"\x89PNG\r\n\x1a\n"
FAST = ["activations", "output_bound"]


def is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 10_000


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Row]]:
    """``ratnn reproduce --quick activations output_bound``, once: the folder and rows."""
    out = tmp_path_factory.mktemp("out")
    code = cli.main(["reproduce", "--quick", "--no-progress", "--out", str(out), *FAST])
    assert code == 0
    rows = [Row(**d) for d in json.loads((out / "report.json").read_text())]
    return out, rows


def check_report(out: Path, rows: list[Row], names: list[str]) -> None:
    """Each experiment has rows in report.md, each named figure exists, none failed."""
    report = (out / "report.md").read_text()
    assert (out / "ratnn.log").is_file()
    assert {r.experiment for r in rows} == set(names), "every experiment has a row"
    for r in rows:
        assert r.status != "failed", r
        assert r.figure is None or is_png(out / r.figure), r
        assert f"| {r.experiment} | {r.result} |" in report.replace("\\|", "|")


def test_reproduce_quick_writes_report_and_figures(quick_run) -> None:
    check_report(*quick_run, FAST)
    report = (quick_run[0] / "report.md").read_text()
    for label in ("sectorconstraints", "RtanhDiff", "RsigCompare", "IReLUDiff"):
        assert f"| {label} | " in report and f"| {label} | not reproduced" not in report


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in EXPERIMENTS if n not in FAST])
def test_reproduce_quick_each_experiment(tmp_path: Path, name: str) -> None:
    """The rest of ``ratnn reproduce --quick`` (= ``make demo``), one experiment a test so
    that they run side by side; FAST ones are in :func:`quick_run`."""
    code = cli.main(["reproduce", "--quick", "--no-progress", "--out", str(tmp_path), name])
    rows = [Row(**d) for d in json.loads((tmp_path / "report.json").read_text())]
    check_report(tmp_path, rows, [name])
    assert code == 0


def test_activation_rows_give_the_max_errors_of_the_paper_formulas(quick_run) -> None:
    out, rows = quick_run
    by_name = {r.result.split()[1].lstrip("|"): r for r in rows if r.result.startswith("max")}
    assert len(rows) == 6
    assert set(by_name) == set(ERRORS)
    for name, row in by_name.items():
        ours = [float(v) for v in row.ours.split(",")]
        expected = [np.abs(ERRORS[name][np.abs(X) <= h]).max() for h in (1.0, 2.0, 3.0)]
        np.testing.assert_allclose(ours, expected, rtol=1e-3)
        assert row.status == "no certificate" and is_png(out / row.figure)


def test_sector_figure(quick_run) -> None:
    out, rows = quick_run
    (row,) = [r for r in rows if "sectorconstraints" in r.paper]
    assert is_png(out / row.figure) and f"{np.tanh(3.0) / 3.0:.4f}" in row.ours


def test_output_bound_encloses_samples_and_beats_interval_propagation(quick_run) -> None:
    out, rows = quick_run
    rows = [row for row in rows if row.experiment == "output_bound"]
    r = json.loads((out / "output_bound.json").read_text())
    (c_lo, c_hi), (s_lo, s_hi), (i_lo, i_hi) = (
        r["certified"], r["sampled"], r["interval_bound_propagation"])
    assert r["validated"] == [True, True]
    assert c_lo <= s_lo and s_hi <= c_hi  # a proof may never exclude a real output
    assert i_lo < c_lo and c_hi < i_hi  # and it is tighter than interval propagation
    assert c_hi - c_lo < 1.01 * (s_hi - s_lo)  # nearly exact (Rtanh is encoded exactly)
    assert [row.status for row in rows] == ["validated", "validated"]
    upper, lower = float(rows[0].ours), float(rows[1].ours)  # printed rounded outward
    assert c_hi <= upper <= c_hi + 1e-6 and c_lo - 1e-6 <= lower <= c_lo


def test_a_refused_certificate_is_never_reported_validated(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the statuses come from Solution.validated: if no check passes, no row may claim one
    monkeypatch.setattr(Solution, "validated", property(lambda self: False))
    rows = output_bound.run(tmp_path, quick=True)
    assert [row.status for row in rows] == ["not certified", "not certified"]
    assert all("solver value" in row.ours for row in rows)


def test_report_lists_every_row(tmp_path: Path) -> None:
    rows = [Row("a", "x | y", "1", "2", "validated", 0.5, figure="f.png"),
            Row("b", "z", "—", "", "failed", 0.1, note="ValueError: bad")]
    text = write_report(rows, tmp_path, quick=True, seconds=0.6).read_text()
    assert ("| a | x \\| y | 1 | 2 | does not match: ours 2, the paper's 1 (×2; tolerance 5%) "
            "| validated | 0.50 | [f.png](f.png) |") in text
    assert "1 validated, 1 failed; 2 does not match the paper" in text
    saved = json.loads((tmp_path / "report.json").read_text())
    assert [d["status"] for d in saved] == ["validated", "failed"]
    assert [d["match"] for d in saved] == ["does not match", "does not match"]
    assert "| RtanhDiff | error Rtanh − tanh | not attempted in this run | — |" in text
    with pytest.raises(ValueError, match="status"):
        Row("a", "x", "1", "2", "proved", 0.0)
    with pytest.raises(ValueError, match="match"):
        Row("a", "x", "1", "2", "validated", 0.0, match="reproduced")


def test_report_judges_numbers_within_the_tolerance(tmp_path: Path) -> None:
    # the ROA rows of the paper (58, 0.94) must not be claimed by far-off numbers
    rows = [Row("roa", "area, Rtanh", "58 (Fig. ROARationalAF)", "0.31", "validated", 1.0),
            Row("roa", "area, tanh", "0.94 (Fig. ROATanhAF)", "0.95", "validated", 1.0),
            Row("reach", "tighter", "Rtanh tighter (Figs. ReachTanhAF)", "0.9", "no certificate",
                0.0, match="same claim", match_reason="holds at every step"),
            Row("x", "figure", "Fig. RtanhCompare", "curves", "no certificate", 0.0)]
    judged = [judge(r) for r in rows]
    assert [r.match for r in judged] == ["does not match", "matches", "same claim",
                                         "not compared"]
    assert "ours 0.31, the paper's 58" in judged[0].match_reason
    text = write_report(rows, tmp_path, quick=True, seconds=1.0).read_text()
    assert "| 58 | region of attraction area, Rtanh controller: 58 | roa | does not match |" \
        in text
    assert "reproduced" not in text


def test_registry_modules_have_run() -> None:
    import importlib

    for name, (module, description) in EXPERIMENTS.items():
        assert callable(importlib.import_module(module).run), name
        assert description and set(STATUSES) >= {"validated", "failed"}


def test_the_report_states_the_degree_of_the_certificates_v() -> None:
    from types import SimpleNamespace

    from certify.experiments.report import v_degree
    from certify.poly import variables

    x, y = variables("x y")
    quadratic = SimpleNamespace(V=x * x + y * y)
    sextic = SimpleNamespace(V=x**6 + x * y + y * y)
    assert v_degree(quadratic, 6) == "degree-2 V (kept over the degree-6 fit)"
    assert v_degree(sextic, 6) == "degree-6 V"
