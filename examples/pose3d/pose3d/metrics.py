"""MPJPE and the per-action table of Human3.6M results.

MPJPE here is protocol #1: subtract the root (pelvis) from prediction and ground truth, take each
joint's Euclidean distance (mm) and average over all 17 joints, the root included (its error is
0), with no Procrustes alignment. Two overall averages are in use, and both are reported:

* the mean over all test poses (Sárándi et al.'s code, Integral regression, 3DMPPE);
* the mean of the 15 per-action means (VideoPose3D's "action-wise average").

They differ when actions have different numbers of test poses.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occluders.atomic import atomic_path

from .h36m import ACTIONS
from .skeleton import ROOT

SHORT_NAMES = {
    "Directions": "Dir", "Discussion": "Disc", "Eating": "Eat", "Greeting": "Greet",
    "Phoning": "Phone", "Posing": "Pose", "Purchases": "Purch", "Sitting": "Sit",
    "SittingDown": "SitD", "Smoking": "Smoke", "Photo": "Photo", "Waiting": "Wait",
    "Walking": "Walk", "WalkDog": "WalkD", "WalkTogether": "WalkT",
}  # fmt: skip


def mpjpe_per_joint(pred: np.ndarray, true: np.ndarray, root: int = ROOT) -> np.ndarray:
    """Root-aligned per-joint position errors.

    Parameters
    ----------
    pred, true : numpy.ndarray
        ``(..., J, 3)`` joint positions (mm), in the same frame.
    root : int
        Root joint index.

    Returns
    -------
    numpy.ndarray
        ``(..., J)`` float64 distances (mm); the root's column is 0.
    """
    pred = np.asarray(pred, np.float64)
    true = np.asarray(true, np.float64)
    if pred.shape != true.shape or pred.shape[-1] != 3:
        raise ValueError(
            f"pred and true must have the same shape (..., J, 3); got {pred.shape} and {true.shape}"
        )
    pred = pred - pred[..., root : root + 1, :]
    true = true - true[..., root : root + 1, :]
    return np.linalg.norm(pred - true, axis=-1)


def mpjpe(pred: np.ndarray, true: np.ndarray, root: int = ROOT) -> np.ndarray:
    """Per-pose MPJPE (mm): :func:`mpjpe_per_joint` averaged over all joints, root included."""
    return mpjpe_per_joint(pred, true, root).mean(-1)


@dataclass(frozen=True)
class ActionTable:
    """MPJPE per action and overall.

    Attributes
    ----------
    actions : tuple of str
        Actions present, in :data:`pose3d.h36m.ACTIONS` order.
    means : tuple of float
        Mean MPJPE per action (mm).
    counts : tuple of int
        Test poses per action.
    mean_all : float
        Mean over all test poses.
    mean_of_actions : float
        Mean of the per-action means.
    """

    actions: tuple[str, ...]
    means: tuple[float, ...]
    counts: tuple[int, ...]
    mean_all: float
    mean_of_actions: float

    def as_dict(self) -> dict[str, float]:
        """``{action: mean, "mean_all": ..., "mean_of_actions": ...}``."""
        out = dict(zip(self.actions, self.means, strict=True))
        out["mean_all"] = self.mean_all
        out["mean_of_actions"] = self.mean_of_actions
        return out


def action_table(errors: np.ndarray, actions: Sequence[str]) -> ActionTable:
    """Group per-pose errors by action.

    Parameters
    ----------
    errors : numpy.ndarray
        ``(N,)`` per-pose MPJPE (mm).
    actions : sequence of str
        ``(N,)`` action of each pose (one of :data:`pose3d.h36m.ACTIONS`).
    """
    errors = np.asarray(errors, np.float64)
    actions = np.asarray(actions, dtype=np.str_)
    if errors.shape != actions.shape or errors.ndim != 1 or errors.size == 0:
        raise ValueError("errors and actions must be non-empty 1-D arrays of the same length")
    unknown = set(actions.tolist()) - set(ACTIONS)
    if unknown:
        raise ValueError(f"unknown actions {sorted(unknown)}; expected names from ACTIONS")
    present = tuple(a for a in ACTIONS if (actions == a).any())
    means = tuple(float(errors[actions == a].mean()) for a in present)
    counts = tuple(int((actions == a).sum()) for a in present)
    return ActionTable(present, means, counts, float(errors.mean()), float(np.mean(means)))


def format_table(rows: Mapping[str, ActionTable | Mapping[str, float]], precision: int = 1) -> str:
    """Text table in the shape of the paper's Table 1: one row per model, one column per action.

    ``rows`` maps a row label to an :class:`ActionTable` or to a dict ``{action: mm,
    "mean_all": mm, "mean_of_actions": mm}`` (missing entries print as ``-``). The last two
    columns are the mean over all poses ("Avg") and the mean of the action means ("AvgA").
    """
    columns = [*ACTIONS, "mean_all", "mean_of_actions"]
    heads = [SHORT_NAMES[a] for a in ACTIONS] + ["Avg", "AvgA"]
    width = max([len(label) for label in rows] + [5])
    lines = [f"{'':<{width}}" + "".join(f"{h:>7}" for h in heads)]
    for label, row in rows.items():
        values = row.as_dict() if isinstance(row, ActionTable) else dict(row)
        cells = []
        for c in columns:
            v = values.get(c)
            cells.append(f"{v:>7.{precision}f}" if v is not None else f"{'-':>7}")
        lines.append(f"{label:<{width}}" + "".join(cells))
    return "\n".join(lines)


def write_table_csv(path: str | os.PathLike[str], table: ActionTable) -> Path:
    """Write ``action, mpjpe_mm, poses`` rows plus the two averages, atomically."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["action", "mpjpe_mm", "poses"])
        for a, m, c in zip(table.actions, table.means, table.counts, strict=True):
            w.writerow([a, repr(m), c])
        w.writerow(["mean_all", repr(table.mean_all), sum(table.counts)])
        w.writerow(["mean_of_actions", repr(table.mean_of_actions), len(table.actions)])
    return path
