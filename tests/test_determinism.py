"""The suite's verdict is the same on every checkout (issue: tests that cannot flake): the
property tests draw fixed examples with no database; `make fuzz` draws fresh ones from a
printed seed."""

import re
import subprocess
from pathlib import Path

from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_profile_is_derandomized_without_a_database():
    assert settings.default.derandomize is True
    assert settings.default.database is None


def test_make_fuzz_prints_the_seed_it_passes_to_hypothesis():
    out = subprocess.run(["make", "-n", "fuzz", "VENV=/nonexistent", "SEED=1234"], cwd=ROOT,
                         capture_output=True, text=True, check=False).stdout
    assert "hypothesis seed 1234" in out
    assert "--hypothesis-profile=fuzz --hypothesis-seed=1234" in out
    fresh = subprocess.run(["make", "-n", "fuzz", "VENV=/nonexistent"], cwd=ROOT,
                           capture_output=True, text=True, check=False).stdout
    seeds = set(re.findall(r"seed[= ](\d+)", fresh))
    assert len(seeds) == 1, fresh  # the seed printed is the seed used
