"""The whole suite runs torch on one intra-op thread, as the retraining worker does.

server/worker/process.py retrains with ``torch.set_num_threads(1)`` and the paper bench's
workers do the same: on tensors this small a second intra-op thread buys nothing, and on
shared cores torch's spinning pool makes every step several times slower (bench/retrain.py
measures both; tests/core/learn went from 93 s to 11 s at load 9).
"""

from __future__ import annotations

import pytest
import torch


def pytest_configure(config: pytest.Config) -> None:
    torch.set_num_threads(1)
