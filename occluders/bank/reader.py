"""Opening a segment bank: checked reads of one build, held open by a file descriptor."""

from __future__ import annotations

import numbers
import os
import re
import stat
import weakref
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .format import (
    COLUMNS,
    HEADER_BYTES,
    KEYPOINTS,
    MANIFEST,
    MAX_META_BYTES,
    META,
    PIXELS,
    BankError,
    SegmentRecord,
    check_columns,
    meta_skeleton,
    parse_keypoints,
    parse_manifest,
    parse_meta,
    parse_npy_header,
)
from .skeleton import Skeleton

LEFTOVER_RE = re.compile(r"\..+\.(partial|old)-.*")
"""Names of the directories a build works in beside its target (never a bank)."""
MAX_MANIFEST_BYTES = 1 << 31
OPEN_FLAGS = os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0)
"""How bank files are opened: read-only, and non-blocking, so that a FIFO or device in place of
a bank file does not block the open (it is then refused as not a regular file)."""


def _open(name: str, dir_fd: int, where: str) -> int:
    """Open bank file ``name`` in the directory ``dir_fd``; ``where`` names it in errors."""
    try:
        return os.open(name, OPEN_FLAGS, dir_fd=dir_fd)
    except FileNotFoundError:
        raise BankError(f"segment bank file {where!r} is missing") from None
    except OSError as e:
        raise BankError(f"cannot open {where}: {e}") from None


def read_all(name: str, dir_fd: int, limit: int, where: str) -> bytes:
    """Return the bytes of the regular file ``name`` in ``dir_fd``, at most ``limit`` of them.

    ``where`` names the file in the :class:`BankError` raised when it is missing, not a regular
    file, or larger than ``limit``.
    """
    fd = _open(name, dir_fd, where)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise BankError(f"{where} is not a regular file")
        if st.st_size > limit:
            raise BankError(f"{where} is {st.st_size} bytes, more than the {limit} a bank's holds")
        chunks, size = [], 0
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
            if size > limit:
                raise BankError(f"{where} grows past {limit} bytes while being read")
        return b"".join(chunks)
    except OSError as e:
        raise BankError(f"cannot read {where}: {e}") from None
    finally:
        os.close(fd)


class _BankData:
    """The columns of one opened bank and a descriptor of its pixels, shared by all its views.

    The bank's three files are opened relative to one descriptor of the directory, so they come
    from the same build even while the bank is replaced. The pixel file stays open: the bank
    keeps reading the build it opened (so do forked children, which inherit the descriptor), and
    every read checks that the file was not changed in place.
    """

    def __init__(self, path: Path, leftover_ok: bool = False) -> None:
        self.path = path
        if not leftover_ok and LEFTOVER_RE.fullmatch(path.name):
            raise BankError(
                f"{str(path)!r} is a leftover of an interrupted build or rebuild (the next build "
                "of its bank removes it), not a segment bank"
            )
        for attempt in range(3):
            try:
                dfd = os.open(path, OPEN_FLAGS | getattr(os, "O_DIRECTORY", 0))
            except FileNotFoundError:
                # Opening reads, never renames: putting back a bank that an interrupted rebuild
                # moved aside is recover()'s (and the next build's) work.
                raise BankError(
                    f"no segment bank at {str(path)!r}: not a directory (if a rebuild of it was "
                    "interrupted, occluders.bank.recover(path) or the next build puts the "
                    "previous bank back)"
                ) from None
            except NotADirectoryError:
                raise BankError(f"no segment bank at {str(path)!r}: not a directory") from None
            except OSError as e:
                raise BankError(f"cannot open the segment bank {str(path)!r}: {e}") from None
            try:
                self._open(dfd)
                return
            except BankError:
                # A rebuild may have replaced the directory while it was read: open the new one.
                if attempt == 2 or not self._replaced(dfd):
                    raise
            finally:
                os.close(dfd)

    def _replaced(self, dfd: int) -> bool:
        try:
            return os.stat(self.path).st_ino != os.fstat(dfd).st_ino
        except OSError:
            return False

    def _open(self, dfd: int) -> None:
        path = self.path
        self.meta = parse_meta(self._meta_bytes(dfd), str(path / META))
        self.build: str | None = self.meta.get("build")
        self._fd = self._open_pixels(dfd)
        self._finalizer = weakref.finalize(self, os.close, self._fd)
        try:
            self._check_pixels()
            where = str(path / MANIFEST)
            raw = read_all(MANIFEST, dfd, MAX_MANIFEST_BYTES, where)
            self.columns = parse_manifest(raw, self.meta["count"], where)
            check_columns(self.columns, self.meta["nbytes"], where)
            self.skeleton: Skeleton | None = meta_skeleton(self.meta, str(path / META))
            self.keypoints: np.ndarray | None = None
            if self.skeleton is not None:
                where = str(path / KEYPOINTS)
                count, k = self.meta["count"], len(self.skeleton)
                # Some slack: a file of another shape is named by its header, not its size.
                raw = read_all(KEYPOINTS, dfd, HEADER_BYTES + count * k * 12 + (1 << 20), where)
                self.keypoints = parse_keypoints(raw, count, k, self.build, where)
        except BaseException:
            self._finalizer()
            raise
        names, codes = np.unique(self.columns["class_name"], return_inverse=True)
        self.class_names: tuple[str, ...] = tuple(str(n) for n in names)
        self.class_codes = codes.astype(np.int32).reshape(-1)

    def _meta_bytes(self, dfd: int) -> bytes:
        try:
            os.stat(META, dir_fd=dfd)
        except FileNotFoundError:
            raise BankError(
                f"{str(self.path)!r} is not a complete segment bank: {META} is missing (an "
                "interrupted build, or not a bank)"
            ) from None
        except OSError as e:
            raise BankError(f"cannot read {self.path / META}: {e}") from None
        return read_all(META, dfd, MAX_META_BYTES, str(self.path / META))

    def _open_pixels(self, dfd: int) -> int:
        return _open(PIXELS, dfd, str(self.path / PIXELS))

    def _check_pixels(self) -> None:
        where = str(self.path / PIXELS)
        try:
            st = os.fstat(self._fd)
            head = os.pread(self._fd, HEADER_BYTES, 0)
        except OSError as e:
            raise BankError(f"cannot read {where}: {e}") from None
        if not stat.S_ISREG(st.st_mode):
            raise BankError(f"{where} is not a regular file")
        nbytes, build = parse_npy_header(head, where)
        if nbytes != self.meta["nbytes"]:
            raise BankError(f"{where} holds {nbytes} bytes but {META} says {self.meta['nbytes']}")
        if st.st_size != HEADER_BYTES + nbytes:
            raise BankError(
                f"{where} is {st.st_size} bytes long; its header and {META} say "
                f"{HEADER_BYTES + nbytes} (a truncated or extended file)"
            )
        if build != self.build:
            raise BankError(
                f"{where} belongs to build {build} but {META} to build {self.build}: the files "
                "come from different builds"
            )
        self._stat = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)

    def check_unchanged(self) -> None:
        """Raise :class:`BankError` if the pixel file was changed in place since the open."""
        try:
            st = os.fstat(self._fd)
        except OSError as e:
            raise BankError(f"cannot read {self.path / PIXELS}: {e}") from None
        if (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns) != self._stat:
            raise BankError(
                f"segment bank {str(self.path)!r} was rebuilt since it was opened ({PIXELS} was "
                "changed in place); open it again"
            )

    def read_segments(
        self, offsets: list[int], heights: list[int], widths: list[int]
    ) -> list[np.ndarray]:
        """Read several segments' RGBA pixels with ``pread``, each as a (h, w, 4) array."""
        fd, pread, frombuffer = self._fd, os.pread, np.frombuffer
        out = []
        try:
            for o, h, w in zip(offsets, heights, widths, strict=True):
                n = h * w * 4
                data = pread(fd, n, HEADER_BYTES + o)
                if len(data) != n:
                    self.check_unchanged()
                    raise BankError(f"{self.path / PIXELS} ends before segment byte {o + n}")
                out.append(frombuffer(data, np.uint8).reshape(h, w, 4))
        except OSError as e:
            raise BankError(f"cannot read {self.path / PIXELS}: {e}") from None
        self.check_unchanged()  # after the reads: a change during them is seen too
        return out

    def identity(self) -> tuple[Any, ...]:
        """Return what a re-opened bank must match to be the same build."""
        return (self.build, len(self.class_codes), self.meta["nbytes"]) + (
            () if self.build is not None else self._stat[1:]
        )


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
    ``(height, width, 4)``, read from the pixel file (no decoding); iteration yields them in
    manifest order. :meth:`record` gives a segment's manifest row. A people bank (format
    version 3) also has a :attr:`skeleton` and each segment's :meth:`keypoints`; an object
    bank's :attr:`skeleton` is None.

    The bank keeps reading the build it opened, even after the directory is rebuilt in place
    (it holds the pixel file open; forked processes share that descriptor). A pixel file changed
    in place, or a pickled view re-opened on another build, raises :class:`BankError` ("was
    rebuilt since it was opened") rather than mixing two builds.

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
        If the directory is not a complete, consistent bank (the message names the file, and for
        the manifest the row and column), or a read finds the bank changed since it was opened.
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
    def skeleton(self) -> Skeleton | None:
        """The skeleton of a people bank's keypoints, or None for an object bank."""
        return self._data.skeleton

    def keypoints(self, i: int) -> np.ndarray:
        """Return segment ``i``'s keypoints: float64 ``(K, 3)`` ``x, y, v`` (a new array).

        ``x, y`` are in the stored segment's pixel coordinates (pixel ``(col, row)`` of
        ``bank[i]`` spans ``[col, col + 1) x [row, row + 1)``), ``v`` is COCO's visibility
        (0 not labelled, with NaN coordinates; 1 labelled, not visible; 2 visible). A
        keypoint may lie outside the stored segment (COCO labels joints beyond a mask).

        Raises
        ------
        ValueError
            If the bank is an object bank (it has no keypoints).
        """
        return self.keypoints_at([self._index(i)])[0]

    def keypoints_at(self, js: Sequence[int] | np.ndarray) -> np.ndarray:
        """Like :meth:`keypoints` for several view indices known to be valid: ``(n, K, 3)``."""
        kp = self._data.keypoints
        if kp is None:
            raise ValueError(
                f"bank {str(self.path)!r} is an object bank: it has no keypoints (build a people "
                "bank with `occluders bank from-coco --people` or `from-folder --keypoints`)"
            )
        return kp[self._rows[np.asarray(js, dtype=np.intp)]].astype(np.float64)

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
        return self.read_many_at([j])[0]

    def read(self, i: int) -> np.ndarray:
        """Return segment ``i``'s RGBA pixels (a read-only array of its own); same as ``bank[i]``.

        Segments are read with ``pread`` at checked offsets, never memory-mapped, so a process
        that reads many segments (a DataLoader worker) keeps a small resident size; the
        operating system's page cache still holds the file once for all processes.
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
        return self._data.read_segments(
            self._offset[js].tolist(), self._height[js].tolist(), self._width[js].tolist()
        )

    def __iter__(self) -> Iterator[np.ndarray]:
        for j in range(len(self._rows)):
            yield self.read_many_at([j])[0]

    def record(self, i: int) -> SegmentRecord:
        """Return the manifest row of segment ``i`` of this view."""
        row = int(self._rows[self._index(i)])
        cols = self._data.columns

        def text(c: str) -> str:
            return str(cols[c][row])

        def integer(c: str) -> int:
            return int(cols[c][row])

        return SegmentRecord(
            segment_id=text("segment_id"),
            source=text("source"),
            image_id=text("image_id"),
            object_index=integer("object_index"),
            class_name=text("class_name"),
            x0=integer("x0"),
            y0=integer("y0"),
            x1=integer("x1"),
            y1=integer("y1"),
            height=integer("height"),
            width=integer("width"),
            area=integer("area"),
            split=text("split"),
            offset=integer("offset"),
            opaque=integer("opaque"),
            anchor_x=integer("anchor_x"),
            anchor_y=integer("anchor_y"),
            inradius=float(cols["inradius"][row]),
        )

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
        # Pickle by reference: a spawned worker re-opens the bank instead of copying pixels, and
        # checks that it is the same build.
        return {
            "path": str(self.path),
            "rows": self._rows,
            "split": self._split,
            "identity": self._data.identity(),
        }

    @property
    def _nall(self) -> int:
        return len(self._data.class_codes)

    def __setstate__(self, state: dict[str, Any]) -> None:
        data = _BankData(Path(state["path"]))
        if data.identity() != tuple(state["identity"]):
            raise BankError(
                f"segment bank {state['path']!r} was rebuilt since it was opened (this view was "
                "pickled from the earlier build); open it again"
            )
        self._init(data, state["rows"], None, None)
        self._split = state["split"]

    def __repr__(self) -> str:
        extra = f", split={self._split!r}" if self._split else ""
        people = "" if self.skeleton is None else f" (people, skeleton {self.skeleton.name!r})"
        return f"SegmentBank({str(self.path)!r}{extra}) with {len(self)} segments{people}"


def as_bank(bank: SegmentBank | str | os.PathLike[str], name: str = "bank") -> SegmentBank:
    """Return ``bank`` if it is a :class:`SegmentBank`, else open the bank at that path."""
    if isinstance(bank, SegmentBank):
        return bank
    if isinstance(bank, str | os.PathLike):
        return SegmentBank(bank)
    raise TypeError(f"{name} must be a SegmentBank or a bank directory path; got {bank!r}")
