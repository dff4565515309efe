"""Each learning test module runs torch on one thread, as the retraining worker does.

server/worker/process.py retrains with ``torch.set_num_threads(1)``: on tensors this
small a second intra-op thread buys nothing, and on shared cores torch's spinning pool
makes every step several times slower (bench/retrain.py measures both).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
