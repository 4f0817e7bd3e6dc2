"""Atomic file output: write to a temporary file beside the target, then rename it into place.

An interrupted run leaves either the previous file or none, never a half-written one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image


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
