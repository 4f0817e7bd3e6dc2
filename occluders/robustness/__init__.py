"""Robustness evaluation: how a model's error and failures grow with the degree of occlusion.

The toolkit runs any ``predict(images) -> predictions`` callable over a seeded, reproducible
occluded test set (every sample, occluder kind, requested degree and repeat) and reports a tidy
table per kind and degree, as in Figs. 4 and 5 of Sárándi et al. (2018): the error, the failure
rate (predictions that are ``None``, all NaN, or reported with :class:`PredictionFailed`),
PCK, per-joint errors, and each mean's standard error and bootstrap 95 % interval.

Modules:

* :mod:`~occluders.robustness.cases`: :class:`Sample`, kinds, seeds and the on-the-fly
  :func:`occluded_test_set`;
* :mod:`~occluders.robustness.test_set`: :func:`write_test_set` and :func:`read_manifest`;
* :mod:`~occluders.robustness.evaluate`: :func:`evaluate`;
* :mod:`~occluders.robustness.clips`: :func:`evaluate_clips`, :class:`ClipSample`,
  :class:`Window` (clip models, occluders that move through the clips, recovery);
* :mod:`~occluders.robustness.metrics`: :func:`keypoint_error`, :func:`mpjpe`, normalisation;
* :mod:`~occluders.robustness.table`: :class:`Table`, :class:`Row`, :func:`transfer_matrix`;
* :mod:`~occluders.robustness.plots`: the figures (matplotlib, the ``plot`` extra);
* :mod:`~occluders.cli.robustness`: the ``occluders robustness`` command.
"""

from __future__ import annotations

from .cases import (
    DEFAULT_DEGREES,
    GEOMETRIC_KINDS,
    MIXTURE_KINDS,
    Case,
    KindSpec,
    Sample,
    as_sample,
    case_seed,
    check_degrees,
    occluded_test_set,
    resolve_kinds,
)
from .clips import (
    CLIP_SAMPLE_KEYS,
    DEFAULT_MOTIONS,
    PHASES,
    RECOVERY_METRICS,
    ClipSample,
    ClipTable,
    Window,
    as_clip_sample,
    clip_keypoint_error,
    clip_label,
    clip_mpjpe,
    clip_scales,
    evaluate_clips,
    schedule_factors,
    split_label,
)
from .evaluate import FAILURE_MODES, PredictionFailed, evaluate, failure_reason
from .metrics import NORMALIZERS, keypoint_distance, keypoint_error, mpjpe, sample_scale
from .scores import SCORE_COLUMNS, Score, format_scores, scores_to_csv
from .sensitivity import (
    SENSITIVITY_KINDS,
    SensitivityCost,
    SensitivityMap,
    sensitivity,
    sensitivity_cost,
    sliding_occlusions,
)
from .sensitivity_plots import plot_sensitivity, plot_sensitivity_joints
from .shards import ShardPart, read_shard, write_shard
from .table import (
    CASE_COLUMNS,
    FAILURE_METRICS,
    METRICS,
    ROW_COLUMNS,
    CaseResult,
    Matrix,
    Row,
    Table,
    metric_bounds,
    transfer_matrix,
)
from .test_set import (
    MANIFEST,
    MANIFEST_COLUMNS,
    TEST_SET_INFO,
    ManifestEntry,
    read_manifest,
    write_test_set,
)

__all__ = [
    "CASE_COLUMNS",
    "CLIP_SAMPLE_KEYS",
    "DEFAULT_DEGREES",
    "DEFAULT_MOTIONS",
    "FAILURE_METRICS",
    "FAILURE_MODES",
    "GEOMETRIC_KINDS",
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "METRICS",
    "MIXTURE_KINDS",
    "NORMALIZERS",
    "PHASES",
    "RECOVERY_METRICS",
    "ROW_COLUMNS",
    "SCORE_COLUMNS",
    "SENSITIVITY_KINDS",
    "TEST_SET_INFO",
    "Case",
    "CaseResult",
    "ClipSample",
    "ClipTable",
    "KindSpec",
    "ManifestEntry",
    "Matrix",
    "PredictionFailed",
    "Row",
    "Sample",
    "Score",
    "SensitivityCost",
    "SensitivityMap",
    "ShardPart",
    "Table",
    "Window",
    "as_clip_sample",
    "as_sample",
    "case_seed",
    "check_degrees",
    "clip_keypoint_error",
    "clip_label",
    "clip_mpjpe",
    "clip_scales",
    "evaluate",
    "evaluate_clips",
    "failure_reason",
    "format_scores",
    "keypoint_distance",
    "keypoint_error",
    "metric_bounds",
    "mpjpe",
    "occluded_test_set",
    "plot_sensitivity",
    "plot_sensitivity_joints",
    "read_manifest",
    "read_shard",
    "resolve_kinds",
    "sample_scale",
    "schedule_factors",
    "scores_to_csv",
    "sensitivity",
    "sensitivity_cost",
    "sliding_occlusions",
    "split_label",
    "transfer_matrix",
    "write_shard",
    "write_test_set",
]
