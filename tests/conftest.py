import os

import pytest
import torch
from hypothesis import settings

# `make test` (and any plain pytest run) draws the same examples on every checkout: hypothesis
# derandomized, no example database, so that a verdict never depends on a machine's history.
# `make fuzz` selects "fuzz" (`--hypothesis-profile=fuzz --hypothesis-seed=N`): fresh draws
# from the printed seed and FUZZ_FACTOR times the examples of every property test.
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("fuzz", derandomize=False, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
FUZZ_FACTOR = int(os.environ.get("FUZZ_FACTOR", "5"))


def pytest_collection_modifyitems(config, items):
    """Under the fuzz profile, every property test runs randomized with FUZZ_FACTOR times its
    examples, whatever its own ``@settings`` fix (a test's settings override a profile's)."""
    profile = config.getoption("hypothesis_profile", None) or os.environ.get("HYPOTHESIS_PROFILE")
    if profile != "fuzz":
        return
    done = set()
    for item in items:
        test = getattr(item, "obj", None)
        own = getattr(test, "_hypothesis_internal_use_settings", None)
        if own is None or not hasattr(test, "hypothesis") or id(test) in done:
            continue
        done.add(id(test))
        test._hypothesis_internal_use_settings = settings(
            own, derandomize=False, database=None, max_examples=own.max_examples * FUZZ_FACTOR)


@pytest.fixture
def single_thread():
    """Run on one intra-op thread: these tests use small tensors, where threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
