"""Robustness evaluation of clip models: the error per kind, motion and degree, and recovery.

The clip counterpart of :func:`~occluders.robustness.evaluate`, for models that take clips
(temporal 3D lifting, tracking, mesh recovery): every clip is occluded by each kind moving
with each motion (:class:`~occluders.ClipOccluder`, one occlusion that moves coherently
through the clip, exact in every frame) at each degree, and the model's per-frame errors are
summarised in the same tidy :class:`~occluders.robustness.Table`, with the same failure rules,
intervals and seeds. A row's kind is the label ``"KIND/MOTION"`` (:func:`clip_label`);
:class:`ClipTable` gives the rows of one motion or one kind.

Case ``(clip, kind, motion, repeat)`` draws all its randomness from
``numpy.random.default_rng(case_seed(seed, clip, clip_label(kind, motion), repeat))``, whatever
the degree: adding clips, kinds, motions, degrees or repeats never changes the other cases.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import numbers
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ..cli.args import progress_enabled
from ..core.aim import Aim, check_joint_radius
from ..core.occlusion import check_region
from ..core.policy import Mixture
from ..video import (
    MOTIONS,
    ClipOccluder,
    ClipWarning,
    Ramp,
    _check_boxes,
    _check_clip,
    _check_regions,
)
from .cases import (
    DEFAULT_DEGREES,
    KindSpec,
    Sample,
    aimed_samples,
    case_seed,
    check_count,
    check_degrees,
    check_seed,
    resolve_kinds,
)
from .evaluate import (
    Counts,
    PredictionFailed,
    RunSummary,
    _call_predict,
    _metric_order,
    _Stats,
    _takes_sample,
    assemble,
    check_bootstrap,
    check_measures,
    joint_names_of,
    shard_samples,
)
from .metrics import check_length, pck_hits, pck_name, sample_scale
from .table import CaseResult, Table

CLIP_SAMPLE_KEYS = ("clip", "boxes", "keypoints", "target", "scale", "region")
"""Keys of a clip sample mapping."""

RECOVERY_METRICS = ("error_before", "error_during", "error_after")
"""The error of the frames before, during and after a schedule's occlusion (with ``schedule``)."""

PHASES = ("before", "during", "after")
"""The suffixes of the recovery metrics: every measured metric ``M`` (the error, each PCK, the
change) has ``M_before``, ``M_during`` and ``M_after`` with a schedule."""

DEFAULT_MOTIONS = MOTIONS
"""Motions evaluated by default: all of :data:`occluders.video.MOTIONS`."""


def clip_label(kind: str, motion: str) -> str:
    """Return the label of kind ``kind`` moving with ``motion``: ``"circles/drift"``.

    The kind of a clip table's rows and cases, and the ``kind`` of their :func:`case_seed`.
    """
    return f"{kind}/{motion}"


def split_label(label: str) -> tuple[str, str]:
    """Return ``(kind, motion)`` of a :func:`clip_label`.

    Raises
    ------
    ValueError
        If ``label`` does not end with ``/`` and a motion.
    """
    kind, sep, motion = label.rpartition("/")
    if not sep or motion not in MOTIONS:
        raise ValueError(f"{label!r} is not a clip label 'KIND/MOTION' with a motion of {MOTIONS}")
    return kind, motion


@dataclass(frozen=True, eq=False)
class ClipSample:
    """One test clip.

    Parameters
    ----------
    clip : numpy.ndarray
        ``(T, H, W)`` or ``(T, H, W, C)`` frames of a dtype the occluders accept.
    boxes : array_like or None
        ``(T, 4)`` person box per frame ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1``
        exclusive, clipped to the frame. None: each region's bounding box, else the whole
        frame. The degree of occlusion refers to it.
    keypoints : numpy.ndarray or None
        ``(T, K, 2+)`` keypoint positions ``x, y`` in pixels, per frame (further columns
        ignored; NaN for unlabelled ones). When given and the error is per frame and keypoint,
        errors are split into occluded and visible ones with :meth:`ClipOcclusion.occluded`.
    target : object
        Ground truth handed to the ``error`` function (anything it understands).
    scale : float, array_like or None
        A length in pixels (e.g. head or torso size) for ``normalize="scale"``: one number for
        every frame, or ``(T,)``, one per frame. Checked into a ``(T,)`` float array.
    region : numpy.ndarray or None
        Bool (or 0/1) ``(T, H, W)`` mask of the person per frame (keyword only): each frame's
        degree is then of its region's pixels, which must lie inside its box.
    """

    clip: np.ndarray
    boxes: Any = None
    keypoints: np.ndarray | None = None
    target: Any = None
    scale: Any = None
    region: np.ndarray | None = field(default=None, kw_only=True)

    @property
    def frames(self) -> int:
        """The number of frames ``T``."""
        return len(self.clip)


def as_clip_sample(item: ClipSample | Mapping[str, Any] | Sequence[Any]) -> ClipSample:
    """Return ``item`` as a checked :class:`ClipSample`, its boxes a ``(T, 4)`` int array.

    Accepted: a :class:`ClipSample`; a mapping with the key ``clip`` and optionally ``boxes``,
    ``keypoints``, ``target``, ``scale``, ``region``; or a tuple ``(clip, boxes[,
    keypoints[, target[, scale]]])``. The boxes are clipped to the frames (each region's
    bounding box, or the whole frame, without boxes), the scale made one per frame and the
    region bool; nothing is modified.

    Raises
    ------
    TypeError
        For anything else, or a clip that is not a numpy array.
    ValueError
        For a clip that is not ``(T, H, W[, C])``, boxes that are not one valid box per frame,
        keypoints that are not ``(T, K, 2+)``, a scale that is neither a number nor ``(T,)``,
        or a region that is not a ``(T, H, W)`` mask whose frames are non-empty and inside
        their boxes.
    """
    if isinstance(item, ClipSample):
        sample = item
    elif isinstance(item, Mapping):
        unknown = set(item) - set(CLIP_SAMPLE_KEYS)
        if "clip" not in item or unknown:
            raise TypeError(
                "a clip sample mapping needs the key 'clip' and may have 'boxes', 'keypoints', "
                f"'target', 'scale', 'region'; got keys {sorted(item)}"
            )
        sample = ClipSample(**item)
    elif isinstance(item, tuple | list) and 1 <= len(item) <= 5:
        sample = ClipSample(*item)
    else:
        raise TypeError(
            "a clip sample must be an occluders.robustness.ClipSample, a mapping with 'clip' or "
            f"a tuple (clip, boxes[, keypoints[, target[, scale]]]); got {type(item).__name__}"
        )
    clip = _check_clip(sample.clip)
    frames, shape = clip.shape[0], clip.shape[1:3]
    regions = _check_regions(sample.region, clip)
    boxes = _check_boxes(sample.boxes, clip, regions)
    region = None
    if regions is not None:
        checked = []
        for t in range(frames):
            inside = None if sample.boxes is None else boxes[t]
            try:
                checked.append(check_region(regions[t], shape, inside)[0])
            except (TypeError, ValueError) as e:
                raise type(e)(f"region[{t}]: {e}") from None
        region = np.stack(checked)
    kp = sample.keypoints
    if kp is not None:
        kp = np.asarray(kp, dtype=np.float64)
        if kp.ndim != 3 or kp.shape[0] != frames or kp.shape[2] < 2:
            raise ValueError(
                f"keypoints must have shape (T, K, 2+) with T = {frames} frames; got {kp.shape}"
            )
    scale = None if sample.scale is None else _frame_values(sample.scale, frames, "scale")
    return ClipSample(clip, np.asarray(boxes, np.int64), kp, sample.target, scale, region=region)


def _frame_values(value: Any, frames: int, name: str) -> np.ndarray:
    """Return a number, or one number per frame, as a ``(frames,)`` float array."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a number or one per frame; got {value!r}")
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or one per frame; got {value!r}") from None
    if v.ndim == 0:
        return np.full(frames, float(v))
    if v.shape != (frames,):
        raise ValueError(
            f"{name} must be a number or one per frame, shape ({frames},); got shape {v.shape}"
        )
    return v.copy()


def as_clip_samples(items: Iterable[Any]) -> list[ClipSample]:
    """Return ``items`` as checked :class:`ClipSample` objects; an error names the sample."""
    out = []
    for k, item in enumerate(items):
        try:
            out.append(as_clip_sample(item))
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {k}: {e}") from None
    return out


def clip_keypoint_error(prediction: Any, sample: ClipSample) -> np.ndarray:
    """Pixel distance per frame and keypoint between predicted and true ``x, y``: ``(T, K)``.

    :func:`~occluders.robustness.keypoint_error` of every frame: ``prediction`` is a
    ``(T, K, 2+)`` array of pixel positions (further columns ignored), ``sample.keypoints``
    the ``(T, K, 2+)`` ground truth; NaN where a keypoint is unlabelled.

    Raises
    ------
    ValueError
        If the sample has no keypoints, or the prediction is not ``(T, K, 2+)`` like them.
    """
    true = sample.keypoints
    if true is None:
        raise ValueError("clip_keypoint_error needs clip samples with keypoints")
    true = np.asarray(true, dtype=np.float64)
    pred = np.asarray(prediction, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[:2] != true.shape[:2] or pred.shape[2] < 2:
        raise ValueError(
            f"clip_keypoint_error needs predictions of shape ({true.shape[0]}, {true.shape[1]}, "
            f"2+) (frames, keypoints, x and y); got {pred.shape}"
        )
    return np.linalg.norm(pred[..., :2] - true[..., :2], axis=-1)


def clip_mpjpe(prediction: Any, sample: ClipSample) -> np.ndarray:
    """Distance per frame and joint between predicted and true joints: ``(T, J)``.

    :func:`~occluders.robustness.mpjpe` of every frame: ``prediction`` and ``sample.target``
    are ``(T, J, D)`` joints in the same units (e.g. 3D camera coordinates in mm).

    Raises
    ------
    ValueError
        If the prediction and the target are not both ``(T, J, D)`` of one shape.
    """
    pred = np.asarray(prediction, dtype=np.float64)
    true = np.asarray(sample.target, dtype=np.float64)
    if pred.shape != true.shape or pred.ndim != 3:
        raise ValueError(
            f"clip_mpjpe needs a (T, J, D) prediction shaped like sample.target {true.shape}; "
            f"got {pred.shape}"
        )
    return np.linalg.norm(pred - true, axis=-1)


class Window:
    """A schedule that occludes frames ``start`` to ``stop - 1`` and no other.

    As ``schedule=`` of :func:`evaluate_clips`: the occluder appears at frame ``start`` at the
    table's degree and is gone from frame ``stop`` on, so the frames before and after show
    whether a model recovers (:data:`RECOVERY_METRICS`).

    Parameters
    ----------
    start, stop : int
        Frame indices, ``0 <= start < stop``; ``stop`` is exclusive and at most the clips'
        length.
    """

    def __init__(self, start: int, stop: int) -> None:
        for name, v in (("start", start), ("stop", stop)):
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise TypeError(f"Window {name} must be an int frame index; got {v!r}")
        if not 0 <= start < stop:
            raise ValueError(f"Window needs 0 <= start < stop; got start={start}, stop={stop}")
        self.start, self.stop = int(start), int(stop)

    def __call__(self, frames: int) -> np.ndarray:
        """Return the ``(frames,)`` factors: 1 inside the window, 0 outside.

        Raises
        ------
        ValueError
            If the clip has fewer than ``stop`` frames.
        """
        if frames < self.stop:
            raise ValueError(
                f"{self!r} occludes up to frame {self.stop - 1}: it needs clips of at least "
                f"{self.stop} frames; got one of {frames} frames"
            )
        out = np.zeros(frames)
        out[self.start : self.stop] = 1.0
        return out

    def __repr__(self) -> str:
        return f"Window({self.start}, {self.stop})"


ClipNormalize = str | Callable[[ClipSample], Any] | None
"""A clip run's ``normalize=``: a name of :data:`~occluders.robustness.NORMALIZERS`, applied to
each frame, or ``callable(sample) -> length or (T,) lengths``."""

Schedule = Ramp | Window | np.ndarray | Callable[[int], Any] | None
"""The shape of a clip's degree over its frames (see :func:`evaluate_clips`)."""


def schedule_factors(schedule: Schedule, frames: int) -> np.ndarray:
    """Return the ``(frames,)`` factors of ``schedule``, in [0, 1] with maximum 1.

    Frame ``t`` of a case at degree ``d`` is asked for ``d * factors[t]``.

    Raises
    ------
    TypeError
        For a schedule of another type.
    ValueError
        For factors that are not ``(frames,)`` numbers in [0, 1] whose maximum is 1.
    """
    if schedule is None:
        return np.ones(frames)
    if isinstance(schedule, Ramp):
        # The ramp's shape; its peak is the table's degree.
        unit = Ramp(1.0, schedule.floor, schedule.rise, schedule.fall)
        values = unit(frames, np.random.default_rng(0))  # a fixed peak draws nothing
    elif isinstance(schedule, np.ndarray):
        values = schedule
    elif callable(schedule) and not isinstance(schedule, str):
        values = np.asarray(schedule(frames))
    else:
        raise TypeError(
            "schedule must be None, an occluders.Ramp, an occluders.robustness.Window, a (T,) "
            f"array of factors or a callable frames -> factors; got {schedule!r}"
        )
    if values.shape != (frames,) or not np.issubdtype(values.dtype, np.number):
        raise ValueError(
            f"schedule gives one factor per frame: shape ({frames},); got shape {values.shape}"
        )
    values = values.astype(np.float64)
    if not (np.isfinite(values).all() and (values >= 0).all() and values.max() == 1.0):
        raise ValueError(
            "schedule factors must be in [0, 1] with maximum 1 (the table's degree is the "
            f"peak); got {np.round(values, 4).tolist()}"
        )
    return values


def _phases(factors: np.ndarray) -> tuple[slice, slice, slice]:
    """Return the frames before, during and after the schedule occludes (first to last)."""
    on = np.flatnonzero(factors > 0)
    first, last = int(on[0]), int(on[-1]) + 1
    return slice(0, first), slice(first, last), slice(last, len(factors))


def _check_motions(motions: str | Sequence[str]) -> tuple[str, ...]:
    values = (motions,) if isinstance(motions, str) else motions
    if not isinstance(values, Sequence):
        raise TypeError(f"motions must be a motion or a sequence of them; got {motions!r}")
    if not values:
        raise ValueError(f"motions must not be empty: give some of {', '.join(MOTIONS)}")
    for m in values:
        if not isinstance(m, str) or m not in MOTIONS:
            raise ValueError(f"motions must be among {', '.join(map(repr, MOTIONS))}; got {m!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"motions names a motion twice: {list(values)}")
    return tuple(values)


@dataclass(frozen=True)
class ClipTable(Table):
    """The :class:`~occluders.robustness.Table` of a clip evaluation: rows by kind and motion.

    Each row's and case's ``kind`` is ``"KIND/MOTION"`` (:func:`clip_label`); everything a
    table does works on these labels (``get("circles/drift", 0.3)``, ``format``, ``scores``,
    the plots), and :meth:`of_motion` and :meth:`of_kind` give the table of one motion (rows
    labelled by kind) or of one kind (rows labelled by motion).
    """

    @property
    def motions(self) -> tuple[str, ...]:
        """The motions, in order."""
        return tuple(dict.fromkeys(split_label(k)[1] for k in self.kinds))

    @property
    def clip_kinds(self) -> tuple[str, ...]:
        """The kind labels without their motions, in order."""
        return tuple(dict.fromkeys(split_label(k)[0] for k in self.kinds))

    def _part(self, keep: Callable[[str, str], str | None]) -> Table:
        def relabel(items: Iterable[Any]) -> tuple[Any, ...]:
            out = []
            for item in items:
                label = keep(*split_label(item.kind))
                if label is not None:
                    out.append(dataclasses.replace(item, kind=label))
            return tuple(out)

        return Table(relabel(self.rows), relabel(self.cases), self.notes)

    def of_motion(self, motion: str) -> Table:
        """Return the rows and cases of ``motion``, labelled by their kinds alone."""
        if motion not in self.motions:
            raise KeyError(motion)
        return self._part(lambda k, m: k if m == motion else None)

    def of_kind(self, kind: str) -> Table:
        """Return the rows and cases of kind ``kind``, labelled by their motions alone."""
        if kind not in self.clip_kinds:
            raise KeyError(kind)
        return self._part(lambda k, m: m if k == kind else None)


@dataclass(frozen=True)
class _ClipRun:
    """The checked arguments of one :func:`evaluate_clips` call."""

    predict: Callable[..., Sequence[Any]]
    samples: list[ClipSample]
    error: Callable[[Any, ClipSample], Any] | None
    change: Callable[..., Any] | None
    change_takes_sample: bool
    labels: list[tuple[str, ClipOccluder, bool]]  # (label, clip occluder, is a mixture)
    degrees: tuple[float, ...]
    factors: list[np.ndarray]  # each sample's schedule factors
    phases: list[tuple[slice, slice, slice]] | None  # None without a schedule
    on_failure: str
    penalty: float
    normalize: ClipNormalize
    thresholds: tuple[float, ...]
    pck_names: list[str]
    scales: list[np.ndarray]  # each sample's (T,) normalize lengths (1 without normalize)
    references: list[np.ndarray]  # each sample's (T,) PCK reference lengths
    joint_names: list[str] | None
    per_joint: bool
    repeats: int
    bootstrap: int
    seed: int
    batch_size: int
    with_boxes: bool
    part: tuple[int, int] | None  # the shard (i, n), None for a whole run
    mine: list[int]  # the clips this run evaluates
    aim: Aim | None
    joint_radius: float | None

    @property
    def judged(self) -> str:
        """The metric that judges a case: the error, else the change."""
        return "error" if self.error is not None else "change"

    @property
    def measured(self) -> tuple[str, ...]:
        return tuple(m for m, fn in (("error", self.error), ("change", self.change)) if fn)


@dataclass
class _ClipState:
    stats: dict[tuple[str, float], _Stats]
    cases: list[CaseResult]
    clean: _Stats
    clean_pred: list[Any]  # the unoccluded prediction of each clip
    clean_failed: list[bool]  # whether it failed (then no change is measured)
    clean_values: dict[int, tuple[float, float, bool]]  # clip -> (error, change, failed)
    joints: list[str]
    joints_failed: int = 0
    joints_expected: int = 0
    joint_cases: int = 0
    frames_failed: int = 0
    frames_expected: int = 0
    frame_cases: int = 0
    case_failures: int = 0
    jumps: int = 0  # occluded clips whose shapes' scale jumped (ClipWarning)
    occluded: int = 0  # occluded clips

    @classmethod
    def start(cls, n: int) -> _ClipState:
        return cls({}, [], _Stats(), [None] * n, [False] * n, {}, [])


@dataclass(frozen=True)
class _Where:
    """Which case a prediction is of, for messages."""

    sample: int
    label: str = ""
    requested: float = 0.0
    repeat: int = 0

    def __str__(self) -> str:
        if not self.requested:
            return f"sample {self.sample} (unoccluded)"
        kind, motion = split_label(self.label)
        rep = f", repeat {self.repeat}" if self.repeat else ""
        return (
            f"sample {self.sample} (kind {kind!r}, motion {motion!r}, requested degree "
            f"{self.requested:g}{rep})"
        )


def evaluate_clips(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[ClipSample | Any],
    error: Callable[[Any, ClipSample], Any] | None = None,
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    motions: str | Sequence[str] = DEFAULT_MOTIONS,
    *,
    schedule: Schedule = None,
    speed: float | Sequence[float] = (1.0, 4.0),
    clip_options: Mapping[str, Any] | None = None,
    change: Callable[..., Any] | bool = False,
    on_failure: str = "count",
    failure_error: float | None = None,
    normalize: ClipNormalize = None,
    pck: float | Sequence[float] | None = None,
    per_joint: bool | Sequence[str] = False,
    repeats: int = 1,
    bootstrap: int = 1000,
    seed: int = 0,
    bank: Any = None,
    batch_size: int = 8,
    with_boxes: bool = False,
    progress: bool | None = None,
    desc: str = "robustness (clips)",
    shard: tuple[int, int] | str | None = None,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> ClipTable:
    """Evaluate a clip model under occluders that move through the clips; return a table.

    Every clip is occluded by each kind moving with each motion at each degree (and repeat),
    by :class:`~occluders.ClipOccluder`; the model predicts each occluded clip, and its
    per-frame errors are summarised per kind, motion and degree.

    Parameters
    ----------
    predict : callable
        ``predict(clips) -> predictions``: ``clips`` is a list of up to ``batch_size``
        occluded clips ``(T, H, W[, C])`` (copies, which ``predict`` may modify); it returns a
        sequence with one prediction per clip (e.g. ``(T, K, D)`` joints). With
        ``with_boxes``, it is called as ``predict(clips, boxes)`` with each clip's ``(T, 4)``
        clipped int boxes. Failures are as in :func:`~occluders.robustness.evaluate`: a
        prediction that is ``None``, without a finite value or a :class:`PredictionFailed`, or
        a clip for which ``predict`` raises :class:`PredictionFailed` (the batch is then
        retried one clip at a time), fails the whole clip.
    samples : sequence of ClipSample (or what :func:`as_clip_sample` accepts)
    error : callable, optional
        ``error(prediction, sample) -> (T,) or (T, K) array``: the error of each frame, or of
        each frame and keypoint, against the clip's ground truth. The case's ``error`` is the
        mean of its values (NaN at unlabelled keypoints ignored); a ``(T, K)`` error of a clip
        with ``keypoints`` is also pooled into ``error_occluded`` and ``error_visible`` by
        each frame's mask (:meth:`ClipOcclusion.occluded`). Values that are not finite at some
        labelled entries are joint failures (``failure_joint`` for ``(T, K)``,
        ``failure_frame`` for ``(T,)``), and none at all fails the clip. None for a model
        without ground truth (then give ``change``, which is judged by the same rules).
    kinds, bank
        See :func:`~occluders.robustness.resolve_kinds`: kinds a :class:`~occluders.ClipOccluder`
        takes (circles, rectangle, rectangles, bars, objects, mixtures of them). Default: the
        geometric kinds (and objects with a bank).
    degrees : float or iterable of float
        The table's degrees in [0, 1]. Without ``schedule``, every frame of a case asks for the
        degree; with one, it is the schedule's peak. Degree 0 is the unoccluded clip,
        predicted once per clip and reported under every kind and motion. Default
        :data:`~occluders.robustness.DEFAULT_DEGREES`.
    motions : str or sequence of str
        Motions of :data:`occluders.video.MOTIONS`. Default: all of them.
    schedule : occluders.Ramp, Window, array or callable, optional
        The shape of each clip's degree over its frames: frame ``t`` of a case at degree ``d``
        asks for ``d * factor[t]``, the factors in [0, 1] with maximum 1. A :class:`Window`
        (1 in a window of frames, 0 outside), an :class:`~occluders.Ramp` (its ``floor``,
        ``rise`` and ``fall``; its ``peak`` is replaced by the degree), a ``(T,)`` array, or a
        callable ``frames -> (T,) factors``. With a schedule the table has the metrics
        :data:`RECOVERY_METRICS` (and ``METRIC_before``, ``_during``, ``_after`` of the PCK
        and the change): the values of the frames before the first frame the schedule
        occludes, from it to the last, and after it, one mean per clip (rows only where there
        are such frames); and a case's ``degree`` is the mean achieved degree of the frames
        it occludes. Default None: every frame at the degree, no recovery rows.
    speed : float or (float, float)
        Speed bounds of the motions, pixels per frame (see :class:`~occluders.ClipOccluder`).
    clip_options : mapping, optional
        Further :class:`~occluders.ClipOccluder` arguments: ``size``, ``max_scale_step``,
        ``on_jump``, ``jitter``.
    change : callable or bool
        Also measure how far each prediction moves from the clip's unoccluded prediction, per
        frame: ``change(prediction, clean_prediction, sample)`` (or of the first two) ``->
        (T,) or (T, K)``, split like the error; True uses
        :func:`~occluders.robustness.keypoint_distance` (per frame and keypoint for ``(T, K,
        D)`` predictions). Not computed where either prediction failed. Default False.
    on_failure, failure_error
        As in :func:`~occluders.robustness.evaluate`: ``"count"``, ``"penalty"`` (a failed
        clip's labelled entries, and each failed entry, get the error and change
        ``failure_error``; PCK counts none of them correct) or ``"raise"`` (naming the clip,
        kind, motion and degree).
    normalize : {"height", "diagonal", "scale"}, callable or None
        Divide every error and change value by a length per frame: the height or diagonal of
        the frame's (clipped) box in pixels, the sample's ``scale`` (one per frame, or one for
        the clip), or ``normalize(sample) -> number or (T,)`` of the :class:`ClipSample`.
        Default None (the error function's own units). As
        :func:`~occluders.robustness.evaluate` defines it, frame by frame.
    pck : float or sequence of float, optional
        Also report PCK at these thresholds: metric ``pck@T`` is the fraction of a clip's
        labelled frame keypoints whose error is at most ``T`` times the frame's reference
        length (the ``normalize`` length, or the frame's box height without it), averaged over
        clips, with ``pck@T_occluded`` / ``pck@T_visible`` pooled by each frame's mask (and
        per joint with ``per_joint``). Needs a ``(T, K)`` error in pixels (or normalised).
    per_joint : bool or sequence of str
        Also report each keypoint on its own (``error[NAME]``, ``pck@T[NAME]``, pooled over
        frames); needs a ``(T, K)`` error. True names joints by index.
    repeats : int
        Independent layouts per clip, kind, motion and positive degree (seeds
        ``case_seed(seed, clip, clip_label(kind, motion), repeat)``). Default 1.
    bootstrap : int
        Resamples of each row's interval, resampling clips (0: none). Default 1000.
    seed : int
        Base seed of the occlusions (:func:`~occluders.robustness.case_seed`).
    batch_size : int
        Clips per ``predict`` call. Default 8.
    with_boxes : bool
        Pass the boxes to ``predict`` too.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).
    desc : str
        The progress bar's label.
    shard : (int, int), "auto" or None
        Evaluate only shard ``i`` of ``n``: the clips whose index is ``i`` modulo ``n``, each
        with all its kinds, motions, degrees and repeats, occluded exactly as a whole run
        occludes them; ``"auto"`` reads ``i`` and ``n`` as
        :func:`~occluders.robustness.evaluate` does (``torch.distributed``, else ``RANK`` and
        ``WORLD_SIZE``). The table carries the shard's values (:attr:`Table.shard`):
        :meth:`Table.merge` of all ``n`` shards (or of their files,
        :func:`~occluders.robustness.write_shard`) is the :class:`ClipTable` of the whole run,
        to the last digit. Default None: every clip.
    aim : occluders.Aim, optional
        Start each clip's shapes on these joints of its first frame's ``keypoints`` (see
        :meth:`~occluders.ClipOccluder.__call__`), the motion then moving them as without an
        aim; case seeds, and the kinds' and motions' own random numbers, are unchanged.
    joint_radius : float, optional
        With ``aim``: each frame's degree is of the aimed joints' neighbourhood in that frame,
        discs of this radius in the frame's box heights (:meth:`~occluders.Aim.region`).
        Default: the degree of the box (or region).

    Returns
    -------
    ClipTable
        Rows (kind ``"KIND/MOTION"``, degree, metric, mean, std, count, samples, sem, ci_low,
        ci_high) for ``degree``, ``failure``, ``failure_joint`` / ``failure_frame``, ``error``
        and its splits, the PCK, change, recovery and per-joint metrics asked for; the
        per-case values in :attr:`Table.cases`; warnings in :attr:`Table.notes`.

    Raises
    ------
    TypeError, ValueError
        For a bad argument (named), ``predict`` returning the wrong number of predictions,
        or an error of the wrong shape.
    PredictionFailed
        With ``on_failure="raise"``, at the first failure.
    """
    run = _check(
        predict, samples, error, kinds, degrees, motions, schedule=schedule, speed=speed,
        clip_options=clip_options, change=change, on_failure=on_failure,
        failure_error=failure_error, normalize=normalize, pck=pck, per_joint=per_joint,
        repeats=repeats, bootstrap=bootstrap, seed=seed, bank=bank, batch_size=batch_size,
        with_boxes=with_boxes, shard=shard, aim=aim, joint_radius=joint_radius,
    )  # fmt: skip
    if progress is None:
        progress = progress_enabled(False)
    state = _ClipState.start(len(run.samples))
    positive = [d for d in run.degrees if d > 0]
    total = len(run.mine) * (1 + len(run.labels) * len(positive) * run.repeats)
    with tqdm(total=total, desc=desc, unit="clip", disable=not progress) as bar:
        _predict_clean(run, state, bar)
        batch: list[tuple[_Where, Any, int, str]] = []
        for label, clipper, mixture in run.labels:
            if 0.0 in run.degrees:
                state.stats[(label, 0.0)] = state.clean
                for i in run.mine:
                    err, chg, failed = state.clean_values[i]
                    s = case_seed(run.seed, i, label)
                    state.cases.append(CaseResult(i, label, 0.0, 0.0, s, err, chg, failed))
            for d in positive:
                state.stats[(label, d)] = _Stats()
                for i in run.mine:
                    sample = run.samples[i]
                    for r in range(run.repeats):
                        s = case_seed(run.seed, i, label, r)
                        rng = np.random.default_rng(s)
                        degree = d * run.factors[i]
                        res = _occlude(state, clipper, sample, degree, rng, run.aim)
                        batch.append((_Where(i, label, d, r), res, s, res.kind if mixture else ""))
                        if len(batch) == run.batch_size:
                            _predict_batch(run, state, batch, bar)
        if batch:
            _predict_batch(run, state, batch, bar)
    return _tabulate(run, state)


def _occlude(
    state: _ClipState,
    clipper: ClipOccluder,
    sample: ClipSample,
    degree: np.ndarray,
    rng: np.random.Generator,
    aim: Aim | None,
) -> Any:
    """Occlude one case; a ClipWarning is counted for the table's notes, not issued per clip."""
    keypoints = None if aim is None else sample.keypoints
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = clipper(sample.clip, sample.boxes, degree=degree, rng=rng, region=sample.region,
                      aim=aim, keypoints=keypoints)  # fmt: skip
    state.occluded += 1
    state.jumps += any(issubclass(w.category, ClipWarning) for w in caught)
    for w in caught:
        if not issubclass(w.category, ClipWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return res


def clip_scales(normalize: ClipNormalize, sample: ClipSample) -> np.ndarray:
    """Return the ``(T,)`` lengths (pixels) that ``normalize`` gives each frame of ``sample``.

    A name is :func:`~occluders.robustness.sample_scale`'s, applied to each frame (its box,
    region and ``scale``); a callable is called with the :class:`ClipSample` and returns one
    length or one per frame. None gives ones.

    Raises
    ------
    TypeError, ValueError
        As :func:`~occluders.robustness.sample_scale`, for a clip without ``scale`` with
        ``"scale"``, or a callable's value that is not one positive length or ``(T,)``.
    """
    frames = sample.frames
    if normalize is None:
        return np.ones(frames)
    if callable(normalize):
        value = normalize(sample)
        v = np.asarray(value, dtype=object)
        if v.ndim == 0:
            return np.full(frames, check_length(value))
        if v.shape != (frames,):
            raise ValueError(
                f"normalize(sample) must return a length or one per frame, shape ({frames},); "
                f"got shape {v.shape}"
            )
        return np.array([check_length(x) for x in v.tolist()])
    if normalize == "scale" and sample.scale is None:
        raise ValueError(
            'normalize="scale" needs a scale in every clip sample (ClipSample(scale=...))'
        )
    out = np.empty(frames)
    for t in range(frames):
        box = tuple(int(b) for b in sample.boxes[t])
        scale = None if sample.scale is None else float(sample.scale[t])
        region = None if sample.region is None else sample.region[t]
        frame = Sample(sample.clip[t], box, None, sample.target, scale, region=region)
        out[t] = sample_scale(normalize, frame)
    return out


def aimed_clip_samples(
    samples: list[ClipSample], aim: Aim | None, joint_radius: float | None
) -> list[ClipSample]:
    """Check ``aim`` and ``joint_radius`` for clip ``samples``; return the samples the cases use.

    As :func:`~occluders.robustness.cases.aimed_samples` checks image samples; with
    ``joint_radius``, each clip's region becomes, frame by frame, its aimed joints'
    neighbourhood (:meth:`~occluders.Aim.region` in the frame's box). Errors name the
    argument, the sample and the frame.
    """
    return aimed_samples(samples, aim, joint_radius, _clip_neighbourhood)


def _clip_neighbourhood(k: int, sample: ClipSample, aim: Aim, radius: float) -> ClipSample:
    """Return clip sample ``k`` whose regions are its aimed joints' neighbourhoods per frame."""
    assert sample.keypoints is not None  # aimed_samples checked them
    shape = sample.clip.shape[1:3]
    regions = []
    for t in range(sample.frames):
        box = tuple(int(b) for b in sample.boxes[t])
        try:
            regions.append(aim.region(shape, sample.keypoints[t], box, radius=radius))
        except ValueError as e:
            raise ValueError(
                f"sample {k}, frame {t}: no joint of the aim to measure on: {e}"
            ) from None
    return dataclasses.replace(sample, region=np.stack(regions))


def _check(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[ClipSample | Any],
    error: Callable[[Any, ClipSample], Any] | None,
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None,
    degrees: float | Iterable[float],
    motions: str | Sequence[str],
    *,
    schedule: Schedule,
    speed: float | Sequence[float],
    clip_options: Mapping[str, Any] | None,
    change: Callable[..., Any] | bool,
    on_failure: str,
    failure_error: float | None,
    normalize: ClipNormalize,
    pck: float | Sequence[float] | None,
    per_joint: bool | Sequence[str],
    repeats: int,
    bootstrap: int,
    seed: int,
    bank: Any,
    batch_size: int,
    with_boxes: bool,
    shard: tuple[int, int] | str | None,
    aim: Aim | None,
    joint_radius: float | None,
) -> _ClipRun:
    """Check :func:`evaluate_clips`'s arguments (errors name them)."""
    if not callable(predict):
        raise TypeError(f"predict must be callable; got {type(predict).__name__}")
    change_fn, penalty, thresholds = check_measures(
        error, change, on_failure, failure_error, pck, per_joint
    )
    batch_size = check_count(batch_size, "batch_size")
    repeats = check_count(repeats, "repeats")
    check_bootstrap(bootstrap)
    checked = aimed_clip_samples(as_clip_samples(samples), aim, joint_radius)
    if not checked:
        raise ValueError("samples must not be empty")
    motions = _check_motions(motions)
    degrees = check_degrees(degrees)
    seed = check_seed(seed)
    part, mine = shard_samples(shard, len(checked))
    if clip_options is not None and not isinstance(clip_options, Mapping):
        raise TypeError(f"clip_options must be a mapping or None; got {clip_options!r}")
    options = dict(clip_options or {})
    for reserved in ("occluder", "motion", "speed", "degree"):
        if reserved in options:
            raise ValueError(f"clip_options must not set {reserved!r}: it is an argument here")
    labels = [
        (clip_label(label, m), ClipOccluder(occluder, m, speed, **options),
         isinstance(occluder, Mixture))
        for label, occluder in resolve_kinds(kinds, bank)
        for m in motions
    ]  # fmt: skip
    factors, scales, references = [], [], []
    for k, sample in enumerate(checked):
        try:
            factors.append(schedule_factors(schedule, sample.frames))
            scales.append(clip_scales(normalize, sample))
            references.append(
                scales[-1] if normalize is not None else clip_scales("height", sample)
            )
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {k}: {e}") from None
    joint_names = joint_names_of(per_joint)
    return _ClipRun(
        predict=predict, samples=checked, error=error, change=change_fn,
        change_takes_sample=change_fn is not None and _takes_sample(change_fn), labels=labels,
        degrees=degrees, factors=factors,
        phases=None if schedule is None else [_phases(f) for f in factors],
        on_failure=on_failure, penalty=penalty, normalize=normalize, thresholds=thresholds,
        pck_names=[pck_name(t) for t in thresholds], scales=scales, references=references,
        joint_names=joint_names, per_joint=per_joint is not False and per_joint is not None,
        repeats=repeats, bootstrap=bootstrap, seed=seed, batch_size=batch_size,
        with_boxes=with_boxes, part=part, mine=mine, aim=aim,
        joint_radius=None if aim is None else check_joint_radius(joint_radius, aim),
    )  # fmt: skip


def _predict_clean(run: _ClipRun, state: _ClipState, bar: Any) -> None:
    """Predict and score the unoccluded clips: the degree-0 rows and the change's reference."""
    for start in range(0, len(run.mine), run.batch_size):
        idx = run.mine[start : start + run.batch_size]
        out = _call_predict(
            run.predict, [run.samples[i].clip.copy() for i in idx],
            [run.samples[i].boxes.copy() for i in idx], run.with_boxes, "clip",
        )  # fmt: skip
        for i, (pred, reason) in zip(idx, out, strict=True):
            state.clean_pred[i] = pred
            state.clean_failed[i] = reason is not None
        bar.update(len(idx))
        for i, (pred, reason) in zip(idx, out, strict=True):
            sample = run.samples[i]
            hidden = None
            if sample.keypoints is not None:
                hidden = np.zeros(sample.keypoints.shape[:2], np.bool_)
            state.clean_values[i] = _score(
                run, state, _Where(i), pred, reason, hidden, state.clean, 0.0
            )
            state.clean_failed[i] = state.clean_values[i][2]  # also a clean error with no value


def _predict_batch(
    run: _ClipRun, state: _ClipState, batch: list[tuple[_Where, Any, int, str]], bar: Any
) -> None:
    """Predict and score a batch of occluded clips, then empty it."""
    out = _call_predict(
        run.predict, [res.images for _, res, _, _ in batch],
        [res.boxes.copy() for _, res, _, _ in batch], run.with_boxes, "clip",
    )  # fmt: skip
    for (where, res, s, drawn), (pred, reason) in zip(batch, out, strict=True):
        i = where.sample
        sample = run.samples[i]
        hidden = None if sample.keypoints is None else res.occluded(sample.keypoints)
        degree = float(res.degrees[run.factors[i] > 0].mean())
        st = state.stats[(where.label, where.requested)]
        err, chg, failed = _score(run, state, where, pred, reason, hidden, st, degree)
        state.cases.append(
            CaseResult(i, where.label, where.requested, degree, s, err, chg, failed,
                       where.repeat, drawn)
        )  # fmt: skip
    bar.update(len(batch))
    batch.clear()


def _measure(run: _ClipRun, metric: str, value: Any, i: int) -> np.ndarray:
    """Return clip ``i``'s ``error`` or ``change``, checked ``(T,)`` or ``(T, K)``, normalised."""
    sample = run.samples[i]
    v = np.asarray(value, dtype=np.float64)
    frames = sample.frames
    if v.ndim not in (1, 2):
        raise ValueError(
            f"{metric} must return (T,) or (T, K) values per clip (one per frame, or per frame "
            f"and keypoint); got shape {v.shape}"
        )
    if v.shape[0] != frames:
        raise ValueError(
            f"{metric} returned values for {v.shape[0]} frames but the clip has {frames} frames"
        )
    kp = sample.keypoints
    if v.ndim == 2 and kp is not None and v.shape[1] != kp.shape[1]:
        raise ValueError(
            f"{metric} returned {v.shape[1]} values per frame but the clip has {kp.shape[1]} "
            "keypoints"
        )
    if metric == "error" and v.ndim != 2:
        if run.per_joint:
            raise ValueError("per_joint needs an error function that returns (T, K) values")
        if run.thresholds:
            raise ValueError(
                "pck needs an error function that returns (T, K) values (per frame and keypoint)"
            )
    return v / _per_frame(run.scales[i], v)


def _per_frame(values: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``(T,)`` per-frame values shaped to broadcast against a ``(T,)`` or ``(T, K)`` array."""
    return values if like.ndim == 1 else values[:, None]


def _entries(value: np.ndarray, sample: ClipSample) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(expected, failed)`` entries as for one image (unlabelled NaN: not expected)."""
    if value.ndim == 1:
        expected = np.ones(value.shape, np.bool_)
    else:
        expected = ~np.isnan(value)
        kp = sample.keypoints
        if kp is not None:
            expected |= np.isfinite(kp[..., :2]).all(axis=-1)
    return expected, expected & ~np.isfinite(value)


def _penalty_value(sample: ClipSample, fill: float) -> np.ndarray:
    """``fill`` at each labelled keypoint of each frame (NaN elsewhere), or each frame."""
    kp = sample.keypoints
    if kp is None:
        return np.full(sample.frames, fill)
    return np.where(np.isfinite(kp[..., :2]).all(axis=-1), fill, np.nan)


def _score(
    run: _ClipRun,
    state: _ClipState,
    where: _Where,
    pred: Any,
    reason: str | None,
    hidden: np.ndarray | None,
    st: _Stats,
    degree: float,
) -> tuple[float, float, bool]:
    """Measure one clip's prediction and record its values; return ``(error, change, failed)``."""
    i = where.sample
    sample = run.samples[i]
    err = chg = math.nan
    try:
        measured_error = measured_change = None
        if reason is None and run.error is not None:
            value = _measure(run, "error", run.error(pred, sample), i)
            measured_error = (value, *_entries(value, sample))
        if reason is None and run.change is not None and not state.clean_failed[i]:
            clean = state.clean_pred[i]
            args = (pred, clean, sample) if run.change_takes_sample else (pred, clean)
            value = _measure(run, "change", run.change(*args), i)
            measured_change = (value, *_entries(value, sample))
        judge = measured_error if run.error is not None else measured_change
        if judge is not None and judge[2].any() and not np.isfinite(judge[0]).any():
            reason = f"the {run.judged} has no finite value"
            state.case_failures += 1
        failed = reason is not None
        st.add("degree", i, degree)
        st.add("failure", i, float(failed))
        if failed and run.on_failure == "raise":
            raise PredictionFailed(
                f"the prediction failed on {where}: {reason} (on_failure='raise'; use 'count' "
                "or 'penalty' to report failures as results)"
            )
        penalised = run.on_failure == "penalty"
        if run.error is not None:
            if measured_error is not None and not failed:
                err = _score_error(run, state, st, where, measured_error, hidden)
            elif penalised:
                err = _record(run, state, st, i, "error", _penalty_value(sample, run.penalty),
                              hidden)  # fmt: skip
                for name in run.pck_names:
                    _record(run, state, st, i, name, _penalty_value(sample, 0.0), hidden)
        if run.change is not None:
            if measured_change is not None and not failed:
                value = _entry_failures(run, state, st, where, "change", measured_change, hidden)
                chg = _record(run, state, st, i, "change", value, hidden, joints=False)
            elif penalised:
                chg = _record(run, state, st, i, "change", _penalty_value(sample, run.penalty),
                              hidden, joints=False)  # fmt: skip
        return err, chg, failed
    except PredictionFailed:
        raise
    except Exception as e:
        if hasattr(e, "add_note"):
            e.add_note(f"(while scoring the prediction on {where})")
        raise


def _score_error(
    run: _ClipRun,
    state: _ClipState,
    st: _Stats,
    where: _Where,
    measured: tuple[np.ndarray, np.ndarray, np.ndarray],
    hidden: np.ndarray | None,
) -> float:
    """Record a measured error (its failed entries, per joint, PCK); return the clip's."""
    i = where.sample
    value = _entry_failures(run, state, st, where, "error", measured, hidden)
    err = _record(run, state, st, i, "error", value, hidden)
    if run.thresholds:
        pixels = value * run.scales[i][:, None]
        reference = run.references[i][:, None]
        for t, name in zip(run.thresholds, run.pck_names, strict=True):
            hit = pck_hits(pixels, reference, t)
            if run.on_failure == "penalty":
                hit[measured[2]] = 0.0  # a failed keypoint is never correct
            _record(run, state, st, i, name, hit, hidden)
    return err


def _entry_failures(
    run: _ClipRun,
    state: _ClipState,
    st: _Stats,
    where: _Where,
    metric: str,
    measured: tuple[np.ndarray, np.ndarray, np.ndarray],
    hidden: np.ndarray | None,
) -> np.ndarray:
    """Apply ``on_failure`` to the failed entries of a measured value; return the value.

    The failed entries of the judging metric are counted (``failure_joint``, ``failure_frame``).
    """
    value, expected, bad = measured
    per_joint = value.ndim == 2
    if bad.any():
        if run.on_failure == "raise":
            what = "keypoint(s)" if per_joint else "frame(s)"
            raise PredictionFailed(
                f"the {metric} is not finite at {int(bad.sum())} {what} on {where} "
                "(on_failure='raise'; use 'count' or 'penalty' to report them as results)"
            )
        value = np.where(bad, run.penalty, value)  # NaN with "count": left out
    if metric != run.judged:
        return value
    rate = np.where(expected, bad.astype(np.float64), np.nan)
    if per_joint:
        state.joints_failed += int(bad.sum())
        state.joints_expected += int(expected.sum())
        state.joint_cases += int(bad.any())
        _pool(st, "failure_joint", where.sample, rate, hidden)
    else:
        state.frames_failed += int(bad.sum())
        state.frames_expected += int(expected.sum())
        state.frame_cases += int(bad.any())
        _pool(st, "failure_frame", where.sample, rate, None)
    return value


def _pool(st: _Stats, metric: str, i: int, value: np.ndarray, hidden: np.ndarray | None) -> float:
    """Record a clip's mean of ``value`` and, per frame and keypoint, its occluded/visible split."""
    finite = np.isfinite(value)
    mean = float(value[finite].mean()) if finite.any() else math.nan
    st.add(metric, i, mean)
    if value.ndim == 2 and hidden is not None:
        st.add(f"{metric}_occluded", i, value[hidden])
        st.add(f"{metric}_visible", i, value[~hidden])
    return mean


def _record(
    run: _ClipRun,
    state: _ClipState,
    st: _Stats,
    i: int,
    metric: str,
    value: np.ndarray,
    hidden: np.ndarray | None,
    joints: bool = True,
) -> float:
    """Record one clip's values of ``metric``; return its mean.

    Pooled and split (:func:`_pool`), per phase with a schedule and, with ``joints``, per joint.
    """
    mean = _pool(st, metric, i, value, hidden)
    if run.phases is not None:
        for phase, frames in zip(PHASES, run.phases[i], strict=True):
            part = value[frames]
            finite = np.isfinite(part)
            if finite.any():
                st.add(f"{metric}_{phase}", i, float(part[finite].mean()))
    if joints and run.per_joint and value.ndim == 2:
        names = run.joint_names or [str(j) for j in range(value.shape[1])]
        if len(names) != value.shape[1]:
            raise ValueError(
                f"per_joint names {len(names)} joints but the error has {value.shape[1]} values "
                "per frame"
            )
        if not state.joints:
            state.joints.extend(names)
        for j, name in enumerate(names):
            st.add(f"{metric}[{name}]", i, value[:, j])
    return mean


def _clip_order(pck_names: Sequence[str]) -> dict[str, float]:
    """Sort keys of a clip table's metrics: an image table's, then the frame and phase ones."""
    order = _metric_order(pck_names)
    order["failure_frame"] = order["failure"] + 0.5
    for base in ("error", *pck_names, "change"):
        for k, phase in enumerate(PHASES):
            order[f"{base}_{phase}"] = order[f"{base}_visible"] + (k + 1) / 4
    return order


def _tabulate(run: _ClipRun, state: _ClipState) -> ClipTable:
    summary = RunSummary(
        labels=tuple(label for label, _, _ in run.labels), degrees=run.degrees,
        bootstrap=run.bootstrap, order=_clip_order(run.pck_names), joints=tuple(state.joints),
        on_failure=run.on_failure, penalty=run.penalty, measured=run.measured, clips=True,
    )  # fmt: skip
    counts = Counts(
        samples=len(run.mine), clean_failed=sum(state.clean_failed[i] for i in run.mine),
        joints_failed=state.joints_failed, joints_expected=state.joints_expected,
        joint_cases=state.joint_cases, case_failures=state.case_failures,
        frames_failed=state.frames_failed, frames_expected=state.frames_expected,
        frame_cases=state.frame_cases, jumps=state.jumps, occluded=state.occluded,
    )  # fmt: skip
    values = {key: st.values for key, st in state.stats.items()}
    table = assemble_clips(summary, values, state.cases, counts)
    if run.part is None:
        return table
    from .shards import ShardPart, run_fingerprint

    factors = hashlib.sha256(np.concatenate(run.factors).tobytes()).hexdigest()
    more = {"factors": factors, "aim": repr(run.aim), "joint_radius": run.joint_radius}
    fingerprint = run_fingerprint(
        run.samples, summary, seed=run.seed, repeats=run.repeats,
        kinds=[repr(clipper) for _, clipper, _ in run.labels], normalize=run.normalize,
        pck=run.thresholds, error=run.error, change=run.change, more=more,
    )  # fmt: skip
    part = ShardPart(
        run.part[0], run.part[1], len(run.samples), fingerprint, summary, values, table.cases,
        counts,
    )  # fmt: skip
    return ClipTable(table.rows, table.cases, table.notes, shard=part)


def assemble_clips(
    run: RunSummary,
    values: Mapping[tuple[str, float], Mapping[str, list[tuple[int, np.ndarray]]]],
    cases: Sequence[CaseResult],
    counts: Counts,
) -> ClipTable:
    """Turn a clip evaluation's values into its :class:`ClipTable`, with the clips' notes.

    :func:`~occluders.robustness.evaluate`'s assembly (rows, sorted cases, failure notes),
    then the notes of frames without a finite value and of clips whose scale jumped.
    """
    table = assemble(run, values, cases, counts)
    notes = table.notes
    judged = run.measured[0]
    if counts.frames_failed:
        bad, total = counts.frames_failed, counts.frames_expected
        what = (
            f"left out of the {judged}"
            if run.on_failure == "count"
            else f"each is given the {judged} {run.penalty:g}"
        )
        notes += (
            f"warning: {bad} of {total} frame {judged}s ({bad / total:.1%}) are not finite, in "
            f"{counts.frame_cases} cases that did not fail; they are counted in the "
            f"failure_frame rows and {what} (on_failure={run.on_failure!r})",
        )
    if counts.jumps:
        notes += (
            f"warning: in {counts.jumps} of {counts.occluded} occluded clips the shapes' scale "
            "changed between frames by more than max_scale_step (a ClipWarning: the schedule or "
            "the boxes jump); the degrees are still met (clip_options={'on_jump': 'clamp'} "
            "holds the scale, 'ignore' drops this note)",
        )
    return ClipTable(table.rows, table.cases, notes)


__all__ = [
    "CLIP_SAMPLE_KEYS",
    "DEFAULT_MOTIONS",
    "PHASES",
    "RECOVERY_METRICS",
    "ClipSample",
    "ClipTable",
    "Schedule",
    "Window",
    "aimed_clip_samples",
    "as_clip_sample",
    "clip_keypoint_error",
    "clip_label",
    "clip_mpjpe",
    "clip_scales",
    "evaluate_clips",
    "schedule_factors",
    "split_label",
]
