"""Train/test split of a bank: assigned per source image, the manifest replaced atomically."""

from __future__ import annotations

import contextlib
import hashlib
import numbers
import os
import shutil
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

from ..atomic import fsync_path, owner_tag
from .format import COLUMNS, MANIFEST, manifest_bytes
from .reader import SegmentBank
from .writer import recover


def _unit_hash(seed: int, source: str, image_id: str) -> float:
    digest = hashlib.blake2b(f"{seed}\x1f{source}\x1f{image_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") / 2.0**64


def assign_split(
    sources: Sequence[str],
    image_ids: Sequence[str],
    class_names: Sequence[str],
    test_fraction: float = 0.2,
    seed: int = 0,
) -> list[str]:
    """Assign each segment to ``"train"`` or ``"test"``, never splitting a source image.

    Images (``(source, image_id)`` pairs) are grouped by their *rarest* class (the class with the
    fewest segments in the whole set that the image contains; ties by name). Within a group they
    are ranked by a hash of ``(seed, source, image_id)`` and taken into the test split in that
    order while that brings the group's test segment count closer to ``test_fraction`` of its
    segments. The result depends only on the set of rows, not their order or the machine.

    Returns
    -------
    list of str
        The split of each row.
    """
    check_fraction = float(test_fraction)
    if not 0.0 <= check_fraction <= 1.0:
        raise ValueError(f"test_fraction must be in [0, 1]; got {test_fraction!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"seed must be an int; got {seed!r}")
    n = len(image_ids)
    if not len(sources) == len(class_names) == n:
        raise ValueError("sources, image_ids and class_names must have the same length")
    class_total = Counter(class_names)
    images: dict[tuple[str, str], list[int]] = {}
    for i, key in enumerate(zip(sources, image_ids, strict=True)):
        images.setdefault(key, []).append(i)
    groups: dict[str, list[tuple[float, tuple[str, str]]]] = {}
    for key, rows in images.items():
        rarest = min({class_names[i] for i in rows}, key=lambda c: (class_total[c], c))
        groups.setdefault(rarest, []).append((_unit_hash(int(seed), *key), key))
    split = ["train"] * n
    for members in groups.values():
        members.sort()
        total = sum(len(images[key]) for _, key in members)
        target, taken = check_fraction * total, 0
        for _, key in members:
            k = len(images[key])
            if abs(taken + k - target) < abs(taken - target):
                taken += k
                for i in images[key]:
                    split[i] = "test"
    return split


def split_bank(
    path: str | os.PathLike[str], test_fraction: float = 0.2, seed: int = 0
) -> dict[tuple[str, str], int]:
    """Assign every segment of the bank at ``path`` to train or test and rewrite its manifest.

    See :func:`assign_split` for the rule. The manifest is replaced atomically; the pixels are
    not touched. Returns the counts per ``(class_name, split)``.
    """
    recover(path)  # temporary manifests of interrupted splits
    bank = SegmentBank(path)
    cols = {c: bank.column(c) for c in COLUMNS}  # every segment, in manifest order
    splits = assign_split(
        cols["source"].tolist(),
        cols["image_id"].tolist(),
        cols["class_name"].tolist(),
        test_fraction,
        seed,
    )
    rows = []
    for i in range(len(splits)):
        row = {}
        for c in COLUMNS:
            v = cols[c][i]
            row[c] = f"{v:.3f}" if c == "inradius" else (str(v) if v.dtype.kind == "U" else int(v))
        row["split"] = splits[i]
        rows.append(row)
    _replace_manifest(bank.path, manifest_bytes(rows))
    return SegmentBank(path).counts()


def _replace_manifest(bank: Path, content: bytes) -> None:
    """Write a new manifest beside the old one and rename it into place.

    The temporary file is named ``.manifest.csv.<host>-<pid>-<random>``: if the split is killed
    before the rename, the next split or build removes it and ``occluders bank info`` lists it.
    """
    target = bank / MANIFEST
    tmp = bank / f".{MANIFEST}.{owner_tag()}"
    try:
        with open(tmp, "xb") as f:
            f.write(content)
            f.flush()
            os.fsync(f.fileno())
        shutil.copymode(target, tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_path(bank)


def format_counts(counts: Mapping[tuple[str, str], int]) -> str:
    """Return a table of segments per class (rows) and split (columns), with totals."""
    classes = sorted({c for c, _ in counts})
    splits = [s for s in ("train", "test", "") if any(k[1] == s for k in counts)]
    names = {"train": "train", "test": "test", "": "unsplit"}
    width = max([len("class"), len("total"), *map(len, classes)])
    head = f"{'class':<{width}}" + "".join(f" {names[s]:>8}" for s in splits) + f" {'total':>8}"
    lines = [head]
    for c in classes:
        vals = [counts.get((c, s), 0) for s in splits]
        lines.append(f"{c:<{width}}" + "".join(f" {v:>8}" for v in vals) + f" {sum(vals):>8}")
    totals = [sum(v for (c, s), v in counts.items() if s == sp) for sp in splits]
    lines.append(f"{'total':<{width}}" + "".join(f" {v:>8}" for v in totals) + f" {sum(totals):>8}")
    return "\n".join(lines)
