import os

import pytest
import torch
from hypothesis import settings

# CI runs the property tests on a fixed sequence of examples, so that a red run can be
# reproduced; a developer's run explores new ones (and hypothesis keeps its failures).
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def single_thread():
    """Run on one intra-op thread: these tests use small tensors, where threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
