"""What the benchmark scripts share: one thread, the same images, the same timing.

Import this module before numpy, OpenCV or albumentations: it pins BLAS and OpenMP to one thread
through the environment (which only works before those libraries load) and turns off
albumentations' update check.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import platform
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

cv2.setNumThreads(1)

SIDE = 256
"""Side of the benchmark crops, in pixels."""

BOX = (26, 26, 231, 231)
"""The person box of every benchmark: 205 px, 80% of each side, centred."""


def make_images(n: int, seed: int) -> list[np.ndarray]:
    """Smooth random colour images: 16x16 noise upsampled, so pixel values vary like a photo."""
    rng = np.random.default_rng(seed)
    return [
        cv2.resize(
            rng.integers(0, 256, (16, 16, 3), dtype=np.uint8),
            (SIDE, SIDE),
            interpolation=cv2.INTER_CUBIC,
        )
        for _ in range(n)
    ]


def time_passes(
    fn: Callable[[np.ndarray, int], object], images: list[np.ndarray], repeats: int
) -> tuple[float, float]:
    """Median and standard deviation of images/second of ``fn(image, index)`` over passes."""
    for i, im in enumerate(images[:20]):  # warm-up
        fn(im, i)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i, im in enumerate(images):
            fn(im, i)
        rates.append(len(images) / (time.perf_counter() - t0))
    return statistics.median(rates), statistics.pstdev(rates)


def time_interleaved(
    fns: dict[str, Callable[[np.ndarray, int], object]], images: list[np.ndarray], repeats: int
) -> dict[str, tuple[float, float]]:
    """Like :func:`time_passes` for several transforms, their passes taken in turn.

    Pass ``k`` of every transform runs before pass ``k + 1`` of any, so that a slow stretch of
    the machine weighs on all of them alike and their ratios move less between runs.
    """
    for fn in fns.values():
        for i, im in enumerate(images[:20]):  # warm-up
            fn(im, i)
    rates: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for i, im in enumerate(images):
                fn(im, i)
            rates[name].append(len(images) / (time.perf_counter() - t0))
    return {name: (statistics.median(r), statistics.pstdev(r)) for name, r in rates.items()}


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, to judge how busy the machine was."""
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def environment() -> str:
    """One line naming the machine and the versions a benchmark ran with."""
    import albumentations as A

    import occluders

    return (
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OpenCV {cv2.__version__}, albumentations {A.__version__}, "
        f"occluders {occluders.__version__}"
    )
