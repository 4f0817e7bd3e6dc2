"""Extracting object segments from Pascal VOC 2012 into a segment bank.

The default :class:`VocRules` are those of Sárándi et al. (2018):

1. only images whose annotation says ``<segmented>1</segmented>``;
2. objects of class ``person`` are skipped, and so are objects marked ``difficult`` or
   ``truncated``;
3. object ``i`` (0-based, in XML order) is the value ``i + 1`` of the palette PNG
   ``SegmentationObject/<id>.png``; the value 255 is VOC's void band around objects and belongs
   to no object (so an annotation's 255th object and later ones are skipped);
4. segments with fewer than 500 object pixels (at full resolution) are skipped;
5. the edge gets a soft border: pixels removed by an erosion with an 8x8 ellipse (a band about
   4 px wide) get opacity 0.75;
6. segments are stored at half resolution.

Unlike the authors' code, the segment is cropped to the tight box of its instance mask (VOC XML
boxes are 1-based and inclusive; slicing with them drops the first row and column), and the
colour under transparent pixels is the nearest object colour (no background halo on resizing).
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from ..bank import (
    BuildReport,
    SourceRules,
    TaskResult,
    available_cpus,
    build_bank,
    check_shard,
    cut_segment,
    open_image,
    storable_names,
)
from ..bank import Cut as _Cut
from .annotation import VOC_CLASSES, AnnotationError, parse_annotation
from .devkit import Devkit, DirDevkit, TarDevkit, open_devkit


def _class_tuple(values: Iterable[str] | None, name: str) -> tuple[str, ...] | None:
    if values is None:
        return None
    if isinstance(values, str):
        values = (values,)
    out = tuple(sorted(set(values)))
    unknown = [v for v in out if v not in VOC_CLASSES]
    if unknown:
        raise ValueError(
            f"{name}: unknown VOC class(es) {', '.join(map(repr, unknown))}; the classes are "
            + ", ".join(VOC_CLASSES)
        )
    return out


@dataclass(frozen=True)
class VocRules(SourceRules):
    """Which VOC objects become segments, and how they are stored.

    Attributes
    ----------
    include_truncated : bool
        Keep objects marked ``truncated`` (paper: no).
    include_difficult : bool
        Keep objects marked ``difficult`` (paper: no).
    keep_classes : tuple of str or None
        Keep only these classes (default: all not excluded).
    exclude_classes : tuple of str
        Skip these classes (paper: ``("person",)``).
    min_area : int
        Smallest object, in pixels of its instance mask at full resolution (paper: 500).
    scale : float
        Storage scale (paper: 0.5).
    border : int
        Soft-border erosion diameter in pixels, 0 for none (paper: 8).
    border_opacity : float
        Opacity of the soft border (paper: 0.75).
    """

    include_truncated: bool = False
    include_difficult: bool = False
    keep_classes: tuple[str, ...] | None = None
    exclude_classes: tuple[str, ...] = ("person",)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "keep_classes", _class_tuple(self.keep_classes, "keep_classes"))
        excl = _class_tuple(self.exclude_classes, "exclude_classes")
        object.__setattr__(self, "exclude_classes", excl or ())

    def object_rule(self, name: str, difficult: bool, truncated: bool) -> str | None:
        """Return why an object is skipped by the class and flag rules, or None to keep it."""
        if name in self.exclude_classes:
            return f"excluded class ({name})"
        if self.keep_classes is not None and name not in self.keep_classes:
            return f"class not kept ({name})"
        if difficult and not self.include_difficult:
            return "difficult"
        if truncated and not self.include_truncated:
            return "truncated"
        return None


_VOID = 255
"""The label of VOC's void band in ``SegmentationObject`` PNGs; objects are 1 to 254."""


def _read_labels(devkit: Devkit, rel: str) -> np.ndarray:
    im = open_image(devkit.read(rel), devkit.display(rel))
    if im.mode not in ("P", "L"):
        raise ValueError(
            f"expected a palette (P) or 8-bit (L) PNG of instance ids; got mode {im.mode}"
        )
    return np.asarray(im)


def _read_rgb(devkit: Devkit, rel: str) -> np.ndarray:
    im = open_image(devkit.read(rel), devkit.display(rel))
    return np.asarray(im.convert("RGB"))


def extract_image(devkit: Devkit, rules: VocRules, source: str, image_id: str) -> TaskResult:
    """Extract the segments of one annotated image (the worker of :func:`extract_voc`)."""
    res = TaskResult()
    xml_rel = f"Annotations/{image_id}.xml"

    def problem(rel: str, reason: str) -> TaskResult:
        res.problems.append((devkit.display(rel), reason))
        res.cuts.clear()
        return res

    try:
        ann = parse_annotation(devkit.read(xml_rel), image_id)
    except FileNotFoundError:
        return problem(xml_rel, "missing file")
    except (OSError, AnnotationError) as e:
        return problem(xml_rel, str(e))
    except Exception as e:  # any failure of one file skips that file
        return problem(xml_rel, f"{type(e).__name__}: {e}")
    if not ann.segmented:
        if ann.objects:
            res.skipped["image not segmented"] += len(ann.objects)
        return res
    kept = []
    for obj in ann.objects:
        reason = rules.object_rule(obj.name, obj.difficult, obj.truncated)
        if reason is None:
            kept.append(obj)
        else:
            res.skipped[reason] += 1
    if not kept:
        return res
    png_rel = f"SegmentationObject/{image_id}.png"
    try:
        labels = _read_labels(devkit, png_rel)
    except FileNotFoundError:
        return problem(png_rel, "missing file")
    except Exception as e:  # corrupt, or a decompression bomb
        return problem(png_rel, f"unreadable PNG: {type(e).__name__}: {e}")
    masks = []
    for obj in kept:
        if obj.index + 1 >= _VOID:  # the PNG cannot number it: 255 is the void band
            res.skipped["numbered 255 or more (the PNG's void label)"] += 1
            continue
        mask = labels == obj.index + 1
        area = int(np.count_nonzero(mask))
        if area == 0:
            res.skipped["no pixels in SegmentationObject"] += 1
        elif area < rules.min_area:
            res.skipped["smaller than min_area"] += 1
        else:
            masks.append((obj, mask, area))
    if not masks:
        return res
    jpg_rel = f"JPEGImages/{image_id}.jpg"
    try:
        rgb = _read_rgb(devkit, jpg_rel)
    except FileNotFoundError:
        return problem(jpg_rel, "missing file")
    except Exception as e:  # corrupt, or a decompression bomb
        return problem(jpg_rel, f"unreadable JPEG: {type(e).__name__}: {e}")
    if rgb.shape[:2] != labels.shape:
        return problem(
            png_rel,
            f"size {labels.shape[1]}x{labels.shape[0]} differs from the JPEG's "
            f"{rgb.shape[1]}x{rgb.shape[0]}",
        )
    options = rules.cut_options()
    try:
        _cut_all(res, masks, rgb, options, source, image_id)
    except Exception as e:
        return problem(jpg_rel, f"cannot cut its objects: {type(e).__name__}: {e}")
    res.used = True
    return res


def _cut_all(res, masks, rgb, options, source: str, image_id: str) -> None:
    for obj, mask, area in masks:
        cut = cut_segment(rgb, mask.view(np.uint8), options)
        if cut is None:  # pragma: no cover (area > 0 above)
            continue
        rgba, box = cut
        res.cuts.append(
            _Cut(f"{source}/{image_id}/{obj.index}", image_id, obj.index, obj.name, box, area, rgba)
        )


def _source_name(devkit: Devkit) -> str:
    """Return ``"voc"`` and the year of the devkit's ``VOCyyyy`` folder (default ``voc2012``)."""
    if isinstance(devkit, TarDevkit):
        name = devkit.prefix.rstrip("/")
    elif isinstance(devkit, DirDevkit):
        name = str(devkit.root)
    else:  # a devkit of the caller's own, with no folder to name the year
        name = ""
    m = re.search(r"VOC(\d{4})$", name)
    return f"voc{m.group(1)}" if m else "voc2012"


def extract_voc(
    root: str | os.PathLike[str],
    out: str | os.PathLike[str],
    rules: VocRules | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
    strict: bool = False,
    shard: tuple[int, int] | None = None,
) -> BuildReport:
    """Extract VOC object segments into a bank at ``out`` (atomically).

    Parameters
    ----------
    root : str or os.PathLike
        The ``VOC2012`` folder, its ``VOCdevkit`` parent, or the devkit ``.tar`` file.
    out : str or os.PathLike
        Bank directory to create or replace.
    rules : VocRules, optional
        Which objects to keep and how to store them. Default: the paper's rules.
    workers : int, optional
        Worker processes. Default: the number of available CPUs.
    progress : bool
        Show a progress bar on stderr.
    strict : bool
        Fail (:class:`~occluders.bank.BuildError`, no bank written) if any file is missing or
        corrupt; by default such files are skipped and listed in the report.
    shard : (int, int), optional
        Build only shard ``i`` of ``n`` (counted from 0): the annotation files at positions
        ``i``, ``i + n``, ... in id order, into a shard bank that
        :func:`~occluders.bank.merge_banks` joins with the others. Default: the whole devkit.

    Returns
    -------
    BuildReport
        Also written to ``out/report.json``.

    Raises
    ------
    ValueError
        If the devkit has no annotation files, or ``shard`` is not ``(i, n)`` with
        ``0 <= i < n``.
    """
    check_shard(shard)
    rules = rules or VocRules()
    devkit = open_devkit(root)
    source = _source_name(devkit)
    ids = devkit.annotation_ids()
    if not ids:
        raise ValueError(f"no annotation files in {devkit.description}/Annotations")
    ids, unnamed = storable_names(ids, lambda i: f"Annotations/{i}.xml")
    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(rules).items()}
    return build_bank(
        out,
        source,
        ids,
        functools.partial(extract_image, devkit, rules, source),
        options=options,
        workers=available_cpus() if workers is None else workers,
        progress=progress,
        strict=strict,
        desc=f"extracting {source}",
        problems=[*getattr(devkit, "rejected", ()), *unnamed],
        shard=shard,
    )
