"""Training tests run torch on one thread: on 2 busy cores, OpenMP spin-waits cost 5–10×."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Sets torch to one intra-op thread for each test and restores it after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
