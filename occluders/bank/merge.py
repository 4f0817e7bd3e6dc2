"""Joining the shard banks of a sharded build into the bank a single build makes.

The merge puts every shard's segments back in build order (task ``k`` is in shard ``k mod n``,
and each shard records how many segments each of its tasks wrote), renumbers the offsets, and
rebuilds the report from the shards' records. Copying a segment changes none of its bytes and
none of its columns but ``offset``, so the pixels, the manifest, and with them the build id
(a hash of both), equal those of a single build of the same source: every file of the merged
bank is byte for byte the single build's.
"""

from __future__ import annotations

import os
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .build import BuildReport
from .format import COLUMNS, SHARD, BankError
from .reader import OPEN_FLAGS, SegmentBank, read_all
from .shard import MAX_SHARD_BYTES, ShardRecord
from .writer import BankWriter, check_target


class MergeError(ValueError):
    """Shard banks that do not make one build together; nothing was written."""


@dataclass
class _Shard:
    path: Path
    bank: SegmentBank
    record: ShardRecord

    @property
    def name(self) -> str:
        return str(self.path)


def _read_record(path: Path, bank: SegmentBank) -> ShardRecord:
    meta = bank.meta
    if "shard" not in meta:
        raise MergeError(
            f"{str(path)!r} is not a shard bank (its bank.json records no shard); build the "
            "shards with --shard I/N (or shard=(i, n))"
        )
    where = str(path / SHARD)
    try:
        dfd = os.open(path, OPEN_FLAGS | getattr(os, "O_DIRECTORY", 0))
    except OSError as e:
        raise BankError(f"cannot open the shard bank {str(path)!r}: {e}") from None
    try:
        raw = read_all(SHARD, dfd, MAX_SHARD_BYTES, where)
    finally:
        os.close(dfd)
    return ShardRecord.parse(raw, meta, len(bank), where)


def _open_shard(path: Path) -> _Shard:
    bank = SegmentBank(path)
    record = _read_record(path, bank)
    split = bank.column("split")
    if len(split) and (split != "").any():
        raise MergeError(
            f"shard bank {str(path)!r} has a train/test split; merge unsplit shards, then split "
            "the merged bank (`occluders bank split`)"
        )
    return _Shard(path, bank, record)


def _check_together(shards: list[_Shard]) -> list[_Shard]:
    """Return the shards ordered by index, or raise :class:`MergeError` naming the problem."""
    ref = shards[0]
    a = ref.record
    for other in shards[1:]:
        b = other.record
        if b.fingerprint == a.fingerprint:
            continue
        if b.source != a.source:
            why = f"source {a.source!r} and {b.source!r}"
        elif b.options != a.options:
            diff = sorted(
                k for k in {*a.options, *b.options} if a.options.get(k) != b.options.get(k)
            )
            shown = ", ".join(f"{k}: {a.options.get(k)!r} vs {b.options.get(k)!r}" for k in diff)
            why = f"settings ({shown})"
        elif b.tasks != a.tasks:
            why = f"source images ({a.tasks} and {b.tasks} tasks)"
        else:
            why = "source images or annotations (build fingerprints differ)"
        raise MergeError(
            f"{ref.name!r} and {other.name!r} are shards of different builds: different {why}"
        )
    for other in shards[1:]:
        if other.record.count != a.count:
            raise MergeError(
                f"{ref.name!r} is shard {a.index} of {a.count} but {other.name!r} is shard "
                f"{other.record.index} of {other.record.count}: shards of one build share N"
            )
    by_index: dict[int, _Shard] = {}
    for s in shards:
        first = by_index.get(s.record.index)
        if first is not None:
            if _same_dir(first.path, s.path):
                raise MergeError(f"shard bank {s.name!r} is given twice")
            raise MergeError(
                f"{first.name!r} and {s.name!r} are both shard {s.record.index} of {a.count} "
                "(duplicate shards)"
            )
        by_index[s.record.index] = s
    missing = [i for i in range(a.count) if i not in by_index]
    if missing:
        got = ", ".join(map(str, sorted(by_index)))
        raise MergeError(
            f"missing shard(s) {', '.join(map(str, missing))} of {a.count} (got {got}); a merge "
            "needs every shard of the build"
        )
    return [by_index[i] for i in range(a.count)]


def _same_dir(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _columns(bank: SegmentBank) -> dict[str, list[Any]]:
    """Return the bank's manifest columns with the values a :class:`BankWriter` writes."""
    cols = {c: bank.column(c).tolist() for c in COLUMNS}
    cols["inradius"] = [f"{v:.3f}" for v in cols["inradius"]]  # as written: 3 decimals
    return cols


def _paths(shards: object) -> list[Path]:
    if isinstance(shards, str | bytes | os.PathLike) or not isinstance(shards, Sequence):
        raise TypeError(f"shards must be a sequence of shard bank paths; got {shards!r}")
    if not shards:
        raise ValueError("shards must name at least one shard bank")
    out = []
    for s in shards:
        if not isinstance(s, str | os.PathLike):
            raise TypeError(f"shards must hold bank paths (str or os.PathLike); got {s!r}")
        out.append(Path(s))
    return out


def merge_banks(
    out: str | os.PathLike[str],
    shards: Sequence[str | os.PathLike[str]],
    *,
    progress: bool = False,
) -> BuildReport:
    """Join the shard banks of a sharded build into one bank at ``out`` (atomically).

    The result equals, file for file and byte for byte, the bank a single build of the same
    source and settings writes (``manifest.csv``, ``pixels.npy``, ``bank.json`` with its
    build id, and ``report.json``), so splits and every reader treat it alike.

    Parameters
    ----------
    out : str or os.PathLike
        Bank directory to create or replace: absent, empty, or a bank (as for a build).
    shards : sequence of str or os.PathLike
        Every shard bank of the build (built with ``shard=(i, n)`` or ``--shard I/N``), in any
        order.
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    BuildReport
        The report of the whole build (also written to ``out/report.json``).

    Raises
    ------
    MergeError
        If a bank is not a shard bank or has a split, the shards come from different sources or
        settings or disagree on N, a shard is given twice or missing (the message names which),
        or ``out`` is one of the shards.
    BankError
        If a shard bank cannot be opened (the message names the file).
    BankWriteError
        If ``out`` is something else than an empty directory or a bank, or cannot be written.
    """
    from tqdm import tqdm

    paths = _paths(shards)
    target = Path(out)
    check_target(target, "out")
    for p in paths:
        if _same_dir(target, p):
            raise MergeError(f"out {str(target)!r} is the shard bank {str(p)!r}; choose another")
    opened = _check_together([_open_shard(p) for p in paths])
    first = opened[0].record
    n, total = first.count, first.tasks
    report = BuildReport(source=first.source, problems=list(first.build_problems))
    skipped: Counter = Counter(first.build_skipped)
    task_problems: list[tuple[int, str, str]] = []
    for s in opened:
        skipped.update(s.record.task_skipped)
        task_problems.extend(s.record.task_problems)
    task_problems.sort(key=lambda p: p[0])  # stable: a task's own problems keep their order
    report.problems.extend((f, r) for _, f, r in task_problems)
    # Columns, not row dicts: the writer keeps a dict per row already, one copy is enough.
    columns = [_columns(s.bank) for s in opened]
    cursor = [0] * n
    per_class: Counter = Counter()
    skeletons = {s.bank.skeleton for s in opened}
    if len(skeletons) > 1:  # the fingerprint covers the skeleton; a hand-edited bank.json may not
        raise MergeError("the shards record different skeletons: they are not one people build")
    skeleton = opened[0].bank.skeleton
    with BankWriter(target, first.source, first.options, skeleton=skeleton) as writer:
        bar = tqdm(
            range(total),
            desc="merging",
            unit="img",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        for k in bar:
            s, j = k % n, k // n
            count = opened[s].record.task_segments[j]
            if not count:
                continue
            start = cursor[s]
            cursor[s] += count
            cols = columns[s]
            rows = list(range(start, start + count))
            pixels = opened[s].bank.read_many_at(rows)
            points = opened[s].bank.keypoints_at(rows) if skeleton is not None else None
            for i, (r, rgba) in enumerate(zip(rows, pixels, strict=True)):
                row = {c: cols[c][r] for c in COLUMNS}
                if points is None:
                    writer.add_stored(row, rgba.tobytes())
                else:
                    writer.add_stored(row, rgba.tobytes(), keypoints=points[i])
                per_class[cols["class_name"][r]] += 1
            report.images_used += 1
        bar.close()
        report.inputs = total
        report.segments = len(writer.rows)
        report.segments_per_class = dict(per_class)
        report.skipped = dict(skipped)
        writer.commit(report.as_dict())
    return report


__all__ = ["MergeError", "merge_banks"]
