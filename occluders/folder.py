"""Your own objects: a folder of RGBA PNG cut-outs (alpha = opacity) into a segment bank.

Every ``*.png`` below the folder is one segment. Its class is the name of the first folder below
the root that holds it (``DIR/cat/a.png`` is a ``cat``); files directly in the root get a default
class. The cut-out is cropped to its non-transparent pixels; its alpha is kept as the opacity
(no soft border is added unless asked for).
"""

from __future__ import annotations

import functools
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .bank import (
    OPAQUE,
    BuildReport,
    Cut,
    SourceRules,
    TaskResult,
    available_cpus,
    build_bank,
    check_shard,
    cut_segment,
    open_image,
    soft_alpha,
    storable_names,
)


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
    try:
        rgba = _read_rgba(root / rel)
    except FileNotFoundError:
        res.problems.append((rel, "missing file"))
        return res
    except Exception as e:  # corrupt, truncated, or a decompression bomb
        res.problems.append(
            (rel, f"unreadable PNG: {e}" if not isinstance(e, ValueError) else str(e))
        )
        return res
    alpha = np.ascontiguousarray(rgba[..., 3])
    area = int(np.count_nonzero(alpha >= OPAQUE))
    if area < rules.min_area:
        res.skipped["smaller than min_area" if area else "no opaque pixel"] += 1
        return res
    options = rules.cut_options()
    if rules.border > 0:
        # A soft band inside the opaque shape's edge; the cut-out's own alpha stays where lower.
        soft = soft_alpha(alpha >= OPAQUE, rules.border, rules.border_opacity)
        alpha = np.where((soft > 0) & (soft < 255), np.minimum(alpha, soft), alpha)
    cut = cut_segment(rgba[..., :3], alpha, options, soften=False)
    if cut is None:
        res.skipped["no opaque pixel"] += 1
        return res
    out, box = cut
    parts = Path(rel).parts
    name = parts[0] if len(parts) > 1 else rules.class_name
    image_id = Path(rel).with_suffix("").as_posix()
    res.cuts.append(Cut(f"folder/{image_id}", image_id, -1, name, box, area, out))
    res.used = True
    return res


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
    if not root.is_dir():
        raise FileNotFoundError(f"folder {str(root)!r} does not exist")
    files = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.suffix.lower() == ".png" and p.is_file()
    )
    if not files:
        raise ValueError(f"no .png files below {str(root)!r}")
    files, unnamed = storable_names(files)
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
