import pytest
import torch


@pytest.fixture
def one_thread():
    """One intra-op thread for tiny networks: they gain nothing from threads, and on a 2-core
    machine shared with other jobs OpenMP spin-waits make two threads several times slower.
    The previous setting is restored, so other tests keep theirs."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
