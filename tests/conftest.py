"""Shared test settings: offline albumentations, a hypothesis profile, common fixtures."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

# Deterministic and bounded: CI must not depend on luck or on a local example database.
settings.register_profile(
    "ci",
    max_examples=60,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# The examples' tests and the kill loops have their own run (pyproject.toml's addopts):
# `pytest -m "examples or kills"`.
_EXAMPLES = ("test_pose3d_", "test_synthetic_pose")
_KILLS = (
    "test_bank_kills.py::",
    "test_robustness_hostile.py::test_cli_killed_at_every_install_step",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        name = item.nodeid.rpartition("/")[2]
        if name.startswith(_EXAMPLES):
            item.add_marker(pytest.mark.examples)
        if name.startswith(_KILLS):
            item.add_marker(pytest.mark.kills)


@pytest.fixture
def photo() -> np.ndarray:
    """A 256x256 RGB uint8 image whose pixels are never 0 (so black fill is visible)."""
    rng = np.random.default_rng(1234)
    return rng.integers(1, 256, (256, 256, 3), dtype=np.uint8)


@pytest.fixture
def one_torch_thread():
    """Run the test with torch on one thread, as small batches run fastest.

    (A shared CI machine is not slowed down either.) The thread count is restored after it.
    """
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
