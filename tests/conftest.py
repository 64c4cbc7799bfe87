import pytest
import torch


@pytest.fixture
def single_thread():
    """Run on one intra-op thread: these tests use small tensors, where threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
