"""Sharded builds: which tasks a shard builds, and what a shard bank records for the merge.

A build's tasks (one per source image, in the order a single build writes them) are dealt out
round robin: with ``n`` shards, task ``k`` goes to shard ``k mod n``. The rule depends only on the
task list and ``n``, never on the machine, the worker count or which images fail, and the shards
differ by at most one task (a list sorted by name interleaves any drift of image size or object
count along it, so each shard gets a fair part of the work).

A shard bank is an ordinary bank of its own segments, plus ``bank.json["shard"]`` (which shard of
which build it is: :meth:`ShardRecord.identity`) and ``shard.json`` (the same, and per task what
the merge needs to rebuild the single build's manifest, pixels and report exactly).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..core import params
from .format import SHARD, BankError

SHARD_FORMAT = "occluders-bank-shard"
SHARD_VERSION = 1
RULE = "task k of the build goes to shard k mod n"
"""The assignment rule, as recorded in ``bank.json``."""
MAX_SHARD_BYTES = 1 << 31
"""Largest ``shard.json`` that is read (a few bytes per source image of the shard)."""

_HEX32 = frozenset("0123456789abcdef")


def check_shard(shard: object, name: str = "shard") -> tuple[int, int] | None:
    """Return ``shard`` as ``(i, n)`` (see :func:`occluders.core.params.shard`), or None for None.

    Raises
    ------
    TypeError
        If ``shard`` is not None or a pair of ints.
    ValueError
        Unless ``n >= 1`` and ``0 <= i < n``.
    """
    return None if shard is None else params.shard(shard, name)


def tasks_of(total: int, i: int, n: int) -> range:
    """Return the build-order indices of the tasks shard ``i`` of ``n`` builds."""
    return range(i, total, n)


def _canonical(obj: Any) -> bytes:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=repr)
    return text.encode("ascii")  # ensure_ascii: surrogate-escaped names cannot break this


def fingerprint(
    source: str,
    options: Mapping[str, Any],
    tasks: Sequence[Any],
    prefilter: Mapping[str, int],
    problems: Sequence[tuple[str, str]],
) -> str:
    """Return a 32-digit hex BLAKE2b digest of everything that decides a build's output.

    That is the source name, the build options, every task (an image's name, and for COCO its
    annotations) in order, and what the source skipped before the tasks were dealt out. Shards
    agree on it exactly when they are parts of the same build.
    """
    h = hashlib.blake2b(digest_size=16)
    head = [SHARD_FORMAT, source, dict(options), len(tasks), dict(prefilter), list(problems)]
    for part in (head, *tasks):
        data = _canonical(part)
        h.update(len(data).to_bytes(8, "little"))  # length-prefixed: no two lists hash alike
        h.update(data)
    return h.hexdigest()


@dataclass(frozen=True)
class ShardRecord:
    """What a shard bank records: which shard of which build it is, and per task what it made.

    Attributes
    ----------
    index, count : int
        Shard ``index`` of ``count`` (counted from 0).
    tasks : int
        Tasks of the whole build.
    fingerprint : str
        :func:`fingerprint` of the whole build.
    source : str
        Source name of the build.
    options : dict
        Build options.
    build_skipped : dict
        Objects the source skipped by rule before the tasks were dealt out (the whole build's).
    build_problems : list of (str, str)
        Input files the source skipped before the tasks were dealt out (the whole build's).
    task_segments : list of int
        Segments written per task of this shard, in build order.
    task_skipped : dict
        Objects this shard's tasks skipped, per reason.
    task_problems : list of (int, str, str)
        ``(task index in the build, file, reason)`` of the files this shard's tasks skipped.
    """

    index: int
    count: int
    tasks: int
    fingerprint: str
    source: str
    options: dict[str, Any]
    build_skipped: dict[str, int] = field(default_factory=dict)
    build_problems: list[tuple[str, str]] = field(default_factory=list)
    task_segments: list[int] = field(default_factory=list)
    task_skipped: dict[str, int] = field(default_factory=dict)
    task_problems: list[tuple[int, str, str]] = field(default_factory=list)

    def identity(self) -> dict[str, Any]:
        """Return the entry written to ``bank.json["shard"]``."""
        return {
            "index": self.index,
            "count": self.count,
            "tasks": self.tasks,
            "fingerprint": self.fingerprint,
            "rule": RULE,
        }

    def as_dict(self) -> dict[str, Any]:
        """Return the contents of ``shard.json``."""
        return {
            "format": SHARD_FORMAT,
            "version": SHARD_VERSION,
            **self.identity(),
            "source": self.source,
            "options": self.options,
            "build_skipped": dict(sorted(self.build_skipped.items())),
            "build_problems": [list(p) for p in self.build_problems],
            "task_segments": list(self.task_segments),
            "task_skipped": dict(sorted(self.task_skipped.items())),
            "task_problems": [list(p) for p in self.task_problems],
        }

    @classmethod
    def parse(cls, raw: bytes, meta: Mapping[str, Any], count: int, where: str) -> ShardRecord:
        """Return the checked record of ``shard.json`` (bytes ``raw``) of a bank.

        ``meta`` is the bank's ``bank.json`` and ``count`` its segment count; the record must
        agree with both.

        Raises
        ------
        BankError
            If the file is not a shard record, or disagrees with the bank.
        """
        try:
            data = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as e:
            raise BankError(f"cannot read {where}: {type(e).__name__}: {e}") from None
        if not isinstance(data, dict) or data.get("format") != SHARD_FORMAT:
            raise BankError(f"{where} is not a shard record (format != {SHARD_FORMAT!r})")
        if data.get("version") != SHARD_VERSION:
            raise BankError(f"{where}: shard record version {data.get('version')!r} is unknown")

        def bad(what: str) -> BankError:
            return BankError(f"{where}: {what}")

        raw_ints = [data.get(k) for k in ("index", "count", "tasks")]
        ints = [v for v in raw_ints if type(v) is int and v >= 0]
        if len(ints) != 3:
            raise bad(f"index, count and tasks must be non-negative integers; got {raw_ints}")
        i, n, total = ints
        if not 0 <= i < n:
            raise bad(f"shard index {i} is not in [0, {n})")
        fp = data.get("fingerprint")
        if not (isinstance(fp, str) and len(fp) == 32 and set(fp) <= _HEX32):
            raise bad(f"fingerprint must be a 32-digit hex digest; got {fp!r}")
        segs = data.get("task_segments")
        if not isinstance(segs, list) or not all(type(c) is int and c >= 0 for c in segs):
            raise bad("task_segments must be a list of non-negative integers")
        if len(segs) != len(tasks_of(total, i, n)):
            raise bad(
                f"task_segments lists {len(segs)} tasks; shard {i} of {n} of {total} tasks has "
                f"{len(tasks_of(total, i, n))}"
            )
        if sum(segs) != count:
            raise bad(f"task_segments add up to {sum(segs)} segments; the bank holds {count}")
        mine = set(tasks_of(total, i, n))
        problems = data.get("task_problems")
        if not isinstance(problems, list) or not all(
            isinstance(p, list)
            and len(p) == 3
            and type(p[0]) is int
            and p[0] in mine
            and isinstance(p[1], str)
            and isinstance(p[2], str)
            for p in problems
        ):
            raise bad("task_problems must be [task, file, reason] rows of this shard's tasks")
        build_problems = data.get("build_problems")
        if not isinstance(build_problems, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
            for p in build_problems
        ):
            raise bad("build_problems must be [file, reason] rows")
        skips = {}
        for key in ("build_skipped", "task_skipped"):
            value = data.get(key)
            if not isinstance(value, dict) or not all(
                type(v) is int and v >= 0 for v in value.values()
            ):
                raise bad(f"{key} must map reasons to non-negative integers")
            skips[key] = value
        source, options = data.get("source"), data.get("options")
        if (source, options) != (meta.get("source"), meta.get("options")):
            raise bad("its source and options differ from those of its bank's bank.json")
        if not isinstance(source, str) or not isinstance(options, dict):
            raise bad("source must be a string and options an object")
        record = cls(
            index=i,
            count=n,
            tasks=total,
            fingerprint=fp,
            source=source,
            options=options,
            build_skipped=skips["build_skipped"],
            build_problems=[(p[0], p[1]) for p in build_problems],
            task_segments=segs,
            task_skipped=skips["task_skipped"],
            task_problems=[(p[0], p[1], p[2]) for p in problems],
        )
        if meta.get("shard") != record.identity():
            raise bad(f"it names another shard than its bank's bank.json ({meta.get('shard')!r})")
        return record


__all__ = [
    "MAX_SHARD_BYTES",
    "RULE",
    "SHARD",
    "ShardRecord",
    "check_shard",
    "fingerprint",
    "tasks_of",
]
