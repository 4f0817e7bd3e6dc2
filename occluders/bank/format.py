"""The on-disk format of a segment bank, and its checked parsing.

Everything here reads bytes that may be corrupt, truncated or hostile, and turns any problem into
a :class:`BankError` that names the file, and for the manifest the row and column.
"""

from __future__ import annotations

import csv
import io
import json
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .skeleton import Skeleton

FORMAT = "occluders-segment-bank"
VERSION = 3
"""The newest format version this library writes: version 3 is a people bank (a skeleton in
``bank.json`` and every segment's keypoints in ``keypoints.npy``)."""
OBJECT_VERSION = 2
"""The format version of the object banks this library writes (unchanged since 0.1.0, so
earlier versions of the library open them)."""
READ_VERSIONS = (1, 2, 3)
"""Format versions this library opens (version 1 banks carry no build id; version 3 banks are
people banks)."""

MANIFEST = "manifest.csv"
PIXELS = "pixels.npy"
META = "bank.json"
REPORT = "report.json"
SHARD = "shard.json"
"""What a shard bank (one part of a sharded build) records for the merge."""
KEYPOINTS = "keypoints.npy"
"""People banks only: every segment's keypoints, float32 ``(count, K, 3)`` in manifest order."""
BANK_FILES = (MANIFEST, PIXELS, META, REPORT, SHARD, KEYPOINTS)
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
_KEYPOINTS_HEADER_RE = re.compile(
    r"\{'descr': '<f4', 'fortran_order': False, 'shape': \((0|[1-9]\d{0,17}), "
    r"([1-9]\d{0,3}), 3\), \} # build ([0-9a-f]{32}) *\n"
)
MAX_KEYPOINT_COORD = float(1 << 24)
"""Largest absolute keypoint coordinate a people bank may hold, in stored pixels."""
_BUILD_RE = re.compile(r"[0-9a-f]{32}")
# 18 digits at most: every accepted integer fits int64, and so do sums of two of them.
_INT_RE = re.compile(r"-?(?:0|[1-9]\d{0,17})")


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


def keypoints_header(count: int, k: int, build: str) -> bytes:
    """Return the 128-byte ``.npy`` header of ``keypoints.npy``: float32 ``(count, k, 3)``.

    The build id follows the dictionary as a comment, as in ``pixels.npy``.
    """
    text = (
        f"{{'descr': '<f4', 'fortran_order': False, 'shape': ({count}, {k}, 3), }} # build {build}"
    )
    body = text.ljust(HEADER_BYTES - 11) + "\n"
    if len(body) != HEADER_BYTES - 10:  # pragma: no cover (count has at most 18 digits)
        raise ValueError(f"keypoint count {count} does not fit the header")
    return _MAGIC + len(body).to_bytes(2, "little") + body.encode("latin1")


def parse_keypoints(raw: bytes, count: int, k: int, build: str | None, where: str) -> np.ndarray:
    """Return the checked keypoints of ``keypoints.npy`` as float32 ``(count, k, 3)``.

    ``x, y`` of a keypoint with ``v = 0`` are NaN; every ``v`` is 0, 1 or 2, and a labelled
    keypoint's coordinates are finite and at most :data:`MAX_KEYPOINT_COORD` in size.
    """
    head = raw[:HEADER_BYTES]
    if len(head) < HEADER_BYTES or head[:8] != _MAGIC or head[8:10] != (118).to_bytes(2, "little"):
        raise BankError(
            f"{where} does not start with the {HEADER_BYTES}-byte .npy header of a bank"
        )
    m = _KEYPOINTS_HEADER_RE.fullmatch(head[10:].decode("latin1"))
    if m is None:
        raise BankError(f"{where}: the .npy header does not describe float32 (N, K, 3) keypoints")
    n, kk, file_build = int(m.group(1)), int(m.group(2)), m.group(3)
    if file_build != build:
        raise BankError(
            f"{where} belongs to build {file_build} but {META} to build {build}: the files come "
            "from different builds"
        )
    if (n, kk) != (count, k):
        raise BankError(
            f"{where} holds ({n}, {kk}, 3) keypoints but {META} says {count} segments of a "
            f"skeleton of {k} keypoints"
        )
    if len(raw) != HEADER_BYTES + count * k * 12:
        raise BankError(
            f"{where} is {len(raw)} bytes long; its header says {HEADER_BYTES + count * k * 12}"
        )
    arr = np.frombuffer(raw, "<f4", offset=HEADER_BYTES).reshape(count, k, 3).astype(np.float32)
    v = arr[..., 2]
    bad = ~np.isin(v, (0.0, 1.0, 2.0))
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise BankError(f"{where}: segment row {i} has a visibility that is not 0, 1 or 2")
    labelled = v > 0
    xy = arr[..., :2]
    bad = labelled & ~(np.abs(xy) <= MAX_KEYPOINT_COORD).all(axis=2)
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise BankError(
            f"{where}: segment row {i} has a labelled keypoint whose x or y is not finite or "
            f"larger than {MAX_KEYPOINT_COORD:g}"
        )
    xy[~labelled] = np.nan
    return arr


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
    if version >= 3:
        if "skeleton" not in meta:
            raise BankError(f"{where}: a version 3 bank (a people bank) must record its skeleton")
        meta_skeleton(meta, where)
    return meta


def meta_skeleton(meta: dict[str, Any], where: str) -> Skeleton | None:
    """Return the skeleton a checked ``bank.json`` records, or None for an object bank.

    Only version 3 banks are people banks; a ``skeleton`` entry in an earlier version's
    ``bank.json`` is not read.
    """
    if meta["version"] < 3:
        return None
    try:
        return Skeleton.from_dict(meta["skeleton"])
    except (TypeError, ValueError) as e:
        raise BankError(f"{where}: skeleton: {e}") from None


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
    A manifest without quoted fields (what :class:`~occluders.bank.BankWriter` writes for
    ordinary ids and class names) is split and converted in numpy, a few operations per
    column group; any other goes through the ``csv`` module, and so does locating a bad field.
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BankError(f"cannot read {where}: not UTF-8 ({e})") from None
    if not text:
        raise BankError(f"{where} is empty (no header row)")
    grid = _Grid.of(raw) if b'"' not in raw and b"\r" not in raw else None
    if grid is not None:
        header, nrows = grid.header, grid.nrows
    else:
        header, rows = _read_csv(text, where)
        nrows = len(rows)
        for i, row in enumerate(rows):
            if len(row) != len(header):
                why = f"{len(row)} fields, expected {len(header)}"
                raise BankError(f"{where}, row {i} (line {i + 2}): {why}")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise BankError(f"{where} lacks the column(s) {', '.join(missing)}")
    if len(set(header)) != len(header):
        raise BankError(f"{where}: the header repeats a column name")
    if nrows != count:
        raise BankError(f"{where} has {nrows} rows but {META} says {count} segments")
    if nrows == 0:
        empty = {c: np.zeros(0, np.int64) for c in _INT_COLUMNS}
        empty.update({c: np.zeros(0, "<U1") for c in _TEXT_COLUMNS})
        empty["inradius"] = np.zeros(0, np.float64)
        return {c: empty[c] for c in COLUMNS}
    if grid is not None:
        cols = grid.parse()
        if cols is not None:
            return cols
        rows = grid.rows(text)
    by_name = {name: [row[j] for row in rows] for j, name in enumerate(header)}
    return _parse_strings(by_name, where)


class _Grid:
    """An unquoted CSV whose rows all have the header's number of fields, as bytes."""

    def __init__(self, b: np.ndarray, seps: np.ndarray, n: int, header: list[str]) -> None:
        self.b, self.seps, self.n, self.header = b, seps, n, header
        self.nrows = len(seps) // n - 1
        self._column: np.ndarray | None = None

    @classmethod
    def of(cls, raw: bytes) -> _Grid | None:
        """Return the grid of ``raw``, or None if it is not a plain CSV of equal rows."""
        if not raw.endswith(b"\n"):
            return None
        b = np.frombuffer(raw, np.uint8)
        seps = np.flatnonzero((b == 44) | (b == 10))
        line_end = b[seps] == 10
        first_end = int(seps[np.argmax(line_end)])
        n = int(np.count_nonzero(b[:first_end] == 44)) + 1
        # Every row has n fields: every n-th separator, and only those, ends a line.
        if len(seps) != n * int(line_end.sum()) or not line_end[n - 1 :: n].all():
            return None
        if max(int(seps[0]), int(np.diff(seps).max(initial=0))) > MAX_FIELD_BYTES:
            return None  # the csv module names the line
        return cls(b, seps, n, raw[:first_end].decode("utf-8").split(","))

    def select(self, names: Sequence[str]) -> bytes:
        """Return the fields of the columns ``names`` (header order), row after row, "," joined."""
        if self._column is None:  # the column of each byte (a separator: of the field it ends)
            n, seps = self.n, self.seps
            per_field = np.tile(np.arange(n, dtype=np.uint16), len(seps) // n)
            per_field[:n] = n  # the header: no column
            lengths = np.diff(seps, prepend=-1)  # each field's bytes and its separator
            self._column = np.repeat(per_field, lengths)
        wanted = np.zeros(self.n + 1, np.bool_)
        wanted[[self.header.index(c) for c in names]] = True
        out = self.b[wanted[self._column]]
        out[out == 10] = 44
        return out[:-1].tobytes()

    def parse(self) -> dict[str, np.ndarray] | None:
        """Return the columns, or None if a numeric field is malformed."""
        ints_order = [c for c in self.header if c in _INT_COLUMNS]
        ints = _parse_ints(self.select(ints_order), len(ints_order) * self.nrows)
        radius = _parse_floats(self.select(["inradius"]), self.nrows)
        if ints is None or radius is None:
            return None
        ints = ints.reshape(self.nrows, len(ints_order))
        out = {c: np.ascontiguousarray(ints[:, k]) for k, c in enumerate(ints_order)}
        out["inradius"] = radius
        text_order = [c for c in self.header if c in _TEXT_COLUMNS]
        texts = self.select(text_order).decode("utf-8").split(",")
        for k, c in enumerate(text_order):
            out[c] = np.array(texts[k :: len(text_order)], dtype=np.str_)
        return {c: out[c] for c in COLUMNS}

    def rows(self, text: str) -> list[list[str]]:
        """Return the rows as lists of strings (the slow path)."""
        return [line.split(",") for line in text[:-1].split("\n")[1:]]


def _parse_strings(by_name: dict[str, list[str]], where: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in _INT_COLUMNS:
        values = by_name[name]
        for i, v in enumerate(values):
            if not _INT_RE.fullmatch(v):
                why = f"must be an integer of at most 18 digits; got {v[:40]!r}"
                raise _bad(where, i, name, why)
        out[name] = np.array(list(map(int, values)), np.int64)
    values = by_name["inradius"]
    for i, v in enumerate(values):
        if not _is_float(v):
            raise _bad(where, i, "inradius", f"must be a number; got {v[:40]!r}")
    out["inradius"] = np.array(list(map(float, values)), np.float64)
    for name in _TEXT_COLUMNS:
        out[name] = np.array(by_name[name], dtype=np.str_)
    return {c: out[c] for c in COLUMNS}


def _read_csv(text: str, where: str) -> tuple[list[str], list[list[str]]]:
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader, None)
        if header is None:
            raise BankError(f"{where} is empty (no header row)")
        return header, list(reader)
    except csv.Error as e:
        raise BankError(f"{where}, line {reader.line_num}: {e}") from None


_FLOAT_BYTES = np.zeros(256, np.bool_)
_FLOAT_BYTES[list(b"0123456789.,-+eE")] = True


def _parse_ints(joined: bytes, count: int) -> np.ndarray | None:
    """Parse ``count`` comma-separated integers; None if any is not in canonical form.

    Canonical: decimal digits only, at most 18 (so that values and their sums fit int64), an
    optional leading ``-``, no leading zero, no ``-0``.
    """
    b = np.frombuffer(joined, np.uint8)
    digit, comma, minus = (b - 48) < 10, b == 44, b == 45  # uint8: b < 48 wraps around
    if not (digit | comma | minus).all():
        return None
    starts = np.concatenate(([0], np.flatnonzero(comma) + 1))
    ends = np.concatenate((np.flatnonzero(comma), [len(b)]))
    if len(starts) != count or (ends <= starts).any():
        return None
    neg = minus[starts]
    first = starts + neg  # the first digit
    width = ends - first
    if (width < 1).any() or (width > 18).any() or int(minus.sum()) != int(neg.sum()):
        return None  # empty, too long, or a "-" elsewhere than first
    if ((b[np.minimum(first, len(b) - 1)] == 48) & ((width > 1) | neg)).any():
        return None  # a leading zero, or "-0"
    out = np.fromstring(joined, dtype=np.int64, sep=",")
    return out if out.size == count else None


def _parse_floats(joined: bytes, count: int) -> np.ndarray | None:
    """Parse ``count`` comma-separated decimal numbers; None if any is not one."""
    b = np.frombuffer(joined, np.uint8)
    if not _FLOAT_BYTES[b].all() or int((b == 44).sum()) != count - 1:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # numpy's warning for bad text
        try:
            out = np.fromstring(joined, dtype=np.float64, sep=",")
        except (ValueError, DeprecationWarning):
            return None
    return out if out.size == count else None


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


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
