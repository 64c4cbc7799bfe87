"""Importing torch_ratnn must not pull in the certification stack."""

import subprocess
import sys
from pathlib import Path

HEAVY = ("cvxpy", "sympy", "matplotlib")


def test_import_does_not_load_heavy_packages():
    code = (
        "import sys, torch_ratnn, torch_ratnn.functional; "
        "torch_ratnn.Rtanh()(__import__('torch').ones(2)); "
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "", f"importing torch_ratnn loaded {result.stdout.strip()}"


def test_import_certify_loads_torch_only_on_use():
    code = ("import sys, certify; a = 'torch' in sys.modules; certify.export; "
            "print(a, 'torch' in sys.modules)")
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )
    assert result.stdout.split() == ["False", "True"], result.stdout
