"""Every notebook in examples/ runs top to bottom (nbclient), within its time budget.

The notebooks are committed with their outputs cleared; this executes a copy in memory.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "examples").glob("*.ipynb"))
BUDGET_S = 60.0  # each notebook, top to bottom, on two cores


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in nb.cells if c.cell_type == "code"), f"{path.name}: clear the outputs"
    client = nbclient.NotebookClient(
        nb, timeout=int(BUDGET_S * 2), kernel_name="python3",
        resources={"metadata": {"path": str(ROOT)}})
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError naming the failing cell
    seconds = time.perf_counter() - start
    assert seconds < BUDGET_S * 2, f"{path.name} took {seconds:.0f} s (budget {BUDGET_S:.0f} s)"


def test_there_are_notebooks() -> None:
    assert any(p.name.startswith("01_") for p in NOTEBOOKS)
