"""The parallel build shared by every source: run a source's worker per input, write a bank.

A failure of one input file, whatever the exception, skips that file and names it in the
report; only a failure of the whole source stops the build.
"""

from __future__ import annotations

import io
import os
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from .shard import ShardRecord, check_shard, fingerprint, tasks_of
from .skeleton import Skeleton
from .writer import BankWriter


@dataclass(slots=True)
class Cut:
    """One segment produced by a source's worker, ready for :meth:`BankWriter.add`.

    ``keypoints`` (people banks only) are (K, 3) ``x, y, v`` in the stored segment's pixels.
    """

    segment_id: str
    image_id: str
    object_index: int
    class_name: str
    box: tuple[int, int, int, int]
    area: int
    rgba: np.ndarray
    keypoints: np.ndarray | None = None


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
    shard : (int, int) or None
        ``(i, n)`` if this was shard ``i`` of ``n`` of a build (not part of :meth:`as_dict`:
        ``bank.json`` records it).
    """

    source: str
    inputs: int = 0
    images_used: int = 0
    segments: int = 0
    segments_per_class: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    problems: list[tuple[str, str]] = field(default_factory=list)
    shard: tuple[int, int] | None = None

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
        part = "" if self.shard is None else f" (shard {self.shard[0]}/{self.shard[1]})"
        lines = [
            f"{self.segments} segments of {len(self.segments_per_class)} classes from "
            f"{self.images_used} images ({self.inputs} inputs read){part}",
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
    return run_guarded(_WORK, task)


def run_guarded(work: Callable[[Any], TaskResult], task: Any) -> TaskResult:
    """Return ``work(task)``; any exception skips the task, reported as a problem file.

    Sources name the failing file themselves where they can; this is the net under them, naming
    the task (an image id, a file path).
    """
    try:
        result = work(task)
    except Exception as e:  # one bad input must never stop the build
        return TaskResult(problems=[(_task_name(task), f"{type(e).__name__}: {e}")])
    if not isinstance(result, TaskResult):
        why = f"the worker returned {type(result).__name__}"
        return TaskResult(problems=[(_task_name(task), why)])
    return result


def _task_name(task: Any) -> str:
    """Name a task in a report: its first item if it is a tuple (a file name), else itself."""
    if isinstance(task, tuple | list) and task:
        task = task[0]
    return str(task)[:300]


class _Guarded:
    """``work`` wrapped by :func:`run_guarded` (picklable when ``work`` is)."""

    def __init__(self, work: Callable[[Any], TaskResult]) -> None:
        self.work = work

    def __call__(self, task: Any) -> TaskResult:
        return run_guarded(self.work, task)


def _pool_context() -> Any:
    """Return a start method that gives workers a fresh OpenCV.

    Forking a process whose OpenCV thread pool has run can deadlock the child.
    """
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def storable_names(
    names: Sequence[str], shown: Callable[[str], str] = lambda name: name
) -> tuple[list[str], list[tuple[str, str]]]:
    """Split input names into those a manifest can store and problems for the others.

    A file name that is not valid UTF-8 comes from the file system as a string with
    surrogate escapes, which no UTF-8 manifest or report can hold: its file is skipped and
    named (its bytes escaped) instead of failing the build. ``shown`` gives the path reported
    for a name.
    """
    kept, problems = [], []
    for name in names:
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:
            printable = os.fsencode(shown(name)).decode("utf-8", "backslashreplace")
            problems.append((printable, "the file name is not valid UTF-8"))
        else:
            kept.append(name)
    return kept, problems


def open_image(data: bytes, name: str) -> Image.Image:
    """Decode a source image from its bytes, fully loaded; ``name`` names it in errors.

    Pillow names a file it cannot identify by the object it read, which for bytes is an
    in-memory buffer; here the message names the file instead.

    Raises
    ------
    PIL.UnidentifiedImageError
        If Pillow knows no format for the bytes.
    OSError
        If the file is truncated or corrupt.
    """
    try:
        im = Image.open(io.BytesIO(data))
    except UnidentifiedImageError:
        raise UnidentifiedImageError(f"cannot identify image file {name!r}") from None
    im.load()
    return im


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
    problems: Sequence[tuple[str, str]] = (),
    shard: tuple[int, int] | None = None,
    skeleton: Skeleton | None = None,
) -> BuildReport:
    """Run ``work`` over ``tasks`` (in parallel) and write the segments, in task order, to a bank.

    The order of the segments, and so the manifest, does not depend on ``workers``. With
    ``shard=(i, n)`` only tasks ``i, i + n, i + 2n, ...`` are run, into a shard bank that
    :func:`~occluders.bank.merge_banks` joins with the other shards into the bank the whole
    build makes.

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
        Raise :class:`BuildError` instead of writing a bank if any input file was skipped.
    desc : str
        Progress bar label.
    prefilter : dict, optional
        Objects the caller already skipped by rule (reason -> count), added to the report.
    problems : sequence of (str, str)
        Input files the caller already skipped, and why, added to the report (and counted by
        ``strict``).
    shard : (int, int), optional
        Build only shard ``i`` of ``n`` (counted from 0): the tasks whose position in
        ``tasks`` is ``i`` modulo ``n``. ``prefilter`` and ``problems`` are the whole build's,
        recorded in every shard (and counted once by the merge).
    skeleton : Skeleton, optional
        Build a people bank: every cut then carries its keypoints in this skeleton.

    Returns
    -------
    BuildReport
        The build's report; with ``shard``, of that shard only (its ``shard`` attribute says
        which).

    Raises
    ------
    TypeError, ValueError
        For a bad ``workers`` or ``shard``.
    BuildError
        With ``strict``, if an input file was skipped.
    """
    from tqdm import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int; got {workers!r}")
    plan = check_shard(shard)
    early = [(str(f), str(r)) for f, r in problems]
    report = BuildReport(source=source, problems=list(early))
    skipped: Counter = Counter(prefilter or {})
    per_class: Counter = Counter()
    total = len(tasks)
    order: Sequence[int] = range(total)
    build_fp = ""
    if plan is not None:
        report.shard = plan
        order = tasks_of(total, *plan)
        recorded = dict(options or {})
        if skeleton is not None:  # the shards of one people build share their skeleton
            recorded["skeleton"] = skeleton.as_dict()
        build_fp = fingerprint(source, recorded, tasks, skipped, early)
        tasks = [tasks[k] for k in order]
        desc = f"{desc} (shard {plan[0]}/{plan[1]})"
    task_segments: list[int] = []
    task_skipped: Counter = Counter()
    task_problems: list[tuple[int, str, str]] = []
    workers = min(workers, max(len(tasks), 1))
    with BankWriter(out, source, options, skeleton=skeleton) as writer:
        pool = None
        if workers > 1:
            # The work function travels once per worker (a tar's index can be large), the
            # tasks in chunks; imap keeps the task order.
            pool = _pool_context().Pool(workers, initializer=_init_worker, initargs=(work,))
            chunk = max(1, min(16, len(tasks) // (workers * 8)))
            results: Iterable[TaskResult] = pool.imap(_run_task, tasks, chunksize=chunk)
        else:
            results = map(_Guarded(work), tasks)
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
            for k, result in zip(order, bar, strict=True):
                report.inputs += 1
                skipped.update(result.skipped)
                task_skipped.update(result.skipped)
                report.problems.extend(result.problems)
                task_problems.extend((k, str(f), str(r)) for f, r in result.problems)
                before = len(writer.rows)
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
                        keypoints=cut.keypoints,
                    ):
                        per_class[cut.class_name] += 1
                        wrote = True
                    else:
                        skipped["no opaque pixel after scaling"] += 1
                        task_skipped["no opaque pixel after scaling"] += 1
                report.images_used += wrote
                task_segments.append(len(writer.rows) - before)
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
        record = None
        if plan is not None:
            record = ShardRecord(
                index=plan[0],
                count=plan[1],
                tasks=total,
                fingerprint=build_fp,
                source=source,
                options=writer.options,
                build_skipped=dict(Counter(prefilter or {})),
                build_problems=early,
                task_segments=task_segments,
                task_skipped=dict(task_skipped),
                task_problems=task_problems,
            )
        writer.commit(report.as_dict(), record)
    return report
