"""The study's use of :mod:`occluders.robustness`: samples, the occluded test set, tables and plots.

Every call of the library's robustness API in this example goes through this module.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from occluders import robustness as ev
from occluders.robustness.plots import plot_degree_curves, plot_transfer_matrix

from .data import PoseSet, mpjpe_error

Table = ev.Table
Matrix = ev.Matrix
DEFAULT_DEGREES = ev.DEFAULT_DEGREES
FIG5_DEGREES = (0.1, 0.2, 0.3, 0.4, 0.5)
"""Degrees pooled in the paper's Fig. 5 (10-50 %)."""


def samples(data: PoseSet) -> list[ev.Sample]:
    """Return ``data`` as samples for the evaluation.

    Keypoints are the projected joints (for the occluded/visible split); the target is
    ``(joints, K)``, which :func:`data.mpjpe_error` uses.
    """
    return [
        ev.Sample(data.images[i], tuple(int(v) for v in data.boxes[i]), data.keypoints[i],
                  (data.joints[i], data.K[i]))
        for i in range(len(data))
    ]  # fmt: skip


def test_kinds(bank: str | Path | None, kinds: Sequence[str] | None = None) -> list[tuple]:
    """``(label, occluder)`` test kinds: the geometric kinds, plus objects from the bank's
    **test** split when ``bank`` is given (or the named ``kinds``)."""
    if kinds is None:
        kinds = [*ev.GEOMETRIC_KINDS, *(["objects"] if bank is not None else [])]
    return ev.resolve_kinds(list(kinds), bank=None if bank is None else str(bank))


def evaluate(
    predict: Callable[[list[np.ndarray]], np.ndarray],
    data: PoseSet,
    kinds: Sequence[tuple],
    degrees: Sequence[float] = DEFAULT_DEGREES,
    *,
    seed: int,
    progress: bool = False,
    desc: str = "eval",
) -> ev.Table:
    """MPJPE (mm) of ``predict`` on ``data`` occluded by each kind at each degree."""
    return ev.evaluate(
        predict, samples(data), mpjpe_error, kinds=dict(kinds), degrees=degrees, seed=seed,
        batch_size=256, progress=progress, desc=desc,
    )  # fmt: skip


def occlude(image: np.ndarray, bbox: tuple, occluder: object, degree: float, seed: int,
            index: int, label: str) -> np.ndarray:  # fmt: skip
    """Occlude one test image the way the evaluation does (same per-case seed)."""
    rng = np.random.default_rng(ev.case_seed(seed, index, label))
    return occluder(image, bbox, degree=degree, rng=rng).image


def transfer_matrix(
    tables: Mapping[str, ev.Table], degrees: Sequence[float] = FIG5_DEGREES
) -> ev.Matrix:
    """Training kind x test kind, mean MPJPE over ``degrees`` (the paper's Fig. 5)."""
    return ev.transfer_matrix(tables, degrees=degrees)


def clean_errors(table: ev.Table, n: int) -> np.ndarray:
    """Per-sample MPJPE (mm) of the unoccluded images in ``table`` (``n`` samples)."""
    out = np.full(n, np.nan)
    for case in table.cases:
        if case.requested == 0.0:
            out[case.sample] = case.error
    return out


def load_table(path: str | Path) -> ev.Table:
    """Read a table written with ``Table.to_csv``."""
    return ev.Table.from_csv(path)


__all__ = [
    "DEFAULT_DEGREES",
    "FIG5_DEGREES",
    "Matrix",
    "Table",
    "clean_errors",
    "evaluate",
    "load_table",
    "occlude",
    "plot_degree_curves",
    "plot_transfer_matrix",
    "samples",
    "test_kinds",
    "transfer_matrix",
]
