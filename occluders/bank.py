"""Segment banks: object cut-outs on disk, opened memory-mapped by any process.

A bank is a directory holding

* ``manifest.csv``: one row per segment (columns :data:`COLUMNS`, described in
  :data:`COLUMN_DOCS`), in the order the segments were extracted;
* ``pixels.npy``: a 1-D uint8 ``.npy`` array holding every segment's RGBA pixels back to back;
  segment ``i`` is ``pixels[offset : offset + height * width * 4].reshape(height, width, 4)``.
  It is memory-mapped, so opening a bank decodes nothing and every process (DataLoader
  workers included) shares the same pages;
* ``bank.json``: the format name and version, the segment count and the byte size of the pixels,
  the source and the options it was built with. It is written last: a directory without it is
  not a bank;
* ``report.json`` (optional): what the build skipped and why.

Segments are straight (not premultiplied) RGBA: alpha is the opacity (255 opaque, 0
transparent), and the RGB under transparent pixels holds the colour of the nearest object pixel,
so that resizing never blends in a background colour (no halo).

Writing is atomic (:class:`BankWriter`): a bank is built in a hidden temporary directory beside
the target and renamed into place when complete, so an interrupted build leaves the previous
bank or none. :class:`SegmentBank` validates a bank when it opens it.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import numbers
import os
import shutil
import socket
import sys
import tempfile
import weakref
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .atomic import atomic_path

FORMAT = "occluders-segment-bank"
VERSION = 1

MANIFEST = "manifest.csv"
PIXELS = "pixels.npy"
META = "bank.json"
REPORT = "report.json"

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
_SPLITS = ("", "train", "test")
_HEADER_BYTES = 128  # reserved .npy header, patched with the real length at the end
OPAQUE = 128
"""Alpha at and above which a pixel counts as occluded (opacity >= 0.5)."""


class BankError(ValueError):
    """A directory that is not a valid segment bank (missing files, wrong sizes, bad rows)."""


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
# Opening a bank


class _BankData:
    """The columns and pixels of one opened bank, shared by all filtered views of it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if not path.is_dir():
            raise BankError(f"no segment bank at {str(path)!r}: not a directory")
        meta_path = path / META
        if not meta_path.is_file():
            raise BankError(
                f"{str(path)!r} is not a complete segment bank: {META} is missing (an "
                "interrupted build, or not a bank)"
            )
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise BankError(f"cannot read {meta_path}: {e}") from e
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise BankError(f"{meta_path} does not describe a segment bank (format != {FORMAT!r})")
        if meta.get("version") != VERSION:
            raise BankError(
                f"{meta_path}: bank format version {meta.get('version')!r} is not supported "
                f"(this library reads version {VERSION})"
            )
        self.meta = meta
        count, nbytes = meta.get("count"), meta.get("nbytes")
        if not isinstance(count, int) or not isinstance(nbytes, int) or count < 0 or nbytes < 0:
            raise BankError(f"{meta_path}: count and nbytes must be non-negative integers")
        self.columns = _read_manifest(path / MANIFEST, count)
        self.pixels, self.data_offset = _open_pixels(path / PIXELS, nbytes)
        _check_layout(self.columns, nbytes, path)
        self._fd: int | None = None
        self._fd_pid = -1
        names, codes = np.unique(self.columns["class_name"], return_inverse=True)
        self.class_names: tuple[str, ...] = tuple(str(n) for n in names)
        self.class_codes = codes.astype(np.int32).reshape(-1)

    def _file(self) -> int:
        """Return this process's descriptor of the pixel file (a forked child opens its own)."""
        if self._fd is None or self._fd_pid != os.getpid():
            self._fd = os.open(self.path / PIXELS, os.O_RDONLY)
            self._fd_pid = os.getpid()
            weakref.finalize(self, os.close, self._fd)
        return self._fd

    def read_segments(
        self, offsets: list[int], heights: list[int], widths: list[int]
    ) -> list[np.ndarray]:
        """Read several segments' RGBA pixels with ``pread``, each as a (h, w, 4) array."""
        fd, base, pread, frombuffer = self._file(), self.data_offset, os.pread, np.frombuffer
        return [
            frombuffer(pread(fd, h * w * 4, base + o), np.uint8).reshape(h, w, 4)
            for o, h, w in zip(offsets, heights, widths, strict=True)
        ]


def _read_manifest(path: Path, count: int) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise BankError(f"segment bank file {str(path)!r} is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise BankError(f"cannot read {path}: {e}") from e
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if header is None:
        raise BankError(f"{path} is empty (no header row)")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise BankError(f"{path} lacks the column(s) {', '.join(missing)}")
    where = [header.index(c) for c in COLUMNS]
    rows = list(reader)
    if len(rows) != count:
        raise BankError(f"{path} has {len(rows)} rows but {META} says {count} segments")
    cols: list[list[str]] = [[] for _ in COLUMNS]
    for n, row in enumerate(rows, start=2):
        if len(row) != len(header):
            raise BankError(f"{path}, line {n}: {len(row)} fields, expected {len(header)}")
        for j, k in enumerate(where):
            cols[j].append(row[k])
    out: dict[str, np.ndarray] = {}
    for name, values in zip(COLUMNS, cols, strict=True):
        if name in _INT_COLUMNS:
            try:
                out[name] = np.array([int(v) for v in values], np.int64)
            except ValueError:
                bad = next(i for i, v in enumerate(values) if not _is_int(v))
                raise BankError(
                    f"{path}, line {bad + 2}: column {name} must be an integer; got {values[bad]!r}"
                ) from None
        elif name == "inradius":
            try:
                out[name] = np.array([float(v) for v in values], np.float64)
            except ValueError:
                raise BankError(f"{path}: column inradius must hold numbers") from None
        else:
            out[name] = np.array(values, dtype=np.str_) if values else np.zeros(0, "<U1")
    return out


def _is_int(v: str) -> bool:
    try:
        int(v)
    except ValueError:
        return False
    return True


def _open_pixels(path: Path, nbytes: int) -> tuple[np.ndarray, int]:
    if not path.is_file():
        raise BankError(f"segment bank file {str(path)!r} is missing")
    try:
        if nbytes == 0:
            pixels = np.load(path)
        else:
            pixels = np.load(path, mmap_mode="r")
    except (OSError, ValueError) as e:
        raise BankError(f"cannot read {path}: {e}") from e
    if pixels.dtype != np.uint8 or pixels.ndim != 1:
        raise BankError(f"{path} must hold a 1-D uint8 array; got {pixels.dtype} {pixels.shape}")
    if pixels.shape[0] != nbytes:
        raise BankError(f"{path} holds {pixels.shape[0]} bytes but {META} says {nbytes}")
    offset = int(getattr(pixels, "offset", 0))
    # A plain ndarray view of the map: slicing it makes no np.memmap objects.
    return pixels.view(np.ndarray), offset


def _check_layout(cols: dict[str, np.ndarray], nbytes: int, path: Path) -> None:
    h, w, off = cols["height"], cols["width"], cols["offset"]
    n = len(h)
    if n == 0:
        if nbytes != 0:
            raise BankError(f"{path}: no segments but {nbytes} bytes of pixels")
        return
    if (h < 1).any() or (w < 1).any():
        i = int(np.flatnonzero((h < 1) | (w < 1))[0])
        raise BankError(f"{path}: segment row {i} has a zero or negative height or width")
    size = h * w * 4
    if int(size.sum()) != nbytes:
        raise BankError(
            f"{path}: the segments' sizes add up to {int(size.sum())} bytes but {PIXELS} holds "
            f"{nbytes}"
        )
    order = np.argsort(off, kind="stable")
    start, end = off[order], off[order] + size[order]
    if start[0] != 0 or (start[1:] != end[:-1]).any() or end[-1] != nbytes:
        raise BankError(f"{path}: the segments' offsets do not tile {PIXELS} (overlap or gap)")
    bad = ~np.isin(cols["split"], _SPLITS)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BankError(
            f"{path}: segment row {i} has split {cols['split'][i]!r}; allowed: train, test, empty"
        )
    if (cols["x1"] <= cols["x0"]).any() or (cols["y1"] <= cols["y0"]).any():
        raise BankError(f"{path}: a segment box is empty (needs x1 > x0 and y1 > y0)")
    if len(np.unique(cols["segment_id"])) != n:
        raise BankError(f"{path}: segment_id values are not unique")
    inside = (cols["anchor_x"] >= 0) & (cols["anchor_x"] < w)
    inside &= (cols["anchor_y"] >= 0) & (cols["anchor_y"] < h)
    if not inside.all() or (cols["opaque"] < 1).any() or (cols["opaque"] > h * w).any():
        raise BankError(f"{path}: a segment's anchor or opaque count is out of range")


def _check_names(values: str | Iterable[str] | None, name: str) -> tuple[str, ...] | None:
    if values is None:
        return None
    if isinstance(values, str):
        return (values,)
    try:
        out = tuple(values)
    except TypeError:
        raise TypeError(f"{name} must be a string, a sequence of strings or None") from None
    if not all(isinstance(v, str) for v in out):
        raise TypeError(f"{name} must hold strings; got {out!r}")
    return out


class SegmentBank(Sequence):
    """An opened segment bank, or a filtered view of one.

    Indexing gives a segment's RGBA pixels as a read-only uint8 array of shape
    ``(height, width, 4)``, a view of the memory-mapped file (no copy, no decoding); iteration
    yields them in manifest order. :meth:`record` gives a segment's manifest row.

    Parameters
    ----------
    path : str or os.PathLike
        The bank directory.
    split : {"train", "test"}, optional
        Keep only the segments of this split (see ``occluders bank split``). Default: all.
    classes : str or sequence of str, optional
        Keep only segments of these classes. Default: all.

    Raises
    ------
    BankError
        If the directory is not a complete, consistent bank.
    ValueError
        For an unknown split or class name, or a split the bank does not have.

    Examples
    --------
    >>> bank = SegmentBank("voc_bank", split="train")  # doctest: +SKIP
    >>> rgba = bank[0]; bank.record(0).class_name  # doctest: +SKIP
    'aeroplane'
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        split: str | None = None,
        classes: str | Iterable[str] | None = None,
    ) -> None:
        self._init(_BankData(Path(path)), None, split, classes)

    def _init(
        self,
        data: _BankData,
        rows: np.ndarray | None,
        split: str | None,
        classes: str | Iterable[str] | None,
    ) -> None:
        self._data = data
        n = len(data.class_codes)
        keep = np.ones(n, np.bool_) if rows is None else np.zeros(n, np.bool_)
        if rows is not None:
            keep[rows] = True
        if split is not None:
            if split not in ("train", "test"):
                raise ValueError(f"split must be 'train', 'test' or None; got {split!r}")
            if n and not (data.columns["split"] != "").any():
                raise ValueError(
                    f"bank {str(data.path)!r} has no train/test split; assign one with "
                    "`occluders bank split BANK`"
                )
            keep &= data.columns["split"] == split
        names = _check_names(classes, "classes")
        if names is not None:
            unknown = sorted(set(names) - set(data.class_names))
            if unknown:
                raise ValueError(
                    f"classes {unknown} are not in bank {str(data.path)!r}; it has "
                    f"{', '.join(data.class_names) or 'no classes'}"
                )
            codes = [data.class_names.index(c) for c in names]
            keep &= np.isin(data.class_codes, codes)
        self._rows = np.flatnonzero(keep)
        self._split = split
        self._classes = names
        # Per-row arrays of the view, for the fast paths (no Python objects per segment).
        cols = data.columns
        r = self._rows
        self._offset, self._height, self._width = (
            cols["offset"][r],
            cols["height"][r],
            cols["width"][r],
        )

    @property
    def path(self) -> Path:
        """The bank directory."""
        return self._data.path

    @property
    def split(self) -> str | None:
        """The split this view keeps, or None."""
        return self._split

    @property
    def meta(self) -> dict[str, Any]:
        """The contents of ``bank.json`` (source, build options, counts)."""
        return dict(self._data.meta)

    @property
    def rows(self) -> np.ndarray:
        """Manifest row numbers of the segments in this view, ascending."""
        return self._rows.copy()

    @property
    def class_names(self) -> tuple[str, ...]:
        """Sorted class names present in this view."""
        codes = np.unique(self._data.class_codes[self._rows])
        return tuple(self._data.class_names[c] for c in codes)

    @property
    def nbytes(self) -> int:
        """Bytes of pixel data in this view."""
        return int((self._height * self._width).sum() * 4)

    def __len__(self) -> int:
        return len(self._rows)

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, numbers.Integral):
            raise TypeError(f"bank index must be an int or a slice; got {type(i).__name__}")
        n = len(self._rows)
        j = int(i) + n if i < 0 else int(i)
        if not 0 <= j < n:
            raise IndexError(f"segment index {i} out of range for a bank of {n} segments")
        return j

    def __getitem__(self, i: int | slice) -> np.ndarray | SegmentBank:  # type: ignore[override]
        """Return segment ``i``'s RGBA pixels (read-only view), or a view for a slice."""
        if isinstance(i, slice):
            return self.subset(np.arange(len(self))[i])
        j = self._index(i)
        return self.rgba_at(j)

    def rgba_at(self, j: int) -> np.ndarray:
        """Return the RGBA pixels of the ``j``-th segment of the view (no bounds check)."""
        o, h, w = int(self._offset[j]), int(self._height[j]), int(self._width[j])
        return self._data.pixels[o : o + h * w * 4].reshape(h, w, 4)

    def read(self, i: int) -> np.ndarray:
        """Return a private copy of segment ``i``'s RGBA pixels, read without the shared map.

        Unlike indexing, this does not map the bank's pages into the process, so a process
        that reads many segments this way (a DataLoader worker) keeps a small resident size;
        the operating system's page cache still holds the file once for all processes.
        """
        return self.read_at(self._index(i))

    def read_at(self, j: int) -> np.ndarray:
        """Like :meth:`read` for the ``j``-th segment of the view (no bounds check)."""
        return self.read_many_at([j])[0]

    def read_many(self, indices: Sequence[int]) -> list[np.ndarray]:
        """Return private copies of several segments' pixels, in order (see :meth:`read`).

        Raises
        ------
        IndexError
            If an index is not in ``[0, len(self))``.
        """
        js = [int(j) for j in indices]
        if js and (min(js) < 0 or max(js) >= len(self._rows)):
            raise IndexError(f"segment indices must be in [0, {len(self._rows)}); got {indices!r}")
        return self.read_many_at(js)

    def read_many_at(self, js: Sequence[int] | np.ndarray) -> list[np.ndarray]:
        """Like :meth:`read_many` for view indices known to be valid (no checks).

        ``js`` may be a list of ints or an integer array (the fast path of ``Objects``).
        """
        if not hasattr(os, "pread"):  # pragma: no cover (Windows)
            return [self.rgba_at(int(j)).copy() for j in js]
        return self._data.read_segments(
            self._offset[js].tolist(), self._height[js].tolist(), self._width[js].tolist()
        )

    def __iter__(self) -> Iterator[np.ndarray]:
        for j in range(len(self._rows)):
            yield self.rgba_at(j)

    def record(self, i: int) -> SegmentRecord:
        """Return the manifest row of segment ``i`` of this view."""
        row = int(self._rows[self._index(i)])
        cols = self._data.columns
        values = {}
        for c in COLUMNS:
            v = cols[c][row]
            values[c] = str(v) if v.dtype.kind == "U" else (float(v) if c == "inradius" else int(v))
        return SegmentRecord(**values)

    def records(self) -> Iterator[SegmentRecord]:
        """Yield the manifest rows of this view, in order."""
        for i in range(len(self)):
            yield self.record(i)

    def column(self, name: str) -> np.ndarray:
        """Return one manifest column for the segments of this view (a new array)."""
        if name not in COLUMNS:
            raise ValueError(f"unknown column {name!r}; columns are {', '.join(COLUMNS)}")
        return self._data.columns[name][self._rows].copy()

    def filter(
        self, classes: str | Iterable[str] | None = None, split: str | None = None
    ) -> SegmentBank:
        """Return a view keeping only the given classes and/or split (sharing the pixels)."""
        view = SegmentBank.__new__(SegmentBank)
        view._init(self._data, self._rows, split if split is not None else self._split, classes)
        if classes is None and self._classes is not None:
            view._classes = self._classes
        return view

    def subset(self, indices: Sequence[int] | np.ndarray) -> SegmentBank:
        """Return a view of the segments at ``indices`` of this view (sorted, no duplicates)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(idx) and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise IndexError(f"subset indices out of range for a bank of {len(self)} segments")
        view = SegmentBank.__new__(SegmentBank)
        view._init(self._data, self._rows[idx], self._split, None)
        return view

    def counts(self) -> dict[tuple[str, str], int]:
        """Return the number of segments per ``(class_name, split)`` in this view."""
        cols = self._data.columns
        pairs = zip(
            cols["class_name"][self._rows].tolist(), cols["split"][self._rows].tolist(), strict=True
        )
        return dict(sorted(Counter(pairs).items()))

    def __getstate__(self) -> dict[str, Any]:
        # Pickle by reference: a spawned worker re-opens the file instead of copying pixels.
        return {"path": str(self.path), "rows": self._rows, "split": self._split, "n": self._nall}

    @property
    def _nall(self) -> int:
        return len(self._data.class_codes)

    def __setstate__(self, state: dict[str, Any]) -> None:
        data = _BankData(Path(state["path"]))
        if len(data.class_codes) != state["n"]:
            raise BankError(f"bank {state['path']!r} changed since this view was pickled")
        self._init(data, state["rows"], None, None)
        self._split = state["split"]

    def __repr__(self) -> str:
        extra = f", split={self._split!r}" if self._split else ""
        return f"SegmentBank({str(self.path)!r}{extra}) with {len(self)} segments"


def as_bank(bank: SegmentBank | str | os.PathLike[str], name: str = "bank") -> SegmentBank:
    """Return ``bank`` if it is a :class:`SegmentBank`, else open the bank at that path."""
    if isinstance(bank, SegmentBank):
        return bank
    if isinstance(bank, str | os.PathLike):
        return SegmentBank(bank)
    raise TypeError(f"{name} must be a SegmentBank or a bank directory path; got {bank!r}")


# ---------------------------------------------------------------------------------------------
# Writing a bank


def _npy_header(nbytes: int) -> bytes:
    text = f"{{'descr': '|u1', 'fortran_order': False, 'shape': ({nbytes},), }}"
    body = text.ljust(_HEADER_BYTES - 11) + "\n"
    return b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body.encode("latin1")


def _fsync(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _is_bank_dir(path: Path) -> bool:
    return (path / META).is_file() or (path / MANIFEST).is_file()


class BankWriter:
    """Builds a bank in a temporary directory beside ``out``; :meth:`commit` puts it in place.

    Use as a context manager: leaving the block with an exception removes the temporary
    directory and leaves ``out`` untouched.

    Parameters
    ----------
    out : str or os.PathLike
        The bank directory to create or replace. If it exists it must be a bank (or empty).
    source : str
        Source name written to ``bank.json`` (e.g. ``"voc2012"``).
    options : dict, optional
        Build options recorded in ``bank.json`` (JSON-serialisable, deterministic).
    """

    def __init__(
        self, out: str | os.PathLike[str], source: str, options: Mapping[str, Any] | None = None
    ) -> None:
        self.out = Path(out)
        if self.out.exists():
            if not self.out.is_dir():
                raise ValueError(f"--out {str(self.out)!r} exists and is not a directory")
            if any(self.out.iterdir()) and not _is_bank_dir(self.out):
                raise ValueError(
                    f"--out {str(self.out)!r} exists and is not a segment bank; refusing to "
                    "replace it (choose a new directory)"
                )
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.source, self.options = source, dict(options or {})
        host = socket.gethostname().replace("-", "_") or "host"
        prefix = f".{self.out.name}.partial-{host}-"
        self._remove_stale(prefix)
        self.tmp = Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=self.out.parent))
        self._pixels = open(self.tmp / PIXELS, "wb")
        self._pixels.write(_npy_header(0))
        self.rows: list[dict[str, Any]] = []
        self._ids: set[str] = set()
        self.offset = 0
        self.closed = False

    def _remove_stale(self, prefix: str) -> None:
        """Remove partial builds of this target left by dead processes on this host."""
        for p in self.out.parent.glob(f"{prefix}*"):
            try:
                pid = int(p.name[len(prefix) :].split("-", 1)[0])
            except ValueError:
                continue
            if p.is_dir() and not _pid_alive(pid):
                shutil.rmtree(p, ignore_errors=True)

    def add(
        self,
        *,
        segment_id: str,
        image_id: str,
        object_index: int,
        class_name: str,
        box: tuple[int, int, int, int],
        area: int,
        rgba: np.ndarray,
        split: str = "",
    ) -> bool:
        """Append one segment; return False (and store nothing) if it has no opaque pixel.

        ``rgba`` is a uint8 (H, W, 4) array; the derived columns (``opaque``, anchor,
        ``inradius``) are computed here.
        """
        if self.closed:
            raise RuntimeError("this BankWriter is closed")
        if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f"rgba must be uint8 (H, W, 4); got {rgba.dtype} {rgba.shape}")
        if segment_id in self._ids:
            raise ValueError(f"duplicate segment_id {segment_id!r}")
        opaque, ax, ay, inradius = segment_geometry(rgba[..., 3])
        if opaque == 0:
            return False
        h, w = rgba.shape[:2]
        self._pixels.write(np.ascontiguousarray(rgba).tobytes())
        self.rows.append(
            {
                "segment_id": segment_id,
                "source": self.source,
                "image_id": image_id,
                "object_index": int(object_index),
                "class_name": class_name,
                "x0": int(box[0]),
                "y0": int(box[1]),
                "x1": int(box[2]),
                "y1": int(box[3]),
                "height": h,
                "width": w,
                "area": int(area),
                "split": split,
                "offset": self.offset,
                "opaque": opaque,
                "anchor_x": ax,
                "anchor_y": ay,
                "inradius": f"{inradius:.3f}",
            }
        )
        self._ids.add(segment_id)
        self.offset += h * w * 4
        return True

    def commit(self, report: Mapping[str, Any] | None = None) -> Path:
        """Finish the files and rename the bank into place; return its path."""
        if self.closed:
            raise RuntimeError("this BankWriter is closed")
        f = self._pixels
        f.seek(0)
        f.write(_npy_header(self.offset))
        f.flush()
        os.fsync(f.fileno())
        f.close()
        (self.tmp / MANIFEST).write_bytes(manifest_bytes(self.rows))
        if report is not None:
            (self.tmp / REPORT).write_text(_json(report), encoding="utf-8")
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "count": len(self.rows),
            "nbytes": self.offset,
            "source": self.source,
            "options": self.options,
        }
        for name in (MANIFEST, REPORT):
            if (self.tmp / name).exists():
                _fsync(self.tmp / name)
        (self.tmp / META).write_text(_json(meta), encoding="utf-8")  # last: marks completion
        _fsync(self.tmp / META)
        _fsync(self.tmp)
        _install(self.tmp, self.out)
        _fsync(self.out.parent)
        self.closed = True
        return self.out

    def abort(self) -> None:
        """Drop the temporary directory; ``out`` is left as it was."""
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(OSError):
            self._pixels.close()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> BankWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is not None:
            self.abort()
        elif not self.closed:
            self.abort()


def _install(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``; an existing ``out`` is moved aside first, then removed."""
    if not out.exists():
        os.rename(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
    os.rename(out, old / "bank")
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old / "bank", out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _json(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def manifest_bytes(rows: Iterable[Mapping[str, Any]]) -> bytes:
    """Return the manifest CSV (header and rows, Unix line ends) as UTF-8 bytes."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([row[c] for c in COLUMNS])
    return buf.getvalue().encode("utf-8")


def segment_geometry(alpha: np.ndarray) -> tuple[int, int, int, float]:
    """Return ``(opaque, anchor_x, anchor_y, inradius)`` of a segment's alpha channel.

    ``opaque`` counts pixels with alpha >= 128; the anchor is the opaque pixel farthest from
    any non-opaque pixel or the border (the first in row-major order on ties), and
    ``inradius`` that distance in pixels. Objects scaled about the anchor keep a solid disk
    around it, so a large enough scale covers any box containing the anchor.
    """
    opaque_mask = (alpha >= OPAQUE).astype(np.uint8)
    opaque = cv2.countNonZero(opaque_mask)
    if opaque == 0:
        return 0, 0, 0, 0.0
    from scipy import ndimage

    # Exact and deterministic (OpenCV's precise transform varies in the last bits with the
    # thread count, which would move the anchor between tied pixels).
    padded = cv2.copyMakeBorder(opaque_mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    k = int(np.argmax(dist))
    ay, ax = divmod(k, alpha.shape[1])
    return opaque, ax, ay, float(dist[ay, ax])


# ---------------------------------------------------------------------------------------------
# Cutting segments out of images (shared by the VOC, COCO and folder sources)


@dataclass(frozen=True, slots=True)
class CutOptions:
    """How object pixels become a stored segment.

    Attributes
    ----------
    scale : float
        Storage scale (the paper stores VOC objects at 0.5). Shrinking uses area averaging,
        enlarging bilinear interpolation.
    border : int
        Diameter in pixels of the elliptical structuring element whose erosion marks the soft
        border band (the paper: 8, a band about 4 px wide). 0: no soft border.
    border_opacity : float
        Opacity of the border band (the paper: 0.75, alpha 192).
    """

    scale: float = 0.5
    border: int = 8
    border_opacity: float = 0.75

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and 0 < self.scale <= 4):
            raise ValueError(f"scale must be in (0, 4]; got {self.scale}")
        if isinstance(self.border, bool) or not isinstance(self.border, int) or self.border < 0:
            raise ValueError(f"border must be a non-negative int (pixels); got {self.border!r}")
        if not 0.0 <= self.border_opacity <= 1.0:
            raise ValueError(f"border_opacity must be in [0, 1]; got {self.border_opacity}")


@dataclass(frozen=True)
class SourceRules:
    """What every source's rules share: the smallest object kept, and how objects are stored.

    Attributes
    ----------
    min_area : int
        Smallest object, in pixels of its mask at full resolution.
    scale, border, border_opacity
        As in :class:`CutOptions`.
    """

    min_area: int = 500
    scale: float = 0.5
    border: int = 8
    border_opacity: float = 0.75

    def __post_init__(self) -> None:
        if isinstance(self.min_area, bool) or not isinstance(self.min_area, int):
            raise TypeError(f"min_area must be an int (pixels); got {self.min_area!r}")
        if self.min_area < 1:
            raise ValueError(f"min_area must be at least 1 pixel; got {self.min_area}")
        self.cut_options()  # validates scale and border

    def cut_options(self) -> CutOptions:
        """Return the storage options as :class:`CutOptions`."""
        return CutOptions(self.scale, self.border, self.border_opacity)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Return the tight box ``(x0, y0, x1, y1)`` (exclusive ends) of a mask's nonzero pixels."""
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8) if mask.dtype == np.bool_ else mask)
    if w == 0 or h == 0:
        return None
    return (x, y, x + w, y + h)


def bleed(rgb: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Return ``rgb`` with each pixel outside ``inside`` set to the nearest inside pixel's colour.

    Transparent pixels then carry object colours, so resizing straight RGBA mixes no background
    colour into the edge.
    """
    from scipy import ndimage

    if inside.all() or not inside.any():
        return rgb
    iy, ix = ndimage.distance_transform_edt(~inside, return_distances=False, return_indices=True)
    return rgb[iy, ix]


def soft_alpha(hard: np.ndarray, border: int, opacity: float) -> np.ndarray:
    """Return the alpha of a hard mask with a soft border: 255 inside, ``opacity`` on the band.

    The band is what an erosion with a ``border`` x ``border`` ellipse removes (about
    ``border / 2`` pixels wide). Its alpha is the smallest whose opacity is at least
    ``opacity`` (0.75 gives 192, as in the paper). Pixels outside the array count as
    background, so edges at the array's border soften too. ``border`` 0 gives a hard edge.
    """
    hard = hard.astype(np.uint8)
    alpha = hard * np.uint8(255)
    if border > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (border, border))
        eroded = cv2.erode(hard, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        alpha[hard > eroded] = min(math.ceil(opacity * 255 - 1e-9), 255)
    return alpha


def cut_segment(
    rgb: np.ndarray,
    alpha: np.ndarray,
    options: CutOptions,
    soften: bool = True,
) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """Cut an object out of an image as a stored RGBA segment.

    Parameters
    ----------
    rgb : numpy.ndarray
        uint8 (H, W, 3) source image.
    alpha : numpy.ndarray
        uint8 (H, W) opacity of the object: 255 (or any nonzero value with ``soften``) on the
        object, 0 elsewhere.
    options : CutOptions
        Storage scale and soft border.
    soften : bool
        Treat ``alpha`` as a hard mask (nonzero = object) and give it the soft border of
        ``options``; False keeps ``alpha`` as the opacity (cut-outs that have their own).

    Returns
    -------
    (rgba, box) or None
        The segment, cropped to the tight box of the object's nonzero pixels and scaled, and
        that box in the source image; None for an empty mask.
    """
    box = mask_box(alpha)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    a = alpha[y0:y1, x0:x1]
    c = rgb[y0:y1, x0:x1]
    if soften:
        a = soft_alpha(a > 0, options.border, options.border_opacity)
    c = bleed(c, a > 0)
    rgba = np.dstack([c, a])
    if options.scale != 1.0:
        h, w = a.shape
        size = (
            max(math.floor(w * options.scale + 0.5), 1),
            max(math.floor(h * options.scale + 0.5), 1),
        )
        interp = cv2.INTER_AREA if options.scale < 1 else cv2.INTER_LINEAR
        rgba = cv2.resize(rgba, size, interpolation=interp)
    return np.ascontiguousarray(rgba), box


# ---------------------------------------------------------------------------------------------
# The parallel build shared by every source


@dataclass(slots=True)
class Cut:
    """One segment produced by a source's worker, ready for :meth:`BankWriter.add`."""

    segment_id: str
    image_id: str
    object_index: int
    class_name: str
    box: tuple[int, int, int, int]
    area: int
    rgba: np.ndarray


@dataclass(slots=True)
class TaskResult:
    """What a worker made of one task (one source image).

    ``skipped`` counts objects left out by a rule (reason -> count); ``problems`` lists
    ``(file, reason)`` for unreadable or inconsistent input files.
    """

    cuts: list[Cut] = field(default_factory=list)
    skipped: Counter = field(default_factory=Counter)
    problems: list[tuple[str, str]] = field(default_factory=list)
    used: bool = False


@dataclass
class BuildReport:
    """What a build did: counts, rules' skips and the problem files.

    Attributes
    ----------
    source : str
        Source name.
    inputs : int
        Tasks processed (annotation files, images).
    images_used : int
        Source images at least one segment came from.
    segments : int
        Segments written.
    segments_per_class : dict
        Segments written per class.
    skipped : dict
        Objects left out, per reason.
    problems : list of (str, str)
        Unreadable or inconsistent files and why; their objects are left out.
    """

    source: str
    inputs: int = 0
    images_used: int = 0
    segments: int = 0
    segments_per_class: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    problems: list[tuple[str, str]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Return the report as JSON-ready data (what ``report.json`` holds)."""
        return {
            "source": self.source,
            "inputs": self.inputs,
            "images_used": self.images_used,
            "segments": self.segments,
            "segments_per_class": dict(sorted(self.segments_per_class.items())),
            "skipped_objects": dict(sorted(self.skipped.items())),
            "problem_files": len(self.problems),
            "problems": [{"file": f, "reason": r} for f, r in self.problems],
        }

    def summary(self) -> str:
        """Return a short human-readable summary (several lines)."""
        lines = [
            f"{self.segments} segments of {len(self.segments_per_class)} classes from "
            f"{self.images_used} images ({self.inputs} inputs read)",
        ]
        if self.skipped:
            parts = ", ".join(f"{r}: {n}" for r, n in sorted(self.skipped.items()))
            lines.append(f"objects skipped by rule: {parts}")
        if self.problems:
            lines.append(f"{len(self.problems)} file(s) skipped as missing or corrupt:")
            lines.extend(f"  {f}: {r}" for f, r in self.problems)
        return "\n".join(lines)


class BuildError(Exception):
    """A build refused to finish (``strict`` with problem files); the old bank is untouched."""

    def __init__(self, message: str, report: BuildReport) -> None:
        super().__init__(message)
        self.report = report


_WORK: Callable[[Any], TaskResult] | None = None


def _init_worker(work: Callable[[Any], TaskResult]) -> None:
    global _WORK
    _WORK = work
    cv2.setNumThreads(1)  # the workers are the parallelism; safe here (not a forked copy)


def _run_task(task: Any) -> TaskResult:
    assert _WORK is not None
    return _WORK(task)


def _pool_context() -> Any:
    """Return a start method that gives workers a fresh OpenCV.

    Forking a process whose OpenCV thread pool has run can deadlock the child.
    """
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def available_cpus() -> int:
    """Return the number of CPUs this process may run on."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def build_bank(
    out: str | os.PathLike[str],
    source: str,
    tasks: Sequence[Any],
    work: Callable[[Any], TaskResult],
    *,
    options: Mapping[str, Any] | None = None,
    workers: int = 1,
    progress: bool = False,
    strict: bool = False,
    desc: str = "extracting",
    prefilter: Mapping[str, int] | None = None,
) -> BuildReport:
    """Run ``work`` over ``tasks`` (in parallel) and write the segments, in task order, to a bank.

    The order of the segments, and so the manifest, does not depend on ``workers``.

    Parameters
    ----------
    out : str or os.PathLike
        Bank directory to create or replace (atomically).
    source : str
        Source name for the manifest's ``source`` column.
    tasks : sequence
        Picklable work items, one per source image.
    work : callable
        Picklable function (module-level, or a ``functools.partial`` of one) from a task to a
        :class:`TaskResult`.
    options : dict, optional
        Build options recorded in ``bank.json``.
    workers : int
        Worker processes; 1 runs in this process.
    progress : bool
        Show a tqdm progress bar on stderr.
    strict : bool
        Raise :class:`BuildError` instead of writing a bank if any input file is a problem.
    desc : str
        Progress bar label.
    prefilter : dict, optional
        Objects the caller already skipped by rule (reason -> count), added to the report.

    Returns
    -------
    BuildReport
    """
    from tqdm import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int; got {workers!r}")
    report = BuildReport(source=source)
    skipped: Counter = Counter(prefilter or {})
    per_class: Counter = Counter()
    workers = min(workers, max(len(tasks), 1))
    with BankWriter(out, source, options) as writer:
        pool = None
        if workers > 1:
            # The work function travels once per worker (a tar's index can be large), the
            # tasks in chunks; imap keeps the task order.
            pool = _pool_context().Pool(workers, initializer=_init_worker, initargs=(work,))
            chunk = max(1, min(16, len(tasks) // (workers * 8)))
            results: Iterable[TaskResult] = pool.imap(_run_task, tasks, chunksize=chunk)
        else:
            results = map(work, tasks)
        try:
            bar = tqdm(
                results,
                total=len(tasks),
                desc=desc,
                unit="img",
                disable=not progress,
                file=sys.stderr,
                dynamic_ncols=True,
            )
            for result in bar:
                report.inputs += 1
                skipped.update(result.skipped)
                report.problems.extend(result.problems)
                wrote = False
                for cut in result.cuts:
                    if writer.add(
                        segment_id=cut.segment_id,
                        image_id=cut.image_id,
                        object_index=cut.object_index,
                        class_name=cut.class_name,
                        box=cut.box,
                        area=cut.area,
                        rgba=cut.rgba,
                    ):
                        per_class[cut.class_name] += 1
                        wrote = True
                    else:
                        skipped["no opaque pixel after scaling"] += 1
                report.images_used += wrote
            bar.close()
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
        report.segments = len(writer.rows)
        report.segments_per_class = dict(per_class)
        report.skipped = dict(skipped)
        if strict and report.problems:
            raise BuildError(
                f"{len(report.problems)} input file(s) are missing or corrupt (--strict); "
                "no bank was written",
                report,
            )
        writer.commit(report.as_dict())
    return report


# ---------------------------------------------------------------------------------------------
# Train/test split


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
    bank = SegmentBank(path)
    data = bank._data
    cols = data.columns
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
    with atomic_path(data.path / MANIFEST) as tmp:
        tmp.write_bytes(manifest_bytes(rows))
    return SegmentBank(path).counts()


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
