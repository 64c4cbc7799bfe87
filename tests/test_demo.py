"""The demo's activation step: its figures and its printed errors."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

from examples import demo

X = np.linspace(-3.0, 3.0, 600_001)
ERRORS = {  # activation minus reference, from the paper's formulas, independently of torch
    "Rtanh - tanh": 4 * X / (X**2 + 4) - np.tanh(X),
    "Rsig - sigmoid": (X + 4) ** 2 / (2 * (X**2 + 16)) - 1 / (1 + np.exp(-X)),
    "IReLU - ReLU": np.sqrt(X**2 + 1) + X - 1 - np.maximum(X, 0.0),
}
FIGURES = ("rtanh_vs_tanh.png", "rsig_vs_sigmoid.png", "irelu_vs_relu.png")


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """Run ``--only activations`` once; its output folder and what it printed."""
    out = tmp_path_factory.mktemp("out")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        demo.main(["--out", str(out), "--only", "activations"])
    return out, buf.getvalue()


def test_figures_written(demo_run: tuple[Path, str]) -> None:
    out, _ = demo_run
    for name in FIGURES:
        path = out / name
        assert path.is_file(), f"{name} missing"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


@pytest.mark.parametrize("label", ERRORS)
def test_printed_max_errors(demo_run: tuple[Path, str], label: str) -> None:
    _, printed = demo_run
    line = next(ln for ln in printed.splitlines() if ln.startswith(label))
    values = [float(v) for v in re.findall(r"\d*\.?\d+(?:e[-+]?\d+)?", line[len(label) :])[:3]]
    expected = [np.abs(ERRORS[label][np.abs(X) <= h]).max() for h in (1.0, 2.0, 3.0)]
    np.testing.assert_allclose(values, expected, rtol=1e-3)


def test_progress_lines(demo_run: tuple[Path, str]) -> None:
    _, printed = demo_run
    assert "[1/1] activations:" in printed and "[1/1] activations done in" in printed


def test_output_bound_step_encloses_samples_and_beats_interval_propagation(
    tmp_path: Path,
) -> None:
    import json

    with contextlib.redirect_stdout(io.StringIO()):
        demo.main(["--out", str(tmp_path), "--only", "output-bound"])
    r = json.loads((tmp_path / "output_bound.json").read_text())
    (c_lo, c_hi), (s_lo, s_hi), (i_lo, i_hi) = (
        r["certified"], r["sampled"], r["interval_bound_propagation"])
    assert c_lo <= s_lo and s_hi <= c_hi  # a proof may never exclude a real output
    assert i_lo < c_lo and c_hi < i_hi  # and it is tighter than interval propagation
    assert c_hi - c_lo < 1.01 * (s_hi - s_lo)  # nearly exact (Rtanh is encoded exactly)
    assert (tmp_path / "output_bound.png").stat().st_size > 10_000
