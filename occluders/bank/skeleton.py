"""Skeletons of people banks: the keypoints' names, and which ones a left-right flip swaps.

A people bank (see :mod:`occluders.bank`) stores, with each person segment, its keypoints as a
``(K, 3)`` array ``x, y, v`` in the segment's own pixel coordinates; ``bank.json`` records the
:class:`Skeleton` they follow, so a bank of people is recognisable as one and a flip knows which
rows to swap.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_KEYPOINTS = 1024
"""Most keypoints a skeleton may have."""

_NAME_RE = re.compile(r"[A-Za-z0-9_.:+-]{1,64}")
_SIDES = (("left", "right"), ("Left", "Right"), ("LEFT", "RIGHT"))


@dataclass(frozen=True, slots=True)
class Skeleton:
    """The keypoints of a people bank: their names, and the pairs a left-right flip swaps.

    Attributes
    ----------
    name : str
        Short name, e.g. ``"coco17"`` (1 to 64 letters, digits or ``_ . : + -``).
    keypoints : tuple of str
        The keypoint names, in row order (K of them, distinct, non-empty).
    flip_pairs : tuple of (int, int)
        Row pairs ``(i, j)``, ``i < j``, that trade places when a person is mirrored left to
        right (left and right eye, ...); each row is in at most one pair.

    Raises
    ------
    TypeError, ValueError
        For a name, keypoint list or pair list that breaks the rules above (the message names
        the field).
    """

    name: str
    keypoints: tuple[str, ...]
    flip_pairs: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.fullmatch(self.name):
            raise ValueError(
                f"skeleton name must be 1 to 64 letters, digits or _ . : + -; got {self.name!r}"
            )
        names = self.keypoints
        if isinstance(names, str) or not isinstance(names, Sequence):
            raise TypeError(f"skeleton keypoints must be a sequence of names; got {names!r}")
        names = tuple(names)
        if not 1 <= len(names) <= MAX_KEYPOINTS:
            raise ValueError(f"a skeleton has 1 to {MAX_KEYPOINTS} keypoints; got {len(names)}")
        if not all(isinstance(n, str) and 0 < len(n) <= 64 for n in names):
            raise ValueError(
                "skeleton keypoints must be non-empty names of at most 64 characters; "
                f"got {names!r}"
            )
        if len(set(names)) != len(names):
            raise ValueError(f"skeleton keypoints must be distinct; got {names!r}")
        object.__setattr__(self, "keypoints", names)
        pairs = self.flip_pairs
        if isinstance(pairs, str) or not isinstance(pairs, Sequence):
            raise TypeError(f"skeleton flip_pairs must be a sequence of (i, j); got {pairs!r}")
        out: list[tuple[int, int]] = []
        seen: set[int] = set()
        for pair in pairs:
            if (
                isinstance(pair, str)
                or not isinstance(pair, Sequence)
                or len(pair) != 2
                or not all(type(k) is int or isinstance(k, np.integer) for k in pair)
            ):
                raise TypeError(f"skeleton flip_pairs must hold pairs of ints; got {pair!r}")
            i, j = sorted((int(pair[0]), int(pair[1])))
            if not (0 <= i < j < len(names)) or i in seen or j in seen:
                raise ValueError(
                    f"skeleton flip_pairs must pair distinct rows in [0, {len(names)}), each "
                    f"row at most once; got {tuple(pairs)!r}"
                )
            seen.update((i, j))
            out.append((i, j))
        object.__setattr__(self, "flip_pairs", tuple(sorted(out)))

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def flip_index(self) -> np.ndarray:
        """Row permutation of a flip: row ``r`` of a mirrored person is row ``flip_index[r]``.

        An int array of length K (a new one).
        """
        index = np.arange(len(self.keypoints))
        for i, j in self.flip_pairs:
            index[i], index[j] = j, i
        return index

    def as_dict(self) -> dict[str, Any]:
        """Return the skeleton as JSON-ready data (what ``bank.json`` records)."""
        return {
            "name": self.name,
            "keypoints": list(self.keypoints),
            "flip_pairs": [list(p) for p in self.flip_pairs],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Skeleton:
        """Return the skeleton :meth:`as_dict` describes.

        Raises
        ------
        TypeError, ValueError
            If ``data`` is not such a mapping.
        """
        if not isinstance(data, Mapping) or set(data) != {"name", "keypoints", "flip_pairs"}:
            raise ValueError(
                "a skeleton must be an object with exactly name, keypoints and flip_pairs; "
                f"got {data!r}"[:300]
            )
        return cls(data["name"], data["keypoints"], data["flip_pairs"])

    @classmethod
    def from_names(cls, name: str, keypoints: Sequence[str]) -> Skeleton:
        """Return a skeleton whose flip pairs are the names that differ only by left/right.

        ``left_eye`` pairs with ``right_eye``, ``LeftHand`` with ``RightHand``; COCO's 17
        names give :data:`COCO17`.
        """
        names = tuple(keypoints)
        if name == COCO17.name and names == COCO17.keypoints:
            return COCO17
        row = {n: i for i, n in enumerate(names)}
        pairs = []
        for i, n in enumerate(names):
            for left, right in _SIDES:
                if left in n:
                    j = row.get(n.replace(left, right, 1))
                    if j is not None and j != i:
                        pairs.append((i, j))
                        break
        return cls(name, names, tuple(pairs))


COCO17 = Skeleton(
    "coco17",
    (
        "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
        "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
        "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    ),
    ((1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16)),
)  # fmt: skip
"""COCO's 17 person keypoints, in COCO's order, with its flip pairs."""

SKELETONS = {COCO17.name: COCO17}
"""The skeletons known by name (what a keypoints file may name instead of listing one)."""


def as_skeleton(value: Skeleton | str | Mapping[str, Any], name: str = "skeleton") -> Skeleton:
    """Return ``value`` as a :class:`Skeleton`: one, a known name (``"coco17"``) or its dict.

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
                "give its keypoints: {'name': ..., 'keypoints': [...], 'flip_pairs': [[i, j]]}"
            ) from None
    if isinstance(value, Mapping):
        try:
            return Skeleton.from_dict(value)
        except (TypeError, ValueError) as e:
            raise type(e)(f"{name}: {e}") from None
    raise TypeError(
        f"{name} must be a Skeleton, a skeleton name or a dict of name, keypoints and "
        f"flip_pairs; got {value!r}"[:300]
    )


def check_keypoints(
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
