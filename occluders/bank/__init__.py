"""Segment banks: object cut-outs on disk, opened by any number of processes.

A bank is a directory holding

* ``manifest.csv``: one row per segment (columns :data:`COLUMNS`, described in
  :data:`COLUMN_DOCS`), in the order the segments were extracted;
* ``pixels.npy``: a 1-D uint8 ``.npy`` array holding every segment's RGBA pixels back to back;
  segment ``i`` is ``pixels[offset : offset + height * width * 4].reshape(height, width, 4)``.
  Its header carries the build id (as a comment numpy ignores). Segments are read with
  ``pread`` at checked offsets, so opening a bank decodes nothing and every process (DataLoader
  workers included) shares the operating system's cached pages;
* ``bank.json``: the marker: the format name and version, the build id, the segment count and
  the byte size of the pixels, the source and the options it was built with. It is written
  last: a directory without it is not a bank, and a build replaces only a directory that has it;
* ``report.json`` (optional): what the build skipped and why;
* ``shard.json`` (shard banks only): which shard of which build the bank is, and what
  :func:`merge_banks` needs to join the shards into the bank a single build makes;
* ``keypoints.npy`` (people banks only, format version 3): a float32 ``(count, K, 3)`` ``.npy``
  array, every segment's keypoints ``x, y, v`` in its stored pixels, in manifest order, in the
  :class:`Skeleton` that ``bank.json`` records (its header carries the build id too).

An object bank is written as format version 2 (so earlier versions of the library still open
it); a people bank as version 3, which earlier versions refuse by its version.

Segments are straight (not premultiplied) RGBA: alpha is the opacity (255 opaque, 0
transparent), and the RGB under transparent pixels holds the colour of the nearest object pixel,
so that resizing never blends in a background colour (no halo).

Writing is atomic (:class:`BankWriter`): a bank is built in a hidden temporary directory beside
the target and swapped into place when complete, so after an interruption at any point the
target is the previous bank or the new one; the next build removes what an interrupted one left
(:func:`recover`, :func:`leftovers`). :class:`SegmentBank` validates a bank when it opens it and
keeps reading the build it opened.

The package's modules: :mod:`~occluders.bank.format` (the files and their checked parsing),
:mod:`~occluders.bank.reader` (:class:`SegmentBank`), :mod:`~occluders.bank.writer`
(:class:`BankWriter`, the atomic install and the recovery), :mod:`~occluders.bank.cut` (cutting
segments out of images), :mod:`~occluders.bank.build` (the parallel build every source uses),
:mod:`~occluders.bank.shard` (which images a shard builds, what a shard bank records),
:mod:`~occluders.bank.merge` (joining shard banks) and :mod:`~occluders.bank.split` (the
train/test split). Each has one exception class: :class:`BankError` (opening and reading),
:class:`BankWriteError` (writing and installing), :class:`BuildError` (a strict build that
skipped input files), :class:`MergeError` (shards that do not make one build).
"""

from __future__ import annotations

from .build import (
    BuildError,
    BuildReport,
    Cut,
    TaskResult,
    available_cpus,
    build_bank,
    open_image,
    run_guarded,
    storable_names,
)
from .cut import CutOptions, SourceRules, bleed, cut_keypoints, cut_segment, mask_box, soft_alpha
from .format import (
    COLUMN_DOCS,
    COLUMNS,
    FORMAT,
    KEYPOINTS,
    MANIFEST,
    META,
    OBJECT_VERSION,
    OPAQUE,
    PIXELS,
    REPORT,
    SHARD,
    VERSION,
    BankError,
    SegmentRecord,
    manifest_bytes,
)
from .merge import MergeError, merge_banks
from .reader import SegmentBank, as_bank
from .shard import ShardRecord, check_shard
from .skeleton import Skeleton
from .split import assign_split, format_counts, split_bank
from .writer import (
    BankWriteError,
    BankWriter,
    Leftover,
    leftovers,
    recover,
    restore,
    segment_geometry,
)

__all__ = [
    "COLUMNS",
    "COLUMN_DOCS",
    "FORMAT",
    "KEYPOINTS",
    "MANIFEST",
    "META",
    "OBJECT_VERSION",
    "OPAQUE",
    "PIXELS",
    "REPORT",
    "SHARD",
    "VERSION",
    "BankError",
    "BankWriteError",
    "BankWriter",
    "BuildError",
    "BuildReport",
    "Cut",
    "CutOptions",
    "Leftover",
    "MergeError",
    "SegmentBank",
    "SegmentRecord",
    "ShardRecord",
    "Skeleton",
    "SourceRules",
    "TaskResult",
    "as_bank",
    "assign_split",
    "available_cpus",
    "bleed",
    "build_bank",
    "check_shard",
    "cut_keypoints",
    "cut_segment",
    "format_counts",
    "leftovers",
    "manifest_bytes",
    "mask_box",
    "merge_banks",
    "open_image",
    "recover",
    "restore",
    "run_guarded",
    "segment_geometry",
    "soft_alpha",
    "split_bank",
    "storable_names",
]
