"""The prepared data set: what ``prepare.py`` writes and what training and evaluation read.

Layout of a prepared directory::

    OUT/settings.json                 options of the run (written first; a resumed run must match)
    OUT/images/S9/Directions 1.54138969/000064.jpg   one JPEG per example (see below)
    OUT/parts/S9/Directions 1.54138969.npz           one per finished video (resume markers)
    OUT/annotations.npz               all examples, written last: its presence means complete
    OUT/report.json                   counts per split and subject, skipped or short videos

Each image is a *context crop* of the original frame: the square around the person box centre
whose side is ``context`` (1.6) times the box's larger side, resized (never enlarged) so the box's
larger side is at most ``box_pixels`` (256) pixels; pixels outside the frame are black. This is
a crop and a scaling of the original image, so the original camera model holds with adjusted
intrinsics (:meth:`pose3d.cameras.Camera.scaled`), lens distortion included, and the virtual-
camera crops of :mod:`pose3d.crops` are computed from it exactly as from the full frame, at a
fraction of the disk space and decoding time.

``annotations.npz`` holds one entry per example (N of them), no pickles:

=============  ==============  ==========================================================
array          shape, dtype    meaning
=============  ==============  ==========================================================
image          (N,) str        image path relative to OUT
subject        (N,) str        ``"S1"`` ... ``"S11"``
sequence       (N,) str        file stem, e.g. ``"Directions 1"``
action         (N,) str        one of :data:`pose3d.h36m.ACTIONS`
camera         (N,) str        camera id, e.g. ``"54138969"``
frame          (N,) int32      0-based frame index in the video
split          (N,) str        ``"train"`` or ``"test"``
joints         (N, 17, 3) f32  world coordinates of the 17 joints (mm), pelvis first
R              (N, 3, 3) f64   world-to-camera rotation
t              (N, 3) f64      optical centre in world coordinates (mm)
K              (N, 3, 3) f64   intrinsics of the stored image (pixels, centres at +0.5)
dist           (N, 5) f64      distortion (k1, k2, p1, p2, k3), OpenCV's model
box            (N, 4) f32      person box (x0, y0, x1, y1) in stored-image pixels
=============  ==============  ==========================================================
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm.auto import tqdm

from occluders.atomic import atomic_path

from .cameras import Camera, CameraTable, read_cameras
from .crops import DEFAULT_PAD_MM, person_box
from .h36m import (
    TEST_FRAME_STEP,
    TEST_SUBJECTS,
    TRAIN_MOTION_MM,
    TRAIN_SUBJECTS,
    Video,
    adaptive_subsample,
    list_videos,
    read_d3_positions,
    select_test_frames,
)
from .skeleton import select_joints

FORMAT_VERSION = 1
ANNOTATIONS = "annotations.npz"
SETTINGS = "settings.json"
REPORT = "report.json"
FIELDS = (
    "image", "subject", "sequence", "action", "camera", "frame", "split", "joints", "R", "t", "K",
    "dist", "box",
)  # fmt: skip


@dataclass(frozen=True)
class PrepareOptions:
    """Settings of a ``prepare`` run (stored in ``settings.json``).

    Attributes
    ----------
    train_subjects, test_subjects : tuple of str
        Which subjects go to which split.
    test_step : int
        Every ``test_step``-th frame of a test video is kept (64).
    train_motion_mm : float
        Adaptive subsampling threshold for training videos (30 mm).
    context : float
        Side of the stored square relative to the person box's larger side (room for the
        training augmentation's zoom-out, shift and rotation).
    box_pixels : int
        The box's larger side is downscaled to at most this many pixels in the stored image.
    jpeg_quality : int
        JPEG quality, 1..100.
    pad_mm : float
        Margin around each joint for the person box (:func:`pose3d.crops.person_box`).
    """

    train_subjects: tuple[str, ...] = TRAIN_SUBJECTS
    test_subjects: tuple[str, ...] = TEST_SUBJECTS
    test_step: int = TEST_FRAME_STEP
    train_motion_mm: float = TRAIN_MOTION_MM
    context: float = 1.6
    box_pixels: int = 256
    jpeg_quality: int = 95
    pad_mm: float = DEFAULT_PAD_MM
    version: int = field(default=FORMAT_VERSION)

    def __post_init__(self) -> None:
        object.__setattr__(self, "train_subjects", tuple(self.train_subjects))
        object.__setattr__(self, "test_subjects", tuple(self.test_subjects))
        if set(self.train_subjects) & set(self.test_subjects):
            raise ValueError("a subject cannot be in both the train and the test split")
        if self.test_step < 1:
            raise ValueError(f"test_step must be >= 1; got {self.test_step}")
        if self.context < 1:
            raise ValueError(f"context must be >= 1; got {self.context}")
        if self.box_pixels < 8:
            raise ValueError(f"box_pixels must be >= 8; got {self.box_pixels}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100; got {self.jpeg_quality}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready settings."""
        d = asdict(self)
        d["train_subjects"] = list(self.train_subjects)
        d["test_subjects"] = list(self.test_subjects)
        return d


def _camera_arrays(camera: Camera) -> tuple[np.ndarray, ...]:
    return camera.R, camera.t, camera.K, camera.dist


def context_crop(
    frame: np.ndarray, camera: Camera, box: np.ndarray, context: float, box_pixels: int
) -> tuple[np.ndarray, Camera, np.ndarray]:
    """Cut the stored image around ``box`` from ``frame``; see the module docstring.

    Returns
    -------
    (numpy.ndarray, Camera, numpy.ndarray)
        The image, its camera and the box in its pixels.
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    larger = max(x1 - x0, y1 - y0)
    side = max(1, math.ceil(context * larger))
    ox = math.floor((x0 + x1) / 2 - side / 2)
    oy = math.floor((y0 + y1) / 2 - side / 2)
    h, w = frame.shape[:2]
    region = np.zeros((side, side, *frame.shape[2:]), frame.dtype)
    sx0, sy0, sx1, sy1 = max(ox, 0), max(oy, 0), min(ox + side, w), min(oy + side, h)
    if sx1 > sx0 and sy1 > sy0:
        region[sy0 - oy : sy1 - oy, sx0 - ox : sx1 - ox] = frame[sy0:sy1, sx0:sx1]
    out_side = max(1, min(side, round(side * box_pixels / larger)))
    if out_side != side:
        region = cv2.resize(region, (out_side, out_side), interpolation=cv2.INTER_AREA)
    scale = out_side / side
    stored = camera.scaled(scale, (ox, oy))
    new_box = (np.asarray(box, np.float64) - [ox, oy, ox, oy]) * scale
    return region, stored, new_box


def _write_jpeg(path: Path, image_bgr: np.ndarray, quality: int) -> None:
    ok, data = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise OSError(f"could not encode {path}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.tobytes())


@dataclass(frozen=True)
class _Job:
    video: Video
    split: str
    frames: np.ndarray  # wanted frame indices
    joints: np.ndarray  # (len(frames), 17, 3) world mm
    camera: Camera
    out: Path
    options: PrepareOptions


def _run_job(job: _Job) -> tuple[str, int, list[str]]:
    """Extract one video's frames; write its images and part file. Returns key, count, notes."""
    cv2.setNumThreads(1)
    v, opt = job.video, job.options
    cap = cv2.VideoCapture(str(v.video))
    if not cap.isOpened():
        raise OSError(f"cannot open video {v.video}")
    image_dir = job.out / "images" / v.subject / f"{v.sequence}.{v.camera}"
    image_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list] = {k: [] for k in FIELDS}
    want = {int(f): k for k, f in enumerate(job.frames)}
    last = int(job.frames[-1]) if len(job.frames) else -1
    index = 0
    try:
        while index <= last and cap.grab():
            k = want.get(index)
            if k is not None:
                ok, frame = cap.retrieve()
                if not ok:
                    break
                world = job.joints[k]
                box = person_box(job.camera.world_to_camera(world), job.camera, opt.pad_mm)
                image, cam, new_box = context_crop(
                    frame, job.camera, box, opt.context, opt.box_pixels
                )
                rel = f"images/{v.subject}/{v.sequence}.{v.camera}/{index:06d}.jpg"
                _write_jpeg(job.out / rel, image, opt.jpeg_quality)
                R, t, K, dist = _camera_arrays(cam)
                values = (
                    rel,
                    v.subject,
                    v.sequence,
                    v.action,
                    v.camera,
                    index,
                    job.split,
                    world,
                    R,
                    t,
                    K,
                    dist,
                    new_box,
                )
                for name, value in zip(FIELDS, values, strict=True):
                    rows[name].append(value)
            index += 1
    finally:
        cap.release()
    notes = []
    if len(rows["image"]) < len(job.frames):
        notes.append(
            f"{v.key}: video ended after {index} frames; kept {len(rows['image'])} of "
            f"{len(job.frames)} wanted frames"
        )
    part = _part_path(job.out, v)
    part.parent.mkdir(parents=True, exist_ok=True)
    _save_npz(part, _as_arrays(rows), compressed=False)
    return v.key, len(rows["image"]), notes


def _as_arrays(rows: dict[str, list]) -> dict[str, np.ndarray]:
    n = len(rows["image"])
    dtypes = {
        "frame": np.int32,
        "joints": np.float32,
        "box": np.float32,
        "R": np.float64,
        "t": np.float64,
        "K": np.float64,
        "dist": np.float64,
    }
    shapes = {"joints": (17, 3), "R": (3, 3), "t": (3,), "K": (3, 3), "dist": (5,), "box": (4,)}
    out = {}
    for name in FIELDS:
        if name in dtypes:
            out[name] = np.asarray(rows[name], dtypes[name]).reshape(n, *shapes.get(name, ()))
        else:
            out[name] = np.asarray(rows[name], dtype=np.str_).reshape(n)
    return out


def _part_path(out: Path, video: Video) -> Path:
    return out / "parts" / video.subject / f"{video.sequence}.{video.camera}.npz"


def _save_npz(path: Path, arrays: dict[str, np.ndarray], compressed: bool = True) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _check_settings(out: Path, options: PrepareOptions, overwrite: bool) -> None:
    path = out / SETTINGS
    wanted = options.as_dict()
    if path.exists():
        have = json.loads(path.read_text(encoding="utf-8"))
        if have != wanted:
            if not overwrite:
                raise ValueError(
                    f"{out} was prepared with other settings ({path}); pass --overwrite to start "
                    "again, or choose another output directory"
                )
            for sub in ("images", "parts"):
                shutil.rmtree(out / sub, ignore_errors=True)
            (out / ANNOTATIONS).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(wanted, indent=2) + "\n", encoding="utf-8")


def prepare(
    root: str | os.PathLike[str],
    cameras: str | os.PathLike[str] | CameraTable,
    out: str | os.PathLike[str],
    options: PrepareOptions | None = None,
    *,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Extract the protocol's frames of the release under ``root`` into ``out``.

    Resumable: videos whose part file exists are not processed again; ``annotations.npz`` is
    written (atomically) only when every video is done.

    Parameters
    ----------
    root : path
        Folder holding ``S1``, ``S5``, ... as extracted from the release.
    cameras : path or dict
        ``metadata.xml``, a camera-parameters JSON, or a table from
        :func:`pose3d.cameras.read_cameras`.
    out : path
        Output directory.
    options : PrepareOptions, optional
    workers : int
        Videos processed in parallel (processes).
    overwrite : bool
        Start again if ``out`` holds a run with other settings.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        The report (also written to ``report.json``).
    """
    options = options or PrepareOptions()
    out = Path(out)
    table = cameras if isinstance(cameras, dict) else read_cameras(cameras)
    _check_settings(out, options, overwrite)
    subjects = options.train_subjects + options.test_subjects
    videos, notes = list_videos(root, subjects)
    jobs: list[_Job] = []
    done: list[Video] = []
    poses_cache: dict[Path, tuple[np.ndarray, np.ndarray]] = {}
    for v in videos:
        if (v.subject, v.camera) not in table:
            raise ValueError(f"the camera file has no camera {v.camera} for subject {v.subject}")
        if _part_path(out, v).exists():
            done.append(v)
            continue
        if v.poses not in poses_cache:
            world = select_joints(read_d3_positions(v.poses))
            if v.subject in options.test_subjects:
                frames = select_test_frames(len(world), options.test_step)
            else:
                frames = adaptive_subsample(world, options.train_motion_mm)
            poses_cache[v.poses] = frames, world[frames]
        frames, joints = poses_cache[v.poses]
        split = "test" if v.subject in options.test_subjects else "train"
        jobs.append(_Job(v, split, frames, joints, table[(v.subject, v.camera)], out, options))
    bar = tqdm(
        total=len(videos), initial=len(done), desc="prepare", unit="video", disable=not progress
    )
    frames_done = 0
    with bar:
        if workers > 1 and len(jobs) > 1:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for _key, n, job_notes in pool.imap_unordered(_run_job, jobs):
                    frames_done += n
                    notes += job_notes
                    bar.update()
                    bar.set_postfix(frames=frames_done)
        else:
            for job in jobs:
                _key, n, job_notes = _run_job(job)
                frames_done += n
                notes += job_notes
                bar.update()
                bar.set_postfix(frames=frames_done)
    parts = [_load_npz(_part_path(out, v)) for v in videos]
    merged = {
        name: np.concatenate([p[name] for p in parts]) if parts else np.zeros(0) for name in FIELDS
    }
    if parts:
        for name in ("image", "subject", "sequence", "action", "camera", "split"):
            merged[name] = merged[name].astype(np.str_)
    report = {
        "examples": len(merged["image"]),
        "videos": len(videos),
        "per_split": _counts(merged["split"]) if parts else {},
        "per_subject": _counts(merged["subject"]) if parts else {},
        "notes": sorted(notes),
    }
    with atomic_path(out / REPORT) as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _save_npz(out / ANNOTATIONS, merged)
    return report


def _counts(values: np.ndarray) -> dict[str, int]:
    names, counts = np.unique(values, return_counts=True)
    return {str(n): int(c) for n, c in zip(names, counts, strict=True)}


class Annotations:
    """The examples of a prepared directory (all, or a selection).

    Parameters
    ----------
    directory : path
        A directory written by :func:`prepare`.
    split : {"train", "test"}, optional
        Keep only this split.
    subjects : iterable of str, optional
        Keep only these subjects.

    Raises
    ------
    FileNotFoundError
        If the directory has no ``annotations.npz`` (not prepared, or interrupted: rerun
        ``prepare.py``, it resumes).
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        split: str | None = None,
        subjects: Iterable[str] | None = None,
    ) -> None:
        self.root = Path(directory)
        path = self.root / ANNOTATIONS
        if not path.exists():
            raise FileNotFoundError(
                f"{path} not found: run prepare.py first (an interrupted run resumes)"
            )
        arrays = _load_npz(path)
        keep = np.ones(len(arrays["image"]), bool)
        if split is not None:
            if split not in ("train", "test"):
                raise ValueError(f"split must be 'train', 'test' or None; got {split!r}")
            keep &= arrays["split"] == split
        if subjects is not None:
            keep &= np.isin(arrays["subject"], list(subjects))
        self.arrays = {k: v[keep] for k, v in arrays.items()}

    def __len__(self) -> int:
        return len(self.arrays["image"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    def subset(self, indices: Sequence[int] | np.ndarray) -> Annotations:
        """Return a view of the given examples."""
        view = object.__new__(Annotations)
        view.root = self.root
        view.arrays = {k: v[np.asarray(indices, np.int64)] for k, v in self.arrays.items()}
        return view

    def camera(self, i: int) -> Camera:
        """The camera of example ``i``'s stored image."""
        a = self.arrays
        return Camera(a["R"][i], a["t"][i], a["K"][i], a["dist"][i])

    def image(self, i: int) -> np.ndarray:
        """Example ``i``'s stored image, RGB uint8."""
        path = self.root / str(self.arrays["image"][i])
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot read image {path}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
