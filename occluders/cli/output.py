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
from .args import CommandError

SHARDS = "shards"
"""The folder of ``OUT`` that sharded runs write their shard files into (kept by a merge)."""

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


def _is_shards(path: Path) -> bool:
    """Whether ``path`` is a folder of shard files only (and shard files being written)."""
    from ..robustness.shards import SHARD_FILE

    try:
        names = os.listdir(path)
    except OSError:
        return False
    # A shard file is written as ".shard-...npz.<random>.npz" beside it, then renamed.
    return all(SHARD_FILE.fullmatch(n) or (n.startswith(".shard-") and n.endswith(".npz"))
               for n in names)  # fmt: skip


def shard_path(
    out: str | os.PathLike[str], index: int, count: int, *, overwrite: bool = False
) -> Path:
    """Check ``OUT`` for shard ``index`` of ``count`` and return the file to write it to.

    ``OUT`` may be absent, empty, hold shards of this run (``OUT/shards/shard-I-of-N.npz``)
    or an earlier run's results; nothing in it is removed. The shard's file must not exist
    yet unless ``overwrite``. ``OUT/shards`` is made (concurrent shards may make it too).

    Raises
    ------
    CommandError
        If ``OUT`` is not a directory, holds other files, holds shards of a run in another
        number of shards, or already holds this shard (without ``overwrite``).
    """
    from ..robustness.shards import SHARD_FILE, shard_name

    out = Path(out)
    where = f"--out {str(out)!r}"
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise CommandError(f"{where} exists and is not a directory; not writing into it")
    shards = out / SHARDS
    if out.exists():
        meta = _read_marker(out) or {}
        names = set(os.listdir(out)) - set(meta.get("files", ())) - {MARKER, SHARDS}
        if names:
            shown = ", ".join(sorted(names)[:3]) + (", ..." if len(names) > 3 else "")
            raise CommandError(
                f"{where} holds files this command did not write ({shown}); a sharded run "
                "writes into an empty directory or one of the same run's: choose another"
            )
        if shards.exists() and not (shards.is_dir() and _is_shards(shards)):
            raise CommandError(f"{where}: {SHARDS} holds other files than shards")
    others = sorted(
        {int(m.group(2)) for n in (os.listdir(shards) if shards.is_dir() else ())
         if (m := SHARD_FILE.fullmatch(n)) and int(m.group(2)) != count}
    )  # fmt: skip
    if others:
        raise CommandError(
            f"{where} holds the shards of a run in {others[0]} shards, not {count}: choose "
            "another directory for this run"
        )
    path = shards / shard_name(index, count)
    if path.exists() and not overwrite:
        raise CommandError(
            f"shard {index} of {count} is already written ({str(path)!r}): pass --overwrite to "
            "evaluate it again"
        )
    try:
        shards.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CommandError(f"cannot write {where}: {e.strerror or e}") from e
    return path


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
    keep_shards : bool
        Carry ``OUT/shards`` (a sharded run's shard files) into the new results: what
        ``occluders robustness merge`` does.

    Raises
    ------
    CommandError
        If ``OUT`` is not a directory, holds an input or the working directory, holds files
        that are not an earlier run's results (without ``overwrite``), or cannot be written.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        inputs: Iterable[Any] = (),
        keep_shards: bool = False,
    ) -> None:
        self.out = Path(out)
        self.overwrite = overwrite
        self.keep_shards = keep_shards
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
        if meta is None and names <= self._kept(out):
            return
        if meta is None:
            raise CommandError(
                f"{where} exists and holds files this command did not write (no {MARKER}); "
                "refusing to replace them: choose a new directory, or pass --overwrite to "
                "replace it and everything in it"
            )
        foreign = sorted(names - set(meta.get("files", ())) - {MARKER} - self._kept(out))
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise CommandError(
                f"{where} holds earlier results but also other files ({shown}); refusing to "
                "replace them: move them out, or pass --overwrite to replace everything"
            )

    def _kept(self, out: Path) -> set[str]:
        """Return the names in ``out`` this run carries over: its shards folder, if asked."""
        if self.keep_shards and _is_shards(out / SHARDS):
            return {SHARDS}
        return set()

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
        if self.keep_shards and (self.out / SHARDS).is_dir():
            _link_tree(self.out / SHARDS, self.tmp / SHARDS)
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


def _link_tree(src: Path, dst: Path) -> None:
    """Copy a folder of files, by hard links where the file system allows (no data copied)."""
    dst.mkdir()
    for entry in os.scandir(src):
        if entry.name.startswith("."):
            continue  # a shard file still being written is not the merge's
        try:
            os.link(entry.path, dst / entry.name)
        except OSError:
            shutil.copy2(entry.path, dst / entry.name)


__all__ = ["FORMAT", "MARKER", "SHARDS", "ResultsDir", "shard_path"]
