"""Plots of robustness results in the style of Sárándi et al. (2018), each saved with its CSV.

* :func:`plot_degree_curves` (Fig. 4): one line per occluder kind, the mean of a metric and
  its uncertainty against the degree of occlusion, with the failure rate below; one panel per
  model when given several tables.
* :func:`plot_transfer_matrix` (Fig. 5): the train kind x test kind matrix of mean errors.

Every plot is written as a PNG and, beside it, a CSV with exactly the numbers plotted (same
name, suffix ``.csv``); both are written atomically. Needs matplotlib (the ``plot`` extra); it
is imported when a plot is made, and only its object-oriented API is used, so the global
pyplot state and backend are left alone.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from .table import Matrix, Row, Table, is_fraction, metric_bounds, write_csv

METRIC_LABELS = {
    "error": "error",
    "error_occluded": "error of occluded keypoints",
    "error_visible": "error of visible keypoints",
    "change": "prediction change",
    "change_occluded": "prediction change of occluded keypoints",
    "change_visible": "prediction change of visible keypoints",
    "degree": "achieved degree",
    "failure": "failure rate",
}

BANDS = ("ci", "sem", "std", None)
"""Shadings of :func:`plot_degree_curves`."""


class MissingMatplotlib(ImportError):
    """Raised by the plot functions when matplotlib is not installed."""


def _figure(width: float, height: float) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise MissingMatplotlib(
            "plots need matplotlib: pip install 'occluders[plot]' (or pip install matplotlib)"
        ) from e
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save_png(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def _png_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"plot path must end in .png; got {str(path)!r}")
    return path


def _panel_rows(t: Table, metric: str) -> dict[str, list[Row]]:
    sub = t.select(metric=metric)
    return {k: sorted(sub.select(kind=k).rows, key=lambda r: r.degree) for k in sub.kinds}


def _band(rows: list[Row], band: str | None, metric: str) -> tuple[np.ndarray, np.ndarray] | None:
    m = np.array([r.mean for r in rows])
    if band is None:
        return None
    if band == "ci":
        lo = np.array([r.ci_low for r in rows])
        hi = np.array([r.ci_high for r in rows])
    else:
        half = np.array([r.sem if band == "sem" else r.std for r in rows])
        lo, hi = m - half, m + half
    low, high = metric_bounds(metric)
    return np.clip(lo, low, high), np.clip(hi, low, high)


def _counts(rows: list[Row], degrees: tuple[float, ...]) -> str:
    """``n=16``, or ``n=0–16``: the samples behind each degree of the table (0 where none)."""
    per = {r.degree: r.samples or r.count for r in rows}
    counts = sorted({per.get(d, 0) for d in degrees})
    return f"n={counts[0]}" if len(counts) == 1 else f"n={counts[0]}–{counts[-1]}"


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
LINESTYLES = ("-", "--", "-.", ":")


def _dodge(kinds: list[str], degrees: tuple[float, ...]) -> dict[str, float]:
    """Horizontal offsets (percentage points) that keep coinciding curves apart.

    The kinds are spread over 15 % of the smallest gap between degrees; the CSV keeps the
    true degrees.
    """
    if len(kinds) < 2:
        return dict.fromkeys(kinds, 0.0)
    gaps = np.diff(sorted({100.0 * d for d in degrees}))
    spread = 0.15 * (float(gaps.min()) if gaps.size else 10.0)
    step = spread / (len(kinds) - 1)
    return {k: (i - (len(kinds) - 1) / 2) * step for i, k in enumerate(kinds)}


def default_ylabel(metric: str, unit: str | None = None) -> str:
    """Return the y-label of a metric: its name and unit, e.g. ``"error (px)"``."""
    base, _, joint = metric.partition("[")
    label = METRIC_LABELS.get(base, base)
    if base.startswith("pck@"):
        threshold, _, split = base[len("pck@") :].partition("_")
        label = f"PCK@{threshold}" + (f" of {split} keypoints" if split else "")
    if joint:
        label += f" of {joint[:-1]}"
    if is_fraction(metric):
        return f"{label} (%)"
    return f"{label} ({unit})" if unit else label


def plot_degree_curves(
    tables: Table | Mapping[str, Table],
    path: str | os.PathLike[str],
    metric: str = "error",
    *,
    ylabel: str | None = None,
    unit: str | None = None,
    title: str | None = None,
    band: str | None = "ci",
    failure: bool | None = None,
    std: bool | None = None,
) -> tuple[Path, Path]:
    """Plot ``metric`` against the degree of occlusion, one line per kind (Fig. 4).

    Each line is the mean, shaded with its uncertainty (clipped to the metric's range, e.g. no
    error below zero) and its band's edges drawn in the kind's line style, so that overlapping
    bands stay apart; the legend gives each kind's sample count (``n=``, a range such as
    ``n=0–16`` when failures leave fewer samples, or none, at some degrees). Every kind has
    its own colour, marker and line style, and the kinds' points are spread a little
    sideways (15 % of the smallest gap between degrees), so that curves that coincide
    (several kinds at 0 % failure, say) all stay visible. A second row of panels shows the
    failure rate of each kind.

    Parameters
    ----------
    tables : Table or mapping of str to Table
        One table, or ``{model label: Table}`` for one panel per model (shared y axis).
    path : path
        The PNG to write; the CSV goes beside it (``.csv``), with columns ``model, kind,
        degree, metric, mean, std, count, samples, sem, ci_low, ci_high`` for every plotted
        row (the failure rows too).
    metric : str
        Which metric of the tables to plot. Default ``"error"``.
    ylabel : str, optional
        Axis label. Default: the metric's name and ``unit`` (:func:`default_ylabel`).
    unit : str, optional
        Unit of the metric for the default label, e.g. ``"px"``, ``"mm"``, ``"box heights"``.
    title : str, optional
        Figure title.
    band : {"ci", "sem", "std"} or None
        The shading: the bootstrap 95 % interval (default), mean ± standard error, mean ± one
        standard deviation, or none.
    failure : bool, optional
        Add the failure-rate panels. Default: when the tables have ``failure`` rows.
    std : bool, optional
        Older spelling: True is ``band="std"``, False is ``band=None``.

    Returns
    -------
    (Path, Path)
        The PNG and the CSV written.

    Raises
    ------
    ValueError
        If a table has no rows for ``metric``, ``band`` is unknown or ``path`` is not a ``.png``.
    """
    path = _png_path(path)
    if std is not None:
        band = "std" if std else None
    if band not in BANDS:
        raise ValueError(f"band must be one of ci, sem, std or None; got {band!r}")
    panels = {"": tables} if isinstance(tables, Table) else dict(tables)
    if not panels:
        raise ValueError("tables must not be empty")
    for label, t in panels.items():
        if not isinstance(t, Table):
            raise TypeError(f"tables must be Tables; got {type(t).__name__} for {label!r}")
        if not t.select(metric=metric).rows:
            raise ValueError(f"table {label!r} has no rows for metric {metric!r}")
    if failure is None:
        failure = metric != "failure" and all(
            t.select(metric="failure").rows for t in panels.values()
        )
    plotted = [metric, "failure"] if failure else [metric]
    kinds = list(dict.fromkeys(k for t in panels.values() for k in t.select(metric=metric).kinds))
    heights = [3.4, 1.8] if failure else [3.4]
    fig = _figure(1.0 + 3.6 * len(panels), sum(heights))
    grid = fig.subplots(
        len(plotted), len(panels), sharey="row", sharex=True, squeeze=False,
        gridspec_kw={"height_ratios": heights},
    )  # fmt: skip
    colours = {k: f"C{i % 10}" for i, k in enumerate(kinds)}
    markers = {k: MARKERS[i % len(MARKERS)] for i, k in enumerate(kinds)}
    styles = {k: LINESTYLES[i % len(LINESTYLES)] for i, k in enumerate(kinds)}
    csv_rows = []
    for col, (label, t) in enumerate(panels.items()):
        for row, m in enumerate(plotted):
            ax = grid[row, col]
            scale = 100.0 if is_fraction(m) else 1.0
            dodge = _dodge(kinds, t.degrees)
            for kind, rows in _panel_rows(t, m).items():
                x = np.array([100.0 * r.degree for r in rows]) + dodge[kind]
                y = np.array([r.mean for r in rows])
                name = f"{kind} ({_counts(rows, t.degrees)})" if m == metric else kind
                style = {"color": colours[kind], "ls": styles[kind]}
                ax.plot(x, scale * y, marker=markers[kind], ms=4, alpha=0.9, label=name, **style)
                shade = _band(rows, band, m)
                if shade is not None:
                    lo, hi = shade
                    ok = np.isfinite(lo) & np.isfinite(hi)
                    ax.fill_between(
                        x[ok], scale * lo[ok], scale * hi[ok], color=colours[kind], alpha=0.1, lw=0
                    )
                    for edge in (lo, hi):
                        ax.plot(x[ok], scale * edge[ok], lw=0.6, alpha=0.6, **style)
                csv_rows += [
                    (label, r.kind, r.degree, r.metric, r.mean, r.std, r.count, r.samples, r.sem,
                     r.ci_low, r.ci_high)
                    for r in rows
                ]  # fmt: skip
            ax.grid(True, alpha=0.3)
            if row == len(plotted) - 1:
                ax.set_xlabel("degree of occlusion (%)")
            if row == 0:
                if label:
                    ax.set_title(label)
                ax.legend(fontsize="x-small", loc="upper left")
            if col == 0:
                ax.set_ylabel(
                    (ylabel or default_ylabel(m, unit)) if m == metric else default_ylabel(m)
                )
            if m == "failure":
                ax.set_ylim(-2, 102)
    if title:
        fig.suptitle(title)
    _save_png(fig, path)
    csv_path = write_csv(
        path.with_suffix(".csv"),
        ("model", "kind", "degree", "metric", "mean", "std", "count", "samples", "sem",
         "ci_low", "ci_high"),
        csv_rows,
    )  # fmt: skip
    return path, csv_path


def plot_transfer_matrix(
    matrix: Matrix,
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    label: str | None = None,
    fmt: str = "{:.1f}",
) -> tuple[Path, Path]:
    """Plot a train kind x test kind matrix (Fig. 5) as an annotated heat map.

    Parameters
    ----------
    matrix : Matrix
        From :func:`occluders.robustness.transfer_matrix`.
    path : path
        The PNG to write; :meth:`Matrix.to_csv` writes the CSV beside it.
    title : str, optional
        Default: the metric and the degrees pooled.
    label : str, optional
        Colour bar label. Default: the metric's name.
    fmt : str
        Format of the numbers in the cells.

    Returns
    -------
    (Path, Path)
        The PNG and the CSV written.
    """
    path = _png_path(path)
    if not isinstance(matrix, Matrix):
        raise TypeError(
            f"matrix must be an occluders.robustness.Matrix; got {type(matrix).__name__}"
        )
    nr, nc = matrix.values.shape
    fig = _figure(1.8 + 1.0 * nc, 1.3 + 0.55 * nr)
    ax = fig.subplots()
    im = ax.imshow(matrix.values, cmap="viridis_r", aspect="auto")
    ax.set_xticks(range(nc), matrix.test)
    ax.set_yticks(range(nr), matrix.train)
    ax.set_xlabel("test kind")
    ax.set_ylabel("trained with")
    finite = matrix.values[np.isfinite(matrix.values)]
    middle = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
    for i in range(nr):
        for j in range(nc):
            v = float(matrix.values[i, j])
            if math.isfinite(v):
                ax.text(
                    j, i, fmt.format(v), ha="center", va="center", fontsize="small",
                    color="white" if v > middle else "black",
                )  # fmt: skip
    fig.colorbar(im, ax=ax, label=label or METRIC_LABELS.get(matrix.metric, matrix.metric))
    if title is None:
        lo, hi = (min(matrix.degrees), max(matrix.degrees)) if matrix.degrees else (0, 0)
        title = f"mean {matrix.metric}, degrees {lo:.0%}–{hi:.0%}"
    ax.set_title(title, fontsize="medium")
    _save_png(fig, path)
    return path, matrix.to_csv(path.with_suffix(".csv"))


__all__ = ["MissingMatplotlib", "default_ylabel", "plot_degree_curves", "plot_transfer_matrix"]
