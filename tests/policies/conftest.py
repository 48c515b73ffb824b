"""Shared fixtures of the policy tests (helpers are in `_helpers.py`)."""

from pathlib import Path

import pytest
import torch

from tests.policies._helpers import write_tiny_dataset


@pytest.fixture(scope="session")
def tiny_dataset_root(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("ds") / "tiny_juicer", cameras=True)


@pytest.fixture(scope="session")
def state_only_dataset_root(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("ds") / "tiny_juicer_state", cameras=False)


@pytest.fixture(autouse=True)
def _few_threads():
    # The CI machine has 2 cores shared with other jobs; with 2 OpenMP threads and the other core busy, small
    # convolutions become ~100x slower (threads spin at barriers), so the policy tests use one thread.
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
