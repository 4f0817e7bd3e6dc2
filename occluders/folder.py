"""Your own objects: a folder of RGBA PNG cut-outs (alpha = opacity) into a segment bank.

Every ``*.png`` below the folder is one segment. Its class is the name of the first folder below
the root that holds it (``DIR/cat/a.png`` is a ``cat``); files directly in the root get a default
class. The cut-out is cropped to its non-transparent pixels; its alpha is kept as the opacity
(no soft border is added unless asked for).
"""

from __future__ import annotations

import functools
import json
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bank import (
    OPAQUE,
    BuildReport,
    Cut,
    Skeleton,
    SourceRules,
    TaskResult,
    available_cpus,
    build_bank,
    check_shard,
    cut_keypoints,
    cut_segment,
    open_image,
    soft_alpha,
    storable_names,
)
from .bank.skeleton import as_skeleton, check_bank_keypoints


@dataclass(frozen=True)
class FolderRules(SourceRules):
    """How cut-outs become segments.

    Attributes
    ----------
    class_name : str
        Class of the PNGs directly in the root folder (default ``"object"``).
    min_area : int
        Smallest cut-out, in pixels with opacity >= 0.5 at full resolution (default 1).
    scale : float
        Storage scale (default 1: as given).
    border : int
        Soft-border erosion diameter in pixels added to the cut-out's own alpha (default 0).
    border_opacity : float
        Opacity of that border (default 0.75).
    """

    class_name: str = "object"
    min_area: int = 1
    scale: float = 1.0
    border: int = 0
    border_opacity: float = 0.75

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.class_name, str) or not self.class_name:
            raise ValueError(f"class_name must be a non-empty string; got {self.class_name!r}")


def _read_rgba(path: Path) -> np.ndarray:
    with open_image(path.read_bytes(), str(path)) as im:
        has_alpha = im.mode in ("RGBA", "LA", "PA") or "transparency" in im.info
        if not has_alpha:
            raise ValueError(f"has no alpha channel (mode {im.mode}); save it as RGBA")
        return np.asarray(im.convert("RGBA"))


def _cutout_task(root: Path, rules: FolderRules, rel: str) -> TaskResult:
    res = TaskResult()
    cut = _cut(root, rules, rel, res)
    if cut is not None:
        res.cuts.append(cut)
        res.used = True
    return res


def _cut(root: Path, rules: FolderRules, rel: str, res: TaskResult) -> Cut | None:
    """Return the segment of the cut-out ``rel``, or None with why recorded in ``res``."""
    try:
        rgba = _read_rgba(root / rel)
    except FileNotFoundError:
        res.problems.append((rel, "missing file"))
        return None
    except Exception as e:  # corrupt, truncated, or a decompression bomb
        res.problems.append(
            (rel, f"unreadable PNG: {e}" if not isinstance(e, ValueError) else str(e))
        )
        return None
    alpha = np.ascontiguousarray(rgba[..., 3])
    area = int(np.count_nonzero(alpha >= OPAQUE))
    if area < rules.min_area:
        res.skipped["smaller than min_area" if area else "no opaque pixel"] += 1
        return None
    options = rules.cut_options()
    if rules.border > 0:
        # A soft band inside the opaque shape's edge; the cut-out's own alpha stays where lower.
        soft = soft_alpha(alpha >= OPAQUE, rules.border, rules.border_opacity)
        alpha = np.where((soft > 0) & (soft < 255), np.minimum(alpha, soft), alpha)
    cut = cut_segment(rgba[..., :3], alpha, options, soften=False)
    if cut is None:
        res.skipped["no opaque pixel"] += 1
        return None
    out, box = cut
    parts = Path(rel).parts
    name = parts[0] if len(parts) > 1 else rules.class_name
    image_id = Path(rel).with_suffix("").as_posix()
    return Cut(f"folder/{image_id}", image_id, -1, name, box, area, out)


def _png_files(root: Path) -> list[str]:
    if not root.is_dir():
        raise FileNotFoundError(f"folder {str(root)!r} does not exist")
    files = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.suffix.lower() == ".png" and p.is_file()
    )
    if not files:
        raise ValueError(f"no .png files below {str(root)!r}")
    return files


def extract_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str],
    rules: FolderRules | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
    strict: bool = False,
    shard: tuple[int, int] | None = None,
) -> BuildReport:
    """Build a bank at ``out`` from the RGBA PNGs below ``folder`` (in path order).

    ``image_id`` is the file's path below ``folder`` without the suffix (its stem for files in
    the root), ``object_index`` is -1. With ``shard=(i, n)`` only every ``n``-th file in path
    order, from the ``i``-th, is read, into a shard bank that
    :func:`~occluders.bank.merge_banks` joins with the others.

    Raises
    ------
    FileNotFoundError
        If ``folder`` does not exist.
    ValueError
        If it holds no PNG file, or ``shard`` is not ``(i, n)`` with ``0 <= i < n``.
    """
    check_shard(shard)
    rules = rules or FolderRules()
    root = Path(folder)
    files, unnamed = storable_names(_png_files(root))
    return build_bank(
        out,
        "folder",
        files,
        functools.partial(_cutout_task, root, rules),
        options=asdict(rules),
        workers=available_cpus() if workers is None else workers,
        progress=progress,
        strict=strict,
        desc="reading cut-outs",
        problems=unnamed,
        shard=shard,
    )


MAX_KEYPOINTS_FILE_BYTES = 1 << 30
"""Largest keypoints file :func:`read_keypoints_file` reads."""


def read_keypoints_file(
    path: str | os.PathLike[str],
) -> tuple[Skeleton, dict[str, np.ndarray]]:
    """Read the keypoints of a folder of people cut-outs; return the skeleton and, per file, them.

    The file is JSON::

        {"skeleton": "coco",
         "keypoints": {"walker.png": [x1, y1, v1, ..., x17, y17, v17],
                       "crowd/runner.png": [[x1, y1, v1], ...]}}

    ``skeleton`` is a known name (``"coco"``) or ``{"name": ..., "joints": [names],
    "flip_pairs": [[i, j], ...]}``. Each cut-out, named by its path below the folder (``/``
    separated), has K keypoints, as COCO's flat list of ``3 * K`` numbers or K rows ``x, y,
    v``, in the PNG's own pixel coordinates (before any cropping; pixel ``(i, j)`` spans
    ``[i, i + 1) x [j, j + 1)``) with COCO's visibility (0 not labelled, 1 labelled but not
    visible, 2 visible).

    Returns
    -------
    (Skeleton, dict)
        The skeleton, and float64 (K, 3) keypoints per file name (NaN ``x, y`` where ``v`` is 0).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it is not such a JSON file; the message names the entry.
    """
    where = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_KEYPOINTS_FILE_BYTES + 1)
    except FileNotFoundError:
        raise FileNotFoundError(f"keypoints file {where!r} does not exist") from None
    if len(raw) > MAX_KEYPOINTS_FILE_BYTES:
        raise ValueError(
            f"keypoints file {where!r} is larger than {MAX_KEYPOINTS_FILE_BYTES} bytes"
        )
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ValueError(f"cannot parse the keypoints file {where!r} as JSON: {e}") from None
    if not isinstance(data, dict) or set(data) != {"skeleton", "keypoints"}:
        raise ValueError(
            f"keypoints file {where!r} must be a JSON object with exactly 'skeleton' and "
            "'keypoints'"
        )
    skeleton = as_skeleton(data["skeleton"], f"{where!r}: skeleton")
    entries = data["keypoints"]
    if not isinstance(entries, dict) or not entries:
        raise ValueError(
            f"{where!r}: 'keypoints' must be a non-empty object from cut-out paths to keypoints"
        )
    out = {}
    for name, value in entries.items():
        out[name] = check_bank_keypoints(value, len(skeleton), f"{where!r}: keypoints[{name!r}]")
    return skeleton, out


def _person_task(root: Path, rules: FolderRules, task: tuple[str, Sequence[Any]]) -> TaskResult:
    rel, keypoints = task
    res = TaskResult()
    cut = _cut(root, rules, rel, res)
    if cut is not None:
        cut.keypoints = cut_keypoints(np.asarray(keypoints, np.float64), cut.box, cut.rgba.shape)
        res.cuts.append(cut)
        res.used = True
    return res


def extract_folder_people(
    folder: str | os.PathLike[str],
    keypoints: str | os.PathLike[str],
    out: str | os.PathLike[str],
    rules: FolderRules | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
    strict: bool = False,
    shard: tuple[int, int] | None = None,
) -> BuildReport:
    """Build a people bank at ``out`` from RGBA cut-outs of people and their keypoints file.

    As :func:`extract_folder` (the same cropping, classes and ids; ``rules`` defaults to
    ``FolderRules(class_name="person")``), and each segment keeps its keypoints from
    ``keypoints`` (see :func:`read_keypoints_file`), carried into the stored segment's pixel
    coordinates. The bank records the file's skeleton. A PNG the file does not list is skipped
    by rule (``no keypoints``); a listed file that is not below ``folder`` is reported missing.

    Raises
    ------
    FileNotFoundError
        If ``folder`` or ``keypoints`` does not exist.
    ValueError
        If the folder holds no PNG file, the keypoints file is malformed (the message names
        the entry), or ``shard`` is not ``(i, n)`` with ``0 <= i < n``.
    """
    check_shard(shard)
    rules = rules or FolderRules(class_name="person")
    root = Path(folder)
    files = _png_files(root)
    skeleton, points = read_keypoints_file(keypoints)
    files, unnamed = storable_names(files)
    on_disk = set(files)
    problems = list(unnamed)
    problems += [(name, "listed in the keypoints file but missing") for name in sorted(points)
                 if name not in on_disk]  # fmt: skip
    skipped: Counter = Counter()
    tasks = []
    for rel in files:
        if rel in points:
            tasks.append((rel, points[rel].tolist()))  # JSON-ready: the shards' fingerprint
        else:
            skipped["no keypoints"] += 1
    return build_bank(
        out,
        "folder",
        tasks,
        functools.partial(_person_task, root, rules),
        options={**asdict(rules), "people": True},
        workers=available_cpus() if workers is None else workers,
        progress=progress,
        strict=strict,
        desc="reading people cut-outs",
        prefilter=skipped,
        problems=problems,
        shard=shard,
        skeleton=skeleton,
    )
