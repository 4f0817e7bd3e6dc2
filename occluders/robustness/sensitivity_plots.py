"""Plots of occlusion sensitivity maps, each saved with a CSV of the numbers plotted.

* :func:`plot_sensitivity`: one map (overall or one joint's), over a sample image with the
  map resampled onto its person box, or on its own in box coordinates.
* :func:`plot_sensitivity_joints`: a grid of every joint's map on one colour scale.

Like :mod:`occluders.robustness.plots`, each writes the PNG and a CSV atomically, needs
matplotlib (the ``plot`` extra; :class:`~occluders.robustness.plots.MissingMatplotlib` when it
is not installed) and uses only its object-oriented API.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.occlusion import check_image, clip_box
from .plots import _figure, _png_path, _save_png
from .sensitivity import VALUES, SensitivityMap
from .table import write_csv

_LABELS = {
    "increase": "error increase over clean",
    "error": "error",
    "failure": "failure rate",
    "degree": "degree of occlusion",
}


def _label(value: str, unit: str | None, joint: str | None = None) -> str:
    label = _LABELS[value] + (f" of {joint}" if joint is not None else "")
    if value in ("failure", "degree"):
        return f"{label} (%)"
    return f"{label} ({unit})" if unit else label


def _scale(value: str, maps: list[np.ndarray]) -> tuple[float, dict[str, Any]]:
    """Return the factor shown (100 for fractions) and imshow's colours, shared by ``maps``."""
    finite = np.concatenate([m[np.isfinite(m)] for m in maps])
    if value in ("failure", "degree"):
        return 100.0, {"cmap": "Reds" if value == "failure" else "viridis", "vmin": 0, "vmax": 100}
    if value == "increase":
        # Diverging around "no change": red where the occluder hurts, blue where it helps.
        top = float(np.abs(finite).max()) if finite.size else 0.0
        top = top if top > 0 else 1.0
        return 1.0, {"cmap": "RdBu_r", "vmin": -top, "vmax": top}
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    return 1.0, {"cmap": "viridis", "vmin": lo, "vmax": hi if hi > lo else lo + 1.0}


def _check(smap: SensitivityMap, value: str) -> None:
    if not isinstance(smap, SensitivityMap):
        raise TypeError(
            f"smap must be an occluders.robustness.SensitivityMap; got {type(smap).__name__}"
        )
    if value not in VALUES:
        raise ValueError(f"value must be one of {', '.join(VALUES)}; got {value!r}")


def _cells(smap: SensitivityMap, values: np.ndarray, joint: str) -> list[tuple[Any, ...]]:
    return [
        (float(y), float(x), joint, float(values[r, c]))
        for r, y in enumerate(smap.y)
        for c, x in enumerate(smap.x)
    ]


def _title(smap: SensitivityMap) -> str:
    return f"{smap.kind}, size {smap.size:g}, {smap.samples} samples"


def _display(image: np.ndarray) -> np.ndarray:
    """Return an image as matplotlib shows it: grey or RGB, floats in [0, 1]."""
    image = check_image(image)
    top = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(image.dtype, 1.0)
    shown = image.astype(np.float64) / top
    if shown.ndim == 3:
        shown = shown[..., 0] if shown.shape[2] < 3 else shown[..., :3]
    return np.clip(shown, 0.0, 1.0)


def plot_sensitivity(
    smap: SensitivityMap,
    path: str | os.PathLike[str],
    sample_image: np.ndarray | None = None,
    bbox: Sequence[float] | None = None,
    joint: int | None = None,
    *,
    value: str = "increase",
    unit: str | None = None,
    names: Sequence[str] | None = None,
    title: str | None = None,
    alpha: float = 0.6,
    csv: str | os.PathLike[str] | None = None,
) -> tuple[Path, Path]:
    """Plot one sensitivity map, over a sample image or on its own.

    Parameters
    ----------
    smap : SensitivityMap
    path : path
        The PNG to write.
    sample_image : numpy.ndarray, optional
        An image to show the map over (e.g. the first sample's): the map is resampled onto
        its person box ``bbox``, semi-transparent, and the box is drawn. Without it, the map
        is drawn alone, in box-normalised coordinates (0 to 1 across the box).
    bbox : sequence of 4 numbers, optional
        The image's person box ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1`` exclusive
        (clipped as the sensitivity run clipped it). Default: the whole image.
    joint : int, optional
        Plot this joint's map instead of the overall one.
    value : {"increase", "error", "failure", "degree"}
        What to show (:meth:`SensitivityMap.values`). Default: the error's increase over the
        clean error, on a diverging scale centred at 0 (red: the occluder there raises the
        error).
    unit : str, optional
        The error's unit for the colour bar, e.g. ``"px"``.
    names : sequence of str, optional
        Joint names, for the label of ``joint``.
    title : str, optional
        Default: the occluder, its size and the number of samples.
    alpha : float
        Opacity of the map over the image.
    csv : path, optional
        Where to write the CSV of the numbers plotted (columns ``y, x, joint, VALUE``: the cell
        centre in box-normalised coordinates and the value shown, fractions as fractions).
        Default: beside the PNG, with the suffix ``.csv``.

    Returns
    -------
    (Path, Path)
        The PNG and the CSV written.

    Raises
    ------
    MissingMatplotlib
        If matplotlib is not installed.
    ValueError
        For an unknown ``value``, a ``joint`` the map does not have, or a ``path`` that is not
        a ``.png``.
    """
    path = _png_path(path)
    _check(smap, value)
    values = smap.values(value, joint)
    joint_name = None if joint is None else (str(names[joint]) if names else f"joint {joint}")
    factor, colours = _scale(value, [values])
    fig = _figure(5.2, 4.4)
    ax = fig.subplots()
    if sample_image is not None:
        image = _display(sample_image)
        x0, y0, x1, y1 = clip_box(bbox, image.shape)
        ax.imshow(image, cmap="gray" if image.ndim == 2 else None, vmin=0, vmax=1)
        # imshow centres pixel i at i: a box edge at pixel coordinate x sits at x - 0.5.
        extent = (x0 - 0.5, x1 - 0.5, y1 - 0.5, y0 - 0.5)
        im = ax.imshow(factor * values, extent=extent, alpha=alpha, interpolation="nearest",
                       **colours)  # fmt: skip
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, lw=1.2,
                               edgecolor="white"))  # fmt: skip
        ax.set_xlim(-0.5, image.shape[1] - 0.5)
        ax.set_ylim(image.shape[0] - 0.5, -0.5)
        ax.set_axis_off()
    else:
        im = ax.imshow(factor * values, extent=(0, 1, 1, 0), interpolation="nearest", **colours)
        ax.set_xlabel("x (fraction of the box width)")
        ax.set_ylabel("y (fraction of the box height)")
    fig.colorbar(im, ax=ax, label=_label(value, unit, joint_name), shrink=0.9)
    ax.set_title(title if title is not None else _title(smap), fontsize="medium")
    _save_png(fig, path)
    csv_path = write_csv(
        path.with_suffix(".csv") if csv is None else csv,
        ("y", "x", "joint", value),
        _cells(smap, values, "all" if joint is None else str(joint)),
    )
    return path, csv_path


def plot_sensitivity_joints(
    smap: SensitivityMap,
    path: str | os.PathLike[str],
    names: Sequence[str] | None = None,
    *,
    value: str = "increase",
    unit: str | None = None,
    columns: int | None = None,
    title: str | None = None,
    csv: str | os.PathLike[str] | None = None,
) -> tuple[Path, Path]:
    """Plot every joint's sensitivity map in a grid, on one shared colour scale.

    Parameters
    ----------
    smap : SensitivityMap
        A map of a per-keypoint error.
    path : path
        The PNG to write.
    names : sequence of str, optional
        One name per joint (default: the joint indices).
    value : {"increase", "error", "failure"}
        What to show, as for :func:`plot_sensitivity`. Default: the error's increase over
        each joint's clean error.
    unit : str, optional
        The error's unit for the colour bar.
    columns : int, optional
        Panels per row. Default: about the square root of the number of joints.
    title : str, optional
        Default: the occluder, its size and the number of samples.
    csv : path, optional
        Where to write the CSV (columns ``y, x, joint, VALUE``, ``joint`` the name). Default:
        beside the PNG, with the suffix ``.csv``.

    Returns
    -------
    (Path, Path)
        The PNG and the CSV written.

    Raises
    ------
    MissingMatplotlib
        If matplotlib is not installed.
    ValueError
        If the map has no per-joint values, ``names`` has the wrong length, or ``value`` is
        unknown.
    """
    path = _png_path(path)
    _check(smap, value)
    k = smap.joints
    if k == 0:
        raise ValueError("the map has no per-joint values (its error function returns a number)")
    labels = [str(j) for j in range(k)] if names is None else [str(n) for n in names]
    if len(labels) != k:
        raise ValueError(f"names has {len(labels)} names but the map has {k} joints")
    maps = [smap.values(value, j) for j in range(k)]
    factor, colours = _scale(value, maps)
    ncols = columns if columns is not None else int(np.ceil(np.sqrt(k)))
    if isinstance(ncols, bool) or not isinstance(ncols, int) or ncols < 1:
        raise ValueError(f"columns must be a positive int; got {columns!r}")
    nrows = int(np.ceil(k / ncols))
    fig = _figure(1.0 + 2.0 * ncols, 0.6 + 2.0 * nrows)
    grid = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    im = None
    rows = []
    for j, ax in enumerate(grid.flat):
        if j >= k:
            ax.set_axis_off()
            continue
        im = ax.imshow(factor * maps[j], extent=(0, 1, 1, 0), interpolation="nearest", **colours)
        ax.set_title(labels[j], fontsize="small")
        ax.tick_params(labelsize="x-small")
        rows += _cells(smap, maps[j], labels[j])
    fig.colorbar(im, ax=grid.ravel().tolist(), label=_label(value, unit), shrink=0.9)
    fig.suptitle(title if title is not None else _title(smap), fontsize="medium")
    _save_png(fig, path)
    csv_path = write_csv(path.with_suffix(".csv") if csv is None else csv,
                         ("y", "x", "joint", value), rows)  # fmt: skip
    return path, csv_path


__all__ = ["plot_sensitivity", "plot_sensitivity_joints"]
