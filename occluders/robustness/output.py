"""The output directory of ``occluders robustness``: checked first, filled aside, swapped in.

``OUT`` is written by this command only. Before the first prediction, :class:`ResultsDir`
checks that ``OUT`` can be written and holds nothing of the user's: it must be absent, empty, or
a results directory of an earlier run (its marker, ``robustness.json``, lists the files that run
wrote) with no other file in it; ``overwrite=True`` replaces anything else, with all it holds.
The results are written into ``.OUT.partial-<host>-<pid>-<random>/`` beside ``OUT`` and put in
place in one step, so ``OUT`` never mixes the files of two runs, and a run that stops early
(bad input, an exception, a kill) leaves ``OUT`` as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..atomic import atomic_path, install_directory, owner_alive, owner_tag
from ..cli import CommandError

MARKER = "robustness.json"
"""The marker file of a results directory, written when the results are put in place."""

FORMAT = "occluders-robustness"
"""The ``format`` the marker names."""


def _read_marker(out: Path) -> dict[str, Any] | None:
    """Return the marker of ``out``; None if it has none (or one that is not this command's)."""
    try:
        with open(out / MARKER, "rb") as f:
            raw = f.read(1 << 20)
        meta = json.loads(raw)
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        return None
    return meta


def _inside(path: Path, directory: Path) -> bool:
    try:
        path.relative_to(directory)
    except ValueError:
        return False
    return True


class ResultsDir:
    """Checks ``OUT``, then collects the results in a directory beside it until :meth:`install`.

    Parameters
    ----------
    out : path
        The results directory.
    overwrite : bool
        Replace ``OUT`` even if it holds files this command did not write (all of them are
        removed).
    inputs : iterable of path
        The files and directories the run reads (dataset, images, model module, bank): ``OUT``
        may neither be one of them nor hold one, whatever ``overwrite`` says.

    Raises
    ------
    CommandError
        If ``OUT`` is not a directory, holds an input or the working directory, holds files
        that are not an earlier run's results (without ``overwrite``), or cannot be written.
    """

    def __init__(
        self, out: str | os.PathLike[str], *, overwrite: bool = False, inputs: Iterable[Any] = ()
    ) -> None:
        self.out = Path(out)
        self.overwrite = overwrite
        self._restore()
        self._check(inputs)
        self._created: list[Path] = []  # parents this run made, removed again on abort
        missing = []
        parent = self.out.absolute().parent
        while not parent.exists() and parent != parent.parent:
            missing.append(parent)
            parent = parent.parent
        self.tmp = self.out.absolute().parent / f".{self.out.name}.partial-{owner_tag()}"
        try:
            for p in reversed(missing):
                p.mkdir()
                self._created.append(p)
            self._remove_leftovers()
            self.tmp.mkdir()
        except OSError as e:
            self._remove_created()
            raise CommandError(f"cannot write --out {str(self.out)!r}: {e.strerror or e}") from e
        self.installed = False

    def _check(self, inputs: Iterable[Any]) -> None:
        out = self.out
        where = f"--out {str(out)!r}"
        if out.is_symlink() or (out.exists() and not out.is_dir()):
            raise CommandError(f"{where} exists and is not a directory; not replacing it")
        resolved = out.resolve()
        for item in inputs:
            path = Path(item).resolve()
            if _inside(path, resolved):
                raise CommandError(
                    f"{where} holds an input of this run ({str(item)!r}); choose another directory"
                )
        if _inside(Path.cwd().resolve(), resolved):
            raise CommandError(f"{where} holds the working directory; choose another directory")
        if not out.exists():
            return
        try:
            names = set(os.listdir(out))
        except OSError as e:
            raise CommandError(f"cannot read {where}: {e.strerror or e}") from e
        if not names or self.overwrite:
            return
        meta = _read_marker(out)
        if meta is None:
            raise CommandError(
                f"{where} exists and holds files this command did not write (no {MARKER}); "
                "refusing to replace them: choose a new directory, or pass --overwrite to "
                "replace it and everything in it"
            )
        foreign = sorted(names - set(meta.get("files", ())) - {MARKER})
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise CommandError(
                f"{where} holds earlier results but also other files ({shown}); refusing to "
                "replace them: move them out, or pass --overwrite to replace everything"
            )

    def _leftovers(self, kind: str) -> list[Path]:
        """Return the ``.OUT.partial-*`` (or ``.OUT.old-*``) directories of killed runs."""
        prefix = f".{self.out.name}.{kind}-"
        found = []
        with contextlib.suppress(OSError):
            for entry in os.scandir(self.out.absolute().parent):
                if entry.name.startswith(prefix) and not owner_alive(entry.name[len(prefix) :]):
                    found.append(Path(entry.path))
        return sorted(found)

    def _restore(self) -> None:
        """Put back the results a run killed in the middle of its install moved aside.

        Only where directories cannot be exchanged: between its two renames, ``OUT`` is
        missing and the previous results are in ``.OUT.old-*``.
        """
        if self.out.exists() or self.out.is_symlink():
            return
        for old in self._leftovers("old"):
            if _read_marker(old) is not None:
                with contextlib.suppress(OSError):
                    os.rename(old, self.out)
                    return

    def _remove_leftovers(self) -> None:
        """Remove what runs into ``OUT`` that were killed left beside it."""
        for path in (*self._leftovers("partial"), *self._leftovers("old")):
            shutil.rmtree(path, ignore_errors=True)

    def _remove_created(self) -> None:
        for p in reversed(self._created):
            with contextlib.suppress(OSError):
                p.rmdir()
        self._created = []

    def path(self, name: str) -> Path:
        """Where to write the result ``name``: in the work directory, then in ``OUT``."""
        return (self.out if self.installed else self.tmp) / name

    def install(self, meta: Mapping[str, Any], later: Iterable[str] = ()) -> None:
        """Write the marker and put the results in place of ``OUT``.

        ``later`` names the files still to be written into ``OUT`` afterwards (the plots), so
        that the marker lists them too.
        """
        files = sorted({*os.listdir(self.tmp), *later} - {MARKER})
        marker = {"format": FORMAT, "version": 1, **meta, "files": files}
        try:
            with atomic_path(self.tmp / MARKER) as tmp:
                tmp.write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
            self._check(())  # nothing of the user's appeared there meanwhile
            install_directory(self.tmp, self.out)
        except OSError as e:
            self.abort()
            raise CommandError(f"cannot write --out {str(self.out)!r}: {e.strerror or e}") from e
        self.installed = True

    def abort(self) -> None:
        """Drop the work directory; ``OUT`` is left as it was."""
        if not self.installed:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._remove_created()

    def __enter__(self) -> ResultsDir:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self.abort()


__all__ = ["FORMAT", "MARKER", "ResultsDir"]
