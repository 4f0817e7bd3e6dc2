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
import math
import numbers
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ..cli.args import progress_enabled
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
    assemble,
    failure_penalty,
)
from .table import CaseResult, Table

CLIP_SAMPLE_KEYS = ("clip", "boxes", "keypoints", "target", "region")
"""Keys of a clip sample mapping."""

RECOVERY_METRICS = ("error_before", "error_during", "error_after")
"""The error of the frames before, during and after a schedule's occlusion (with ``schedule``)."""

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
    region : numpy.ndarray or None
        Bool (or 0/1) ``(T, H, W)`` mask of the person per frame (keyword only): each frame's
        degree is then of its region's pixels, which must lie inside its box.
    """

    clip: np.ndarray
    boxes: Any = None
    keypoints: np.ndarray | None = None
    target: Any = None
    region: np.ndarray | None = field(default=None, kw_only=True)

    @property
    def frames(self) -> int:
        """The number of frames ``T``."""
        return len(self.clip)


def as_clip_sample(item: ClipSample | Mapping[str, Any] | Sequence[Any]) -> ClipSample:
    """Return ``item`` as a checked :class:`ClipSample`, its boxes a ``(T, 4)`` int array.

    Accepted: a :class:`ClipSample`; a mapping with the key ``clip`` and optionally ``boxes``,
    ``keypoints``, ``target``, ``region``; or a tuple ``(clip, boxes[, keypoints[, target]])``.
    The boxes are clipped to the frames (each region's bounding box, or the whole frame,
    without boxes) and the region made bool; nothing is modified.

    Raises
    ------
    TypeError
        For anything else, or a clip that is not a numpy array.
    ValueError
        For a clip that is not ``(T, H, W[, C])``, boxes that are not one valid box per frame,
        keypoints that are not ``(T, K, 2+)``, or a region that is not a ``(T, H, W)`` mask
        whose frames are non-empty and inside their boxes.
    """
    if isinstance(item, ClipSample):
        sample = item
    elif isinstance(item, Mapping):
        unknown = set(item) - set(CLIP_SAMPLE_KEYS)
        if "clip" not in item or unknown:
            raise TypeError(
                "a clip sample mapping needs the key 'clip' and may have 'boxes', 'keypoints', "
                f"'target', 'region'; got keys {sorted(item)}"
            )
        sample = ClipSample(**item)
    elif isinstance(item, tuple | list) and 1 <= len(item) <= 4:
        sample = ClipSample(*item)
    else:
        raise TypeError(
            "a clip sample must be an occluders.robustness.ClipSample, a mapping with 'clip' or "
            f"a tuple (clip, boxes[, keypoints[, target]]); got {type(item).__name__}"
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
    return ClipSample(clip, np.asarray(boxes, np.int64), kp, sample.target, region=region)


def as_clip_samples(items: Iterable[Any]) -> list[ClipSample]:
    """Return ``items`` as checked :class:`ClipSample` objects; an error names the sample."""
    out = []
    for k, item in enumerate(items):
        try:
            out.append(as_clip_sample(item))
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {k}: {e}") from None
    return out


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
    error: Callable[[Any, ClipSample], Any]
    labels: list[tuple[str, ClipOccluder, bool]]  # (label, clip occluder, is a mixture)
    degrees: tuple[float, ...]
    factors: list[np.ndarray]  # each sample's schedule factors
    phases: list[tuple[slice, slice, slice]] | None  # None without a schedule
    on_failure: str
    penalty: float
    joint_names: list[str] | None
    per_joint: bool
    repeats: int
    bootstrap: int
    seed: int
    batch_size: int
    with_boxes: bool


@dataclass
class _ClipState:
    stats: dict[tuple[str, float], _Stats]
    cases: list[CaseResult]
    clean: _Stats
    clean_values: dict[int, tuple[float, bool]]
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
    error: Callable[[Any, ClipSample], Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    motions: str | Sequence[str] = DEFAULT_MOTIONS,
    *,
    schedule: Schedule = None,
    speed: float | Sequence[float] = (1.0, 4.0),
    clip_options: Mapping[str, Any] | None = None,
    on_failure: str = "count",
    failure_error: float | None = None,
    per_joint: bool | Sequence[str] = False,
    repeats: int = 1,
    bootstrap: int = 1000,
    seed: int = 0,
    bank: Any = None,
    batch_size: int = 8,
    with_boxes: bool = False,
    progress: bool | None = None,
    desc: str = "robustness (clips)",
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
    error : callable
        ``error(prediction, sample) -> (T,) or (T, K) array``: the error of each frame, or of
        each frame and keypoint, against the clip's ground truth. The case's ``error`` is the
        mean of its values (NaN at unlabelled keypoints ignored); a ``(T, K)`` error of a clip
        with ``keypoints`` is also pooled into ``error_occluded`` and ``error_visible`` by
        each frame's mask (:meth:`ClipOcclusion.occluded`). Values that are not finite at some
        labelled entries are joint failures (``failure_joint`` for ``(T, K)``,
        ``failure_frame`` for ``(T,)``), and none at all fails the clip.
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
        :data:`RECOVERY_METRICS`: the error of the frames before the first frame the schedule
        occludes, from it to the last, and after it (rows only where there are such frames);
        and a case's ``degree`` is the mean achieved degree of the frames it occludes.
        Default None: every frame at the degree, no recovery rows.
    speed : float or (float, float)
        Speed bounds of the motions, pixels per frame (see :class:`~occluders.ClipOccluder`).
    clip_options : mapping, optional
        Further :class:`~occluders.ClipOccluder` arguments: ``size``, ``max_scale_step``,
        ``on_jump``, ``jitter``.
    on_failure, failure_error
        As in :func:`~occluders.robustness.evaluate`: ``"count"``, ``"penalty"`` (a failed
        clip's labelled entries, and each failed entry, get the error ``failure_error``) or
        ``"raise"`` (naming the clip, kind, motion and degree).
    per_joint : bool or sequence of str
        Also report each keypoint on its own (``error[NAME]``, pooled over frames); needs a
        ``(T, K)`` error. True names joints by index.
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

    Returns
    -------
    ClipTable
        Rows (kind ``"KIND/MOTION"``, degree, metric, mean, std, count, samples, sem, ci_low,
        ci_high) for ``degree``, ``failure``, ``failure_joint`` / ``failure_frame``, ``error``
        and its splits, the recovery and per-joint metrics; the per-case values in
        :attr:`Table.cases`; warnings in :attr:`Table.notes`.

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
        clip_options=clip_options, on_failure=on_failure, failure_error=failure_error,
        per_joint=per_joint, repeats=repeats, bootstrap=bootstrap, seed=seed, bank=bank,
        batch_size=batch_size, with_boxes=with_boxes,
    )  # fmt: skip
    if progress is None:
        progress = progress_enabled(False)
    state = _ClipState({}, [], _Stats(), {}, [])
    positive = [d for d in run.degrees if d > 0]
    n = len(run.samples)
    total = n * (1 + len(run.labels) * len(positive) * run.repeats)
    with tqdm(total=total, desc=desc, unit="clip", disable=not progress) as bar:
        _predict_clean(run, state, bar)
        batch: list[tuple[_Where, Any, int, str]] = []
        for label, clipper, mixture in run.labels:
            if 0.0 in run.degrees:
                state.stats[(label, 0.0)] = state.clean
                for i in range(n):
                    err, failed = state.clean_values[i]
                    s = case_seed(run.seed, i, label)
                    state.cases.append(CaseResult(i, label, 0.0, 0.0, s, err, math.nan, failed))
            for d in positive:
                state.stats[(label, d)] = _Stats()
                for i, sample in enumerate(run.samples):
                    for r in range(run.repeats):
                        s = case_seed(run.seed, i, label, r)
                        rng = np.random.default_rng(s)
                        degree = d * run.factors[i]
                        res = _occlude(state, clipper, sample, degree, rng)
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
) -> Any:
    """Occlude one case; a ClipWarning is counted for the table's notes, not issued per clip."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = clipper(sample.clip, sample.boxes, degree=degree, rng=rng, region=sample.region)
    state.occluded += 1
    state.jumps += any(issubclass(w.category, ClipWarning) for w in caught)
    for w in caught:
        if not issubclass(w.category, ClipWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return res


def _check(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[ClipSample | Any],
    error: Callable[[Any, ClipSample], Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None,
    degrees: float | Iterable[float],
    motions: str | Sequence[str],
    *,
    schedule: Schedule,
    speed: float | Sequence[float],
    clip_options: Mapping[str, Any] | None,
    on_failure: str,
    failure_error: float | None,
    per_joint: bool | Sequence[str],
    repeats: int,
    bootstrap: int,
    seed: int,
    bank: Any,
    batch_size: int,
    with_boxes: bool,
) -> _ClipRun:
    """Check :func:`evaluate_clips`'s arguments (errors name them)."""
    if not callable(predict):
        raise TypeError(f"predict must be callable; got {type(predict).__name__}")
    if not callable(error):
        raise TypeError(f"error must be callable; got {type(error).__name__}")
    penalty = failure_penalty(on_failure, failure_error)
    batch_size = check_count(batch_size, "batch_size")
    repeats = check_count(repeats, "repeats")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise ValueError(f"bootstrap must be a non-negative int; got {bootstrap!r}")
    checked = as_clip_samples(samples)
    if not checked:
        raise ValueError("samples must not be empty")
    motions = _check_motions(motions)
    degrees = check_degrees(degrees)
    seed = check_seed(seed)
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
    factors = []
    for k, sample in enumerate(checked):
        try:
            factors.append(schedule_factors(schedule, sample.frames))
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {k}: {e}") from None
    joint_names: list[str] | None = None
    reported = per_joint is not False and per_joint is not None
    if reported and per_joint is not True:
        if isinstance(per_joint, str) or not isinstance(per_joint, Sequence):
            raise TypeError(f"per_joint must be a bool or a sequence of names; got {per_joint!r}")
        joint_names = [str(j) for j in per_joint]
    return _ClipRun(
        predict=predict, samples=checked, error=error, labels=labels, degrees=degrees,
        factors=factors, phases=None if schedule is None else [_phases(f) for f in factors],
        on_failure=on_failure, penalty=penalty, joint_names=joint_names, per_joint=reported,
        repeats=repeats, bootstrap=bootstrap, seed=seed, batch_size=batch_size,
        with_boxes=with_boxes,
    )  # fmt: skip


def _predict_clean(run: _ClipRun, state: _ClipState, bar: Any) -> None:
    """Predict and score the unoccluded clips: the degree-0 rows."""
    n = len(run.samples)
    for start in range(0, n, run.batch_size):
        idx = range(start, min(start + run.batch_size, n))
        out = _call_predict(
            run.predict, [run.samples[i].clip.copy() for i in idx],
            [run.samples[i].boxes.copy() for i in idx], run.with_boxes, "clip",
        )  # fmt: skip
        bar.update(len(idx))
        for i, (pred, reason) in zip(idx, out, strict=True):
            sample = run.samples[i]
            hidden = None
            if sample.keypoints is not None:
                hidden = np.zeros(sample.keypoints.shape[:2], np.bool_)
            state.clean_values[i] = _score(
                run, state, _Where(i), pred, reason, hidden, state.clean, 0.0
            )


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
        err, failed = _score(run, state, where, pred, reason, hidden, st, degree)
        state.cases.append(
            CaseResult(i, where.label, where.requested, degree, s, err, math.nan, failed,
                       where.repeat, drawn)
        )  # fmt: skip
    bar.update(len(batch))
    batch.clear()


def _measure(run: _ClipRun, pred: Any, sample: ClipSample) -> np.ndarray:
    """Return the error of one prediction, checked to be ``(T,)`` or ``(T, K)``."""
    v = np.asarray(run.error(pred, sample), dtype=np.float64)
    frames = sample.frames
    if v.ndim not in (1, 2):
        raise ValueError(
            "error must return (T,) or (T, K) values per clip (one per frame, or per frame and "
            f"keypoint); got shape {v.shape}"
        )
    if v.shape[0] != frames:
        raise ValueError(
            f"error returned values for {v.shape[0]} frames but the clip has {frames} frames"
        )
    kp = sample.keypoints
    if v.ndim == 2 and kp is not None and v.shape[1] != kp.shape[1]:
        raise ValueError(
            f"error returned {v.shape[1]} values per frame but the clip has {kp.shape[1]} keypoints"
        )
    if run.per_joint and v.ndim != 2:
        raise ValueError("per_joint needs an error function that returns (T, K) values")
    return v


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
) -> tuple[float, bool]:
    """Measure one clip's prediction and record its values; return ``(error, failed)``."""
    i = where.sample
    sample = run.samples[i]
    try:
        measured = None
        if reason is None:
            value = _measure(run, pred, sample)
            expected, bad = _entries(value, sample)
            measured = (value, expected, bad)
            if bad.any() and not np.isfinite(value).any():
                reason = "the error has no finite value"
                state.case_failures += 1
        failed = reason is not None
        st.add("degree", i, degree)
        st.add("failure", i, float(failed))
        if failed and run.on_failure == "raise":
            raise PredictionFailed(
                f"the prediction failed on {where}: {reason} (on_failure='raise'; use 'count' "
                "or 'penalty' to report failures as results)"
            )
        if measured is not None and not failed:
            value = _entry_failures(run, state, st, where, measured, hidden)
        elif run.on_failure == "penalty":
            value = _penalty_value(sample, run.penalty)
        else:
            return math.nan, True
        return _record(run, state, st, i, value, hidden), failed
    except PredictionFailed:
        raise
    except Exception as e:
        if hasattr(e, "add_note"):
            e.add_note(f"(while scoring the prediction on {where})")
        raise


def _entry_failures(
    run: _ClipRun,
    state: _ClipState,
    st: _Stats,
    where: _Where,
    measured: tuple[np.ndarray, np.ndarray, np.ndarray],
    hidden: np.ndarray | None,
) -> np.ndarray:
    """Count the failed entries of a measured error, apply ``on_failure``; return the error."""
    value, expected, bad = measured
    per_joint = value.ndim == 2
    if bad.any():
        if run.on_failure == "raise":
            what = "keypoint(s)" if per_joint else "frame(s)"
            raise PredictionFailed(
                f"the error is not finite at {int(bad.sum())} {what} on {where} "
                "(on_failure='raise'; use 'count' or 'penalty' to report them as results)"
            )
        value = np.where(bad, run.penalty, value)  # NaN with "count": left out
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
    value: np.ndarray,
    hidden: np.ndarray | None,
) -> float:
    """Record one clip's error: pooled, split, per phase and per joint; return its mean."""
    err = _pool(st, "error", i, value, hidden)
    if run.phases is not None:
        for name, frames in zip(RECOVERY_METRICS, run.phases[i], strict=True):
            part = value[frames]
            finite = np.isfinite(part)
            if finite.any():
                st.add(name, i, float(part[finite].mean()))
    if run.per_joint and value.ndim == 2:
        names = run.joint_names or [str(j) for j in range(value.shape[1])]
        if len(names) != value.shape[1]:
            raise ValueError(
                f"per_joint names {len(names)} joints but the error has {value.shape[1]} values "
                "per frame"
            )
        if not state.joints:
            state.joints.extend(names)
        for j, name in enumerate(names):
            st.add(f"error[{name}]", i, value[:, j])
    return err


def _tabulate(run: _ClipRun, state: _ClipState) -> ClipTable:
    order = _metric_order(())
    order["failure_frame"] = order["failure"] + 0.5
    for k, name in enumerate(RECOVERY_METRICS):
        order[name] = order["error_visible"] + (k + 1) / 4
    summary = RunSummary(
        labels=tuple(label for label, _, _ in run.labels), degrees=run.degrees,
        bootstrap=run.bootstrap, order=order, joints=tuple(state.joints),
        on_failure=run.on_failure, penalty=run.penalty, measured=("error",),
    )  # fmt: skip
    counts = Counts(
        samples=len(run.samples), clean_failed=sum(f for _, f in state.clean_values.values()),
        joints_failed=state.joints_failed, joints_expected=state.joints_expected,
        joint_cases=state.joint_cases, case_failures=state.case_failures,
    )  # fmt: skip
    values = {key: st.values for key, st in state.stats.items()}
    table = assemble(summary, values, state.cases, counts)
    notes = table.notes
    if state.frames_failed:
        bad, total = state.frames_failed, state.frames_expected
        what = (
            "left out of the error"
            if run.on_failure == "count"
            else f"each is given the error {run.penalty:g}"
        )
        notes += (
            f"warning: {bad} of {total} frame errors ({bad / total:.1%}) are not finite, in "
            f"{state.frame_cases} cases that did not fail; they are counted in the "
            f"failure_frame rows and {what} (on_failure={run.on_failure!r})",
        )
    if state.jumps:
        notes += (
            f"warning: in {state.jumps} of {state.occluded} occluded clips the shapes' scale "
            "changed between frames by more than max_scale_step (a ClipWarning: the schedule or "
            "the boxes jump); the degrees are still met (clip_options={'on_jump': 'clamp'} "
            "holds the scale, 'ignore' drops this note)",
        )
    return ClipTable(table.rows, table.cases, notes)


__all__ = [
    "CLIP_SAMPLE_KEYS",
    "DEFAULT_MOTIONS",
    "RECOVERY_METRICS",
    "ClipSample",
    "ClipTable",
    "Schedule",
    "Window",
    "as_clip_sample",
    "clip_label",
    "evaluate_clips",
    "schedule_factors",
    "split_label",
]
