"""Atomic output: write to a temporary file or directory beside the target, then put it in place.

An interrupted run leaves either the previous file (or directory) or none, never a half-written
one. Temporary names carry an owner tag, ``<host>-<pid>-<random>``, so that the leftovers of a
killed process can be told from the work of a running one.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import secrets
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from PIL import Image


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"


def owner_tag() -> str:
    """Return ``<host>-<pid>-<random>``: whose temporary file or directory this is."""
    return f"{_host()}-{os.getpid()}-{secrets.token_hex(4)}"


_OWNED = re.compile(r"(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[0-9a-f]+")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def owner_alive(tag: str) -> bool:
    """Return whether the process an :func:`owner_tag` names may still be running.

    A tag of another machine cannot be checked, so it counts as running (left alone); a
    name without a tag counts as not running.
    """
    m = _OWNED.match(tag)
    if m is None:
        return False  # made by an older version of this library, which named no owner
    if m["host"] != _host():
        return True
    return _pid_alive(int(m["pid"]))


def fsync_path(path: Path) -> None:
    """Flush a file or directory to disk (best effort: errors are ignored)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def exchange_directories(a: Path, b: Path) -> bool:
    """Swap two directories atomically (Linux ``renameat2``); return False where it cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


def install_directory(tmp: Path, out: Path, discard: Callable[[Path], None] = _remove_tree) -> None:
    """Put the finished directory ``tmp`` at ``out``; an existing ``out`` is replaced in one step.

    Where the file system can exchange two directories, ``out`` is swapped with ``tmp`` and
    the old one removed with ``discard``; elsewhere the old ``out`` is first renamed to
    ``.OUT.old-<owner tag>`` beside it (a kill between the two renames leaves it there, and
    ``out`` missing, for the next run to put back or remove).
    """
    if not out.exists():
        os.rename(tmp, out)
        return
    if exchange_directories(tmp, out):  # tmp now holds the old directory
        fsync_path(out.parent)
        discard(tmp)
        return
    old = out.parent / f".{out.name}.old-{owner_tag()}"
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    fsync_path(out.parent)
    discard(old)


def _umask() -> int:
    try:  # Linux reports it without changing it
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path`` atomically.

    The temporary file has the same suffix (so format detection by extension still works). The
    result gets the permissions a newly created file would get (or keeps those of the file it
    replaces). If the body raises, the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if path.exists():
            shutil.copymode(path, tmp_path)
        else:  # mkstemp makes files private (0600)
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def image_format(path: str | os.PathLike[str]) -> str:
    """Return the Pillow format :func:`write_image` writes ``path`` in, from its suffix.

    Raises
    ------
    ValueError
        If the suffix names no image format Pillow can write.
    """
    fmt = Image.registered_extensions().get(Path(path).suffix.lower())
    if fmt is None or fmt not in Image.SAVE:
        raise ValueError(f"cannot tell an image format from the file name {os.fspath(path)!r}")
    return fmt


def write_image(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write a uint8 (H, W), (H, W, 3) or (H, W, 4) image atomically; the format follows the suffix.

    Raises
    ------
    ValueError
        If the suffix names no image format Pillow can write, or the array is not an image.
    """
    path = Path(path)
    fmt = image_format(path)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"image must be uint8 (H, W[, C]); got {image.dtype} {image.shape}")
    pil = Image.fromarray(image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image)
    with atomic_path(path) as tmp:
        pil.save(tmp, format=fmt)
    return path
