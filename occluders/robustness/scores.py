"""One number per curve: the area under a degree curve, its increase, the 50 % failure point.

For a kind's curve of ``metric`` (the mean at each evaluated degree, as in the table):

* ``area``: the area under the curve over the evaluated degrees by the trapezoidal rule,
  divided by their range: the curve's mean height, in the metric's units (the mean error over
  0-70 % with the default degrees). A curve without a value at some degrees (every prediction
  failed there, or the occluded keypoints' error at degree 0) is scored over the others, and
  :attr:`Score.degrees` says over how many;
* ``increase``: ``area / clean - 1``, the relative increase of that mean over the clean value
  (the metric at degree 0; NaN without degree 0 or with a clean value of 0);
* ``failure50``: the degree at which the failure rate first reaches 50 %, linearly interpolated
  between evaluated degrees; ``inf`` when it never does within them (printed "none").

Each comes with a bootstrap 95 % interval that resamples the *samples*, the same resample for
every kind and degree (so the curves stay paired), from the table's per-case values; the row
``mean`` averages the kinds (per resample for its interval). A table read from CSV has no
per-case values: its scores are computed from the rows' means, without intervals.
"""

from __future__ import annotations

import math
import os
import zlib
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .table import CONFIDENCE, write_csv

if TYPE_CHECKING:
    from .table import Table

SCORE_METRICS = ("error", "change")
"""Metrics whose scores get intervals: those with one value per case in :attr:`Table.cases`."""

MEAN_KIND = "mean"
"""The kind label of the row that averages the scores of the kinds."""


@dataclass(frozen=True, slots=True)
class Score:
    """The scores of one kind's curve of one metric (see the module docstring).

    Attributes
    ----------
    kind, metric : str
    area, area_low, area_high : float
        The normalised area under the curve and its 95 % interval (metric units).
    increase, increase_low, increase_high : float
        ``area / clean - 1`` and its interval (a fraction: 1.5 is +150 %).
    failure50, failure50_low, failure50_high : float
        The degree at which the failure rate reaches 50 % (``inf``: not within the degrees).
    degrees : int
        How many of the table's degrees the curve has a value at (the area is over those; for
        ``mean``, the degrees every kind has).
    evaluated : int
        How many degrees the table has.
    """

    kind: str
    metric: str
    area: float
    area_low: float
    area_high: float
    increase: float
    increase_low: float
    increase_high: float
    failure50: float
    failure50_low: float
    failure50_high: float
    degrees: int
    evaluated: int


SCORE_COLUMNS = tuple(f.name for f in fields(Score))


def area(degrees: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Return the trapezoidal area under ``values`` (..., D) over ``degrees`` (D,), per range.

    A single degree gives its value. NaN where any value is NaN.
    """
    d = np.asarray(degrees, np.float64)
    v = np.asarray(values, np.float64)
    if d.size == 1:
        return v[..., 0]
    widths = np.diff(d)
    return ((v[..., 1:] + v[..., :-1]) / 2 * widths).sum(-1) / (d[-1] - d[0])


def first_crossing(degrees: np.ndarray, rates: np.ndarray, level: float = 0.5) -> np.ndarray:
    """Return the degree at which ``rates`` (..., D) first reach ``level``, interpolated.

    ``inf`` where they never do; NaN where a rate before the crossing is NaN.
    """
    d = np.asarray(degrees, np.float64)
    r = np.atleast_2d(np.asarray(rates, np.float64))
    out = np.full(r.shape[0], math.inf)
    for i, row in enumerate(r):
        for j, value in enumerate(row):
            if math.isnan(value):
                out[i] = math.nan
                break
            if value >= level:
                if j == 0 or row[j] == row[j - 1]:
                    out[i] = d[j]
                else:
                    t = (level - row[j - 1]) / (row[j] - row[j - 1])
                    out[i] = d[j - 1] + t * (d[j] - d[j - 1])
                break
    return out.reshape(np.shape(rates)[:-1])


def _increase(areas: np.ndarray, clean: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(clean > 0, areas / clean - 1.0, math.nan)


def _interval(draws: np.ndarray) -> tuple[float, float]:
    """Return the percentile interval of bootstrap draws (NaN ones left out, ``inf`` kept)."""
    ok = draws[~np.isnan(draws)]
    if ok.size < max(2, draws.size // 2):
        return math.nan, math.nan
    alpha = (1.0 - CONFIDENCE) / 2
    lo, hi = np.quantile(ok, [alpha, 1.0 - alpha], method="inverted_cdf")
    return float(lo), float(hi)


def table_scores(table: Table, metric: str = "error", bootstrap: int = 1000) -> tuple[Score, ...]:
    """Return the :class:`Score` of every kind's curve of ``metric``, and their mean over kinds.

    Parameters
    ----------
    table : Table
        An evaluation's table (its per-case values give the intervals).
    metric : str
        The metric whose curves are scored. Default ``"error"``. Intervals need one value per
        case (:data:`SCORE_METRICS`); for other metrics, and tables without per-case values,
        the intervals are NaN.
    bootstrap : int
        Resamples of the intervals (0: none).

    Raises
    ------
    ValueError
        If the table has no rows of ``metric``.
    """
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise ValueError(f"bootstrap must be a non-negative int; got {bootstrap!r}")
    sub = table.select(metric=metric)
    if not sub.rows:
        raise ValueError(f"the table has no rows of metric {metric!r}")
    kinds = sub.kinds
    degrees = np.array(table.degrees)
    has_zero = degrees.size and degrees[0] == 0.0

    def row_curve(kind: str, m: str) -> np.ndarray:
        got = {r.degree: r.mean for r in table.select(kind=kind, metric=m).rows}
        return np.array([got.get(float(d), math.nan) for d in degrees])

    means = np.stack([row_curve(k, metric) for k in kinds])  # (K, D)
    rates = np.stack([row_curve(k, "failure") for k in kinds])
    # Each curve over the degrees where it has a value (an error where some cases answered; the
    # occluded keypoints' error from the first positive degree).
    present = np.isfinite(means)
    areas = np.array([area(degrees[p], m[p]) if p.any() else math.nan
                      for m, p in zip(means, present, strict=True)])  # fmt: skip
    clean = means[:, 0] if has_zero else np.full(len(kinds), math.nan)
    increases = _increase(areas, clean)
    crossings = first_crossing(degrees, rates)

    draws: dict[str, np.ndarray] | None = None
    if bootstrap and table.cases and metric in SCORE_METRICS:
        draws = _bootstrap(table, metric, kinds, degrees, present, bootstrap, bool(has_zero))

    def score(k: int | None) -> Score:
        if k is None:  # the mean over kinds; the 50 % point of the kinds' mean failure rate
            point = (
                float(np.mean(areas)),
                float(np.mean(increases)),
                float(first_crossing(degrees, rates.mean(0))),
            )
        else:
            point = (float(areas[k]), float(increases[k]), float(crossings[k]))
        ivals = []
        for name in ("area", "increase", "failure50"):
            if draws is None:
                ivals.append((math.nan, math.nan))
            elif k is not None:
                ivals.append(_interval(draws[name][k]))
            elif name == "failure50":
                ivals.append(_interval(first_crossing(degrees, draws["rates"].mean(0))))
            else:
                ivals.append(_interval(draws[name].mean(0)))
        return Score(
            MEAN_KIND if k is None else kinds[k], metric,
            point[0], *ivals[0], point[1], *ivals[1], point[2], *ivals[2],
            int(present.all(0).sum() if k is None else present[k].sum()), len(degrees),
        )  # fmt: skip

    out = [score(k) for k in range(len(kinds))]
    if len(kinds) > 1:
        out.append(score(None))
    return tuple(out)


def _bootstrap(
    table: Table,
    metric: str,
    kinds: tuple[str, ...],
    degrees: np.ndarray,
    present: np.ndarray,
    bootstrap: int,
    has_zero: bool,
) -> dict[str, np.ndarray]:
    """Bootstrap draws (K, B) of each score and (K, B, D) of the failure rates.

    The samples are resampled, one resample for every kind and degree.
    """
    cases = table.cases
    ids = np.unique([c.sample for c in cases])
    where = {s: i for i, s in enumerate(ids.tolist())}
    g = len(ids)
    key = [zlib.crc32(b"scores"), zlib.crc32(metric.encode())]
    weights = (
        np.random.default_rng(np.random.SeedSequence(key))
        .multinomial(g, np.full(g, 1.0 / g), bootstrap)
        .astype(np.float64)
    )  # (B, g)
    column = {k: i for i, k in enumerate(kinds)}
    index = {float(d): j for j, d in enumerate(degrees)}
    shape = (len(kinds), len(degrees), g)
    sums, counts = np.zeros(shape), np.zeros(shape)
    fails, tried = np.zeros(shape), np.zeros(shape)
    for c in cases:
        if c.kind not in column or c.requested not in index:
            continue
        at = (column[c.kind], index[c.requested], where[c.sample])
        tried[at] += 1
        fails[at] += float(c.failed)
        value = getattr(c, metric)
        if math.isfinite(value):
            sums[at] += value
            counts[at] += 1
    with np.errstate(divide="ignore", invalid="ignore"):
        means = np.einsum("bg,kdg->kbd", weights, sums) / np.einsum("bg,kdg->kbd", weights, counts)
        rates = np.einsum("bg,kdg->kbd", weights, fails) / np.einsum("bg,kdg->kbd", weights, tried)
    # The point estimate's degrees; a resample without a value at one of them has no area.
    areas = np.stack([area(degrees[p], m[:, p]) if p.any() else np.full(bootstrap, math.nan)
                      for m, p in zip(means, present, strict=True)])  # (K, B)  # fmt: skip
    clean = means[..., 0] if has_zero else np.full(areas.shape, math.nan)
    crossings = np.stack([first_crossing(degrees, r) for r in rates])
    return {
        "area": areas,
        "increase": _increase(areas, clean),
        "failure50": crossings,
        "rates": rates,
    }


def format_scores(scores: tuple[Score, ...], precision: int = 1) -> str:
    """Return a text table of scores: one line per kind, each 95 % interval beside its value."""
    if not scores:
        return ""
    width = max(len(f"scores of {scores[0].metric}"), *(len(s.kind) + 24 for s in scores))
    num = "{:." + str(precision) + "f}"
    rows = [(f"scores of {scores[0].metric}", "area", "95% interval", "increase",
             "95% interval", "50% failure at", "95% interval")]  # fmt: skip
    for s in scores:
        over = "" if s.degrees == s.evaluated else f" ({s.degrees} of {s.evaluated} degrees)"
        rows.append((
            s.kind + over,
            "-" if math.isnan(s.area) else num.format(s.area),
            _pair(s.area_low, s.area_high, num.format),
            _percent(s.increase), _pair(s.increase_low, s.increase_high, _percent),
            _degree(s.failure50), _pair(s.failure50_low, s.failure50_high, _degree),
        ))  # fmt: skip
    sizes = [max(len(r[c]) for r in rows) for c in range(1, 7)]
    return "\n".join(
        f"{r[0]:<{width}}" + "".join(f"{v:>{n + 2}}" for v, n in zip(r[1:], sizes, strict=True))
        for r in rows
    )


def _pair(lo: float, hi: float, fmt: Callable[[float], str]) -> str:
    if math.isnan(lo) or math.isnan(hi):
        return ""
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)}–{fmt(hi)}"


def _percent(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:+.0%}"


def _degree(value: float) -> str:
    if math.isnan(value):
        return "-"
    return "none" if math.isinf(value) else f"{value:.0%}"


def scores_to_csv(scores: tuple[Score, ...], path: str | os.PathLike[str]) -> Path:
    """Write scores as CSV (columns :data:`SCORE_COLUMNS`), atomically."""
    return write_csv(path, SCORE_COLUMNS, ((getattr(s, c) for c in SCORE_COLUMNS) for s in scores))


__all__ = [
    "MEAN_KIND",
    "SCORE_COLUMNS",
    "SCORE_METRICS",
    "Score",
    "area",
    "first_crossing",
    "format_scores",
    "scores_to_csv",
    "table_scores",
]
