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
