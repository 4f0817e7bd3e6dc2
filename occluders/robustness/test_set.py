"""The occluded test set on disk: images, masks and a manifest, for a model that runs elsewhere.

:func:`write_test_set` writes the cases of :func:`~occluders.robustness.occluded_test_set`;
:func:`read_manifest` reads the manifest back. Images are encoded on a pool of threads (PNG
encoding releases the GIL) at a fast zlib level, while the main thread draws the occlusions.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..atomic import atomic_path
from ..cli.args import progress_enabled
from ..core.aim import Aim
from .cases import (
    DEFAULT_DEGREES,
    Case,
    KindSpec,
    Sample,
    aimed_samples,
    as_samples,
    check_count,
    check_degrees,
    check_seed,
    occluded_test_set,
    resolve_kinds,
)
from .table import write_csv

MANIFEST = "manifest.csv"
"""File name of a written test set's manifest (written last: its presence means complete)."""

TEST_SET_INFO = "test_set.json"
"""File name of a written test set's settings (seed, degrees, kinds)."""

MANIFEST_COLUMNS = (
    "case", "sample", "kind", "target", "degree", "seed", "x0", "y0", "x1", "y1", "image", "mask",
    "repeat", "drawn",
)  # fmt: skip
"""Columns of :data:`MANIFEST`; ``target`` is the requested degree (:attr:`Case.requested`),
``image`` and ``mask`` are paths relative to the test set, ``repeat`` and ``drawn`` as in
:class:`~occluders.robustness.Case`. Manifests of earlier versions (without the last two) still
read."""

_OLD_MANIFEST_COLUMNS = MANIFEST_COLUMNS[:-2]

PNG_COMPRESSION = 1
"""zlib level of the written PNGs (0-9): lossless at any level; level 1 with the "sub" row
filter encodes several times faster than Pillow's default (level 6, adaptive filters), for
files about a quarter larger."""

_PNG_FILTER = (
    [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
    if hasattr(cv2, "IMWRITE_PNG_FILTER")
    else []
)


def write_png(path: Path, image: np.ndarray, compression: int = PNG_COMPRESSION) -> None:
    """Write a uint8 (H, W), (H, W, 1), (H, W, 3) RGB or (H, W, 4) RGBA image as PNG, atomically.

    Encoded with OpenCV (which releases the GIL, so threads encode in parallel).
    """
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2BGRA)
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, compression, *_PNG_FILTER])
    if not ok:  # pragma: no cover - OpenCV reports no reason
        raise ValueError(f"cannot encode an image of shape {image.shape} as PNG")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.tobytes())


def _save(path: Path, image: np.ndarray, compression: int) -> None:
    """Save an image: PNG for uint8, ``.npy`` otherwise (lossless)."""
    if path.suffix == ".png":
        write_png(path, image, compression)
    else:
        with atomic_path(path) as tmp:
            np.save(tmp, image)


def _name(stem: str, image: np.ndarray) -> str:
    return stem + (".png" if image.dtype == np.uint8 else ".npy")


def write_test_set(
    directory: str | os.PathLike[str],
    samples: Sequence[Sample | Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    seed: int = 0,
    bank: Any = None,
    repeats: int = 1,
    progress: bool | None = None,
    workers: int | None = None,
    compression: int = PNG_COMPRESSION,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> list[Case]:
    """Write the occluded test set of :func:`occluded_test_set` to ``directory``.

    Layout::

        directory/
          manifest.csv     one row per case: MANIFEST_COLUMNS (written last)
          test_set.json    seed, degrees, kinds (their repr), number of samples
          clean/000000.png the unoccluded sample images (the cases of degree 0 point here)
          images/000123.png, masks/000123.png   occluded image and mask (0/255) per case

    uint8 images are PNG; other dtypes are ``.npy`` (lossless). Every file is written
    atomically, and an existing manifest is removed first and rewritten last, so a directory
    with a manifest always holds a complete test set.

    Parameters
    ----------
    directory : path
        Where to write (created if missing).
    samples, kinds, degrees, seed, bank, repeats, aim, joint_radius
        As for :func:`occluded_test_set`.
    progress : bool, optional
        Show a progress bar (on stderr). Default: when stderr is a terminal.
    workers : int, optional
        Threads that encode and write the files. Default: the number of CPUs (at most 8).
    compression : int
        PNG zlib level, 0 (fastest, largest) to 9; lossless at every level. Default 1.

    Returns
    -------
    list of Case
        The manifest's entries.
    """
    root = Path(directory)
    samples = as_samples(samples)
    aimed_samples(samples, aim, joint_radius)  # checked before any file is written
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = check_seed(seed)
    repeats = check_count(repeats, "repeats")
    if progress is None:
        progress = progress_enabled(False)
    if isinstance(compression, bool) or compression not in range(10):
        raise ValueError(f"compression must be an int in 0..9; got {compression!r}")
    if workers is None:
        workers = min(8, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int; got {workers!r}")
    for sub in ("clean", "images", "masks"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    (root / MANIFEST).unlink(missing_ok=True)
    rows: list[tuple] = []
    cases: list[Case] = []
    positive = sum(d > 0 for d in degrees)
    total = len(samples) * len(resolved) * (len(degrees) - positive + positive * repeats)
    pending: list[Future] = []

    def drain(limit: int) -> None:
        while len(pending) > limit:
            pending.pop(0).result()  # re-raises a failed write

    with (
        ThreadPoolExecutor(max_workers=workers) as pool,
        tqdm(total=total, desc="writing test set", unit="img", disable=not progress) as bar,
    ):
        try:
            clean = []
            for i, s in enumerate(samples):
                name = "clean/" + _name(f"{i:06d}", s.image)
                pending.append(pool.submit(_save, root / name, s.image, compression))
                clean.append(name)
            for case, res in occluded_test_set(
                samples, dict(resolved), degrees, seed=seed, repeats=repeats, aim=aim,
                joint_radius=joint_radius,
            ):  # fmt: skip
                if case.requested == 0.0:
                    image, mask = clean[case.sample], ""
                else:
                    image = "images/" + _name(f"{case.index:06d}", res.image)
                    mask = f"masks/{case.index:06d}.png"
                    pending.append(pool.submit(_save, root / image, res.image, compression))
                    pending.append(
                        pool.submit(
                            _save, root / mask, res.mask.view(np.uint8) * np.uint8(255), compression
                        )
                    )
                cases.append(case)
                rows.append(
                    (case.index, case.sample, case.kind, case.requested, case.degree, case.seed,
                     *case.box, image, mask, case.repeat, case.drawn)
                )  # fmt: skip
                drain(4 * workers)  # bounded memory: a few images in flight per thread
                bar.update()
            drain(0)
        except BaseException:
            for f in pending:
                f.cancel()
            raise
    info = {
        "seed": seed,
        "degrees": list(degrees),
        "kinds": {label: repr(o) for label, o in resolved},
        "samples": len(samples),
        "repeats": repeats,
    }
    with atomic_path(root / TEST_SET_INFO) as tmp:
        tmp.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    write_csv(root / MANIFEST, MANIFEST_COLUMNS, rows)
    return cases


@dataclass(frozen=True, slots=True)
class ManifestEntry:
    """One row of a written test set's manifest: the case and its files (absolute paths)."""

    case: Case
    image: Path
    mask: Path | None


def read_manifest(directory: str | os.PathLike[str]) -> list[ManifestEntry]:
    """Read the manifest of a test set written by :func:`write_test_set`.

    Raises
    ------
    FileNotFoundError
        If the directory has no manifest (not a test set, or an interrupted write).
    ValueError
        If the manifest's columns are not :data:`MANIFEST_COLUMNS`.
    """
    root = Path(directory)
    with open(root / MANIFEST, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) not in (MANIFEST_COLUMNS, _OLD_MANIFEST_COLUMNS):
            raise ValueError(f"{root / MANIFEST} is not a test-set manifest (header {header})")
        out = []
        for r in reader:
            case = Case(
                index=int(r[0]),
                sample=int(r[1]),
                kind=r[2],
                requested=float(r[3]),
                degree=float(r[4]),
                seed=int(r[5]),
                box=(int(r[6]), int(r[7]), int(r[8]), int(r[9])),
                repeat=int(r[12]) if len(r) > 12 else 0,
                drawn=r[13] if len(r) > 13 else "",
            )
            out.append(ManifestEntry(case, root / r[10], root / r[11] if r[11] else None))
    return out


__all__ = [
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "PNG_COMPRESSION",
    "TEST_SET_INFO",
    "ManifestEntry",
    "read_manifest",
    "write_test_set",
]
