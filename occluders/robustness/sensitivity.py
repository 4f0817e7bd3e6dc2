"""Occlusion sensitivity maps: where in the person box an occluder hurts a model most.

For each sample, :func:`sensitivity` slides **one** occluder (a square, a disc or an object
segment) over a grid of positions covering the person box, predicts every occluded image, and
averages the error per position over the samples: a map of the error (overall and per joint)
and of the failure rate against the occluder's position, beside the error on the clean images.
It is the occlusion analysis of PARE (Kocabas et al., 2021) and the sliding-window
``Occlusion`` attribution of Captum, on a grid and with an occluder size that are both relative
to the person box, so that samples with boxes of any size and place add up cell by cell.

Conventions:

* **Grid.** Cell ``(row, col)`` of an ``(n_y, n_x)`` grid puts the occluder's centre at the
  box-normalised point ``u = (col + 0.5) / n_x``, ``v = (row + 0.5) / n_y``, i.e. at the image
  point ``x = x0 + u * (x1 - x0)``, ``y = y0 + v * (y1 - y0)`` (continuous pixel coordinates:
  pixel ``(i, j)`` spans ``[i, i + 1) x [j, j + 1)``) of the clipped person box ``(x0, y0, x1,
  y1)`` (exclusive ends). ``stride`` (a fraction of the box side) gives
  ``n = ceil(1 / stride)`` positions per axis, so the stride used, ``1 / n``, is at most the
  one asked for; ``grid`` gives the counts directly.
* **Size.** ``size`` is the occluder's side as a fraction of the square root of the box area:
  a square of side ``s = size * sqrt((x1 - x0) * (y1 - y0))`` pixels (rounded to a whole
  number, at least 1; its left and top edges at the centre minus half that side, rounded
  half up), a disc of the same nominal area (radius ``s / sqrt(pi)``, drawn with sub-pixel
  precision), or an object segment whose opaque area is ``s ** 2`` (its linear
  size, as :class:`~occluders.Objects` measures it). Inside the box it covers about ``size **
  2`` of the box's pixels; near the box's edges it may extend past the box (it is clipped to
  the image), and :attr:`SensitivityMap.degree` gives the degree of occlusion each position
  achieved.
* **Randomness.** Sample ``i`` draws everything random (the object segment and its flip, random
  fills) from ``numpy.random.default_rng(case_seed(seed, i, "sensitivity:" + kind))``: the same
  seed gives the same images, whatever the batch size or the other samples.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterator, Sequence, Sized
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from tqdm.auto import tqdm

from ..atomic import atomic_path
from ..bank import SegmentBank, as_bank
from ..cli.args import progress_enabled
from ..core.fill import Fill, FillSpec, composite, parse_fill
from ..core.layout import Disk
from ..core.occlusion import Box, Occlusion, clip_box, degree_of_occlusion
from ..kinds.objects import Objects, Segment
from .cases import Sample, as_samples, case_seed, check_count, check_seed, sample_box
from .evaluate import (
    PredictionFailed,
    _call_predict,
    _failed_entries,
    _per_value,
    failure_penalty,
)
from .metrics import Normalize, sample_scale
from .table import write_csv

SENSITIVITY_KINDS = ("square", "disc", "objects")
"""Occluders :func:`sensitivity` slides: a filled square, a filled disc of the same area, or an
object segment from a bank."""

VALUES = ("increase", "error", "failure", "degree")
"""What :meth:`SensitivityMap.values` (and the plots) can show: the error's increase over the
clean error, the error, the failure rate, the achieved degree of occlusion."""

CSV_COLUMNS = ("y", "x", "joint", "mean", "count", "failure", "clean", "degree")
"""Columns of :meth:`SensitivityMap.to_csv`."""


class SensitivityCost(NamedTuple):
    """How many predictions a sensitivity map takes: ``rows * cols * samples + samples``.

    Attributes
    ----------
    rows, cols : int
        The grid's positions along the box height and width.
    samples : int
        The number of samples (each is also predicted once unoccluded).
    """

    rows: int
    cols: int
    samples: int

    @property
    def positions(self) -> int:
        """Occluder positions per sample (``rows * cols``)."""
        return self.rows * self.cols

    @property
    def predictions(self) -> int:
        """Images handed to ``predict``: every position of every sample, and each clean one."""
        return self.positions * self.samples + self.samples

    def __str__(self) -> str:
        return (
            f"{self.predictions} predictions ({self.positions} positions x {self.samples} "
            f"samples + {self.samples} clean)"
        )


def _check_size(size: float) -> float:
    if isinstance(size, bool) or not isinstance(size, numbers.Real):
        raise TypeError(f"size must be a number in (0, 1]; got {size!r}")
    size = float(size)
    if not 0.0 < size <= 1.0:  # also refuses NaN
        raise ValueError(
            f"size must be in (0, 1] (the occluder's side as a fraction of the square root of "
            f"the box area); got {size!r}"
        )
    return size


def _grid_shape(
    size: float, stride: float | None, grid: int | Sequence[int] | None
) -> tuple[int, int]:
    if stride is not None and grid is not None:
        raise ValueError("give stride or grid, not both")
    if grid is not None:
        counts: Any = [grid] if isinstance(grid, numbers.Integral) else grid
        if (
            isinstance(counts, str | bytes)
            or not isinstance(counts, Sequence)
            or not (1 <= len(counts) <= 2)
        ):
            raise TypeError(f"grid must be a positive int or (n_y, n_x); got {grid!r}")
        ns = [check_count(c, "grid") for c in counts]
        return (ns[0], ns[-1])
    if stride is None:
        stride = size / 2.0  # neighbouring positions overlap by half the occluder
    elif isinstance(stride, bool) or not isinstance(stride, numbers.Real):
        raise TypeError(f"stride must be a number in (0, 1]; got {stride!r}")
    stride = float(stride)
    if not 0.0 < stride <= 1.0:
        raise ValueError(
            f"stride must be in (0, 1] (the step between positions as a fraction of the box "
            f"side); got {stride!r}"
        )
    # The small allowance keeps 1 / 0.1 at 10 positions despite rounding.
    n = max(1, math.ceil(1.0 / stride - 1e-9))
    return (n, n)


def sensitivity_cost(
    samples: int | Sequence[Any],
    *,
    size: float = 0.2,
    stride: float | None = None,
    grid: int | Sequence[int] | None = None,
) -> SensitivityCost:
    """Return how many predictions :func:`sensitivity` makes with these settings, without any.

    Parameters
    ----------
    samples : int or sequence
        The samples, or their number.
    size, stride, grid
        As for :func:`sensitivity`.

    Returns
    -------
    SensitivityCost
        ``str()`` of it reads ``"N predictions (P positions x S samples + S clean)"``.
    """
    if (
        isinstance(samples, numbers.Integral)
        and not isinstance(samples, bool)
        and int(samples) >= 0
    ):
        n = int(samples)
    elif isinstance(samples, Sized) and not isinstance(samples, str | bytes):
        n = len(samples)
    else:
        raise TypeError(f"samples must be a sequence or a non-negative count; got {samples!r}")
    rows, cols = _grid_shape(_check_size(size), stride, grid)
    return SensitivityCost(rows, cols, n)


def _check_kind(kind: str) -> str:
    if kind not in SENSITIVITY_KINDS:
        raise ValueError(f"kind must be one of {', '.join(SENSITIVITY_KINDS)}; got {kind!r}")
    return kind


def _objects(
    kind: str, bank: SegmentBank | Objects | str | os.PathLike[str] | None
) -> Objects | None:
    """Return the segments of the objects kind: a bank's test split, or an Objects' own."""
    if kind != "objects":
        if bank is not None:
            raise ValueError(f"bank applies only to kind='objects'; got kind={kind!r}")
        return None
    if bank is None:
        raise ValueError(
            "kind='objects' needs bank=, a segment bank directory, a SegmentBank or an "
            "occluders.Objects occluder"
        )
    if isinstance(bank, Objects):
        return bank
    return Objects(as_bank(bank), split="test")


class _Slider:
    """One sample's occluder, placed at any cell centre of the grid."""

    def __init__(
        self,
        image: np.ndarray,
        box: Box,
        kind: str,
        size: float,
        fill: Fill,
        objects: Objects | None,
        rng: np.random.Generator,
    ) -> None:
        self.image, self.box, self.kind, self.fill, self.rng = image, box, kind, fill, rng
        x0, y0, x1, y1 = box
        self.side = size * math.sqrt((x1 - x0) * (y1 - y0))
        self.segment: tuple[np.ndarray, tuple[int, int], int, bool] | None = None
        self.bgr = objects is not None and objects.bgr
        if objects is not None:
            bank = objects.bank
            pick = int(rng.integers(len(bank)))
            flip = bool(objects.flip and rng.random() < 0.5)
            rgba = bank.read_many_at([pick])[0]
            anchor = (int(bank.column("anchor_x")[pick]), int(bank.column("anchor_y")[pick]))
            self.segment = (rgba, anchor, int(bank.column("opaque")[pick]), flip)

    def occlude(self, u: float, v: float) -> Occlusion:
        """Occlude the image with the occluder centred at box-normalised ``(u, v)``."""
        h, w = self.image.shape[:2]
        x0, y0, x1, y1 = self.box
        cx, cy = x0 + u * (x1 - x0), y0 + v * (y1 - y0)
        mask = np.zeros((h, w), np.uint8)
        if self.segment is not None:
            rgba, anchor, opaque, flip = self.segment
            seg = Segment(rgba, cx, cy, self.side / math.sqrt(opaque), anchor, opaque, flip,
                          (0, 0, w, h))  # fmt: skip
            out = self.image.copy()
            seg.paste(out, 1.0, self.bgr, mask)
        else:
            if self.kind == "square":
                side = max(1, math.floor(self.side + 0.5))
                left = math.floor(cx - side / 2 + 0.5)
                top = math.floor(cy - side / 2 + 0.5)
                extent = (max(left, 0), max(top, 0), min(left + side, w), min(top + side, h))
                mask[extent[1] : extent[3], extent[0] : extent[2]] = 1
            else:
                # Disk takes OpenCV's coordinates, in which pixel centres are integers.
                disk = Disk(cx - 0.5, cy - 0.5, self.side / math.sqrt(math.pi), subpixel=True)
                disk.draw(mask, 1.0)
                bx0, by0, bx1, by1 = disk.bounds(1.0)
                extent = (max(math.floor(bx0), 0), max(math.floor(by0), 0),
                          min(math.ceil(bx1) + 1, w), min(math.ceil(by1) + 1, h))  # fmt: skip
            empty = extent[2] <= extent[0] or extent[3] <= extent[1]
            out = composite(self.image, mask, None if empty else extent, self.fill, self.rng,
                            box=self.box)  # fmt: skip
        degree = degree_of_occlusion(mask, self.box)
        return Occlusion(out, mask.view(np.bool_), degree, self.box, 0.0, self.kind)


def _centres(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n


def _slider(
    sample: Sample, index: int, kind: str, size: float, fill: Fill, objects: Objects | None,
    seed: int,
) -> _Slider:  # fmt: skip
    rng = np.random.default_rng(case_seed(seed, index, f"sensitivity:{kind}"))
    box = sample_box(sample)  # the bbox, else the region's box, else the image
    return _Slider(sample.image, box, kind, size, fill, objects, rng)


def sliding_occlusions(
    sample: Sample | Any,
    index: int = 0,
    *,
    kind: str = "square",
    size: float = 0.2,
    stride: float | None = None,
    grid: int | Sequence[int] | None = None,
    bank: SegmentBank | Objects | str | os.PathLike[str] | None = None,
    fill: FillSpec | Fill = "black",
    seed: int = 0,
) -> Iterator[tuple[int, int, Occlusion]]:
    """Yield ``(row, col, occlusion)`` for every grid position: the images the model is given.

    The images :func:`sensitivity` hands to ``predict`` for sample number ``index`` (the seed
    depends on it), in row-major order; use it to look at what the model saw at a cell.

    Parameters
    ----------
    sample : Sample (or what :func:`as_sample` accepts)
    index : int
        The sample's index in the sample list (it selects the sample's seed).
    kind, size, stride, grid, bank, fill, seed
        As for :func:`sensitivity`.

    Yields
    ------
    (int, int, Occlusion)
        The cell's row and column, and the occluded image with its mask and the achieved
        degree of occlusion of the box (:attr:`Occlusion.requested` is 0, nothing was requested).
    """
    (sample,) = as_samples([sample])
    kind = _check_kind(kind)
    size = _check_size(size)
    rows, cols = _grid_shape(size, stride, grid)
    objects = _objects(kind, bank)
    if isinstance(index, bool) or not isinstance(index, numbers.Integral) or index < 0:
        raise TypeError(f"index must be a non-negative int; got {index!r}")
    slider = _slider(sample, int(index), kind, size, parse_fill(fill), objects, check_seed(seed))
    return _slide(slider, rows, cols)  # the arguments are checked now, not at the first image


def _slide(slider: _Slider, rows: int, cols: int) -> Iterator[tuple[int, int, Occlusion]]:
    ys, xs = _centres(rows), _centres(cols)
    for r in range(rows):
        for c in range(cols):
            yield r, c, slider.occlude(float(xs[c]), float(ys[r]))


@dataclass(frozen=True, eq=False)
class SensitivityMap:
    """An occlusion sensitivity map: the error per occluder position, averaged over samples.

    Arrays are indexed ``[row, col]`` (``[row, col, joint]`` for the per-joint ones), rows
    along the box height (top first), columns along its width (left first); they are
    read-only.

    Attributes
    ----------
    kind : str
        The occluder: ``"square"``, ``"disc"`` or ``"objects"``.
    size : float
        The occluder's side as a fraction of the square root of the box area.
    x, y : numpy.ndarray
        (n_x,) and (n_y,) cell centres in box-normalised coordinates (0 is the box's left or
        top edge, 1 its right or bottom edge).
    error : numpy.ndarray
        (n_y, n_x) mean error with the occluder at each cell (in the error function's units,
        divided by the ``normalize`` length if given): the mean over samples of each sample's
        error (a per-keypoint error averaged over its keypoints first); NaN where no sample
        has one.
    count : numpy.ndarray
        (n_y, n_x) int, how many samples' errors each cell averages.
    failure : numpy.ndarray
        (n_y, n_x) fraction of the samples whose prediction failed with the occluder there.
    degree : numpy.ndarray
        (n_y, n_x) mean achieved degree of occlusion of the box.
    clean_error : float
        The mean error on the unoccluded images (NaN if every one failed).
    clean_failure : float
        The fraction of unoccluded images whose prediction failed.
    samples : int
        The number of samples.
    joint_error, joint_count, joint_failure : numpy.ndarray or None
        (n_y, n_x, K) for a per-keypoint error: each joint's mean error over the samples where
        it has one, their number, and the fraction of the samples labelling the joint whose
        error for it failed (the whole prediction, or that joint); None for a scalar error.
    clean_joint_error, clean_joint_failure : numpy.ndarray or None
        (K,) the same on the unoccluded images.
    seed : int
        The base seed.
    fill : str
        The fill of the square and disc: its name, or ``repr`` of its value(s).
    notes : tuple of str
        One-line warnings: how many predictions or joints failed and how they were counted.
    """

    kind: str
    size: float
    x: np.ndarray
    y: np.ndarray
    error: np.ndarray
    count: np.ndarray
    failure: np.ndarray
    degree: np.ndarray
    clean_error: float
    clean_failure: float
    samples: int
    joint_error: np.ndarray | None = None
    joint_count: np.ndarray | None = None
    joint_failure: np.ndarray | None = None
    clean_joint_error: np.ndarray | None = None
    clean_joint_failure: np.ndarray | None = None
    seed: int = 0
    fill: str = "'black'"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("x", "y", "error", "count", "failure", "degree", "joint_error",
                     "joint_count", "joint_failure", "clean_joint_error",
                     "clean_joint_failure"):  # fmt: skip
            value = getattr(self, name)
            if value is not None:
                # A read-only copy: the map stays as made, and the caller's arrays writable.
                value = np.array(value)
                value.setflags(write=False)
                object.__setattr__(self, name, value)

    @property
    def shape(self) -> tuple[int, int]:
        """The grid's ``(n_y, n_x)``."""
        return (len(self.y), len(self.x))

    @property
    def joints(self) -> int:
        """The number of joints of a per-keypoint error (0 for a scalar error)."""
        return 0 if self.joint_error is None else int(self.joint_error.shape[2])

    @property
    def increase(self) -> np.ndarray:
        """(n_y, n_x) mean error minus the clean error: how much the occluder there adds."""
        return self.error - self.clean_error

    def values(self, value: str = "increase", joint: int | None = None) -> np.ndarray:
        """Return one (n_y, n_x) map: overall, or of joint ``joint``.

        Parameters
        ----------
        value : {"increase", "error", "failure", "degree"}
            The error's increase over the clean error, the error, the failure rate (a
            fraction), or the achieved degree of occlusion (a fraction; the same for every
            joint).
        joint : int, optional
            A joint index, for a per-keypoint error.
        """
        if value not in VALUES:
            raise ValueError(f"value must be one of {', '.join(VALUES)}; got {value!r}")
        if value == "degree":
            return self.degree
        if joint is None:
            return {"increase": self.increase, "error": self.error, "failure": self.failure}[value]
        if self.joint_error is None:
            raise ValueError("joint= needs a map of a per-keypoint error; this one is scalar")
        if isinstance(joint, bool) or not isinstance(joint, numbers.Integral):
            raise TypeError(f"joint must be a joint index (int); got {joint!r}")
        if not 0 <= joint < self.joints:
            raise ValueError(f"joint must be in [0, {self.joints}); got {joint}")
        assert self.joint_failure is not None and self.clean_joint_error is not None
        if value == "failure":
            return self.joint_failure[..., joint]
        err = self.joint_error[..., joint]
        return err - self.clean_joint_error[joint] if value == "increase" else err

    def peak(self, value: str = "increase", joint: int | None = None) -> tuple[float, float, float]:
        """Return ``(y, x, value)``: the cell centre (box-normalised) where the map is largest.

        NaN cells are ignored; ties go to the first cell in row-major order. Returns NaNs
        for a map without a finite value.
        """
        m = self.values(value, joint)
        if not np.isfinite(m).any():
            return (math.nan, math.nan, math.nan)
        r, c = np.unravel_index(int(np.nanargmax(np.where(np.isfinite(m), m, -np.inf))), m.shape)
        return (float(self.y[r]), float(self.x[c]), float(m[r, c]))

    def rows(self) -> Iterator[tuple[Any, ...]]:
        """Yield the CSV rows: per cell, the overall row (joint ``"all"``), then one per joint."""
        for r, yv in enumerate(self.y.tolist()):
            for c, xv in enumerate(self.x.tolist()):
                deg = float(self.degree[r, c])
                yield (yv, xv, "all", float(self.error[r, c]), int(self.count[r, c]),
                       float(self.failure[r, c]), float(self.clean_error), deg)  # fmt: skip
                if self.joint_error is None:
                    continue
                assert self.joint_count is not None and self.joint_failure is not None
                assert self.clean_joint_error is not None
                for k in range(self.joints):
                    yield (yv, xv, str(k), float(self.joint_error[r, c, k]),
                           int(self.joint_count[r, c, k]), float(self.joint_failure[r, c, k]),
                           float(self.clean_joint_error[k]), deg)  # fmt: skip

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the map as a CSV file (atomically); return its path.

        One row per cell and joint, columns :data:`CSV_COLUMNS`: ``y``, ``x`` (the cell centre,
        box-normalised), ``joint`` (``all`` for the overall error, else the joint index),
        ``mean`` (the mean error), ``count`` (the values averaged), ``failure`` (the failure
        rate), ``clean`` (the clean error of the row's joint, or overall) and ``degree`` (the
        achieved degree of occlusion). The increase is ``mean - clean``.
        """
        return write_csv(path, CSV_COLUMNS, self.rows())

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write the map as a numpy ``.npz`` file (atomically); read it with :meth:`from_npz`."""
        path = Path(path)
        arrays: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if value is None:
                continue
            if name == "notes":
                value = np.array(value, dtype=np.str_)
            arrays[name] = np.asarray(value)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        return path

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str]) -> SensitivityMap:
        """Read a map written by :meth:`to_npz`."""
        with np.load(path, allow_pickle=False) as data:
            fields: dict[str, Any] = {k: data[k] for k in data.files}
        for name in ("kind", "fill"):
            fields[name] = str(fields[name])
        for name in ("size", "clean_error", "clean_failure"):
            fields[name] = float(fields[name])
        for name in ("samples", "seed"):
            fields[name] = int(fields[name])
        fields["notes"] = tuple(str(n) for n in fields.get("notes", ()))
        return cls(**fields)


class _Scored(NamedTuple):
    """One prediction judged: the sample's error, and per joint its values, failures, labels."""

    scalar: float
    value: np.ndarray | None
    bad: np.ndarray | None
    expected: np.ndarray | None
    failed: bool


class _Accumulator:
    """Sums per cell (and joint) of the values a map averages."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self.sum = np.zeros(shape)
        self.count = np.zeros(shape, np.int64)
        self.failed = np.zeros(shape, np.int64)
        self.trials = np.zeros(shape, np.int64)
        self.degree = np.zeros(shape)
        self.joints: tuple[np.ndarray, ...] | None = None  # sum, count, failed, expected

    def add_joints(self, cell: Any, value: np.ndarray, failed: np.ndarray, expected: np.ndarray):
        if self.joints is None:
            k = len(value)
            self.joints = (np.zeros((*self.shape, k)), *(np.zeros((*self.shape, k), np.int64)
                                                          for _ in range(3)))  # fmt: skip
        total, count, bad, seen = self.joints
        finite = np.isfinite(value)
        total[cell] += np.where(finite, value, 0.0)
        count[cell] += finite
        bad[cell] += failed & expected
        seen[cell] += expected

    def means(self) -> tuple[Any, ...]:
        """Mean error, count, failure rate, degree; per joint mean, count, failure (or None)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (self.sum / self.count, self.count, self.failed / self.trials,
                   self.degree / self.trials)  # fmt: skip
            if self.joints is None:
                return (*out, None, None, None)
            total, count, bad, seen = self.joints
            return (*out, total / count, count, bad / seen)


def sensitivity(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[Sample | Any],
    error: Callable[[Any, Sample], Any],
    *,
    kind: str = "square",
    size: float = 0.2,
    stride: float | None = None,
    grid: int | Sequence[int] | None = None,
    bank: SegmentBank | Objects | str | os.PathLike[str] | None = None,
    fill: FillSpec | Fill = "black",
    batch_size: int = 32,
    seed: int = 0,
    on_failure: str = "count",
    failure_error: float | None = None,
    normalize: Normalize = None,
    with_boxes: bool = False,
    progress: bool | None = None,
) -> SensitivityMap:
    """Map a model's error against the position of one occluder slid over the person box.

    For every sample, the occluder is placed at each cell centre of a grid over the clipped
    person box (see the module docstring for the grid, size and seed conventions), every
    occluded image and each clean image is predicted, and the errors are averaged per cell
    over the samples. The number of predictions is :func:`sensitivity_cost`.

    Parameters
    ----------
    predict : callable
        ``predict(images) -> predictions``, as for :func:`evaluate`: a list of up to
        ``batch_size`` images (copies, same dtype and shape as the sample images, which
        ``predict`` may modify in place) in, one prediction per image out; with
        ``with_boxes``, ``predict(images, boxes)`` with the clipped integer person boxes. A
        prediction that is ``None``, without a finite value or a :class:`PredictionFailed`,
        or an image for which ``predict`` raises :class:`PredictionFailed`, is a failure.
    samples : sequence of Sample (or what :func:`as_sample` accepts)
    error : callable
        ``error(prediction, sample) -> float or (K,) array`` (e.g. :func:`keypoint_error`,
        :func:`mpjpe`). A per-keypoint error also gives per-joint maps. As in
        :func:`evaluate`, an error with no finite value fails the prediction, and one that is
        not finite at some labelled keypoints fails those joints (NaN at a keypoint the
        ground truth does not label is no error and no failure).
    kind : {"square", "disc", "objects"}
        The occluder: a square filled with ``fill``, a disc of the same area, or an object
        segment (one per sample, drawn from ``bank``, anchored at its deepest opaque pixel and
        mirrored with probability 1/2). Default ``"square"``, as PARE's analysis.
    size : float
        The occluder's side as a fraction of the square root of the box area, in (0, 1]:
        it covers about ``size ** 2`` of the box. Default 0.2 (4 % of the box).
    stride : float, optional
        The step between positions as a fraction of the box width and height, in (0, 1]:
        ``ceil(1 / stride)`` positions per axis. Default ``size / 2`` (neighbouring
        positions overlap by half the occluder).
    grid : int or (int, int), optional
        The number of positions per axis, or ``(n_y, n_x)``, instead of ``stride``.
    bank : path, SegmentBank or Objects, optional
        The segments of ``kind="objects"``: a bank directory or :class:`SegmentBank` (its
        **test** split is used), or an :class:`~occluders.Objects` occluder (its own
        segments, e.g. another split or some classes, and its ``flip``). Refused for the
        other kinds.
    fill : fill spec
        Fill of the square and disc (see :mod:`occluders.core.fill`); the objects kind pastes the
        segment's own pixels. Default ``"black"``.
    batch_size : int
        Images per ``predict`` call.
    seed : int
        Base seed of the random draws (the segments, random fills).
    on_failure : {"count", "penalty", "raise"}
        As for :func:`evaluate`: ``"count"`` (default) leaves failures out of the error
        (they are in :attr:`SensitivityMap.failure`), ``"penalty"`` gives each failed
        prediction (and each failed joint) the error ``failure_error``, ``"raise"`` raises
        :class:`PredictionFailed` at the first one, naming the sample and position.
    failure_error : float, optional
        The penalty of ``on_failure="penalty"``, in the map's units (after ``normalize``).
        Required with it, refused otherwise.
    normalize : {"height", "diagonal", "scale"}, callable or None
        Divide every error by a per-sample length (see :func:`evaluate`). Default None.
    with_boxes : bool
        Call ``predict(images, boxes)``.
    progress : bool, optional
        Show a tqdm progress bar on stderr, its label stating the number of predictions.
        Default: only when stderr is a terminal.

    Returns
    -------
    SensitivityMap

    Raises
    ------
    TypeError, ValueError
        For a bad argument (named in the message), or ``predict`` returning the wrong number
        of predictions.
    PredictionFailed
        With ``on_failure="raise"``, at the first failed prediction or joint.
    """
    run = _check_map_arguments(
        predict, samples, error, kind=kind, size=size, stride=stride, grid=grid, bank=bank,
        fill=fill, batch_size=batch_size, seed=seed, on_failure=on_failure,
        failure_error=failure_error, normalize=normalize, with_boxes=with_boxes,
    )  # fmt: skip
    if progress is None:
        progress = progress_enabled(False)
    state = _MapState(_Accumulator(()), _Accumulator((run.rows, run.cols)))
    with tqdm(total=run.cost.predictions, desc=f"sensitivity: {run.cost}", unit="img",
              disable=not progress) as bar:  # fmt: skip
        _map_clean(run, state, bar)
        _map_positions(run, state, bar)
    return _finish_map(run, state)


# --- The steps of sensitivity: check the arguments, predict and judge, average ----------------


@dataclass(frozen=True)
class _MapRun:
    """The checked arguments of one :func:`sensitivity` call and what follows from them alone."""

    predict: Callable[..., Sequence[Any]]
    error: Callable[[Any, Sample], Any]
    samples: list[Sample]
    kind: str
    size: float
    rows: int
    cols: int
    fill: FillSpec | Fill  # as given (the map records it)
    parsed_fill: Fill
    objects: Objects | None
    on_failure: str
    penalty: float
    batch_size: int
    seed: int
    with_boxes: bool
    scales: list[float]  # the normalize length of each sample (1 without normalize)
    boxes: list[Box]  # the clipped person boxes
    xs: np.ndarray  # the cell centres across the box, 0 to 1
    ys: np.ndarray

    @property
    def cost(self) -> SensitivityCost:
        return SensitivityCost(self.rows, self.cols, len(self.samples))

    def where(self, i: int, cell: tuple[int, int] | None) -> str:
        """Name a prediction in a message: the sample, and the occluder's position."""
        if cell is None:
            return f"sample {i} (unoccluded)"
        r, c = cell
        return (f"sample {i} (the {self.kind} centred at x={self.xs[c]:.3g}, "
                f"y={self.ys[r]:.3g} of the box, cell {r}, {c})")  # fmt: skip


@dataclass
class _MapState:
    """What a sensitivity map accumulates as it predicts and judges."""

    clean: _Accumulator  # the unoccluded predictions
    grid: _Accumulator  # per cell of the grid
    failed: int = 0  # failed predictions
    by_value: int = 0  # of them, failed because the error has no finite value
    joints_failed: int = 0  # non-finite keypoint errors of predictions that did not fail
    joint_cases: int = 0  # predictions with such a keypoint
    expected: int = 0  # labelled keypoint errors of predictions that did not fail
    joints: int | None = None  # the number of keypoints, once an error has shown it
    # Failed predictions seen before the number of keypoints was known: (accumulator, cell, i).
    pending: list[tuple[_Accumulator, Any, int]] = field(default_factory=list)


def _check_map_arguments(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[Sample | Any],
    error: Callable[[Any, Sample], Any],
    *,
    kind: str,
    size: float,
    stride: float | None,
    grid: int | Sequence[int] | None,
    bank: SegmentBank | Objects | str | os.PathLike[str] | None,
    fill: FillSpec | Fill,
    batch_size: int,
    seed: int,
    on_failure: str,
    failure_error: float | None,
    normalize: Normalize,
    with_boxes: bool,
) -> _MapRun:
    """Check :func:`sensitivity`'s arguments (errors name them); return the run they describe."""
    if not callable(predict):
        raise TypeError(f"predict must be callable; got {type(predict).__name__}")
    if not callable(error):
        raise TypeError(f"error must be callable; got {type(error).__name__}")
    kind = _check_kind(kind)
    size = _check_size(size)
    rows, cols = _grid_shape(size, stride, grid)
    penalty = failure_penalty(on_failure, failure_error)
    batch_size = check_count(batch_size, "batch_size")
    seed = check_seed(seed)
    parsed_fill = parse_fill(fill)
    objects = _objects(kind, bank)
    checked = as_samples(samples)
    if not checked:
        raise ValueError("samples must not be empty")
    if objects is None:
        # A fill value the images cannot take is refused now, not after the clean predictions.
        for key in {(s.image.dtype, s.image.shape[2:]) for s in checked}:
            parsed_fill.check(key[0], key[1][0] if key[1] else None)
    return _MapRun(
        predict=predict, error=error, samples=checked, kind=kind, size=size, rows=rows,
        cols=cols, fill=fill, parsed_fill=parsed_fill, objects=objects, on_failure=on_failure,
        penalty=penalty, batch_size=batch_size, seed=seed, with_boxes=with_boxes,
        scales=[1.0 if normalize is None else sample_scale(normalize, s) for s in checked],
        boxes=[clip_box(s.bbox, s.image.shape) for s in checked],
        xs=_centres(cols), ys=_centres(rows),
    )  # fmt: skip


def _map_clean(run: _MapRun, state: _MapState, bar: Any) -> None:
    """Predict and judge the unoccluded samples."""
    samples = run.samples
    for start in range(0, len(samples), run.batch_size):
        idx = range(start, min(start + run.batch_size, len(samples)))
        # Copies: a model may normalise its input in place; the samples stay as given.
        out = _call_predict(
            run.predict, [samples[i].image.copy() for i in idx], [run.boxes[i] for i in idx],
            run.with_boxes,
        )  # fmt: skip
        for i, (pred, reason) in zip(idx, out, strict=True):
            _add(run, state, state.clean, (), i, _judge(run, state, i, None, pred, reason))
        bar.update(len(idx))


def _map_positions(run: _MapRun, state: _MapState, bar: Any) -> None:
    """Occlude every sample at every cell, predict (in batches) and judge."""
    batch: list[tuple[int, tuple[int, int], np.ndarray, float]] = []
    for i, sample in enumerate(run.samples):
        slider = _slider(sample, i, run.kind, run.size, run.parsed_fill, run.objects, run.seed)
        for r in range(run.rows):
            for c in range(run.cols):
                res = slider.occlude(float(run.xs[c]), float(run.ys[r]))
                batch.append((i, (r, c), res.image, res.degree))
                if len(batch) == run.batch_size:
                    _map_batch(run, state, batch, bar)
    if batch:
        _map_batch(run, state, batch, bar)


def _map_batch(
    run: _MapRun,
    state: _MapState,
    batch: list[tuple[int, tuple[int, int], np.ndarray, float]],
    bar: Any,
) -> None:
    """Predict and judge a batch of occluded images ``(sample, cell, image, degree)``; empty it."""
    out = _call_predict(
        run.predict, [im for _, _, im, _ in batch], [run.boxes[i] for i, _, _, _ in batch],
        run.with_boxes,
    )  # fmt: skip
    for (i, cell, _, degree), (pred, reason) in zip(batch, out, strict=True):
        state.grid.degree[cell] += degree
        _add(run, state, state.grid, cell, i, _judge(run, state, i, cell, pred, reason))
    bar.update(len(batch))
    batch.clear()


def _judge(
    run: _MapRun,
    state: _MapState,
    i: int,
    cell: tuple[int, int] | None,
    pred: Any,
    reason: str | None,
) -> _Scored:
    """Judge one prediction as :func:`evaluate` does; apply ``on_failure``."""
    sample = run.samples[i]
    value = None
    try:
        if reason is None:
            value = _per_value("error", run.error(pred, sample)) / run.scales[i]
    except Exception as e:
        if hasattr(e, "add_note"):
            e.add_note(f"(while scoring the prediction on {run.where(i, cell)})")
        raise
    if value is not None:
        expected, bad = _failed_entries(value, sample)
        if bad.any() and not np.isfinite(value).any():
            reason = "the error has no finite value"
            state.by_value += 1
    if reason is not None:
        state.failed += 1
        if run.on_failure == "raise":
            raise PredictionFailed(
                f"the prediction failed on {run.where(i, cell)}: {reason} (on_failure='raise'; "
                "use 'count' or 'penalty' to map failures)"
            )
        return _Scored(run.penalty, None, None, None, True)
    assert value is not None
    if value.ndim == 0:
        return _Scored(float(value), None, None, None, False)
    if bad.any():
        if run.on_failure == "raise":
            raise PredictionFailed(
                f"the error is not finite at keypoint(s) "
                f"{', '.join(map(str, np.flatnonzero(bad)))} on {run.where(i, cell)} "
                "(on_failure='raise'; use 'count' or 'penalty' to map them)"
            )
        value = np.where(bad, run.penalty, value)
        state.joints_failed += int(bad.sum())
        state.joint_cases += 1
    state.expected += int(expected.sum())
    finite = np.isfinite(value)
    scalar = float(value[finite].mean()) if finite.any() else math.nan
    return _Scored(scalar, value, bad, expected, False)


def _add(
    run: _MapRun, state: _MapState, acc: _Accumulator, cell: Any, i: int, scored: _Scored
) -> None:
    """Add a judged prediction to ``acc`` at ``cell``, per joint once their number is known."""
    scalar, value, bad, expected, failed = scored
    acc.trials[cell] += 1
    acc.failed[cell] += failed
    if math.isfinite(scalar):
        acc.sum[cell] += scalar
        acc.count[cell] += 1
    if value is not None:
        if state.joints is not None and state.joints != len(value):
            raise ValueError(
                f"the error function returned {len(value)} values for sample {i} but "
                f"{state.joints} for an earlier prediction"
            )
        if state.joints is None:
            state.joints = len(value)
            for p in state.pending:
                _add_failed_joints(run, state, *p)
            state.pending.clear()
        assert bad is not None and expected is not None
        acc.add_joints(cell, value, bad, expected)
    elif failed:
        if state.joints is not None:
            _add_failed_joints(run, state, acc, cell, i)
        else:
            state.pending.append((acc, cell, i))
    elif state.joints is not None:
        raise ValueError(
            f"the error function returned one number for sample {i} but {state.joints} "
            "values (one per keypoint) for an earlier prediction"
        )


def _add_failed_joints(
    run: _MapRun, state: _MapState, acc: _Accumulator, cell: Any, i: int
) -> None:
    """Count a failed prediction's labelled joints as failed (with the penalty as their error)."""
    assert state.joints is not None
    kp, k = run.samples[i].keypoints, state.joints
    expected = np.ones(k, np.bool_) if kp is None or len(kp) != k else (
        np.isfinite(kp[:, :2]).all(axis=1))  # fmt: skip
    acc.add_joints(cell, np.where(expected, run.penalty, np.nan), expected, expected)


def _map_notes(run: _MapRun, state: _MapState) -> tuple[str, ...]:
    """Return the map's warnings: how many predictions and joints failed, how they count."""
    on_failure, penalty = run.on_failure, run.penalty
    total = run.cost.predictions
    notes: tuple[str, ...] = ()
    if state.failed == total:
        notes = (f"warning: every prediction failed ({total} of {total}): there is no error to "
                 "map (see the failure map)",)  # fmt: skip
    elif state.failed:
        what = ("the error averages the other samples" if on_failure == "count"
                else f"each is given the error {penalty:g}")  # fmt: skip
        by_value = state.by_value
        why = f", {by_value} of them because the error has no finite value" if by_value else ""
        notes = (f"warning: {state.failed} of {total} predictions failed "
                 f"({state.failed / total:.1%}{why}; see the failure map); {what} "
                 f"(on_failure={on_failure!r})",)  # fmt: skip
    if state.joints_failed:
        what = ("left out of the error" if on_failure == "count"
                else f"each is given the error {penalty:g}")  # fmt: skip
        bad, expected = state.joints_failed, state.expected
        notes += (f"warning: {bad} of {expected} keypoint errors ({bad / expected:.1%}) are not "
                  f"finite (inf, or NaN at a labelled keypoint), in {state.joint_cases} "
                  f"predictions that did not fail; they are counted in the joint failure maps "
                  f"and {what} (on_failure={on_failure!r})",)  # fmt: skip
    return notes


def _finish_map(run: _MapRun, state: _MapState) -> SensitivityMap:
    """Average the accumulated values into the map."""
    error_map, count, failure, degree, j_error, j_count, j_failure = state.grid.means()
    c_error, _, c_failure, _, cj_error, _, cj_failure = state.clean.means()
    fill = run.fill
    return SensitivityMap(
        kind=run.kind, size=run.size, x=run.xs, y=run.ys, error=error_map, count=count,
        failure=failure, degree=degree, clean_error=float(c_error),
        clean_failure=float(c_failure), samples=len(run.samples), joint_error=j_error,
        joint_count=j_count, joint_failure=j_failure, clean_joint_error=cj_error,
        clean_joint_failure=cj_failure, seed=run.seed,
        fill=fill if isinstance(fill, str) else repr(fill), notes=_map_notes(run, state),
    )  # fmt: skip


__all__ = [
    "CSV_COLUMNS",
    "SENSITIVITY_KINDS",
    "VALUES",
    "SensitivityCost",
    "SensitivityMap",
    "sensitivity",
    "sensitivity_cost",
    "sliding_occlusions",
]
