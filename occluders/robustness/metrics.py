"""Built-in error measures and the scales that normalise them.

* :func:`keypoint_error`: per-keypoint pixel distance to the sample's 2D keypoints.
* :func:`mpjpe`: per-joint Euclidean distance to 3D joints in ``sample.target`` (MPJPE is
  its mean), optionally root-aligned.
* :func:`keypoint_distance`: the default prediction change, prediction against prediction.
* :func:`sample_scale`: the length a ``normalize=`` reference gives a sample (box height, box
  diagonal, or the sample's own ``scale``), by which errors are divided.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .cases import Sample, sample_box

NORMALIZERS = ("height", "diagonal", "scale")
"""Names accepted by ``normalize=``: the person box's height, its diagonal (both in pixels,
from ``sample.bbox``; without one, the bounding box of ``sample.region``, else the whole
image), or ``sample.scale``."""

Normalize = str | Callable[[Sample], float] | None


def keypoint_distance(a: Any, b: Any) -> np.ndarray:
    """Euclidean distance between two array predictions along their last axis.

    For keypoint predictions of shape (K, D) this is the per-keypoint distance (K,); for a flat
    vector (D,) it is one number. The default prediction-change measure of ``evaluate``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"predictions to compare differ in shape: {a.shape} and {b.shape}")
    return np.linalg.norm(a - b, axis=-1)


def keypoint_error(prediction: Any, sample: Sample) -> np.ndarray:
    """Per-keypoint pixel distance between predicted and true ``x, y`` (NaN where unlabelled).

    ``prediction`` is a (K, 2+) array of pixel positions (further columns ignored);
    ``sample.keypoints`` the (K, 2+) ground truth.
    """
    true = sample.keypoints
    if true is None:
        raise ValueError("keypoint_error needs samples with keypoints")
    pred = np.asarray(prediction, dtype=np.float64)
    if pred.ndim != 2 or pred.shape[0] != len(true) or pred.shape[1] < 2:
        raise ValueError(
            f"keypoint_error needs predictions of shape ({len(true)}, 2+); got {pred.shape}"
        )
    return np.linalg.norm(pred[:, :2] - np.asarray(true, np.float64)[:, :2], axis=-1)


def mpjpe(prediction: Any, sample: Sample, root: int | None = None) -> np.ndarray:
    """Per-joint Euclidean distance between predicted and true joints (MPJPE is the mean).

    Parameters
    ----------
    prediction : array-like
        (J, D) predicted joints, e.g. 3D camera coordinates in mm.
    sample : Sample
        ``sample.target`` holds the (J, D) true joints in the same units.
    root : int, optional
        Align both skeletons at this joint first (protocol #1 of Human3.6M uses the pelvis).
        Use ``functools.partial(mpjpe, root=0)`` as an ``error`` function.

    Returns
    -------
    numpy.ndarray
        (J,) distances in the units of the joints.
    """
    pred = np.asarray(prediction, dtype=np.float64)
    true = np.asarray(sample.target, dtype=np.float64)
    if pred.shape != true.shape or pred.ndim != 2:
        raise ValueError(
            f"mpjpe needs a (J, D) prediction shaped like sample.target {true.shape}; "
            f"got {pred.shape}"
        )
    if root is not None:
        pred = pred - pred[root]
        true = true - true[root]
    return np.linalg.norm(pred - true, axis=-1)


def sample_scale(normalize: Normalize, sample: Sample) -> float:
    """Return the length (pixels) that ``normalize`` assigns to ``sample``.

    Raises
    ------
    ValueError
        For an unknown name, a sample without ``scale`` for ``"scale"``, or a length that is
        not positive and finite.
    TypeError
        If ``normalize`` is neither a name nor a callable.
    """
    if callable(normalize):
        value = normalize(sample)
    elif normalize in ("height", "diagonal"):
        # The bbox as given; without one, the region's box, or the whole image.
        x0, y0, x1, y1 = sample_box(sample) if sample.bbox is None else sample.bbox
        height, width = float(y1) - float(y0), float(x1) - float(x0)
        value = height if normalize == "height" else math.hypot(height, width)
    elif normalize == "scale":
        if sample.scale is None:
            raise ValueError('normalize="scale" needs a scale in every sample (Sample(scale=...))')
        value = sample.scale
    elif isinstance(normalize, str):
        raise ValueError(f"normalize must be one of {', '.join(NORMALIZERS)} or a callable; "
                         f"got {normalize!r}")  # fmt: skip
    else:
        raise TypeError(
            f"normalize must be None, a name ({', '.join(NORMALIZERS)}) or a callable; "
            f"got {type(normalize).__name__}"
        )
    return check_length(value)


def check_length(value: Any) -> float:
    """Return a normalising length (``normalize=``, a sample's ``scale``) as a float.

    Raises
    ------
    TypeError
        If ``value`` is not a number.
    ValueError
        If it is not positive and finite.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"a normalising scale must be a number; got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"a normalising scale must be positive and finite; got {value}")
    return value


def pck_hits(error: np.ndarray, reference: Any, threshold: float) -> np.ndarray:
    """Return PCK's hits: 1 where ``error / reference <= threshold``, 0 where above, NaN elsewhere.

    ``error`` (in pixels, or in the units of ``reference``) and ``reference`` (the PCK
    reference length, e.g. the box height) broadcast against each other; an entry whose ratio
    is not finite (an unlabelled keypoint) is NaN, counted neither way.
    """
    ratio = error / reference
    return np.where(np.isfinite(ratio), (ratio <= threshold).astype(np.float64), np.nan)


def check_thresholds(pck: float | Any) -> tuple[float, ...]:
    """Validate PCK thresholds (positive numbers); return them sorted, without duplicates."""
    if pck is None:
        return ()
    values = [pck] if isinstance(pck, int | float) else list(pck)
    out = []
    for t in values:
        if isinstance(t, bool) or not isinstance(t, int | float) or not (0 < t < math.inf):
            raise ValueError(f"pck thresholds must be positive numbers; got {t!r}")
        out.append(float(t))
    return tuple(sorted(set(out)))


def pck_name(threshold: float) -> str:
    """Return the metric name of PCK at ``threshold``: ``"pck@0.1"``."""
    return f"pck@{threshold:g}"


__all__ = [
    "NORMALIZERS",
    "check_length",
    "check_thresholds",
    "keypoint_distance",
    "keypoint_error",
    "mpjpe",
    "pck_hits",
    "pck_name",
    "sample_scale",
]
