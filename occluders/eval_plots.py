"""Plots of robustness results in the style of Sárándi et al. (2018), each saved with its CSV.

* :func:`plot_degree_curves` (Fig. 4): one line per occluder kind, mean ± std of a metric
  against the degree of occlusion; one panel per model when given several tables.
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

from .atomic import atomic_path
from .eval import Matrix, Table, _write_csv

METRIC_LABELS = {
    "error": "error",
    "error_occluded": "error of occluded keypoints",
    "error_visible": "error of visible keypoints",
    "change": "prediction change",
    "change_occluded": "prediction change of occluded keypoints",
    "change_visible": "prediction change of visible keypoints",
    "degree": "achieved degree",
}


def _figure(width: float, height: float) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError(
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


def plot_degree_curves(
    tables: Table | Mapping[str, Table],
    path: str | os.PathLike[str],
    metric: str = "error",
    *,
    ylabel: str | None = None,
    title: str | None = None,
    std: bool = True,
) -> tuple[Path, Path]:
    """Plot ``metric`` against the degree of occlusion, one line per kind (Fig. 4).

    Parameters
    ----------
    tables : Table or mapping of str to Table
        One table, or ``{model label: Table}`` for one panel per model (shared y axis).
    path : path
        The PNG to write; the CSV goes beside it (``.csv``), with columns ``model, kind,
        degree, metric, mean, std, count``.
    metric : str
        Which metric of the tables to plot. Default ``"error"``.
    ylabel, title : str, optional
        Axis label (default: the metric's name) and figure title.
    std : bool
        Shade mean ± one standard deviation. Default True.

    Returns
    -------
    (Path, Path)
        The PNG and the CSV written.

    Raises
    ------
    ValueError
        If a table has no rows for ``metric`` or ``path`` is not a ``.png``.
    """
    path = _png_path(path)
    panels = {"": tables} if isinstance(tables, Table) else dict(tables)
    if not panels:
        raise ValueError("tables must not be empty")
    for label, t in panels.items():
        if not isinstance(t, Table):
            raise TypeError(f"tables must be Tables; got {type(t).__name__} for {label!r}")
        if not t.select(metric=metric).rows:
            raise ValueError(f"table {label!r} has no rows for metric {metric!r}")
    kinds = list(dict.fromkeys(k for t in panels.values() for k in t.select(metric=metric).kinds))
    fig = _figure(1.0 + 3.6 * len(panels), 3.4)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    colours = {k: f"C{i % 10}" for i, k in enumerate(kinds)}
    csv_rows = []
    for ax, (label, t) in zip(axes, panels.items(), strict=True):
        sub = t.select(metric=metric)
        for kind in sub.kinds:
            rows = sorted(sub.select(kind=kind).rows, key=lambda r: r.degree)
            x = np.array([100.0 * r.degree for r in rows])
            m = np.array([r.mean for r in rows])
            s = np.array([r.std for r in rows])
            ax.plot(x, m, marker="o", ms=3, color=colours[kind], label=kind)
            if std:
                ax.fill_between(x, m - s, m + s, color=colours[kind], alpha=0.15, lw=0)
            csv_rows += [(label, r.kind, r.degree, r.metric, r.mean, r.std, r.count) for r in rows]
        ax.set_xlabel("degree of occlusion (%)")
        ax.grid(True, alpha=0.3)
        if label:
            ax.set_title(label)
    axes[0].set_ylabel(ylabel or METRIC_LABELS.get(metric, metric))
    axes[-1].legend(fontsize="small", loc="upper left")
    if title:
        fig.suptitle(title)
    _save_png(fig, path)
    csv_path = _write_csv(
        path.with_suffix(".csv"),
        ("model", "kind", "degree", "metric", "mean", "std", "count"),
        csv_rows,
    )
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
        From :func:`occluders.eval.transfer_matrix`.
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
        raise TypeError(f"matrix must be an occluders.eval.Matrix; got {type(matrix).__name__}")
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


__all__ = ["plot_degree_curves", "plot_transfer_matrix"]
