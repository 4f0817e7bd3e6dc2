"""Writing a segment bank and installing it atomically; finding and removing leftovers.

A build writes into ``.BANK.partial-<host>-<pid>-<random>/`` beside the target and writes
``bank.json`` (the marker) last. The finished directory then replaces ``BANK`` in one atomic
step: an exchange of the two directories (Linux ``renameat2``), or where the file system cannot
exchange, a rename of the old bank to ``.BANK.old-<host>-<pid>-<random>/`` and of the new one into
place, which the next build undoes if it was interrupted in between. An old bank is removed marker
first, so a half-removed one is never taken for a bank.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..atomic import fsync_path, install_directory, owner_alive, owner_tag
from .format import (
    BANK_FILES,
    FORMAT,
    KEYPOINTS,
    MANIFEST,
    MAX_META_BYTES,
    META,
    OBJECT_VERSION,
    OPAQUE,
    PIXELS,
    REPORT,
    SHARD,
    VERSION,
    dumps,
    is_marker,
    keypoints_header,
    manifest_bytes,
    npy_header,
)
from .shard import ShardRecord
from .skeleton import Skeleton, as_skeleton, check_bank_keypoints


class BankWriteError(ValueError):
    """A bank could not be written or installed (a target that is not a bank, a failed write).

    The target is left as it was.
    """


def has_marker(path: Path) -> bool:
    """Return whether ``path`` holds a ``bank.json`` naming this library's bank format."""
    try:
        fd = os.open(path / META, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        raw = os.read(fd, MAX_META_BYTES + 1)
    except OSError:
        return False
    finally:
        os.close(fd)
    return len(raw) <= MAX_META_BYTES and is_marker(raw)


# ---------------------------------------------------------------------------------------------
# Leftovers of interrupted builds and splits


_SPLIT_TMP = re.compile(r"\.manifest\.csv\..+")


@dataclass(frozen=True)
class Leftover:
    """A temporary file or directory that an interrupted build or split left behind.

    Attributes
    ----------
    path : Path
        Where it is.
    kind : str
        ``"partial"`` (a build's work directory), ``"old"`` (a replaced bank being removed) or
        ``"split"`` (a split's temporary manifest).
    active : bool
        Whether the process that made it is still running on this host (then it is left alone).
    """

    path: Path
    kind: str
    active: bool


def leftovers(out: str | os.PathLike[str]) -> list[Leftover]:
    """Return the leftovers of interrupted builds and splits of the bank at ``out``, sorted."""
    out = Path(out)
    found = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(out.parent):
            for kind in ("partial", "old"):
                prefix = f".{out.name}.{kind}-"
                if entry.name.startswith(prefix):
                    tag = entry.name[len(prefix) :]
                    found.append(Leftover(Path(entry.path), kind, owner_alive(tag)))
    with contextlib.suppress(OSError):
        for entry in os.scandir(out):
            if _SPLIT_TMP.fullmatch(entry.name):
                tag = entry.name[len(".manifest.csv.") :]
                found.append(Leftover(Path(entry.path), "split", owner_alive(tag)))
    return sorted(found, key=lambda x: str(x.path))


def _discard(path: Path) -> None:
    """Remove a bank directory, its marker first (a half-removed bank never has one)."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path / META)
    old = path / "bank"  # the layout of earlier versions' .old directories
    if old.is_dir():
        with contextlib.suppress(FileNotFoundError):
            os.unlink(old / META)
    shutil.rmtree(path, ignore_errors=True)


def _complete_bank(path: Path) -> bool:
    from .reader import _BankData

    try:
        _BankData(path, leftover_ok=True)
    except ValueError:
        return False
    return True


def restore(out: str | os.PathLike[str]) -> bool:
    """Put back the bank an interrupted rebuild moved aside, if ``out`` is missing.

    Only the fallback install (where directories cannot be exchanged) moves a bank aside; a kill
    between its two renames leaves ``out`` missing and the complete previous bank in
    ``.OUT.old-*``. Return whether a bank was put back. :func:`recover` and every build call
    this; opening a bank does not (it never renames anything).
    """
    out = Path(out)
    for item in leftovers(out):
        if out.exists():
            return False
        if item.kind != "old" or item.active:
            continue
        inner = item.path / "bank" if (item.path / "bank").is_dir() else item.path
        if _complete_bank(inner):
            try:
                os.rename(inner, out)
            except OSError:
                continue
            return True
    return False


def recover(out: str | os.PathLike[str]) -> list[str]:
    """Clean up after interrupted builds and splits of the bank at ``out``; return what was done.

    If ``out`` is missing and an interrupted rebuild's replaced bank is complete, it is put back
    at ``out``. Every other leftover of a process that is no longer running is removed. The
    leftovers of running processes (and of other machines) are left alone.
    """
    out = Path(out)
    done = []
    if not out.exists() and restore(out):
        done.append(f"restored the previous bank at {out}")
    for item in leftovers(out):
        if item.active:
            continue
        if item.kind == "split":
            with contextlib.suppress(FileNotFoundError):
                os.unlink(item.path)
        else:
            _discard(item.path)
        done.append(f"removed {item.path}")
    return done


def _make_dir(path: Path) -> None:
    """Create a directory with the umask's permissions."""
    os.mkdir(path, 0o777)


# ---------------------------------------------------------------------------------------------
# The writer


class BankWriter:
    """Builds a bank in a temporary directory beside ``out``; :meth:`commit` puts it in place.

    Use as a context manager: leaving the block with an exception removes the temporary
    directory and leaves ``out`` untouched.

    Parameters
    ----------
    out : str or os.PathLike
        The bank directory to create or replace. If it exists it must be empty or a bank this
        library wrote (its ``bank.json`` names the format) holding only a bank's files;
        anything else is never touched.
    source : str
        Source name written to ``bank.json`` (e.g. ``"voc2012"``).
    options : dict, optional
        Build options recorded in ``bank.json`` (JSON-serialisable, deterministic).
    skeleton : Skeleton or str, optional
        Makes a people bank (format version 3): every segment then comes with its keypoints,
        in this skeleton's order, stored in ``keypoints.npy``; ``bank.json`` records the
        skeleton. Default None: an object bank (format version 2, as earlier versions of the
        library write and read).

    Notes
    -----
    The build id (in ``bank.json`` and the pixel file's header) is a BLAKE2b hash of the pixels
    and the manifest as built (and of a people bank's keypoints): two builds share it only when
    their contents are the same.

    Raises
    ------
    BankWriteError
        If ``out`` is something else than an empty directory or a bank, or cannot be written.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        source: str,
        options: Mapping[str, Any] | None = None,
        *,
        skeleton: Skeleton | str | None = None,
    ) -> None:
        self.skeleton = None if skeleton is None else as_skeleton(skeleton)
        self.out = Path(out)
        check_target(self.out)
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.recovered = recover(self.out)
            check_target(self.out)  # a restored bank is a bank: still fine
            self.source, self.options = source, dict(options or {})
            self._hash = hashlib.blake2b(digest_size=16)
            self.tmp = self.out.parent / f".{self.out.name}.partial-{owner_tag()}"
            _make_dir(self.tmp)
            self._pixels = open(self.tmp / PIXELS, "xb")
            self._pixels.write(npy_header(0, None))
        except OSError as e:
            raise BankWriteError(f"cannot write a bank at {str(self.out)!r}: {e}") from e
        self.rows: list[dict[str, Any]] = []
        self.keypoints: list[np.ndarray] = []  # float32 (K, 3) per row, people banks only
        self._ids: set[str] = set()
        self.offset = 0
        self.closed = False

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
        keypoints: np.ndarray | None = None,
    ) -> bool:
        """Append one segment; return False (and store nothing) if it has no opaque pixel.

        ``rgba`` is a uint8 (H, W, 4) array; the derived columns (``opaque``, anchor,
        ``inradius``) are computed here. A people bank's segments need ``keypoints``, (K, 3)
        ``x, y, v`` in the stored segment's pixel coordinates (pixel ``(i, j)`` spans
        ``[i, i + 1) x [j, j + 1)``; COCO visibility 0/1/2, NaN coordinates where ``v`` is 0);
        an object bank's take none.
        """
        if self.closed:
            raise RuntimeError("this BankWriter is closed")
        if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f"rgba must be uint8 (H, W, 4); got {rgba.dtype} {rgba.shape}")
        if segment_id in self._ids:
            raise ValueError(f"duplicate segment_id {segment_id!r}")
        kp = self._check_keypoints(keypoints)
        opaque, ax, ay, inradius = segment_geometry(rgba[..., 3])
        if opaque == 0:
            return False
        h, w = rgba.shape[:2]
        data = np.ascontiguousarray(rgba).tobytes()
        self._hash.update(data)
        try:
            self._pixels.write(data)
        except OSError as e:
            raise BankWriteError(f"cannot write {self.tmp / PIXELS}: {e}") from e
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
        if kp is not None:
            self.keypoints.append(kp)
        self._ids.add(segment_id)
        self.offset += h * w * 4
        return True

    def _check_keypoints(self, keypoints: np.ndarray | None) -> np.ndarray | None:
        if self.skeleton is None:
            if keypoints is not None:
                raise ValueError(
                    "keypoints given to an object bank's writer; make a people bank with "
                    "BankWriter(..., skeleton=...)"
                )
            return None
        if keypoints is None:
            raise ValueError(
                f"a people bank's segments need their keypoints ({len(self.skeleton)} of "
                f"skeleton {self.skeleton.name!r})"
            )
        return check_bank_keypoints(keypoints, len(self.skeleton), flat=False).astype(np.float32)

    def add_stored(
        self, row: Mapping[str, Any], data: bytes, keypoints: np.ndarray | None = None
    ) -> None:
        """Append a segment copied from another bank: its manifest ``row`` and its pixel bytes.

        The row's derived columns are kept as they are (they are a function of the pixels, so a
        copy needs no recomputing); only ``offset`` is set to the segment's place here. The
        bytes must be the ``height * width * 4`` bytes the row describes; a people bank's
        segments come with their ``keypoints`` (see :meth:`add`).
        """
        if self.closed:
            raise RuntimeError("this BankWriter is closed")
        h, w = int(row["height"]), int(row["width"])
        if len(data) != h * w * 4:
            raise ValueError(f"data holds {len(data)} bytes; the row describes {h * w * 4}")
        segment_id = str(row["segment_id"])
        if segment_id in self._ids:
            raise ValueError(f"duplicate segment_id {segment_id!r}")
        kp = self._check_keypoints(keypoints)
        if kp is not None:
            self.keypoints.append(kp)
        self._hash.update(data)
        try:
            self._pixels.write(data)
        except OSError as e:
            raise BankWriteError(f"cannot write {self.tmp / PIXELS}: {e}") from e
        self.rows.append({**row, "offset": self.offset})
        self._ids.add(segment_id)
        self.offset += len(data)

    def commit(
        self, report: Mapping[str, Any] | None = None, shard: ShardRecord | None = None
    ) -> Path:
        """Finish the files, write the marker last and put the bank in place; return its path.

        ``shard`` makes the bank a shard bank: its identity goes into ``bank.json`` and the
        record into ``shard.json``.
        """
        if self.closed:
            raise RuntimeError("this BankWriter is closed")
        try:
            manifest = manifest_bytes(self.rows)
            self._hash.update(manifest)
            keypoints = b""
            if self.skeleton is not None:
                k = len(self.skeleton)
                stacked = np.zeros((len(self.rows), k, 3), "<f4")
                if self.keypoints:
                    stacked[...] = np.stack(self.keypoints)
                keypoints = stacked.tobytes()
                self._hash.update(keypoints)
            self.build = self._hash.hexdigest()
            f = self._pixels
            f.seek(0)
            f.write(npy_header(self.offset, self.build))
            f.flush()
            os.fsync(f.fileno())
            f.close()
            (self.tmp / MANIFEST).write_bytes(manifest)
            if self.skeleton is not None:
                head = keypoints_header(len(self.rows), len(self.skeleton), self.build)
                (self.tmp / KEYPOINTS).write_bytes(head + keypoints)
            if report is not None:
                (self.tmp / REPORT).write_text(dumps(report), encoding="utf-8")
            if shard is not None:
                (self.tmp / SHARD).write_text(dumps(shard.as_dict()), encoding="utf-8")
            meta = {
                "format": FORMAT,
                "version": OBJECT_VERSION if self.skeleton is None else VERSION,
                "build": self.build,
                "count": len(self.rows),
                "nbytes": self.offset,
                "source": self.source,
                "options": self.options,
            }
            if self.skeleton is not None:
                meta["skeleton"] = self.skeleton.as_dict()
            if shard is not None:
                meta["shard"] = shard.identity()
            for name in (MANIFEST, REPORT, SHARD, KEYPOINTS):
                if (self.tmp / name).exists():
                    fsync_path(self.tmp / name)
            (self.tmp / META).write_text(dumps(meta), encoding="utf-8")  # last: the marker
            fsync_path(self.tmp / META)
            fsync_path(self.tmp)
            check_target(self.out)  # nothing else appeared there meanwhile
            install_directory(self.tmp, self.out, discard=_discard)
            fsync_path(self.out.parent)
        except OSError as e:
            self.abort()
            raise BankWriteError(f"cannot write the bank {str(self.out)!r}: {e}") from e
        except BaseException:
            self.abort()
            raise
        self.closed = True
        return self.out

    def abort(self) -> None:
        """Drop the temporary directory; ``out`` is left as it was."""
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(OSError):
            self._pixels.close()
        _discard(self.tmp)

    def __enter__(self) -> BankWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if not self.closed:
            self.abort()


def check_target(out: Path, name: str = "--out") -> None:
    """Raise :class:`BankWriteError` unless ``out`` is absent, an empty directory or a bank.

    A bank is recognised by its marker only (``bank.json`` naming the format), and may hold
    nothing but a bank's files and the temporary manifests of interrupted splits. ``name``
    names the target in the messages (the command's option or argument).
    """
    if not out.exists() and not out.is_symlink():
        return
    if out.is_symlink() or not out.is_dir():
        raise BankWriteError(f"{name} {str(out)!r} exists and is not a directory; not replacing it")
    try:
        names = os.listdir(out)
    except OSError as e:
        raise BankWriteError(f"cannot read {name} {str(out)!r}: {e}") from e
    if not names:
        return
    if not has_marker(out):
        raise BankWriteError(
            f"{name} {str(out)!r} exists and is not a segment bank (no {META} naming the format "
            f"{FORMAT!r}); refusing to replace it (choose a new directory)"
        )
    foreign = sorted(n for n in names if n not in BANK_FILES and not _SPLIT_TMP.fullmatch(n))
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise BankWriteError(
            f"{name} {str(out)!r} is a segment bank but also holds other files ({shown}); "
            "refusing to replace it (move them out first)"
        )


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
