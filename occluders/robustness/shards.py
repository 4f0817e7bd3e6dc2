"""Sharded evaluation: one run split over processes or machines, merged into the run's table.

``evaluate(..., shard=(i, n))`` evaluates the samples whose index is ``i`` modulo ``n``, each
with every kind, degree and repeat, drawn exactly as a whole run draws them (a case's seed
depends on the sample, kind and repeat only). Its table carries a :class:`ShardPart`: the
values every row is computed from, tagged by sample. :func:`merge_shards` puts the parts of all
``n`` shards back in the order one process would have measured them and computes the rows with
the same code, so the merged table equals the whole run's to the last digit, bootstrap
intervals included (they are seeded by kind, degree and metric).
``evaluate_clips(..., shard=(i, n))`` shards clips the same way; its parts merge into the
whole run's :class:`~occluders.robustness.ClipTable`, with the clips' notes.

A shard file (:func:`write_shard`, :func:`read_shard`) is an ``.npz`` archive holding the part
and a fingerprint of the run: the settings (kinds, degrees, seed, repeats, failure handling,
normalisation, PCK thresholds, per-joint names, bootstrap, the error and change functions'
names) and every sample's image shape, box and keypoints (not its pixels: hashing them would
cost each shard a pass over the whole dataset). Shards of different runs are refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from .evaluate import Counts, RunSummary, assemble
from .table import CaseResult, Table

FORMAT = "occluders-robustness-shard"
"""The ``format`` a shard file names."""

VERSION = 1

SHARD_FILE = re.compile(r"shard-(\d+)-of-(\d+)\.npz")
"""The name of a shard file in a results directory: ``shard-I-of-N.npz``."""

Values = dict[tuple[str, float], dict[str, list[tuple[int, np.ndarray]]]]
"""Per (kind, degree): metric -> ``(sample, values)`` in the order they were measured."""


def shard_name(index: int, count: int) -> str:
    """Return the file name of shard ``index`` of ``count``: ``shard-0003-of-0016.npz``."""
    return f"shard-{index:04d}-of-{count:04d}.npz"


@dataclass(frozen=True)
class ShardPart:
    """One shard's share of a run: what :func:`merge_shards` needs from it.

    Attributes
    ----------
    index, count : int
        Shard ``index`` of ``count`` (0-based).
    samples : int
        The number of samples of the whole run.
    fingerprint : str
        SHA-256 of the run's settings and samples (see the module docstring); equal for every
        shard of one run.
    run : RunSummary
        How the values become rows.
    values : dict
        Per (kind, degree): metric -> ``(sample, values)``, as measured.
    cases : tuple of CaseResult
        The shard's cases.
    counts : Counts
        The counts of the shard's notes.
    extra : dict
        JSON-able information a caller stores with the shard (the command line keeps its
        settings there, to write the merged results as a whole run would).
    """

    index: int
    count: int
    samples: int
    fingerprint: str
    run: RunSummary
    values: Values
    cases: tuple[CaseResult, ...]
    counts: Counts
    extra: Mapping[str, Any] = field(default_factory=dict)

    def table(self) -> Table:
        """Return the table of this shard alone (its rows, cases and notes), carrying it."""
        table = assemble_run(self.run, self.values, self.cases, self.counts)
        return type(table)(table.rows, table.cases, table.notes, shard=self)

    def with_extra(self, extra: Mapping[str, Any]) -> ShardPart:
        """Return this part with ``extra`` stored beside it (see :attr:`extra`)."""
        return replace(self, extra=dict(extra))


def assemble_run(
    run: RunSummary, values: Values, cases: Sequence[CaseResult], counts: Counts
) -> Table:
    """Return the table of a run's values: :func:`assemble`'s, or a clip run's ``ClipTable``."""
    if run.clips:
        from .clips import assemble_clips

        return assemble_clips(run, values, cases, counts)
    return assemble(run, values, cases, counts)


def _name(fn: Any) -> str | None:
    """Return a stable name of a function (module and qualified name); None for None."""
    if fn is None:
        return None
    if isinstance(fn, str):
        return fn
    module = getattr(fn, "__module__", None) or type(fn).__module__
    name = getattr(fn, "__qualname__", None) or type(fn).__qualname__
    return f"{module}:{name}"


def run_fingerprint(
    samples: Sequence[Any],
    run: RunSummary,
    *,
    seed: int,
    repeats: int,
    kinds: Sequence[str],
    normalize: Any,
    pck: Sequence[float],
    error: Callable[..., Any] | None,
    change: Callable[..., Any] | None,
    more: Mapping[str, Any] | None = None,
) -> str:
    """Return the SHA-256 that identifies a run: its settings and samples (not their pixels).

    ``samples`` are :class:`~occluders.robustness.Sample` or
    :class:`~occluders.robustness.ClipSample` objects (a clip's shape, boxes and scale then
    stand for the image's; a sample's region, the joints' neighbourhoods of a
    ``joint_radius`` run included, counts with its pixels); ``more`` holds further JSON-able
    settings (the aim, a clip run's schedule and joint radius).
    """
    settings = {
        "labels": list(run.labels), "kinds": list(kinds), "degrees": list(run.degrees),
        "seed": seed, "repeats": repeats, "bootstrap": run.bootstrap,
        "on_failure": run.on_failure, "penalty": _json_float(run.penalty),
        "normalize": _name(normalize), "pck": list(pck), "joints": list(run.joints),
        "error": _name(error), "change": _name(change), "samples": len(samples),
    }  # fmt: skip
    if more:
        settings["more"] = dict(more)
    h = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    for s in samples:
        clip = getattr(s, "clip", None)
        if clip is not None:
            scale = None if s.scale is None else np.asarray(s.scale, np.float64).tolist()
            h.update(repr((clip.shape, clip.dtype.str, s.boxes.tolist(), scale)).encode())
        else:
            h.update(repr((s.image.shape, s.image.dtype.str, s.bbox, s.scale)).encode())
        if s.keypoints is not None:
            h.update(np.ascontiguousarray(s.keypoints, np.float64).tobytes())
        else:
            h.update(b"no keypoints")
        region = getattr(s, "region", None)  # what the degrees are of
        if region is not None:
            h.update(repr(region.shape).encode() + np.packbits(region).tobytes())
        else:
            h.update(b"no region")
    return h.hexdigest()


def _json_float(v: float) -> float | None:
    return None if math.isnan(v) else v


def merge_shards(parts: Sequence[ShardPart]) -> Table:
    """Return the whole run's table from the parts of all its shards.

    Raises
    ------
    ValueError
        If the parts are of different runs, one is given twice, or some are missing.
    """
    if not parts:
        raise ValueError("merge needs the shards of a run; got none")
    first = parts[0]
    for p in parts[1:]:
        if p.count != first.count:
            raise ValueError(
                f"shards of different runs: shard {p.index} is one of {p.count}, shard "
                f"{first.index} one of {first.count}"
            )
        if p.fingerprint != first.fingerprint:
            raise ValueError(
                f"shards of different runs: shard {p.index} of {p.count} was evaluated with "
                f"other samples or settings than shard {first.index} (fingerprints "
                f"{p.fingerprint[:12]} and {first.fingerprint[:12]})"
            )
    seen: dict[int, int] = {}
    for p in parts:
        seen[p.index] = seen.get(p.index, 0) + 1
    twice = sorted(i for i, k in seen.items() if k > 1)
    if twice:
        raise ValueError(f"shard(s) {', '.join(map(str, twice))} of {first.count} given twice")
    missing = sorted(set(range(first.count)) - set(seen))
    if missing:
        raise ValueError(
            f"missing shard(s) {', '.join(map(str, missing))} of {first.count}: every shard "
            "of the run is needed"
        )
    ordered = sorted(parts, key=lambda p: p.index)
    values: Values = {}
    for key in first.values:
        metrics: dict[str, list[tuple[int, np.ndarray]]] = {}
        for p in ordered:
            for metric, entries in p.values[key].items():
                metrics.setdefault(metric, []).extend(entries)
        for entries in metrics.values():
            # A whole run measures the samples in order, each sample's repeats in order: a
            # stable sort by sample restores that from the shards (each has all of a sample).
            entries.sort(key=lambda e: e[0])
        values[key] = metrics
    counts = ordered[0].counts
    for p in ordered[1:]:
        counts = counts + p.counts
    cases = [c for p in ordered for c in p.cases]
    return assemble_run(first.run, values, cases, counts)


_CASE_NUMBERS = {
    "sample": "sample", "target": "requested", "degree": "degree", "error": "error",
    "change": "change", "failed": "failed", "repeat": "repeat",
}  # fmt: skip
"""The per-case arrays of a shard file (``case_NAME``) and the :class:`CaseResult` field of each."""


def write_shard(table: Table, path: str | os.PathLike[str]) -> Path:
    """Write the shard of ``table`` (from ``evaluate(..., shard=...)``) to ``path``, atomically.

    The file is an ``.npz`` archive (numpy arrays and a JSON header, no pickles) that
    :func:`read_shard` reads back; a ``.npz`` suffix is added if missing.

    Raises
    ------
    ValueError
        If ``table`` is not the table of a shard.
    """
    part = table.shard
    if part is None:
        raise ValueError("write_shard takes the table of a shard (evaluate(..., shard=...))")
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    groups, group_of, sample_of, sizes, chunks = [], [], [], [], []
    for (label, degree), metrics in part.values.items():
        for metric, entries in metrics.items():
            groups.append([label, degree, metric])
            for sample, v in entries:
                group_of.append(len(groups) - 1)
                sample_of.append(sample)
                sizes.append(v.size)
                chunks.append(v)
    run = asdict(part.run)
    run["penalty"] = _json_float(part.run.penalty)
    header = {
        "format": FORMAT, "version": VERSION, "index": part.index, "count": part.count,
        "samples": part.samples, "fingerprint": part.fingerprint, "run": run,
        "counts": asdict(part.counts), "groups": groups, "extra": dict(part.extra),
        "case_kind": [c.kind for c in part.cases], "case_drawn": [c.drawn for c in part.cases],
        "keys": [[label, degree] for label, degree in part.values],
    }  # fmt: skip
    arrays: dict[str, np.ndarray] = {
        "header": np.frombuffer(json.dumps(header).encode(), np.uint8),
        "part_group": np.asarray(group_of, np.int64),
        "part_sample": np.asarray(sample_of, np.int64),
        "part_size": np.asarray(sizes, np.int64),
        "values": np.concatenate(chunks) if chunks else np.zeros(0, np.float64),
        "case_seed": np.asarray([c.seed for c in part.cases], np.uint64),
    }
    for name, attribute in _CASE_NUMBERS.items():
        arrays[f"case_{name}"] = np.asarray([getattr(c, attribute) for c in part.cases])
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, allow_pickle=False, **arrays)
    return path


def read_shard(path: str | os.PathLike[str]) -> Table:
    """Read a shard file (:func:`write_shard`) as the table of that shard.

    Raises
    ------
    ValueError
        If the file is not a shard file of this format.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(arrays["header"].tobytes())
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"{str(path)!r} is not a readable shard file: {e}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not a shard file of occluders robustness")
    if header.get("version") != VERSION:
        raise ValueError(
            f"{str(path)!r} is a shard file of version {header.get('version')}; this version "
            f"of occluders reads version {VERSION}"
        )
    run = dict(header["run"])
    run["penalty"] = math.nan if run["penalty"] is None else run["penalty"]
    summary = RunSummary(
        labels=tuple(run["labels"]), degrees=tuple(run["degrees"]), bootstrap=run["bootstrap"],
        order=dict(run["order"]), joints=tuple(run["joints"]), on_failure=run["on_failure"],
        penalty=run["penalty"], measured=tuple(run["measured"]), clips=run.get("clips", False),
    )  # fmt: skip
    values: Values = {(label, float(degree)): {} for label, degree in header["keys"]}
    groups = header["groups"]
    flat, offsets = arrays["values"], np.concatenate([[0], np.cumsum(arrays["part_size"])])
    for k, (g, sample) in enumerate(zip(arrays["part_group"], arrays["part_sample"], strict=True)):
        label, degree, metric = groups[int(g)]
        entries = values[(label, float(degree))].setdefault(metric, [])
        entries.append((int(sample), flat[offsets[k] : offsets[k + 1]].copy()))
    cases = tuple(
        CaseResult(
            int(arrays["case_sample"][k]),
            kind,
            float(arrays["case_target"][k]),
            float(arrays["case_degree"][k]),
            int(arrays["case_seed"][k]),
            float(arrays["case_error"][k]),
            float(arrays["case_change"][k]),
            bool(arrays["case_failed"][k]),
            int(arrays["case_repeat"][k]),
            drawn,
        )
        for k, (kind, drawn) in enumerate(
            zip(header["case_kind"], header["case_drawn"], strict=True)
        )
    )
    part = ShardPart(
        header["index"], header["count"], header["samples"], header["fingerprint"], summary,
        values, cases, Counts(**header["counts"]), header["extra"],
    )  # fmt: skip
    return part.table()


def shard_files(directory: str | os.PathLike[str]) -> list[Path]:
    """Return the shard files (``shard-I-of-N.npz``) in ``directory``, sorted by name."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if SHARD_FILE.fullmatch(p.name))


__all__ = [
    "SHARD_FILE",
    "ShardPart",
    "assemble_run",
    "merge_shards",
    "read_shard",
    "run_fingerprint",
    "shard_files",
    "shard_name",
    "write_shard",
]
