"""The on-disk format of a segment bank, and its checked parsing.

Everything here reads bytes that may be corrupt, truncated or hostile, and turns any problem into
a :class:`BankError` that names the file, and for the manifest the row and column.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

FORMAT = "occluders-segment-bank"
VERSION = 2
"""The format version this library writes."""
READ_VERSIONS = (1, 2)
"""Format versions this library opens (version 1 banks carry no build id)."""

MANIFEST = "manifest.csv"
PIXELS = "pixels.npy"
META = "bank.json"
REPORT = "report.json"
BANK_FILES = (MANIFEST, PIXELS, META, REPORT)
"""The files a bank directory holds."""

COLUMNS = (
    "segment_id",
    "source",
    "image_id",
    "object_index",
    "class_name",
    "x0",
    "y0",
    "x1",
    "y1",
    "height",
    "width",
    "area",
    "split",
    "offset",
    "opaque",
    "anchor_x",
    "anchor_y",
    "inradius",
)
"""The manifest's columns, in file order."""

COLUMN_DOCS = {
    "segment_id": "unique id, e.g. voc2012/2007_000032/1",
    "source": "where the segment comes from: voc2012, coco, folder",
    "image_id": "the source image's file stem (folder: path below the folder, no suffix)",
    "object_index": "0-based position of the object in its annotation file; -1 if none",
    "class_name": "object class",
    "x0": "segment box in the source image, pixels, 0-based (x1, y1 exclusive)",
    "y0": "",
    "x1": "",
    "y1": "",
    "height": "stored height in pixels",
    "width": "stored width in pixels",
    "area": "object pixels in the source image at full resolution",
    "split": "train, test or empty",
    "offset": "byte offset of the segment's RGBA pixels in pixels.npy",
    "opaque": "stored pixels with opacity >= 0.5 (alpha >= 128)",
    "anchor_x": "column of the stored pixel farthest inside the opaque region",
    "anchor_y": "row of that pixel",
    "inradius": "its distance to the nearest non-opaque pixel, stored pixels",
}

_INT_COLUMNS = (
    "object_index",
    "x0",
    "y0",
    "x1",
    "y1",
    "height",
    "width",
    "area",
    "offset",
    "opaque",
    "anchor_x",
    "anchor_y",
)
_TEXT_COLUMNS = ("segment_id", "source", "image_id", "class_name", "split")
SPLITS = ("", "train", "test")
MAX_SIDE = 1 << 20
"""Largest stored height or width of a segment, in pixels."""
MAX_COORD = 1 << 40
"""Largest source-image coordinate or area a manifest may hold."""
MAX_META_BYTES = 1 << 20
"""Largest ``bank.json`` that opens (it holds a few counts and the build options)."""
MAX_FIELD_BYTES = 1 << 17
"""Largest manifest field (the ``csv`` module's default limit, 128 KiB)."""
HEADER_BYTES = 128
"""Length of the ``.npy`` header of ``pixels.npy``, magic included."""
OPAQUE = 128
"""Alpha at and above which a pixel counts as occluded (opacity >= 0.5)."""

_MAGIC = b"\x93NUMPY\x01\x00"
_HEADER_RE = re.compile(
    r"\{'descr': '\|u1', 'fortran_order': False, 'shape': \((0|[1-9]\d{0,17}),\), \}"
    r"(?: # build ([0-9a-f]{32}))? *\n"
)
_BUILD_RE = re.compile(r"[0-9a-f]{32}")
# 18 digits at most: every accepted integer fits int64, and so do sums of two of them.
_INT_RE = re.compile(r"-?(?:0|[1-9]\d{0,17})")
_FLOAT_RE = re.compile(r"(?:0|[1-9]\d{0,8})(?:\.\d{1,9})?")


class BankError(ValueError):
    """A directory that is not a valid segment bank, or one that changed under an open bank.

    Every problem met while opening or reading a bank (missing files, corrupt or inconsistent
    contents, a rebuild in place) raises this one class; its message names the file and, for the
    manifest, the row and column.
    """


@dataclass(frozen=True, slots=True)
class SegmentRecord:
    """One manifest row; see :data:`COLUMN_DOCS` for the fields."""

    segment_id: str
    source: str
    image_id: str
    object_index: int
    class_name: str
    x0: int
    y0: int
    x1: int
    y1: int
    height: int
    width: int
    area: int
    split: str
    offset: int
    opaque: int
    anchor_x: int
    anchor_y: int
    inradius: float

    @property
    def box(self) -> tuple[int, int, int, int]:
        """The segment's box ``(x0, y0, x1, y1)`` in the source image (exclusive ends)."""
        return (self.x0, self.y0, self.x1, self.y1)


# ---------------------------------------------------------------------------------------------
# pixels.npy


def npy_header(nbytes: int, build: str | None) -> bytes:
    """Return the 128-byte ``.npy`` header of a 1-D uint8 array of ``nbytes`` bytes.

    The build id follows the header's dictionary as a comment: ``numpy.load`` ignores it.
    """
    text = f"{{'descr': '|u1', 'fortran_order': False, 'shape': ({nbytes},), }}"
    if build is not None:
        text += f" # build {build}"
    body = text.ljust(HEADER_BYTES - 11) + "\n"
    if len(body) != HEADER_BYTES - 10:  # pragma: no cover (nbytes has at most 19 digits)
        raise ValueError(f"pixel count {nbytes} does not fit the header")
    return _MAGIC + len(body).to_bytes(2, "little") + body.encode("latin1")


def parse_npy_header(head: bytes, where: str) -> tuple[int, str | None]:
    """Return ``(nbytes, build)`` of a ``pixels.npy`` header (its first 128 bytes)."""
    if len(head) < HEADER_BYTES:
        raise BankError(
            f"{where} is {len(head)} bytes long, shorter than the {HEADER_BYTES}-byte .npy header"
        )
    if head[:6] != _MAGIC[:6]:
        raise BankError(f"{where} is not a .npy file (its first bytes are {head[:6]!r})")
    if head[6:8] != _MAGIC[6:]:
        raise BankError(f"{where}: .npy format version {head[6]}.{head[7]} is not 1.0")
    length = int.from_bytes(head[8:10], "little")
    if length != HEADER_BYTES - 10:
        raise BankError(f"{where}: .npy header length {length}, expected {HEADER_BYTES - 10}")
    m = _HEADER_RE.fullmatch(head[10:HEADER_BYTES].decode("latin1"))
    if m is None:
        raise BankError(f"{where}: the .npy header does not describe a 1-D uint8 array")
    return int(m.group(1)), m.group(2)


# ---------------------------------------------------------------------------------------------
# bank.json


def parse_meta(raw: bytes, where: str) -> dict[str, Any]:
    """Return the checked contents of ``bank.json``."""
    if len(raw) > MAX_META_BYTES:
        raise BankError(f"{where} is larger than {MAX_META_BYTES} bytes: not a bank's {META}")
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise BankError(f"cannot read {where}: {type(e).__name__}: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise BankError(f"{where} does not describe a segment bank (format != {FORMAT!r})")
    version = meta.get("version")
    if type(version) is not int or version not in READ_VERSIONS:
        raise BankError(
            f"{where}: bank format version {version!r} is not supported (this library reads "
            f"versions {', '.join(map(str, READ_VERSIONS))})"
        )
    for key in ("count", "nbytes"):
        v = meta.get(key)
        if type(v) is not int or not 0 <= v < 1 << 62:
            raise BankError(f"{where}: {key} must be a non-negative integer; got {v!r}")
    build = meta.get("build")
    if version >= 2 and not (isinstance(build, str) and _BUILD_RE.fullmatch(build)):
        raise BankError(f"{where}: build must be a 32-digit hex id; got {build!r}")
    if not isinstance(meta.get("source", ""), str):
        raise BankError(f"{where}: source must be a string")
    if not isinstance(meta.get("options", {}), dict):
        raise BankError(f"{where}: options must be an object")
    return meta


def is_marker(raw: bytes) -> bool:
    """Return whether ``raw`` (the bytes of a ``bank.json``) names this library's bank format."""
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return False
    return isinstance(meta, dict) and meta.get("format") == FORMAT


def dumps(obj: Any) -> str:
    """Return ``obj`` as indented, sorted JSON text (the bank's JSON files)."""
    return json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


# ---------------------------------------------------------------------------------------------
# manifest.csv


def manifest_bytes(rows: Iterable[Mapping[str, Any]]) -> bytes:
    """Return the manifest CSV (header and rows, Unix line ends) as UTF-8 bytes."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([row[c] for c in COLUMNS])
    return buf.getvalue().encode("utf-8")


def _bad(where: str, row: int, column: str, why: str) -> BankError:
    return BankError(f"{where}, row {row} (line {row + 2}), column {column}: {why}")


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def parse_manifest(raw: bytes, count: int, where: str) -> dict[str, np.ndarray]:
    """Return the manifest's columns (text as ``str`` arrays, numbers as int64 / float64).

    Checks the structure and each column's syntax; :func:`check_columns` checks the values.
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BankError(f"cannot read {where}: not UTF-8 ({e})") from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader, None)
        if header is None:
            raise BankError(f"{where} is empty (no header row)")
        rows = list(reader)
    except csv.Error as e:
        raise BankError(f"{where}, line {reader.line_num}: {e}") from None
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise BankError(f"{where} lacks the column(s) {', '.join(missing)}")
    if len(set(header)) != len(header):
        raise BankError(f"{where}: the header repeats a column name")
    if len(rows) != count:
        raise BankError(f"{where} has {len(rows)} rows but {META} says {count} segments")
    n = len(header)
    for i, row in enumerate(rows):
        if len(row) != n:
            raise BankError(f"{where}, row {i} (line {i + 2}): {len(row)} fields, expected {n}")
    by_name = dict(zip(header, zip(*rows, strict=True), strict=True)) if rows else {}
    out: dict[str, np.ndarray] = {}
    for name in COLUMNS:
        values: tuple[str, ...] = by_name.get(name, ())
        if name in _INT_COLUMNS:
            joined = "\n".join(values)
            if values and not _fullmatch_lines(_INT_RE, joined):
                i = next(k for k, v in enumerate(values) if not _INT_RE.fullmatch(v))
                raise _bad(
                    where,
                    i,
                    name,
                    f"must be an integer of at most 18 digits; got {values[i][:40]!r}",
                )
            out[name] = np.array(list(map(int, values)), np.int64)
        elif name == "inradius":
            if values and not _fullmatch_lines(_FLOAT_RE, "\n".join(values)):
                i = next(k for k, v in enumerate(values) if not _FLOAT_RE.fullmatch(v))
                raise _bad(
                    where,
                    i,
                    name,
                    f"must be a plain non-negative decimal number; got {values[i][:40]!r}",
                )
            out[name] = np.array(list(map(float, values)), np.float64)
        else:
            out[name] = np.array(values, dtype=np.str_) if values else np.zeros(0, "<U1")
    return out


def _fullmatch_lines(pattern: re.Pattern[str], joined: str) -> bool:
    # One regular expression over the whole column: every line must match.
    return re.fullmatch(f"(?:{pattern.pattern})(?:\\n(?:{pattern.pattern}))*", joined) is not None


def check_columns(cols: dict[str, np.ndarray], nbytes: int, where: str) -> None:
    """Check the manifest's values against each other and against the pixels' size.

    Every comparison is on int64 values of at most 18 digits bounded first, so no product or sum
    can wrap around.
    """
    h, w, off = cols["height"], cols["width"], cols["offset"]
    n = len(h)
    if n == 0:
        if nbytes != 0:
            raise BankError(f"{where}: no segments but {PIXELS} holds {nbytes} bytes of pixels")
        return
    for name in _TEXT_COLUMNS[:-1]:
        empty = cols[name] == ""
        if empty.any():
            raise _bad(where, _first(empty), name, "is empty")
    for name, arr in (("height", h), ("width", w)):
        bad = (arr < 1) | (arr > MAX_SIDE)
        if bad.any():
            i = _first(bad)
            raise _bad(where, i, name, f"must be in [1, {MAX_SIDE}]; got {int(arr[i])}")
    for name in ("x0", "y0", "x1", "y1", "area"):
        arr = cols[name]
        lo = 1 if name == "area" else 0
        bad = (arr < lo) | (arr > MAX_COORD)
        if bad.any():
            i = _first(bad)
            raise _bad(where, i, name, f"must be in [{lo}, {MAX_COORD}]; got {int(arr[i])}")
    for lo_name, hi_name in (("x0", "x1"), ("y0", "y1")):
        bad = cols[hi_name] <= cols[lo_name]
        if bad.any():
            raise _bad(
                where, _first(bad), hi_name, f"the box is empty (needs {hi_name} > {lo_name})"
            )
    bad = cols["object_index"] < -1
    if bad.any():
        raise _bad(where, _first(bad), "object_index", "must be -1 or more")
    bad = (off < 0) | (off > nbytes)
    if bad.any():
        i = _first(bad)
        raise _bad(where, i, "offset", f"must be in [0, {nbytes}]; got {int(off[i])}")
    size = h * w * 4  # <= 2**42 each
    order = np.argsort(off, kind="stable")
    start, end = off[order], off[order] + size[order]
    gaps = np.flatnonzero(start[1:] != end[:-1])
    if start[0] != 0 or len(gaps) or end[-1] != nbytes:
        i = int(order[0] if start[0] != 0 else (order[gaps[0] + 1] if len(gaps) else order[-1]))
        raise _bad(
            where,
            i,
            "offset",
            f"the segments' pixels do not tile the {nbytes} bytes of {PIXELS} (overlap or gap)",
        )
    bad = ~np.isin(cols["split"], SPLITS)
    if bad.any():
        i = _first(bad)
        raise _bad(
            where, i, "split", f"got {str(cols['split'][i])[:40]!r}; allowed: train, test, empty"
        )
    ids = cols["segment_id"]
    uniq, counts = np.unique(ids, return_counts=True)
    if len(uniq) != n:
        dup = uniq[counts > 1][0]
        rows = np.flatnonzero(ids == dup)
        raise _bad(
            where, int(rows[1]), "segment_id", f"{str(dup)[:60]!r} repeats row {int(rows[0])}"
        )
    for name, side in (("anchor_x", w), ("anchor_y", h)):
        a = cols[name]
        bad = (a < 0) | (a >= side)
        if bad.any():
            i = _first(bad)
            raise _bad(where, i, name, f"{int(a[i])} is outside the stored segment")
    o = cols["opaque"]
    bad = (o < 1) | (o > h * w)
    if bad.any():
        i = _first(bad)
        raise _bad(where, i, "opaque", f"must be in [1, height * width]; got {int(o[i])}")
    r = cols["inradius"]
    bad = ~((r >= 1.0) & (r <= np.minimum(h, w)))
    if bad.any():
        i = _first(bad)
        raise _bad(where, i, "inradius", f"must be in [1, min(height, width)]; got {float(r[i])}")
