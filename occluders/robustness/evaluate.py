"""Evaluate a model on the occluded test set: errors, failures and their uncertainty.

A **failure** is a prediction that is ``None``, an array without a finite value, an instance
of :class:`PredictionFailed`, an image for which ``predict`` raises :class:`PredictionFailed`
(the batch is then retried one image at a time, so only that image fails), or a prediction
whose error has no finite value. Every table has the metric ``failure`` per kind and degree:
the fraction of failed cases. A per-keypoint error that is not finite at some labelled keypoints
only (``inf``, or NaN where the ground truth is labelled) is a **joint failure**, reported as
the metric ``failure_joint``. What happens to the error of a failed case or joint is chosen
with ``on_failure``; neither is ever dropped silently.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ..cli.args import progress_enabled
from ..core.aim import Aim
from ..core.occlusion import Box, Occlusion, clip_box, empty_occlusion
from .cases import (
    DEFAULT_DEGREES,
    Case,
    KindSpec,
    Sample,
    aimed_samples,
    as_samples,
    case_seed,
    check_count,
    check_degrees,
    check_seed,
    check_shard,
    occlude_case,
    resolve_kinds,
)
from .metrics import (
    Normalize,
    check_thresholds,
    keypoint_distance,
    pck_hits,
    pck_name,
    sample_scale,
)
from .table import CaseResult, Row, Table, summarize

FAILURE_MODES = ("count", "penalty", "raise")
"""Values of ``on_failure``."""


class PredictionFailed(Exception):
    """A model's report that it has no prediction for an image (e.g. it detected no person).

    ``predict`` may raise it (for a batch, which is then retried one image at a time, or for a
    single image), or put an instance in its output in place of that image's prediction; the
    message is the reason. :func:`evaluate` also raises it with ``on_failure="raise"``, naming
    the case.
    """


def failure_reason(prediction: Any) -> str | None:
    """Why ``prediction`` is a failure (``None``, no finite value, a :class:`PredictionFailed`).

    Returns None for a prediction that is not a failure.
    """
    if prediction is None:
        return "the prediction is None"
    if isinstance(prediction, PredictionFailed):
        return str(prediction) or "PredictionFailed"
    try:
        values = np.asarray(prediction, dtype=np.float64)
    except (TypeError, ValueError):
        return None  # not numeric: the error function judges it
    if values.size and not np.isfinite(values).any():
        return "the prediction is all NaN" if np.isnan(values).all() else (
            "the prediction has no finite value")  # fmt: skip
    return None


def failure_penalty(on_failure: str, failure_error: float | None) -> float:
    """Check ``on_failure`` and ``failure_error``; return the penalty (NaN unless "penalty").

    Raises
    ------
    ValueError
        If ``on_failure`` is not one of :data:`FAILURE_MODES`, ``failure_error`` is not finite,
        or it is given without ``on_failure="penalty"``.
    TypeError
        If ``on_failure="penalty"`` comes without a number ``failure_error``.
    """
    if on_failure not in FAILURE_MODES:
        raise ValueError(
            f"on_failure must be one of {', '.join(FAILURE_MODES)}; got {on_failure!r}"
        )
    if on_failure == "penalty":
        if isinstance(failure_error, bool) or not isinstance(failure_error, int | float):
            raise TypeError(
                f'on_failure="penalty" needs failure_error=, a number; got {failure_error!r}'
            )
        if not math.isfinite(failure_error):
            raise ValueError(f"failure_error must be finite; got {failure_error}")
        return float(failure_error)
    if failure_error is not None:
        raise ValueError('failure_error applies only with on_failure="penalty"')
    return math.nan  # "count" leaves a failed value out; "raise" never uses it


def _takes_sample(fn: Callable[..., Any]) -> bool:
    """Whether ``fn`` accepts a third positional argument (the sample)."""
    try:
        inspect.signature(fn).bind(None, None, None)
    except TypeError:
        return False
    except ValueError:  # no signature (some builtins): assume the documented three arguments
        return True
    return True


def _per_value(name: str, value: Any) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim > 1:
        raise ValueError(
            f"{name} must return a number or a 1-D array (one per keypoint); got {v.shape}"
        )
    return v


def _failed_entries(value: np.ndarray, sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(expected, failed)``: where ``value`` should hold a number, and where it does not.

    A scalar is always expected. A per-keypoint entry is expected unless it is NaN at a keypoint
    the ground truth does not label (``sample.keypoints`` NaN there, or no keypoints given): an
    unlabelled keypoint has no error. ``inf`` is never "unlabelled". A failed entry is an
    expected one that is not finite.
    """
    expected = ~np.isnan(value)
    kp = sample.keypoints
    if value.ndim == 0:
        expected = np.ones((), dtype=bool)
    elif kp is not None and len(kp) == len(value):
        expected |= np.isfinite(kp[:, :2]).all(axis=1)
    return expected, expected & ~np.isfinite(value)


class _Stats:
    """Running collection of one (kind, degree)'s values per metric, tagged by sample."""

    def __init__(self) -> None:
        self.values: dict[str, list[tuple[int, np.ndarray]]] = {}

    def add(self, metric: str, sample: int, values: np.ndarray | float) -> None:
        v = np.atleast_1d(np.asarray(values, dtype=np.float64))
        v = v[np.isfinite(v)]
        if v.size:
            self.values.setdefault(metric, []).append((sample, v))


def _record(st: _Stats, metric: str, value: np.ndarray, i: int, sample: Sample, res: Occlusion):
    """Add one sample's metric value (scalar or per keypoint); return the sample-level value."""
    if value.ndim == 0:
        st.add(metric, i, value)
        return float(value)
    finite = np.isfinite(value)
    scalar = float(value[finite].mean()) if finite.any() else math.nan
    st.add(metric, i, scalar)
    if sample.keypoints is not None:
        if len(sample.keypoints) != len(value):
            raise ValueError(
                f"the {metric} function returned {len(value)} values per sample but the sample "
                f"has {len(sample.keypoints)} keypoints"
            )
        hidden = res.occluded(sample.keypoints)
        st.add(f"{metric}_occluded", i, value[hidden])
        st.add(f"{metric}_visible", i, value[~hidden])
    return scalar


def _call_predict(
    predict: Callable[..., Sequence[Any]],
    images: list[np.ndarray],
    boxes: list[Box],
    with_boxes: bool,
    unit: str = "image",
) -> list[tuple[Any, str | None]]:
    """Predict a batch; return ``(prediction, failure reason or None)`` per image.

    ``unit`` names what is predicted (``"image"``, ``"clip"``) in the messages.
    """
    try:
        out = predict(images, boxes) if with_boxes else predict(images)
    except PredictionFailed as e:
        if len(images) == 1:
            return [(None, str(e) or "predict raised PredictionFailed")]
        return [
            r
            for k in range(len(images))
            for r in _call_predict(predict, images[k : k + 1], boxes[k : k + 1], with_boxes, unit)
        ]
    try:
        n = len(out)
    except TypeError:
        raise TypeError(
            f"predict must return a sequence of predictions, one per {unit}; "
            f"got {type(out).__name__}"
        ) from None
    if n != len(images):
        raise ValueError(f"predict returned {n} predictions for {len(images)} {unit}s")
    preds = [out[k] for k in range(n)]
    return [(p, failure_reason(p)) for p in preds]


def _where(case: Case) -> str:
    rep = f", repeat {case.repeat}" if case.repeat else ""
    if case.requested == 0.0:
        return f"sample {case.sample} (unoccluded)"
    return f"sample {case.sample} (kind {case.kind!r}, requested degree {case.requested:g}{rep})"


def evaluate(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[Sample | Any],
    error: Callable[[Any, Sample], Any] | None = None,
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    change: Callable[..., Any] | bool = False,
    on_failure: str = "count",
    failure_error: float | None = None,
    normalize: Normalize = None,
    pck: float | Sequence[float] | None = None,
    per_joint: bool | Sequence[str] = False,
    repeats: int = 1,
    bootstrap: int = 1000,
    seed: int = 0,
    bank: Any = None,
    batch_size: int = 32,
    with_boxes: bool = False,
    progress: bool | None = None,
    desc: str = "robustness",
    shard: tuple[int, int] | str | None = None,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> Table:
    """Evaluate a model on the occluded test set; return a tidy :class:`Table`.

    Parameters
    ----------
    predict : callable
        ``predict(images) -> predictions``: ``images`` is a list of up to ``batch_size`` image
        arrays (the occluded samples, same dtype and shape as the sample images); it returns a
        sequence (list, array, tensor) with one prediction per image. The images are copies
        that ``predict`` may modify in place. With ``with_boxes``, it is called as
        ``predict(images, boxes)`` with the clipped integer person boxes. A prediction that is
        ``None``, without a finite value or a :class:`PredictionFailed`, or an image for which
        ``predict`` raises :class:`PredictionFailed`, is a **failure**.
    samples : sequence of Sample (or what :func:`as_sample` accepts)
    error : callable, optional
        ``error(prediction, sample) -> float or (K,) array``: the error of one prediction
        against the sample's ground truth (e.g. :func:`keypoint_error`, :func:`mpjpe`). A
        per-keypoint array is averaged for the sample's error (NaN at an unlabelled keypoint
        ignored) and, when the sample has ``keypoints``, also pooled into ``error_occluded``
        and ``error_visible`` according to the occlusion mask. An error with no finite value
        makes the case a failure; one that is not finite (inf, or NaN where the keypoint is
        labelled) at some keypoints is a joint failure of those, reported as
        ``failure_joint`` and handled as ``on_failure`` says. None for a model without ground
        truth (then give ``change``, to which the same rules apply).
    kinds, bank
        See :func:`resolve_kinds`. Default: the geometric kinds (and objects with a bank).
    degrees : float or iterable of float
        Requested degrees in [0, 1]. Default :data:`DEFAULT_DEGREES` (0 to 70 % in steps of 10).
    change : callable or bool
        Also measure how far each prediction moves from the sample's unoccluded prediction:
        ``change(prediction, clean_prediction, sample)`` (or ``change(prediction,
        clean_prediction)``) ``-> float or (K,) array``, split like ``error``. True uses
        :func:`keypoint_distance`. Not computed where either prediction failed. Default False.
    on_failure : {"count", "penalty", "raise"}
        ``"count"`` (default): failures are counted in the ``failure`` rows (failed keypoints
        in the ``failure_joint`` rows) and left out of the error and change, which average
        the other cases and keypoints (the table's notes say so). ``"penalty"``: a failure's
        error and change (and those of each of its labelled keypoints, and of each failed
        keypoint; PCK counts none of them correct) are ``failure_error``. ``"raise"``: raise
        :class:`PredictionFailed` at the first failed case or keypoint, naming it.
    failure_error : float, optional
        The penalty of ``on_failure="penalty"``, in the units of the table's error (after
        ``normalize``). Required with it, refused otherwise.
    normalize : {"height", "diagonal", "scale"}, callable or None
        Divide every error and change value by a per-sample length: the person box's height or
        diagonal (pixels, from ``sample.bbox``; the image without a box), ``sample.scale``, or
        ``normalize(sample)``. Default None (the error function's own units).
    pck : float or sequence of float, optional
        Also report PCK at these thresholds: metric ``pck@T`` is the fraction of a sample's
        labelled keypoints whose error is at most ``T`` times the reference length (the
        ``normalize`` length, or the box height without ``normalize``), averaged over samples,
        with ``pck@T_occluded`` / ``pck@T_visible`` pooled over keypoints. Needs a
        per-keypoint ``error`` in pixels (or normalised).
    per_joint : bool or sequence of str
        Also report every keypoint on its own: metrics ``error[NAME]`` (and ``pck@T[NAME]``),
        over the samples where it is labelled. True names joints by index (``error[0]``, ...);
        or give one name per keypoint.
    repeats : int
        Independent occluder layouts per sample, kind and degree (seeds
        ``case_seed(seed, sample, kind, repeat)``; repeat 0 is the layout without repeats).
        The unoccluded image is predicted once per sample. Default 1.
    bootstrap : int
        Resamples of the bootstrap interval of each row (0: no interval). Default 1000.
    seed : int
        Base seed of the test set (:func:`case_seed`); the same seed gives the same images.
    batch_size : int
        Images per ``predict`` call.
    with_boxes : bool
        Pass the boxes to ``predict`` too.
    progress : bool, optional
        Show a tqdm progress bar (on stderr). Default: when stderr is a terminal, as the
        command line does.
    desc : str
        The progress bar's label.
    shard : (int, int), "auto" or None
        Evaluate only shard ``i`` of ``n``, ``(i, n)`` with ``0 <= i < n``: the samples whose
        index is ``i`` modulo ``n``, each with all its kinds, degrees and repeats (so every
        shard has its share of every kind and degree), drawn exactly as a whole run draws them.
        ``"auto"`` takes ``i`` and ``n`` from an initialised ``torch.distributed`` (rank, world
        size), else from the ``RANK`` and ``WORLD_SIZE`` environment variables torchrun sets.
        The returned table summarises the shard alone and carries its values
        (:attr:`Table.shard`): :meth:`Table.merge` of all ``n`` shards (or of their files, see
        :func:`~occluders.robustness.write_shard`) equals the table of the whole run, to the
        last digit. Default None: every sample.
    aim : occluders.Aim, optional
        Centre the shapes on these joints of each sample's ``keypoints``
        (:class:`~occluders.Aim`), case seeds and the kinds' own random numbers unchanged.
        With ``per_joint``, the per-joint errors then show which joints the model depends
        on when the aimed ones are covered.
    joint_radius : float, optional
        With ``aim``: each case's degree is of the aimed joints' neighbourhood, discs of this
        radius in box heights (:meth:`~occluders.Aim.region`), so that ``degrees=(0, 0.3,
        0.9)`` covers the legs 0, 30 and 90%. Default: the degree of the box (or region).

    Returns
    -------
    Table
        Rows (kind, degree, metric, mean, std, count, samples, sem, ci_low, ci_high) for the
        metrics ``degree`` (achieved), ``failure``, ``failure_joint`` (for a per-keypoint
        error, with its ``_occluded``/``_visible`` splits), ``error`` and/or ``change``, their
        ``_occluded``/``_visible`` splits, and the PCK and per-joint metrics asked for (rows
        with no values are left out, e.g. occluded keypoints at degree 0); the per-case values
        in :attr:`Table.cases`; a warning in :attr:`Table.notes` when any case or keypoint
        failed.
        Degree 0 is the unoccluded image; it is predicted once per sample and reported under
        every kind.

    Raises
    ------
    ValueError
        If neither ``error`` nor ``change`` is given, an argument is out of range, or
        ``predict`` returns the wrong number of predictions.
    PredictionFailed
        With ``on_failure="raise"``, at the first failed prediction.
    """
    run = _check_arguments(
        predict, samples, error, kinds, degrees, change=change, on_failure=on_failure,
        failure_error=failure_error, normalize=normalize, pck=pck, per_joint=per_joint,
        repeats=repeats, bootstrap=bootstrap, seed=seed, bank=bank, batch_size=batch_size,
        with_boxes=with_boxes, shard=shard, aim=aim, joint_radius=joint_radius,
    )  # fmt: skip
    if progress is None:
        progress = progress_enabled(False)
    state = _State.start(len(run.samples))
    with tqdm(total=run.total, desc=desc, unit="img", disable=not progress) as bar:
        _predict_clean(run, state, bar)
        _predict_occluded(run, state, bar)
    return _tabulate(run, state)


# --- The steps of evaluate: check the arguments, predict and score, tabulate -----------------


@dataclass(frozen=True)
class _Run:
    """The checked arguments of one :func:`evaluate` call and what follows from them alone."""

    predict: Callable[..., Sequence[Any]]
    samples: list[Sample]
    error: Callable[[Any, Sample], Any] | None
    change: Callable[..., Any] | None
    change_takes_sample: bool
    resolved: list[tuple[str, Any]]
    degrees: tuple[float, ...]
    on_failure: str
    penalty: float
    normalize: Normalize
    thresholds: tuple[float, ...]
    pck_names: list[str]
    per_joint: bool | Sequence[str]
    joint_names: list[str] | None  # None: joints named by index
    scales: list[float]  # the normalize length of each sample (1 without normalize)
    references: list[float]  # the PCK reference length of each sample
    repeats: int
    bootstrap: int
    seed: int
    batch_size: int
    with_boxes: bool
    part: tuple[int, int] | None  # the shard (i, n), None for a whole run
    mine: list[int]  # the samples this run evaluates
    order: dict[str, float]  # metric -> sort key
    aim: Aim | None = None  # the joints the shapes are centred on

    @property
    def positive(self) -> list[float]:
        """The degrees that occlude (degree 0 is the unoccluded image, predicted once)."""
        return [d for d in self.degrees if d > 0]

    @property
    def total(self) -> int:
        """Images to predict: each sample unoccluded, then per kind, positive degree, repeat."""
        return len(self.mine) * (1 + len(self.resolved) * len(self.positive) * self.repeats)

    @property
    def judged(self) -> str:
        """The metric that judges a case: the error, else the change."""
        return "error" if self.error is not None else "change"

    @property
    def joints_reported(self) -> bool:
        return self.per_joint is not False and self.per_joint is not None


@dataclass
class _State:
    """What an evaluation accumulates as it predicts and scores."""

    stats: dict[tuple[str, float], _Stats]  # (kind, degree) -> values per metric
    cases: list[CaseResult]
    clean_stats: _Stats  # the degree-0 values, reported under every kind
    clean_pred: list[Any]  # the unoccluded prediction of each sample
    clean_failed: list[bool]  # whether it failed (then no change is measured)
    clean_values: dict[int, tuple[float, float, bool]]  # sample -> (error, change, failed)
    joints: list[str]  # the per-joint names, once the first value is seen
    joints_failed: int = 0  # non-finite keypoint values of the judging metric
    joints_expected: int = 0  # labelled keypoint values of the judging metric
    joint_cases: int = 0  # cases with a non-finite keypoint value
    case_failures: int = 0  # cases failed because the judging metric has no finite value

    @classmethod
    def start(cls, n: int) -> _State:
        return cls({}, [], _Stats(), [None] * n, [False] * n, {}, [])


def _check_arguments(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[Sample | Any],
    error: Callable[[Any, Sample], Any] | None,
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None,
    degrees: float | Iterable[float],
    *,
    change: Callable[..., Any] | bool,
    on_failure: str,
    failure_error: float | None,
    normalize: Normalize,
    pck: float | Sequence[float] | None,
    per_joint: bool | Sequence[str],
    repeats: int,
    bootstrap: int,
    seed: int,
    bank: Any,
    batch_size: int,
    with_boxes: bool,
    shard: tuple[int, int] | str | None,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> _Run:
    """Check :func:`evaluate`'s arguments (errors name them); return the run they describe."""
    if not callable(predict):
        raise TypeError(f"predict must be callable; got {type(predict).__name__}")
    change_fn, penalty, thresholds = check_measures(
        error, change, on_failure, failure_error, pck, per_joint
    )
    batch_size = check_count(batch_size, "batch_size")
    repeats = check_count(repeats, "repeats")
    check_bootstrap(bootstrap)
    checked = aimed_samples(as_samples(samples), aim, joint_radius)
    if not checked:
        raise ValueError("samples must not be empty")
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = check_seed(seed)
    part, mine = shard_samples(shard, len(checked))
    scales = [1.0 if normalize is None else sample_scale(normalize, s) for s in checked]
    references = scales if normalize is not None else [sample_scale("height", s) for s in checked]
    joint_names = joint_names_of(per_joint)
    pck_names = [pck_name(t) for t in thresholds]
    return _Run(
        predict=predict, samples=checked, error=error, change=change_fn,
        change_takes_sample=change_fn is not None and _takes_sample(change_fn),
        resolved=resolved, degrees=degrees, on_failure=on_failure, penalty=penalty,
        normalize=normalize, thresholds=thresholds, pck_names=pck_names, per_joint=per_joint,
        joint_names=joint_names, scales=scales, references=references, repeats=repeats,
        bootstrap=bootstrap, seed=seed, batch_size=batch_size, with_boxes=with_boxes, part=part,
        mine=mine, order=_metric_order(pck_names), aim=aim,
    )  # fmt: skip


def check_measures(
    error: Callable[..., Any] | None,
    change: Callable[..., Any] | bool,
    on_failure: str,
    failure_error: float | None,
    pck: float | Sequence[float] | None,
    per_joint: bool | Sequence[str],
) -> tuple[Callable[..., Any] | None, float, tuple[float, ...]]:
    """Check what an evaluation measures; return the change function, the penalty, the PCK.

    ``change=True`` is :func:`keypoint_distance`, False or None no change. The penalty is
    :func:`failure_penalty`'s; the PCK thresholds :func:`check_thresholds`'.

    Raises
    ------
    TypeError
        For an ``error`` or ``change`` that is not callable (or a bool).
    ValueError
        Without an error and a change, or for ``pck`` or ``per_joint`` without an error.
    """
    if error is not None and not callable(error):
        raise TypeError(f"error must be callable or None; got {type(error).__name__}")
    change_fn: Callable[..., Any] | None
    if change is True:
        change_fn = keypoint_distance
    elif change is False or change is None:
        change_fn = None
    elif callable(change):
        change_fn = change
    else:
        raise TypeError(f"change must be a callable or a bool; got {type(change).__name__}")
    if error is None and change_fn is None:
        raise ValueError("give an error function, change=True, or both")
    penalty = failure_penalty(on_failure, failure_error)
    thresholds = check_thresholds(pck)
    if thresholds and error is None:
        raise ValueError("pck needs an error function (per-keypoint distances)")
    if per_joint and error is None:
        raise ValueError("per_joint needs an error function")
    return change_fn, penalty, thresholds


def check_bootstrap(bootstrap: int) -> int:
    """Validate ``bootstrap``: a non-negative int (0: no intervals)."""
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise ValueError(f"bootstrap must be a non-negative int; got {bootstrap!r}")
    return bootstrap


def joint_names_of(per_joint: bool | Sequence[str]) -> list[str] | None:
    """Return ``per_joint``'s names, or None (no per-joint rows, or joints named by index)."""
    if per_joint is False or per_joint is None or per_joint is True:
        return None
    if isinstance(per_joint, str) or not isinstance(per_joint, Sequence):
        raise TypeError(f"per_joint must be a bool or a sequence of names; got {per_joint!r}")
    return [str(j) for j in per_joint]


def shard_samples(
    shard: tuple[int, int] | str | None, n: int
) -> tuple[tuple[int, int] | None, list[int]]:
    """Resolve ``shard=`` for ``n`` samples; return the shard ``(i, n)`` (or None) and its samples.

    Shard ``i`` of ``n`` has the samples whose index is ``i`` modulo ``n``.

    Raises
    ------
    TypeError, ValueError
        As :func:`~occluders.robustness.cases.check_shard`, or for a shard without samples.
    """
    part = None if shard is None else check_shard(shard)
    mine = list(range(n)) if part is None else list(range(part[0], n, part[1]))
    if not mine:
        assert part is not None  # a whole run has every sample, and there is at least one
        raise ValueError(
            f"shard {part[0]} of {part[1]} has no samples: there are only {n}; use at most "
            f"{n} shards"
        )
    return part, mine


def _metric_order(pck_names: Sequence[str]) -> dict[str, float]:
    """Sort keys of the pooled metrics: degree, failures, error, PCK, then the change."""
    order: dict[str, float] = {"degree": 0, "failure": 1}
    for suffix in ("", "_occluded", "_visible"):
        order["failure_joint" + suffix] = len(order)
    for base in ("error", *pck_names):
        for suffix in ("", "_occluded", "_visible"):
            order[base + suffix] = len(order)
    for suffix in ("", "_occluded", "_visible"):
        order["change" + suffix] = len(order) + 10**6
    return order


def _predict_clean(run: _Run, state: _State, bar: Any) -> None:
    """Predict and score the unoccluded samples: the degree-0 rows and the change's reference."""
    samples = run.samples
    boxes = [clip_box(s.bbox, s.image.shape) for s in samples]
    for start in range(0, len(run.mine), run.batch_size):
        idx = run.mine[start : start + run.batch_size]
        # Copies: a model may normalise its input in place; the samples must stay as given.
        out = _call_predict(
            run.predict, [samples[i].image.copy() for i in idx], [boxes[i] for i in idx],
            run.with_boxes,
        )  # fmt: skip
        for i, (pred, reason) in zip(idx, out, strict=True):
            state.clean_pred[i] = pred
            state.clean_failed[i] = reason is not None
        bar.update(len(idx))
        for i, (pred, reason) in zip(idx, out, strict=True):
            res = empty_occlusion(samples[i].image, boxes[i])
            case = Case(-1, i, "", 0.0, 0.0, 0, boxes[i])
            state.clean_values[i] = _score(run, state, case, pred, reason, res, state.clean_stats)
            state.clean_failed[i] = state.clean_values[i][2]  # also a clean error with no value


def _predict_occluded(run: _Run, state: _State, bar: Any) -> None:
    """Occlude, predict (in batches) and score every case; degree 0 reuses the clean scores."""
    batch: list[tuple[Case, Occlusion]] = []
    positive, n = run.positive, len(run.samples)
    for a, (label, occluder) in enumerate(run.resolved):
        if 0.0 in run.degrees:
            state.stats[(label, 0.0)] = state.clean_stats
            for i in run.mine:
                err, chg, failed = state.clean_values[i]
                s = case_seed(run.seed, i, label)
                state.cases.append(CaseResult(i, label, 0.0, 0.0, s, err, chg, failed))
        for t, requested in enumerate(positive):
            state.stats[(label, requested)] = _Stats()
            for i in run.mine:
                for r in range(run.repeats):
                    # The case's number in a whole run, whichever shard draws it.
                    index = ((a * len(positive) + t) * n + i) * run.repeats + r
                    batch.append(
                        occlude_case(occluder, run.samples[i], i, label, requested, run.seed,
                                     index, r, aim=run.aim)
                    )  # fmt: skip
                    if len(batch) == run.batch_size:
                        _predict_batch(run, state, batch, bar)
    if batch:
        _predict_batch(run, state, batch, bar)


def _predict_batch(run: _Run, state: _State, batch: list[tuple[Case, Occlusion]], bar: Any) -> None:
    """Predict and score a batch of occluded cases, then empty it."""
    out = _call_predict(
        run.predict, [r.image for _, r in batch], [c.box for c, _ in batch], run.with_boxes
    )
    for (case, res), (pred, reason) in zip(batch, out, strict=True):
        st = state.stats[(case.kind, case.requested)]
        err, chg, failed = _score(run, state, case, pred, reason, res, st)
        state.cases.append(
            CaseResult(case.sample, case.kind, case.requested, case.degree, case.seed, err, chg,
                       failed, case.repeat, case.drawn)
        )  # fmt: skip
    bar.update(len(batch))
    batch.clear()


def _score(
    run: _Run,
    state: _State,
    case: Case,
    pred: Any,
    reason: str | None,
    res: Occlusion,
    st: _Stats,
) -> tuple[float, float, bool]:
    """Measure one prediction, decide whether it failed, record its values in ``st``.

    Returns the case's ``(error, change, failed)``.
    """
    i = case.sample
    sample = run.samples[i]
    err = chg = math.nan
    try:
        measured_error = measured_change = None
        if reason is None and run.error is not None:
            value = _per_value("error", run.error(pred, sample)) / run.scales[i]
            measured_error = (value, *_failed_entries(value, sample))
        if reason is None and run.change is not None and not state.clean_failed[i]:
            clean = state.clean_pred[i]
            args = (pred, clean, sample) if run.change_takes_sample else (pred, clean)
            value = _per_value("change", run.change(*args)) / run.scales[i]
            measured_change = (value, *_failed_entries(value, sample))
        judge = measured_error if run.error is not None else measured_change
        if judge is not None and judge[2].any() and not np.isfinite(judge[0]).any():
            reason = f"the {run.judged} has no finite value"
            state.case_failures += 1
        failed = reason is not None
        st.add("degree", i, res.degree)
        st.add("failure", i, float(failed))
        if failed and run.on_failure == "raise":
            raise PredictionFailed(
                f"the prediction failed on {_where(case)}: {reason} (on_failure='raise'; use "
                "'count' or 'penalty' to report failures as results)"
            )
        penalised = run.on_failure == "penalty"
        if run.error is not None:
            if measured_error is not None and not failed:
                err = _score_error(run, state, st, case, measured_error, res)
            elif penalised:
                err = _record(st, "error", _penalty_value(sample, run.penalty), i, sample, res)
                if run.per_joint and sample.keypoints is not None:
                    _per_joint_values(run, state, st, "error", _penalty_value(sample, run.penalty),
                                      i)  # fmt: skip
                for name in run.pck_names:
                    _record(st, name, _penalty_value(sample, 0.0), i, sample, res)
        if run.change is not None:
            if measured_change is not None and not failed:
                value = _joint_failures(run, state, st, "change", case, measured_change, res)
                chg = _record(st, "change", value, i, sample, res)
            elif penalised:
                chg = _record(st, "change", _penalty_value(sample, run.penalty), i, sample, res)
    except PredictionFailed:
        raise
    except Exception as e:
        if hasattr(e, "add_note"):
            e.add_note(f"(while scoring the prediction on {_where(case)})")
        raise
    return err, chg, failed


def _score_error(
    run: _Run,
    state: _State,
    st: _Stats,
    case: Case,
    measured: tuple[np.ndarray, ...],
    res: Occlusion,
) -> float:
    """Record a measured error (its failed keypoints, per joint, PCK); return the sample's."""
    i = case.sample
    sample = run.samples[i]
    value = _joint_failures(run, state, st, "error", case, measured, res)
    err = _record(st, "error", value, i, sample, res)
    _per_joint_values(run, state, st, "error", value, i)
    if run.thresholds:
        if value.ndim != 1:
            raise ValueError("pck needs an error function that returns one value per keypoint")
        pixels = value * run.scales[i]
        for t, name in zip(run.thresholds, run.pck_names, strict=True):
            hit = pck_hits(pixels, run.references[i], t)
            if run.on_failure == "penalty":
                hit[measured[2]] = 0.0  # a failed keypoint is never correct
            _record(st, name, hit, i, sample, res)
            _per_joint_values(run, state, st, name, hit, i)
    return err


def _joint_failures(
    run: _Run,
    state: _State,
    st: _Stats,
    metric: str,
    case: Case,
    measured: tuple[np.ndarray, ...],
    res: Occlusion,
) -> np.ndarray:
    """Apply ``on_failure`` to the failed keypoints of a measured value; return the value."""
    value, expected, bad = measured
    i = case.sample
    if bad.any():
        if run.on_failure == "raise":
            raise PredictionFailed(
                f"the {metric} is not finite at keypoint(s) "
                f"{', '.join(map(str, np.flatnonzero(bad)))} on {_where(case)} "
                "(on_failure='raise'; use 'count' or 'penalty' to report them as results)"
            )
        value = np.where(bad, run.penalty, value)  # the penalty is NaN with "count": left out
    if metric == run.judged and value.ndim == 1:
        state.joints_failed += int(bad.sum())
        state.joints_expected += int(expected.sum())
        state.joint_cases += int(bad.any())
        failed_joint = np.where(expected, bad.astype(np.float64), np.nan)
        _record(st, "failure_joint", failed_joint, i, run.samples[i], res)
        if metric == "error":
            _per_joint_values(run, state, st, "failure_joint", failed_joint, i)
    return value


def _per_joint_values(
    run: _Run, state: _State, st: _Stats, metric: str, value: np.ndarray, i: int
) -> None:
    """Record each keypoint's value as the metric ``METRIC[joint]`` (with ``per_joint``)."""
    if not run.joints_reported:
        return
    if value.ndim != 1:
        raise ValueError("per_joint needs an error function that returns one value per joint")
    names = run.joint_names
    if names is None:
        names = [str(j) for j in range(len(value))]
    if len(names) != len(value):
        raise ValueError(
            f"per_joint names {len(names)} joints but the error has {len(value)} values"
        )
    if not state.joints:
        state.joints.extend(names)
    for name, v in zip(names, value, strict=True):
        st.add(f"{metric}[{name}]", i, v)


def _penalty_value(sample: Sample, fill: float) -> np.ndarray:
    """``fill`` for a sample-level value, or at each labelled keypoint (NaN elsewhere)."""
    if sample.keypoints is None:
        return np.asarray(fill)
    return np.where(np.isfinite(sample.keypoints[:, :2]).all(axis=1), fill, np.nan)


def _tabulate(run: _Run, state: _State) -> Table:
    """Turn the accumulated values into the table (with its shard's values for a shard)."""
    summary = RunSummary(
        labels=tuple(label for label, _ in run.resolved),
        degrees=run.degrees,
        bootstrap=run.bootstrap,
        order=run.order,
        joints=tuple(state.joints),
        on_failure=run.on_failure,
        penalty=run.penalty,
        measured=tuple(
            m for m, fn in (("error", run.error), ("change", run.change)) if fn is not None
        ),
    )
    values = {key: st.values for key, st in state.stats.items()}
    counts = Counts(
        samples=len(run.mine),
        clean_failed=sum(state.clean_failed[i] for i in run.mine),
        joints_failed=state.joints_failed,
        joints_expected=state.joints_expected,
        joint_cases=state.joint_cases,
        case_failures=state.case_failures,
    )
    table = assemble(summary, values, state.cases, counts)
    if run.part is None:
        return table
    from .shards import ShardPart, run_fingerprint

    fingerprint = run_fingerprint(
        run.samples, summary, seed=run.seed, repeats=run.repeats,
        kinds=[repr(k) for _, k in run.resolved], normalize=run.normalize, pck=run.thresholds,
        error=run.error, change=run.change, more={"aim": repr(run.aim)},
    )  # fmt: skip
    part = ShardPart(
        run.part[0], run.part[1], len(run.samples), fingerprint, summary, values, table.cases,
        counts,
    )  # fmt: skip
    return Table(table.rows, table.cases, table.notes, shard=part)


@dataclass(frozen=True)
class RunSummary:
    """What turns an evaluation's values into its table, besides the values themselves.

    Attributes
    ----------
    labels : tuple of str
        The kinds' labels, in the table's order.
    degrees : tuple of float
        The requested degrees, ascending.
    bootstrap : int
        Resamples of each row's interval.
    order : dict
        Sort key of each metric name (per-joint metrics sort by their base metric and joint).
    joints : tuple of str
        The per-joint names reported (empty without ``per_joint``).
    on_failure : str
        How failures were handled.
    penalty : float
        The failure penalty (NaN unless ``on_failure="penalty"``).
    measured : tuple of str
        ``"error"`` and/or ``"change"``: what was measured.
    clips : bool
        Whether the run is of clips (:func:`~occluders.robustness.evaluate_clips`): its table
        is then a :class:`~occluders.robustness.ClipTable`, with the clips' notes.
    """

    labels: tuple[str, ...]
    degrees: tuple[float, ...]
    bootstrap: int
    order: dict[str, float]
    joints: tuple[str, ...]
    on_failure: str
    penalty: float
    measured: tuple[str, ...]
    clips: bool = False

    def sort_key(self, metric: str) -> float:
        """Return where ``metric`` goes among a (kind, degree)'s rows."""
        key = self.order.get(metric)
        if key is not None:
            return key
        base, _, joint = metric.partition("[")
        joint = joint[:-1]
        if joint in self.joints:  # after every pooled metric, grouped by metric, then joint
            return (
                1000
                + self.order.get(base, 999)
                + (self.joints.index(joint) + 1) / (len(self.joints) + 2)
            )
        return float(len(self.order))


@dataclass(frozen=True)
class Counts:
    """Counts an evaluation's notes are made of (sums over shards for a merged table).

    The last five are of clips only (0 for images): frame values that are not finite (of
    ``(T,)`` errors), the labelled frames, the cases with such frames, the occluded clips
    whose shapes' scale jumped (:class:`~occluders.ClipWarning`) and the occluded clips.
    """

    samples: int
    clean_failed: int
    joints_failed: int
    joints_expected: int
    joint_cases: int
    case_failures: int
    frames_failed: int = 0
    frames_expected: int = 0
    frame_cases: int = 0
    jumps: int = 0
    occluded: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(*(a + b for a, b in zip(astuple(self), astuple(other), strict=True)))


def assemble(
    run: RunSummary,
    values: Mapping[tuple[str, float], Mapping[str, list[tuple[int, np.ndarray]]]],
    cases: Sequence[CaseResult],
    counts: Counts,
) -> Table:
    """Turn an evaluation's values into its :class:`Table`: rows, sorted cases and notes.

    ``values`` holds per kind and degree: metric -> ``(sample, values)``, in the order they
    were measured (the order the rows' statistics are computed in).
    """
    rows: list[Row] = []
    for label in run.labels:
        for d in run.degrees:
            by_metric = values[(label, d)]
            for metric in sorted(by_metric, key=run.sort_key):
                parts = by_metric[metric]
                v = np.concatenate([p for _, p in parts])
                c = np.concatenate([np.full(p.size, i) for i, p in parts])
                rows.append(summarize(label, d, metric, v, c, run.bootstrap))
    position = {label: k for k, label in enumerate(run.labels)}
    ordered = sorted(cases, key=lambda c: (position[c.kind], c.requested, c.sample, c.repeat))
    failed_count = counts.clean_failed + sum(c.failed for c in ordered if c.requested > 0)
    predicted = counts.samples + sum(1 for c in ordered if c.requested > 0)
    notes: tuple[str, ...] = ()
    judged = run.measured[0]
    on_failure, penalty = run.on_failure, run.penalty
    if failed_count == predicted:
        notes = (
            f"warning: every prediction failed ({failed_count} of {predicted}): there is no "
            "error to report (see the failure rows)",
        )
    elif failed_count:
        measured = " and ".join(run.measured)
        verb = "average" if " and " in measured else "averages"
        what = (
            f"the {measured} {verb} the other cases"
            if on_failure == "count"
            else f"each is given the {measured} {penalty:g}"
        )
        by_value = counts.case_failures
        why = f", {by_value} of them because the {judged} has no finite value" if by_value else ""
        notes = (
            f"warning: {failed_count} of {predicted} predictions failed "
            f"({failed_count / predicted:.1%}{why}; see the failure rows); {what} "
            f"(on_failure={on_failure!r})",
        )
    if counts.joints_failed:
        what = (
            f"left out of the {judged}"
            if on_failure == "count"
            else f"each is given the {judged} {penalty:g}"
        )
        bad, total, where = counts.joints_failed, counts.joints_expected, counts.joint_cases
        notes += (
            f"warning: {bad} of {total} keypoint {judged}s ({bad / total:.1%}) are not finite "
            f"(inf, or NaN at a labelled keypoint), in {where} cases that did not fail; they "
            f"are counted in the failure_joint rows and {what} (on_failure={on_failure!r})",
        )
    return Table(tuple(rows), tuple(ordered), notes)


__all__ = ["FAILURE_MODES", "PredictionFailed", "evaluate", "failure_penalty", "failure_reason"]
