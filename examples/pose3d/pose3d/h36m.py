"""Human3.6M as users download it: file layout, pose files, protocol, frame selection.

The official release, per subject, after extracting its archives::

    ROOT/S9/Videos/{sequence}.{camera}.mp4              50 fps, e.g. "Directions 1.54138969.mp4"
    ROOT/S9/MyPoseFeatures/D3_Positions/{sequence}.cdf  world joints, 'Pose' (1, N, 32 x 3), mm

plus the camera calibration: ``metadata.xml`` from the release code or the widely used
``camera-parameters.json`` (:func:`pose3d.cameras.read_cameras`).

Protocol (the paper's): train on S1, S5, S6, S7, S8; test on S9, S11; every 64th frame for
testing; training frames adaptively subsampled (a frame is kept when some joint moved at least
30 mm since the last kept frame); the 17-joint subset; all four cameras; the corrupt S11
"Directions" video of camera 54138969 skipped.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .cameras import CAMERA_IDS

TRAIN_SUBJECTS = ("S1", "S5", "S6", "S7", "S8")
TEST_SUBJECTS = ("S9", "S11")
ACTIONS = (
    "Directions", "Discussion", "Eating", "Greeting", "Phoning", "Posing", "Purchases",
    "Sitting", "SittingDown", "Smoking", "Photo", "Waiting", "Walking", "WalkDog",
    "WalkTogether",
)  # fmt: skip
"""The 15 actions, in the order of the usual result tables."""

ACTION_ALIASES = {"TakingPhoto": "Photo", "WalkingDog": "WalkDog"}
"""File-name spellings of actions that differ between subjects."""

CORRUPT_VIDEOS = frozenset({("S11", "Directions", "54138969")})
"""``(subject, sequence, camera)`` videos skipped because the release's file is corrupt."""

TEST_FRAME_STEP = 64
TRAIN_MOTION_MM = 30.0


def action_of(sequence: str) -> str:
    """Return the action of a sequence name: ``"Directions 1"`` -> ``"Directions"``.

    Sub-actions differ by a suffix after a space; ``TakingPhoto`` and ``WalkingDog`` are the
    same actions as ``Photo`` and ``WalkDog``.

    Raises
    ------
    ValueError
        If the name is not one of the 15 actions.
    """
    head = sequence.split(" ")[0]
    action = ACTION_ALIASES.get(head, head)
    if action not in ACTIONS:
        raise ValueError(f"unknown Human3.6M action in sequence name {sequence!r}")
    return action


def read_d3_positions(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a ``D3_Positions`` CDF file: world joints ``(N, 32, 3)`` float64, in mm.

    Needs ``cdflib`` (``pip install cdflib``).
    """
    try:
        import cdflib
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError("reading Human3.6M's .cdf files needs cdflib: pip install cdflib") from e
    pose = np.asarray(cdflib.CDF(str(path)).varget("Pose"), dtype=np.float64)
    if pose.size % 96:
        raise ValueError(f"{path}: 'Pose' has {pose.size} values, not a multiple of 32 x 3")
    return pose.reshape(-1, 32, 3)


def adaptive_subsample(poses: np.ndarray, threshold_mm: float = TRAIN_MOTION_MM) -> np.ndarray:
    """Indices of the frames to keep: the first, then each one where a joint moved enough.

    Parameters
    ----------
    poses : numpy.ndarray
        ``(N, J, 3)`` joint positions (mm) of consecutive frames.
    threshold_mm : float
        A frame is kept when at least one joint is at least this far from its position in the
        last kept frame.

    Returns
    -------
    numpy.ndarray
        Increasing int64 frame indices.
    """
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[-1] != 3:
        raise ValueError(f"poses must have shape (N, J, 3); got {poses.shape}")
    if threshold_mm < 0:
        raise ValueError(f"threshold_mm must be >= 0; got {threshold_mm}")
    kept: list[int] = []
    last = None
    for i, pose in enumerate(poses):
        if last is None or np.max(np.linalg.norm(pose - last, axis=-1)) >= threshold_mm:
            kept.append(i)
            last = pose
    return np.asarray(kept, np.int64)


def select_test_frames(n_frames: int, step: int = TEST_FRAME_STEP) -> np.ndarray:
    """Indices of the test frames of a sequence: ``0, step, 2 * step, ...``."""
    return np.arange(0, n_frames, step, dtype=np.int64)


@dataclass(frozen=True)
class Video:
    """One video of the release and the pose file it belongs to.

    Attributes
    ----------
    subject : str
        ``"S1"``, ...
    sequence : str
        File stem of the sequence, e.g. ``"Directions 1"``.
    camera : str
        Camera id, e.g. ``"54138969"``.
    video : Path
        ``ROOT/S*/Videos/{sequence}.{camera}.mp4``.
    poses : Path
        ``ROOT/S*/MyPoseFeatures/D3_Positions/{sequence}.cdf``.
    """

    subject: str
    sequence: str
    camera: str
    video: Path
    poses: Path

    @property
    def action(self) -> str:
        """The action (sub-actions merged)."""
        return action_of(self.sequence)

    @property
    def key(self) -> str:
        """A file-name-safe unique name: ``"S9/Directions 1.54138969"``."""
        return f"{self.subject}/{self.sequence}.{self.camera}"


def list_videos(
    root: str | os.PathLike[str],
    subjects: Iterable[str] = TRAIN_SUBJECTS + TEST_SUBJECTS,
    cameras: Sequence[str] = CAMERA_IDS,
) -> tuple[list[Video], list[str]]:
    """Find the videos of the release under ``root``, by their pose files.

    Returns
    -------
    (list of Video, list of str)
        The videos, sorted, and notes about what was skipped (corrupt or missing videos).

    Raises
    ------
    FileNotFoundError
        If a subject has no ``MyPoseFeatures/D3_Positions`` folder.
    """
    root = Path(root)
    videos, notes = [], []
    for subject in subjects:
        pose_dir = root / subject / "MyPoseFeatures" / "D3_Positions"
        if not pose_dir.is_dir():
            raise FileNotFoundError(f"{pose_dir} not found: extract the subject's pose archive")
        for cdf in sorted(pose_dir.glob("*.cdf")):
            sequence = cdf.stem
            if sequence.startswith("_"):  # "_ALL" concatenations, not part of the protocol
                continue
            action_of(sequence)  # validates the name
            for camera in cameras:
                path = root / subject / "Videos" / f"{sequence}.{camera}.mp4"
                if (subject, sequence, camera) in CORRUPT_VIDEOS:
                    notes.append(f"skipped {path.name} of {subject}: known corrupt video")
                elif not path.is_file():
                    notes.append(f"missing {subject}/Videos/{path.name}")
                else:
                    videos.append(Video(subject, sequence, camera, path, cdf))
    return videos, notes
