"""The README's ten-line example runs and proves a bound no sample exceeds."""

import re
from pathlib import Path

import torch

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_example_proves_an_upper_bound() -> None:
    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    torch.manual_seed(0)
    scope: dict = {}
    exec(compile(code, str(README), "exec"), scope)
    sol, model = scope["sol"], scope["model"]
    assert sol.status == "optimal" and sol.validated
    x = torch.rand(100_000, 2, dtype=torch.float64) * 2 - 1
    with torch.no_grad():
        assert model(x).max().item() <= sol.validated_bound
