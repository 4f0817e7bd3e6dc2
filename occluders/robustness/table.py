"""The tidy result table: one row per kind, requested degree and metric, with its uncertainty.

A row's ``mean``, ``std`` and ``count`` describe the metric's values; ``sem`` (the standard
error of the mean) and ``ci_low`` / ``ci_high`` (a bootstrap 95 % interval) describe how well
the mean is known. Both treat the *samples* as the independent units: the repeats of one
sample, and the keypoints of one sample for the per-keypoint metrics, are kept together
(a cluster standard error, and a bootstrap that resamples samples).
"""

from __future__ import annotations

import csv
import math
import os
import warnings
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, overload

import numpy as np

from ..atomic import atomic_path
from ..core.occlusion import _NO_VALUE, _deprecated_keyword
from .cases import check_degrees

if TYPE_CHECKING:
    from .scores import Score
    from .shards import ShardPart

FAILURE_METRICS = (
    "failure",
    "failure_joint",
    "failure_joint_occluded",
    "failure_joint_visible",
)
"""The failure rates: of cases (``failure``), and of the labelled keypoints of the cases that did
not fail whose error is not finite (``failure_joint``, split into occluded and visible ones)."""

METRICS = (
    *FAILURE_METRICS,
    "error",
    "error_occluded",
    "error_visible",
    "change",
    "change_occluded",
    "change_visible",
)
"""Metric names of a :class:`Table`, besides ``"degree"`` (the achieved degree), in the order
tables list them. PCK metrics (``"pck@0.1"``, with ``_occluded`` / ``_visible``) and per-joint
metrics (``"error[name]"``, ``"pck@0.1[name]"``) follow ``error`` when requested."""

FRACTION_METRICS = ("failure", "pck@", "degree")
"""Metrics (or prefixes) whose values are fractions in [0, 1]; the others are >= 0."""

CONFIDENCE = 0.95
"""Coverage of the bootstrap interval of every row."""


def metric_bounds(metric: str) -> tuple[float, float]:
    """Return the range of a metric: [0, 1] for fractions (failure, PCK, degree), else [0, inf).

    Plots clip their uncertainty bands to it.
    """
    base = metric.split("[")[0]
    if base.startswith(FRACTION_METRICS):
        return 0.0, 1.0
    return 0.0, math.inf


def is_fraction(metric: str) -> bool:
    """Whether a metric is a fraction (printed and plotted as a percentage)."""
    return metric_bounds(metric)[1] == 1.0


def write_csv(
    path: str | os.PathLike[str], header: Sequence[str], rows: Iterable[Iterable[object]]
) -> Path:
    """Write a CSV file atomically; floats are written losslessly (``repr``)."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return path


@dataclass(frozen=True, slots=True)
class Row:
    """One row of a tidy result table: a metric's statistics for one kind and requested degree.

    Attributes
    ----------
    kind : str
        Occluder kind label.
    degree : float
        Requested degree of occlusion.
    metric : str
        ``"failure"`` (1 for a failed case, 0 otherwise: the mean is the failure rate),
        ``"failure_joint"`` (the fraction of a case's labelled keypoints whose error is not
        finite, over the cases that did not fail; ``_occluded`` / ``_visible`` pooled over the
        keypoints that are / are not occluded),
        ``"error"`` (per-sample error), ``"error_occluded"`` / ``"error_visible"`` (per-keypoint
        error over keypoints that are / are not occluded, pooled over samples), ``"change"``,
        ``"change_occluded"``, ``"change_visible"`` (the same for the prediction change against
        the unoccluded prediction), ``"pck@T"`` (fraction of keypoints within ``T`` box heights,
        or ``T`` units of the ``normalize`` scale), ``"METRIC[joint]"`` (one joint), or
        ``"degree"`` (the achieved degree).
    mean, std : float
        Mean and population standard deviation (ddof 0) of the metric's values.
    count : int
        Number of values: cases, or keypoints for the per-keypoint metrics.
    samples : int
        Number of distinct samples behind the values.
    sem : float
        Standard error of the mean, with the samples as independent units (NaN for fewer
        than two samples).
    ci_low, ci_high : float
        Bootstrap 95 % percentile interval of the mean, resampling samples (NaN for fewer
        than two samples, or when the bootstrap is turned off).
    """

    kind: str
    degree: float
    metric: str
    mean: float
    std: float
    count: int
    samples: int = 0
    sem: float = math.nan
    ci_low: float = math.nan
    ci_high: float = math.nan


@dataclass(frozen=True, slots=True, init=False)
class CaseResult:
    """The per-case values of an evaluation.

    Attributes
    ----------
    sample, kind, requested, degree, seed
        As in :class:`~occluders.robustness.Case` (``requested`` is the ``target`` column of
        :meth:`Table.cases_to_csv`).
    error, change : float
        The case's sample-level error and prediction change (NaN where not computed, e.g.
        for a failed prediction with ``on_failure="count"``; the penalty with ``"penalty"``).
    failed : bool
        Whether the prediction failed.
    repeat : int
        Which of the sample's layouts (0 without repeats).
    drawn : str
        The kind a Mixture drew (``""`` for other kinds and for degree 0).
    target : float
        Deprecated name of :attr:`requested` (also as a constructor keyword); warns with a
        DeprecationWarning.
    """

    sample: int
    kind: str
    requested: float
    degree: float
    seed: int
    error: float
    change: float
    failed: bool
    repeat: int
    drawn: str

    def __init__(
        self,
        sample: int,
        kind: str,
        requested: float = _NO_VALUE,
        degree: float = _NO_VALUE,
        seed: int = _NO_VALUE,
        error: float = math.nan,
        change: float = math.nan,
        failed: bool = False,
        repeat: int = 0,
        drawn: str = "",
        *,
        target: float = _NO_VALUE,
    ) -> None:
        if target is not _NO_VALUE:
            requested = _deprecated_keyword("CaseResult", requested, target)
        values = {"requested": requested, "degree": degree, "seed": seed}
        missing = [name for name, v in values.items() if v is _NO_VALUE]
        if missing:
            raise TypeError(f"CaseResult() missing argument(s): {', '.join(missing)}")
        for name, value in (("sample", sample), ("kind", kind), *values.items(), ("error", error),
                            ("change", change), ("failed", failed), ("repeat", repeat),
                            ("drawn", drawn)):  # fmt: skip
            object.__setattr__(self, name, value)

    @property
    def target(self) -> float:
        """Deprecated name of :attr:`requested`."""
        warnings.warn(
            "CaseResult.target is deprecated; the requested degree is CaseResult.requested",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.requested


def _split(metric: str) -> tuple[str, int]:
    """``("pck@0.1", 1)`` for ``"pck@0.1_occluded"``: the base metric and the split's rank."""
    for rank, suffix in ((1, "_occluded"), (2, "_visible")):
        if metric.endswith(suffix):
            return metric[: -len(suffix)], rank
    return metric, 0


ROW_COLUMNS = tuple(f.name for f in fields(Row))
"""Columns of :meth:`Table.to_csv`: the fields of :class:`Row`."""

_CASE_FIELDS = tuple(f.name for f in fields(CaseResult))
CASE_COLUMNS = tuple("target" if name == "requested" else name for name in _CASE_FIELDS)
"""Columns of :meth:`Table.cases_to_csv`: the fields of :class:`CaseResult`, the requested degree
in the column ``target`` (the files' format is unchanged)."""
_OLD_ROW_COLUMNS = ROW_COLUMNS[:6]


def _boot_seed(kind: str, degree: float, metric: str) -> np.random.Generator:
    key = [zlib.crc32(kind.encode()), zlib.crc32(metric.encode()), round(degree * 1e9)]
    return np.random.default_rng(np.random.SeedSequence(key))


def summarize(
    kind: str,
    degree: float,
    metric: str,
    values: np.ndarray,
    clusters: np.ndarray,
    bootstrap: int = 1000,
) -> Row:
    """Return the :class:`Row` of one metric's values, each tagged with its sample (cluster).

    The standard error is the cluster (sandwich) standard error of the pooled mean, which for
    one value per sample is ``std(ddof=1) / sqrt(n)``. The interval is the 2.5 and 97.5
    percentiles of ``bootstrap`` means over samples drawn with replacement, from a generator
    seeded by the kind, degree and metric (so tables are reproducible).
    """
    x = np.asarray(values, np.float64)
    c = np.asarray(clusters)
    n = x.size
    mean = float(x.mean())
    std = float(x.std())
    ids, inverse = np.unique(c, return_inverse=True)
    g = len(ids)
    sem = lo = hi = math.nan
    if g > 1:
        sums = np.bincount(inverse, weights=x, minlength=g)
        sizes = np.bincount(inverse, minlength=g).astype(np.float64)
        sem = float(math.sqrt(g / (g - 1) * np.sum((sums - mean * sizes) ** 2)) / n)
        if bootstrap:
            draws = _boot_seed(kind, degree, metric).multinomial(g, np.full(g, 1.0 / g), bootstrap)
            means = (draws @ sums) / (draws @ sizes)
            alpha = (1.0 - CONFIDENCE) / 2
            lo, hi = (float(v) for v in np.quantile(means, [alpha, 1.0 - alpha]))
    return Row(kind, degree, metric, mean, std, int(n), int(g), sem, lo, hi)


@dataclass(frozen=True)
class Table(Sequence[Row]):
    """A tidy table of evaluation results: a sequence of :class:`Row`, plus the per-case values.

    Rows are ordered by kind (as given), degree, then metric. ``notes`` are one-line warnings
    about the results (e.g. how many predictions failed), printed with the table.
    """

    rows: tuple[Row, ...]
    cases: tuple[CaseResult, ...] = field(default=(), repr=False)
    notes: tuple[str, ...] = ()
    shard: ShardPart | None = field(default=None, repr=False, compare=False)
    """For the table of one shard of a run (``evaluate(..., shard=(i, n))``): its values, which
    :meth:`merge` combines with the other shards' into the whole run's table. None otherwise."""

    @classmethod
    def merge(cls, shards: Iterable[Table | str | os.PathLike[str]]) -> Table:
        """Return the table of a whole run from the tables (or shard files) of its shards.

        The result equals, to the last digit, the table one process evaluating every sample
        would return (rows, intervals, cases and notes).

        Parameters
        ----------
        shards : iterable of Table or path
            Every shard of one run: tables returned by ``evaluate(..., shard=(i, n))``, or the
            files :func:`~occluders.robustness.write_shard` wrote.

        Raises
        ------
        ValueError
            For a table that is not a shard, shards of different runs (other samples, kinds,
            degrees, seeds or settings), a shard given twice, or missing shards (named).
        """
        from .shards import merge_shards, read_shard

        parts = []
        for item in shards:
            table = item if isinstance(item, Table) else read_shard(item)
            if table.shard is None:
                raise ValueError(
                    "Table.merge takes the tables of shards (evaluate(..., shard=...))"
                )
            parts.append(table.shard)
        return merge_shards(parts)

    def __len__(self) -> int:
        return len(self.rows)

    @overload
    def __getitem__(self, i: int) -> Row: ...

    @overload
    def __getitem__(self, i: slice) -> tuple[Row, ...]: ...

    def __getitem__(self, i: int | slice) -> Row | tuple[Row, ...]:
        return self.rows[i]

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kind labels, in order."""
        return tuple(dict.fromkeys(r.kind for r in self.rows))

    @property
    def degrees(self) -> tuple[float, ...]:
        """The requested degrees, ascending."""
        return tuple(sorted({r.degree for r in self.rows}))

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metric names present: ``degree``, then :data:`METRICS` order, then the others."""
        present = {r.metric for r in self.rows}
        known = ("degree", *METRICS)
        ordered = [m for m in known if m in present]
        extra = [m for m in dict.fromkeys(r.metric for r in self.rows) if m not in known]
        # A metric's _occluded and _visible splits follow it, in that order.
        bases: dict[str, int] = {}
        for m in extra:
            bases.setdefault(_split(m)[0], len(bases))
        extra.sort(key=lambda m: (bases[_split(m)[0]], _split(m)[1]))
        # PCK and per-joint metrics right after the error and its splits.
        errors = [k for k, m in enumerate(ordered) if m.startswith("error")]
        at = errors[-1] + 1 if errors else len(ordered)
        return tuple(ordered[:at] + extra + ordered[at:])

    def select(
        self, *, kind: str | None = None, metric: str | None = None, degree: float | None = None
    ) -> Table:
        """Return the rows matching every given field (the per-case values are dropped)."""
        return Table(
            tuple(
                r
                for r in self.rows
                if (kind is None or r.kind == kind)
                and (metric is None or r.metric == metric)
                and (degree is None or math.isclose(r.degree, degree, abs_tol=1e-12))
            )
        )

    def get(self, kind: str, degree: float, metric: str = "error") -> Row:
        """Return the one row for ``kind``, ``degree`` and ``metric``.

        Raises
        ------
        KeyError
            If there is none.
        """
        found = self.select(kind=kind, metric=metric, degree=degree).rows
        if not found:
            raise KeyError((kind, degree, metric))
        return found[0]

    def drawn_kinds(self) -> dict[str, tuple[str, ...]]:
        """Return, per mixture kind, the kinds its cases drew (sorted), from :attr:`cases`.

        Empty when no case is of a mixture (or the table has no per-case values).
        """
        drawn: dict[str, set[str]] = {}
        for c in self.cases:
            if c.drawn:
                drawn.setdefault(c.kind, set()).add(c.drawn)
        return {kind: tuple(sorted(names)) for kind, names in drawn.items()}

    def by_drawn_kind(self, bootstrap: int = 1000) -> Table:
        """Split the mixture kinds by the kind each case drew; return a table of the splits.

        A mixture labelled ``mix`` that drew circles and bars gives the kinds ``mix:circles``
        and ``mix:bars``; the unoccluded cases (degree 0) are reported under each. Built from
        :attr:`cases`, so it has the sample-level metrics: ``degree``, ``failure``, ``error``
        and ``change``. Kinds that are not mixtures are left out.

        Raises
        ------
        ValueError
            If the table has no per-case values.
        """
        if not self.cases:
            raise ValueError("this table has no per-case values (Table.cases) to split")
        mixtures = list(dict.fromkeys(c.kind for c in self.cases if c.drawn))
        groups: dict[tuple[str, float], list[CaseResult]] = {}
        for kind in mixtures:
            mine = [c for c in self.cases if c.kind == kind]
            drawn = sorted({c.drawn for c in mine if c.drawn})
            for d in drawn:
                for c in mine:
                    if c.drawn == d or c.requested == 0.0:
                        groups.setdefault((f"{kind}:{d}", c.requested), []).append(c)
        rows: list[Row] = []
        for (label, requested), cs in sorted(groups.items(), key=lambda kv: kv[0]):
            clusters = np.array([c.sample for c in cs])
            columns = {
                "degree": np.array([c.degree for c in cs]),
                "failure": np.array([float(c.failed) for c in cs]),
                "error": np.array([c.error for c in cs]),
                "change": np.array([c.change for c in cs]),
            }
            for metric, v in columns.items():
                ok = np.isfinite(v)
                if ok.any() and (metric != "error" or self.select(metric="error").rows):
                    rows.append(summarize(label, requested, metric, v[ok], clusters[ok], bootstrap))
        return Table(tuple(rows))

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows as CSV (columns :data:`ROW_COLUMNS`), atomically."""
        return write_csv(path, ROW_COLUMNS, ((getattr(r, c) for c in ROW_COLUMNS) for r in self))

    def cases_to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the per-case values as CSV (columns :data:`CASE_COLUMNS`), atomically."""
        return write_csv(
            path,
            CASE_COLUMNS,
            ((int(v) if isinstance(v, bool) else v for v in (getattr(c, k) for k in _CASE_FIELDS))
             for c in self.cases),
        )  # fmt: skip

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> Table:
        """Read a table written by :meth:`to_csv` (also the older six-column tables)."""
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            columns = tuple(reader.fieldnames or ())
            if columns not in (ROW_COLUMNS, _OLD_ROW_COLUMNS):
                raise ValueError(f"{path} has columns {list(columns)}, not {list(ROW_COLUMNS)}")
            rows = []
            for r in reader:
                extra = (
                    (int(r["samples"]), float(r["sem"]), float(r["ci_low"]), float(r["ci_high"]))
                    if columns == ROW_COLUMNS
                    else ()
                )
                rows.append(
                    Row(r["kind"], float(r["degree"]), r["metric"], float(r["mean"]),
                        float(r["std"]), int(r["count"]), *extra)
                )  # fmt: skip
            return cls(tuple(rows))

    def format(self, metric: str = "error", precision: int | None = None) -> str:
        """Return a text grid of ``metric``'s means: one line per kind, one column per degree.

        Fractions (``failure``, PCK, ``degree``) are printed as percentages with one decimal;
        other metrics with ``precision`` decimals (default 1).
        """
        if precision is None:
            precision = 1
        if isinstance(precision, bool) or not isinstance(precision, int) or precision < 0:
            raise ValueError(f"precision must be a non-negative int; got {precision!r}")
        sub = self.select(metric=metric)
        degrees = self.degrees
        percent = is_fraction(metric)
        cell = max(9, precision + 6)
        width = max([len(k) for k in sub.kinds] + [len(metric)])
        head = f"{metric:<{width}}" + "".join(f"{d:>{cell}.0%}" for d in degrees)
        lines = [head]
        for kind in sub.kinds:
            cells = []
            for d in degrees:
                rows = sub.select(kind=kind, degree=d).rows
                if not rows:
                    cells.append(f"{'-':>{cell}}")
                elif percent:
                    cells.append(f"{rows[0].mean:>{cell}.1%}")
                else:
                    cells.append(f"{rows[0].mean:>{cell}.{precision}f}")
            lines.append(f"{kind:<{width}}" + "".join(cells))
        return "\n".join(lines)

    def scores(self, metric: str = "error", bootstrap: int = 1000) -> tuple[Score, ...]:
        """Return one :class:`~occluders.robustness.Score` per kind's curve of ``metric``.

        The normalised area under the curve, its relative increase over the clean value and
        the degree at which the failure rate reaches 50 %, with bootstrap 95 % intervals, for
        every kind and their mean (see :mod:`occluders.robustness.scores`).
        """
        from .scores import table_scores

        return table_scores(self, metric, bootstrap)

    def summary(self, precision: int | None = None, bootstrap: int = 1000) -> str:
        """Return the notes, the kinds each mixture drew, one grid per metric, the scores.

        The failure rates come right after ``error``; the scores are those of the error's
        curves (of the change's without an error), with ``bootstrap`` resamples for their
        intervals. A mixture's line names the kinds its cases drew (``mixture drew: bars,
        circles``; see :meth:`by_drawn_kind`).
        """
        from .scores import format_scores

        metrics = [m for m in self.metrics if m != "degree"]
        if "error" in metrics:
            rates = [m for m in FAILURE_METRICS if m in metrics]
            metrics = [m for m in metrics if m not in rates]
            at = metrics.index("error") + 1
            metrics[at:at] = rates
        blocks = [*self.notes]
        drawn = self.drawn_kinds()
        if drawn:
            blocks.append(
                "\n".join(f"{kind} drew: {', '.join(names)}" for kind, names in drawn.items())
            )
        blocks += [self.format(m, precision) for m in metrics]
        scored = next((m for m in ("error", "change") if m in metrics), None)
        if scored is not None and "failure" in metrics:
            scores = self.scores(scored, bootstrap)
            blocks.append(format_scores(scores, 1 if precision is None else precision))
        return "\n\n".join(blocks)

    def __str__(self) -> str:
        return self.summary()


@dataclass(frozen=True)
class Matrix:
    """A train kind x test kind matrix of mean errors (the paper's Fig. 5).

    Attributes
    ----------
    train : tuple of str
        Row labels: what each model was trained with (e.g. ``"none"``, ``"circles"``).
    test : tuple of str
        Column labels: the test kinds.
    values : numpy.ndarray
        (len(train), len(test)) mean of ``metric`` over the selected degrees (NaN if missing).
    counts : numpy.ndarray
        The number of values behind each mean.
    metric : str
    degrees : tuple of float
        The requested degrees pooled.
    """

    train: tuple[str, ...]
    test: tuple[str, ...]
    values: np.ndarray
    counts: np.ndarray
    metric: str
    degrees: tuple[float, ...]

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write one row per cell: ``train, test, metric, mean, count`` (atomic)."""
        rows = (
            (tr, te, self.metric, float(self.values[i, j]), int(self.counts[i, j]))
            for i, tr in enumerate(self.train)
            for j, te in enumerate(self.test)
        )
        return write_csv(path, ("train", "test", "metric", "mean", "count"), rows)


def transfer_matrix(
    tables: Mapping[str, Table],
    metric: str = "error",
    degrees: Iterable[float] | None = None,
) -> Matrix:
    """Arrange models' tables into a train kind x test kind matrix.

    Parameters
    ----------
    tables : mapping
        ``{train label: Table}``, e.g. ``{"none": baseline, "circles": aug_circles}``.
    metric : str
        Which metric to pool. Default ``"error"``.
    degrees : iterable of float, optional
        Requested degrees to pool (count-weighted mean of the rows' means, i.e. the mean over all
        their values). Default: every positive degree present.

    Returns
    -------
    Matrix
    """
    if not isinstance(tables, Mapping) or not tables:
        raise TypeError("tables must be a non-empty mapping {train label: Table}")
    train = tuple(str(k) for k in tables)
    test = tuple(dict.fromkeys(k for t in tables.values() for k in t.select(metric=metric).kinds))
    if degrees is None:
        chosen = sorted({d for t in tables.values() for d in t.degrees if d > 0})
    else:
        chosen = list(check_degrees(degrees))
    values = np.full((len(train), len(test)), np.nan)
    counts = np.zeros((len(train), len(test)), np.int64)
    for i, t in enumerate(tables.values()):
        for j, kind in enumerate(test):
            rows = [
                r
                for r in t.select(kind=kind, metric=metric).rows
                if any(math.isclose(r.degree, d, abs_tol=1e-12) for d in chosen)
            ]
            c = sum(r.count for r in rows)
            if c:
                values[i, j] = sum(r.mean * r.count for r in rows) / c
                counts[i, j] = c
    return Matrix(train, test, values, counts, metric, tuple(chosen))


__all__ = [
    "CASE_COLUMNS",
    "CONFIDENCE",
    "METRICS",
    "ROW_COLUMNS",
    "CaseResult",
    "Matrix",
    "Row",
    "Table",
    "metric_bounds",
    "summarize",
    "transfer_matrix",
]
