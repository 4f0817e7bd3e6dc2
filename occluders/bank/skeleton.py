"""The skeletons of people banks, and the keypoints they store.

A people bank (see :mod:`occluders.bank`) stores, with each person segment, its keypoints as a
``(K, 3)`` array ``x, y, v`` in the segment's own pixel coordinates; ``bank.json`` records the
:class:`~occluders.Skeleton` they follow (:mod:`occluders.core.skeletons`, the one definition
aiming at joints reads too), so a bank of people is recognisable as one and a flip knows which
rows to swap.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..core.skeletons import SKELETONS, Skeleton

__all__ = ["Skeleton", "as_skeleton", "check_bank_keypoints"]


def as_skeleton(value: Skeleton | str | Mapping[str, Any], name: str = "skeleton") -> Skeleton:
    """Return ``value`` as a :class:`Skeleton`: one, a known name (``"coco"``) or its dict.

    Raises
    ------
    TypeError, ValueError
        Naming ``name``, for anything else.
    """
    if isinstance(value, Skeleton):
        return value
    if isinstance(value, str):
        try:
            return SKELETONS[value]
        except KeyError:
            raise ValueError(
                f"{name} {value!r} is not a known skeleton (known: {', '.join(SKELETONS)}); "
                "give its joints: {'name': ..., 'joints': [...], 'flip_pairs': [[i, j]]}"
            ) from None
    if isinstance(value, Mapping):
        try:
            return Skeleton.from_dict(value)
        except (TypeError, ValueError) as e:
            raise type(e)(f"{name}: {e}") from None
    raise TypeError(
        f"{name} must be a Skeleton, a skeleton name or a dict of name, joints and "
        f"flip_pairs; got {value!r}"[:300]
    )


def check_bank_keypoints(
    keypoints: Any, k: int, name: str = "keypoints", *, flat: bool = True
) -> np.ndarray:
    """Return COCO-style keypoints as a float64 ``(K, 3)`` array ``x, y, v``.

    ``keypoints`` is ``(K, 3)`` rows or, with ``flat``, COCO's flat list of ``3 * K`` numbers.
    ``v`` must be 0 (not labelled), 1 (labelled, not visible) or 2 (labelled and visible);
    ``x, y`` of a labelled keypoint must be finite; those of an unlabelled one become NaN.

    Raises
    ------
    TypeError, ValueError
        Naming ``name``, for any other value.
    """
    try:
        arr = np.asarray(keypoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be numbers x, y, v per keypoint; got {keypoints!r}"[:300]
        ) from None
    if flat and arr.ndim == 1 and arr.shape[0] == 3 * k:
        arr = arr.reshape(k, 3)
    if arr.shape != (k, 3):
        raise ValueError(
            f"{name} must hold {k} keypoints x, y, v ({'3 * K numbers or ' if flat else ''}"
            f"(K, 3) rows, K = {k}); got shape {arr.shape}"
        )
    v = arr[:, 2]
    if not np.isin(v, (0.0, 1.0, 2.0)).all():
        raise ValueError(f"{name}: visibility v must be 0, 1 or 2; got {sorted(set(v.tolist()))}")
    labelled = v > 0
    if not np.isfinite(arr[labelled, :2]).all():
        raise ValueError(f"{name}: a labelled keypoint (v > 0) needs finite x and y")
    out = arr.copy()
    out[~labelled, :2] = np.nan
    return out
