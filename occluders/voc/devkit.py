"""Reading a VOC 2012 devkit from a folder or straight from the downloaded tar.

:func:`open_devkit` accepts the ``VOC2012`` folder, its ``VOCdevkit`` parent (or the folder the
tar was unpacked into), and ``VOCtrainval_11-May-2012.tar`` itself. A tar is read in place: its
member headers are indexed once, then each file is read at its offset, so no file is unpacked to
disk and worker processes read the tar concurrently.
"""

from __future__ import annotations

import os
import tarfile
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any


class Devkit(ABC):
    """Files of one VOC year, addressed by paths relative to its ``VOC2012`` folder."""

    description: str
    rejected: tuple[tuple[str, str], ...] | list[tuple[str, str]] = ()
    """Files of the source left out before extraction (``(name, reason)``), for the report."""

    @abstractmethod
    def annotation_ids(self) -> list[str]:
        """Return the stems of ``Annotations/*.xml``, sorted."""

    @abstractmethod
    def read(self, relpath: str) -> bytes:
        """Return the bytes of ``relpath`` (e.g. ``"JPEGImages/2007_000032.jpg"``).

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        """

    def display(self, relpath: str) -> str:
        """Return how to name ``relpath`` in reports."""
        return relpath


class DirDevkit(Devkit):
    """A devkit unpacked on disk."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.description = str(root)

    def annotation_ids(self) -> list[str]:  # noqa: D102
        names = (e.name for e in os.scandir(self.root / "Annotations"))
        return sorted(n[:-4] for n in names if n.endswith(".xml"))

    def read(self, relpath: str) -> bytes:  # noqa: D102
        return (self.root / relpath).read_bytes()


class TarDevkit(Devkit):
    """A devkit inside an uncompressed tar file, read in place."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            with tarfile.open(path, "r:") as tar:
                members = tar.getmembers()
        except tarfile.ReadError as e:
            raise ValueError(
                f"cannot read {str(path)!r} as an uncompressed tar ({e}); the VOC download "
                "(VOCtrainval_11-May-2012.tar) is uncompressed: pass it as is, or unpack a "
                "compressed archive first"
            ) from None
        self.rejected: list[tuple[str, str]] = []
        """Members left out (``(name, reason)``), for the build report."""
        safe = []
        for m in members:
            parts = m.name.split("/")
            if m.name.startswith("/") or ".." in parts or "\\" in m.name:
                if m.isfile():
                    self.rejected.append(
                        (f"{path.name}:{m.name}", "unsafe member name (absolute or with '..')")
                    )
            else:
                safe.append(m)
        members = safe
        prefixes = sorted(
            {
                m.name[: m.name.rindex("Annotations/")]
                for m in members
                if m.isfile() and "Annotations/" in m.name and m.name.endswith(".xml")
            }
        )
        if not prefixes:
            raise ValueError(f"no Annotations/*.xml in {str(path)!r}: not a VOC devkit tar")
        if len(prefixes) > 1:
            voc12 = [p for p in prefixes if p.rstrip("/").endswith("VOC2012")]
            if len(voc12) != 1:
                raise ValueError(
                    f"{str(path)!r} holds several devkits ({', '.join(prefixes)}); unpack the one "
                    "to use and pass its folder"
                )
            prefixes = voc12
        self.prefix = prefixes[0]
        n = len(self.prefix)
        self.index: dict[str, tuple[int, int]] = {
            m.name[n:]: (m.offset_data, m.size)
            for m in members
            if m.isfile() and m.name.startswith(self.prefix)
        }
        self.description = f"{path} ({self.prefix or 'top level'})"
        self._fd: int | None = None

    def annotation_ids(self) -> list[str]:  # noqa: D102
        return sorted(
            k[len("Annotations/") : -4]
            for k in self.index
            if k.startswith("Annotations/") and k.endswith(".xml") and k.count("/") == 1
        )

    def read(self, relpath: str) -> bytes:  # noqa: D102
        try:
            offset, size = self.index[relpath]
        except KeyError:
            raise FileNotFoundError(f"{relpath} is not in {self.path}") from None
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDONLY)
        data = os.pread(self._fd, size, offset)
        if len(data) != size:
            raise OSError(f"{relpath}: the tar ends before the file does (truncated tar)")
        return data

    def display(self, relpath: str) -> str:  # noqa: D102
        return f"{self.path.name}:{self.prefix}{relpath}"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_fd"] = None  # each process opens the tar itself
        return state

    def __del__(self) -> None:
        fd = getattr(self, "_fd", None)
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass


def open_devkit(root: str | os.PathLike[str]) -> Devkit:
    """Open a VOC devkit given its ``VOC2012`` folder, a parent of it, or the tar file.

    Raises
    ------
    FileNotFoundError
        If ``root`` does not exist.
    ValueError
        If no ``Annotations`` folder is found where a devkit would have it.
    """
    path = Path(root)
    if not path.exists():
        raise FileNotFoundError(f"VOC root {str(path)!r} does not exist")
    if path.is_file():
        return TarDevkit(path)
    candidates = [path, path / "VOC2012", path / "VOCdevkit" / "VOC2012"]
    for c in candidates:
        if (c / "Annotations").is_dir():
            return DirDevkit(c)
    raise ValueError(
        f"no VOC devkit at {str(path)!r}: looked for Annotations/ in "
        + ", ".join(str(c) for c in candidates)
        + " (pass the VOC2012 folder, its VOCdevkit parent, or the .tar file)"
    )
