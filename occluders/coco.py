"""Object segments from a COCO-format instances file (polygons and RLE) into a segment bank.

Needs pycocotools (``pip install "occluders[coco]"``) to rasterise the annotations. The filters
mirror the VOC rules: ``person`` excluded, crowd annotations (``iscrowd = 1``) skipped, at least
500 object pixels, the same soft border and half-resolution storage.

:func:`extract_coco_people` cuts the other part: the people of a COCO person-keypoints file,
each with its keypoints, into a people bank (the occluders of :class:`occluders.People`).
"""

from __future__ import annotations

import functools
import json
import os
import warnings
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bank import (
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
    storable_names,
)
from .bank.skeleton import check_bank_keypoints
from .core.skeletons import COCO


def _names(values: Iterable[str] | None) -> tuple[str, ...] | None:
    if values is None:
        return None
    if isinstance(values, str):
        values = (values,)
    return tuple(sorted(set(values)))


@dataclass(frozen=True)
class CocoRules(SourceRules):
    """Which COCO annotations become segments, and how they are stored.

    Attributes
    ----------
    include_crowd : bool
        Keep ``iscrowd = 1`` annotations (default: no; they cover groups of objects).
    keep_classes : tuple of str or None
        Keep only these category names (default: all not excluded).
    exclude_classes : tuple of str
        Skip these category names (default ``("person",)``).
    min_area : int
        Smallest object in pixels of its rasterised mask at full resolution (default 500).
    scale, border, border_opacity
        Storage scale and soft border, as for VOC (defaults 0.5, 8, 0.75).
    """

    include_crowd: bool = False
    keep_classes: tuple[str, ...] | None = None
    exclude_classes: tuple[str, ...] = ("person",)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "keep_classes", _names(self.keep_classes))
        object.__setattr__(self, "exclude_classes", _names(self.exclude_classes) or ())


def _mask_utils() -> Any:
    try:
        from pycocotools import mask
    except ImportError:
        raise ImportError(
            "building a bank from COCO needs pycocotools: pip install 'occluders[coco]'"
        ) from None
    return mask


def decode_segmentation(segmentation: Any, height: int, width: int) -> np.ndarray:
    """Rasterise a COCO ``segmentation`` (polygons, RLE or compressed RLE) to a uint8 0/1 mask.

    Raises
    ------
    ValueError
        If the segmentation is not one of the COCO forms or does not fit the image size.
    """
    mask_utils = _mask_utils()
    try:
        if isinstance(segmentation, list):
            polys = [p for p in segmentation if isinstance(p, list) and len(p) >= 6]
            if not polys:
                raise ValueError("no polygon with at least 3 points")
            rle = mask_utils.merge(mask_utils.frPyObjects(polys, height, width))
        elif isinstance(segmentation, dict) and "counts" in segmentation:
            size = segmentation.get("size")
            if list(size or ()) != [height, width]:
                raise ValueError(f"RLE size {size} differs from the image's [{height}, {width}]")
            counts = segmentation["counts"]
            if isinstance(counts, list):
                rle = mask_utils.frPyObjects(segmentation, height, width)
            else:
                rle = {
                    "size": size,
                    "counts": counts.encode() if isinstance(counts, str) else counts,
                }
        else:
            raise ValueError(f"unknown segmentation form {type(segmentation).__name__}")
        with warnings.catch_warnings():  # pycocotools' numpy 2 copy-keyword notice
            warnings.simplefilter("ignore", DeprecationWarning)
            mask = mask_utils.decode(rle)
    except (TypeError, KeyError, IndexError) as e:
        raise ValueError(f"malformed segmentation: {e}") from None
    if mask.ndim == 3:
        mask = mask.max(axis=2)
    return np.ascontiguousarray(mask, dtype=np.uint8)


def _read_image(
    images_dir: Path, file_name: str, height: int | None, width: int | None, res: TaskResult
) -> np.ndarray | None:
    """Return an image of a task as RGB, or None with the problem recorded in ``res``."""
    path = images_dir / file_name
    try:
        with open_image(path.read_bytes(), str(path)) as im:
            rgb = np.asarray(im.convert("RGB"))
    except FileNotFoundError:
        res.problems.append((file_name, "missing file"))
        return None
    except Exception as e:  # corrupt, truncated, or a decompression bomb
        res.problems.append((file_name, f"unreadable image: {e}"))
        return None
    h, w = rgb.shape[:2]
    if (height is not None and height != h) or (width is not None and width != w):
        res.problems.append((file_name, f"size {w}x{h} differs from the json's {width}x{height}"))
        return None
    return rgb


def _image_task(
    images_dir: Path,
    rules: CocoRules,
    task: tuple[str, int | None, int | None, list[tuple[int, str, Any]]],
) -> TaskResult:
    file_name, height, width, anns = task
    res = TaskResult()
    image_id = Path(file_name).stem
    rgb = _read_image(images_dir, file_name, height, width, res)
    if rgb is None:
        return res
    h, w = rgb.shape[:2]
    options = rules.cut_options()
    for index, name, segmentation in anns:
        try:
            mask = decode_segmentation(segmentation, h, w)
        except ValueError as e:
            res.problems.append((f"annotation {index} ({file_name})", str(e)))
            continue
        area = int(np.count_nonzero(mask))
        if area == 0:
            res.skipped["empty mask"] += 1
            continue
        if area < rules.min_area:
            res.skipped["smaller than min_area"] += 1
            continue
        rgba, box = cut_segment(rgb, mask, options)  # type: ignore[misc]
        res.cuts.append(Cut(f"coco/{image_id}/{index}", image_id, index, name, box, area, rgba))
    res.used = bool(res.cuts)
    return res


def _load_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"COCO instances file {str(path)!r} does not exist") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot parse {str(path)!r} as JSON: {e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("annotations"), list):
        raise ValueError(f"{str(path)!r} is not a COCO instances file (no 'annotations' list)")
    if not isinstance(data.get("images"), list) or not isinstance(data.get("categories"), list):
        raise ValueError(f"{str(path)!r} is not a COCO instances file (no images/categories)")
    _check_entries(data, str(path))
    return data


_REQUIRED = {"categories": ("id", "name"), "images": ("id", "file_name"), "annotations": ()}
"""The fields every entry of each list must have."""

_KEYS = {"categories": ("id",), "images": ("id",), "annotations": ("image_id", "category_id")}
"""The fields entries are looked up by: integers or strings where present."""


def _check_entries(data: dict[str, Any], where: str) -> None:
    """Name the first entry of the file that is not an object with the fields it needs."""
    for name, fields in _REQUIRED.items():
        for i, entry in enumerate(data[name]):
            if not isinstance(entry, dict):
                raise ValueError(
                    f"{where!r}: {name}[{i}] must be an object; got {type(entry).__name__}"
                )
            for field in fields:
                if field not in entry:
                    raise ValueError(f"{where!r}: {name}[{i}] has no {field!r}")
            for field in _KEYS[name]:
                value = entry.get(field)
                keyable = isinstance(value, int | str) and not isinstance(value, bool)
                if value is not None and not keyable:
                    raise ValueError(
                        f"{where!r}: {name}[{i}] {field!r} must be an integer or a string; "
                        f"got {value!r}"
                    )
            if name == "images" and not isinstance(entry["file_name"], str):
                raise ValueError(
                    f"{where!r}: images[{i}] 'file_name' must be a string; "
                    f"got {entry['file_name']!r}"
                )


def _tasks(
    images: dict[Any, dict[str, Any]], per_image: dict[Any, list[Any]]
) -> tuple[list[tuple[Any, ...]], list[tuple[str, str]]]:
    """Return the build's tasks, one per image with kept annotations, in ``file_name`` order.

    The second list names the images whose file name no manifest can store.
    """
    tasks = []
    for image_key, anns in per_image.items():
        im = images[image_key]
        tasks.append((str(im["file_name"]), im.get("height"), im.get("width"), anns))
    tasks.sort(key=lambda t: t[0])
    storable, unnamed = storable_names([t[0] for t in tasks])
    kept = set(storable)
    return [t for t in tasks if t[0] in kept], unnamed


def extract_coco(
    instances: str | os.PathLike[str],
    images_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    rules: CocoRules | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
    strict: bool = False,
    shard: tuple[int, int] | None = None,
) -> BuildReport:
    """Build a bank at ``out`` from a COCO instances json and its images folder.

    ``object_index`` is the annotation's 0-based position in the json's ``annotations`` list;
    ``image_id`` is the image file's stem. Images are processed in ``file_name`` order (the
    images with at least one annotation kept by the class and crowd rules); with
    ``shard=(i, n)`` only every ``n``-th of them, from the ``i``-th, into a shard bank that
    :func:`~occluders.bank.merge_banks` joins with the others.

    Raises
    ------
    ValueError
        If the json is not a COCO instances file, a kept/excluded class is not among its
        categories, or ``shard`` is not ``(i, n)`` with ``0 <= i < n``.
    ImportError
        If pycocotools is not installed.
    """
    check_shard(shard)
    _mask_utils()
    rules = rules or CocoRules()
    data = _load_json(Path(instances))
    images_dir = Path(images_dir)
    if not images_dir.is_dir():
        raise FileNotFoundError(f"images folder {str(images_dir)!r} does not exist")
    categories = {c["id"]: str(c["name"]) for c in data["categories"]}
    named = set(categories.values())
    for label, values in (
        ("keep_classes", rules.keep_classes),
        ("exclude_classes", rules.exclude_classes),
    ):
        unknown = sorted(set(values or ()) - named)
        if unknown:
            raise ValueError(
                f"{label}: {unknown} are not categories of {instances}; it has "
                + ", ".join(sorted(named))
            )
    images = {im["id"]: im for im in data["images"]}
    per_image: dict[Any, list[tuple[int, str, Any]]] = {}
    skipped: Counter = Counter()
    for index, ann in enumerate(data["annotations"]):
        name = categories.get(ann.get("category_id"))
        if name is None or ann.get("image_id") not in images:
            skipped["unknown category or image"] += 1
            continue
        if name in rules.exclude_classes:
            skipped[f"excluded class ({name})"] += 1
        elif rules.keep_classes is not None and name not in rules.keep_classes:
            skipped[f"class not kept ({name})"] += 1
        elif ann.get("iscrowd", 0) and not rules.include_crowd:
            skipped["crowd"] += 1
        else:
            per_image.setdefault(ann["image_id"], []).append((index, name, ann.get("segmentation")))
    tasks, unnamed = _tasks(images, per_image)
    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(rules).items()}
    return build_bank(
        out,
        "coco",
        tasks,
        functools.partial(_image_task, images_dir, rules),
        options=options,
        workers=available_cpus() if workers is None else workers,
        progress=progress,
        strict=strict,
        desc="extracting coco",
        prefilter=skipped,
        problems=unnamed,
        shard=shard,
    )


@dataclass(frozen=True)
class CocoPeopleRules(SourceRules):
    """Which COCO person annotations become person segments of a people bank.

    Attributes
    ----------
    category : str
        The category of the people (default ``"person"``); its ``keypoints`` names, if the
        json lists them, make the bank's skeleton (COCO's 17 give ``coco``).
    include_crowd : bool
        Keep ``iscrowd = 1`` annotations (default: no; they cover groups of people).
    min_keypoints : int
        Fewest labelled keypoints (``v > 0``) a person needs (default 1: people without any
        are mostly tiny or hidden).
    min_area : int
        Smallest person in pixels of its rasterised mask at full resolution (default 500).
    scale, border, border_opacity
        Storage scale and soft border, as for objects (defaults 0.5, 8, 0.75).
    """

    category: str = "person"
    include_crowd: bool = False
    min_keypoints: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.category, str) or not self.category:
            raise ValueError(f"category must be a non-empty string; got {self.category!r}")
        k = self.min_keypoints
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"min_keypoints must be a non-negative int; got {k!r}")


def _skeleton_of(category: dict[str, Any], where: str) -> Skeleton:
    """Return the skeleton a COCO category's ``keypoints`` names give (COCO's without any)."""
    names = category.get("keypoints")
    if names is None:
        return COCO
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{where!r}: category {category['name']!r} 'keypoints' must list names")
    if tuple(names) == COCO.joints:
        return COCO
    safe = "".join(c if c.isalnum() or c in "_.:+-" else "_" for c in str(category["name"]))
    try:
        return Skeleton.from_names(f"{safe[:56]}{len(names)}", names)
    except ValueError as e:
        raise ValueError(f"{where!r}: category {category['name']!r}: {e}") from None


def _labelled(keypoints: Any, k: int) -> int | None:
    """Return how many keypoints of an annotation are labelled, or None if they are malformed."""
    try:
        return int((check_bank_keypoints(keypoints, k)[:, 2] > 0).sum())
    except (TypeError, ValueError):
        return None


def _people_task(
    images_dir: Path,
    rules: CocoPeopleRules,
    k: int,
    task: tuple[str, int | None, int | None, list[tuple[int, Any, Any]]],
) -> TaskResult:
    file_name, height, width, anns = task
    res = TaskResult()
    image_id = Path(file_name).stem
    rgb = _read_image(images_dir, file_name, height, width, res)
    if rgb is None:
        return res
    h, w = rgb.shape[:2]
    options = rules.cut_options()
    for index, segmentation, raw_keypoints in anns:
        where = f"annotation {index} ({file_name})"
        try:
            keypoints = check_bank_keypoints(raw_keypoints, k)
            mask = decode_segmentation(segmentation, h, w)
        except (TypeError, ValueError) as e:
            res.problems.append((where, str(e)))
            continue
        area = int(np.count_nonzero(mask))
        if area == 0:
            res.skipped["empty mask"] += 1
            continue
        if area < rules.min_area:
            res.skipped["smaller than min_area"] += 1
            continue
        rgba, box = cut_segment(rgb, mask, options)  # type: ignore[misc]
        res.cuts.append(
            Cut(f"coco/{image_id}/{index}", image_id, index, rules.category, box, area, rgba,
                cut_keypoints(keypoints, box, rgba.shape))
        )  # fmt: skip
    res.used = bool(res.cuts)
    return res


def extract_coco_people(
    instances: str | os.PathLike[str],
    images_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    rules: CocoPeopleRules | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
    strict: bool = False,
    shard: tuple[int, int] | None = None,
) -> BuildReport:
    """Build a people bank at ``out`` from a COCO person-keypoints json and its images folder.

    Every person annotation (``rules.category``) with a mask and enough labelled keypoints
    becomes a segment of class ``person`` (the category's name) with its keypoints, carried
    into the stored segment's pixel coordinates (cropped to the mask's box and scaled as the
    pixels; COCO's visibility kept; NaN coordinates for ``v = 0``). The bank records the
    skeleton (``coco`` for COCO's 17 keypoints). ``segment_id``, ``image_id``,
    ``object_index``, the task order and ``shard`` are as in :func:`extract_coco`, so
    ``occluders bank split`` and :func:`~occluders.bank.merge_banks` work the same.

    Raises
    ------
    ValueError
        If the json is not a COCO instances file or has no category ``rules.category``, or
        ``shard`` is not ``(i, n)`` with ``0 <= i < n``.
    ImportError
        If pycocotools is not installed.
    """
    check_shard(shard)
    _mask_utils()
    rules = rules or CocoPeopleRules()
    data = _load_json(Path(instances))
    images_dir = Path(images_dir)
    if not images_dir.is_dir():
        raise FileNotFoundError(f"images folder {str(images_dir)!r} does not exist")
    people = [c for c in data["categories"] if c["name"] == rules.category]
    if not people:
        named = sorted(str(c["name"]) for c in data["categories"])
        raise ValueError(
            f"category {rules.category!r} is not a category of {instances}; it has "
            + ", ".join(named)
        )
    skeleton = _skeleton_of(people[0], str(instances))
    k = len(skeleton)
    ids = {c["id"] for c in people}
    images = {im["id"]: im for im in data["images"]}
    per_image: dict[Any, list[tuple[int, Any, Any]]] = {}
    skipped: Counter = Counter()
    for index, ann in enumerate(data["annotations"]):
        if ann.get("category_id") not in ids:
            skipped["not a person"] += 1
            continue
        if ann.get("image_id") not in images:
            skipped["unknown image"] += 1
            continue
        if ann.get("iscrowd", 0) and not rules.include_crowd:
            skipped["crowd"] += 1
            continue
        keypoints = ann.get("keypoints")
        labelled = _labelled(keypoints, k)
        if labelled is not None and labelled < rules.min_keypoints:
            skipped["fewer than min_keypoints"] += 1
            continue
        # Malformed keypoints go to the worker, which names the annotation in the report.
        per_image.setdefault(ann["image_id"], []).append(
            (index, ann.get("segmentation"), keypoints)
        )
    tasks, unnamed = _tasks(images, per_image)
    return build_bank(
        out,
        "coco",
        tasks,
        functools.partial(_people_task, images_dir, rules, k),
        options={**asdict(rules), "people": True},
        workers=available_cpus() if workers is None else workers,
        progress=progress,
        strict=strict,
        desc="extracting coco people",
        prefilter=skipped,
        problems=unnamed,
        shard=shard,
        skeleton=skeleton,
    )
