"""Skeletons: the names of a keypoint layout's joints, their groups, and their flip pairs.

One :class:`Skeleton` serves aiming at joints (:class:`~occluders.Aim` reads its names and
groups) and people banks (``bank.json`` records the skeleton of the stored keypoints, and a
left-right flip swaps its :attr:`~Skeleton.flip_pairs`). COCO-17 and Human3.6M-17 are built in
(:data:`SKELETONS`).

``left`` and ``right`` are the person's own sides, as both datasets label them (for a person
facing the camera, the left joints appear on the image's right).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

MAX_JOINTS = 1024
"""Most joints a skeleton may have."""

_NAME_RE = re.compile(r"[A-Za-z0-9_.:+-]{1,64}")
_SIDES = (("left", "right"), ("Left", "Right"), ("LEFT", "RIGHT"))


@dataclass(frozen=True, slots=True)
class Skeleton:
    """The names of a keypoint layout: one per joint, named groups, and the pairs a flip swaps.

    Attributes
    ----------
    name : str
        Short name (``"coco"``, ``"h36m"``; 1 to 64 letters, digits or ``_ . : + -``).
    joints : tuple of str
        The name of each joint, in keypoint order: ``joints[i]`` is row ``i`` of a (K, 2) or
        (K, 3) keypoint array (K distinct non-empty names).
    groups : mapping of str to tuple of int
        Named sets of joint indices (``"head"``, ``"left_leg"``, ``"all"``, ...), each sorted;
        none by default. Group and joint names are distinct.
    flip_pairs : tuple of (int, int)
        Row pairs ``(i, j)``, ``i < j``, that trade places when a person is mirrored left to
        right (the left and right eye, ...); each row is in at most one pair. None by default.

    Raises
    ------
    TypeError, ValueError
        For a field that breaks the rules above (the message names the field).
    """

    name: str
    joints: tuple[str, ...]
    groups: Mapping[str, tuple[int, ...]] = field(default_factory=dict, hash=False, kw_only=True)
    flip_pairs: tuple[tuple[int, int], ...] = field(default=(), kw_only=True)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.fullmatch(self.name):
            raise ValueError(
                f"skeleton name must be 1 to 64 letters, digits or _ . : + -; got {self.name!r}"
            )
        names = self.joints
        if isinstance(names, str) or not isinstance(names, Sequence):
            raise TypeError(f"skeleton joints must be a sequence of names; got {names!r}")
        names = tuple(names)
        if not 1 <= len(names) <= MAX_JOINTS:
            raise ValueError(f"a skeleton has 1 to {MAX_JOINTS} joints; got {len(names)}")
        if not all(isinstance(n, str) and 0 < len(n) <= 64 for n in names):
            raise ValueError(
                f"skeleton joints must be non-empty names of at most 64 characters; got {names!r}"
            )
        if len(set(names)) != len(names):
            raise ValueError(f"skeleton joints must be distinct; got {names!r}")
        object.__setattr__(self, "joints", names)
        if not isinstance(self.groups, Mapping):
            raise TypeError(f"skeleton groups must map names to joint indices; got {self.groups!r}")
        groups = {}
        for key, members in self.groups.items():
            rows = tuple(sorted({int(i) for i in members}))
            if not isinstance(key, str) or not rows or not (0 <= rows[0] and rows[-1] < len(names)):
                raise ValueError(
                    f"skeleton groups must map names to joint indices in [0, {len(names)}); "
                    f"got {key!r}: {members!r}"
                )
            groups[key] = rows
        if set(groups) & set(names):
            raise ValueError(
                f"skeleton {self.name!r}: joint and group names must be distinct; both have "
                f"{sorted(set(groups) & set(names))}"
            )
        object.__setattr__(self, "groups", MappingProxyType(groups))
        object.__setattr__(self, "flip_pairs", _check_pairs(self.flip_pairs, len(names)))

    def __reduce__(self) -> tuple[Any, ...]:
        # The groups' read-only view does not pickle: rebuild from a plain dict.
        return (_rebuild, (self.name, self.joints, dict(self.groups), self.flip_pairs))

    def __len__(self) -> int:
        return len(self.joints)

    def names(self) -> dict[str, tuple[int, ...]]:
        """Return every name the skeleton knows, groups first, each mapped to its indices."""
        return {**self.groups, **{name: (i,) for i, name in enumerate(self.joints)}}

    @property
    def flip_index(self) -> np.ndarray:
        """Row permutation of a flip: row ``r`` of a mirrored person is row ``flip_index[r]``.

        An int array of length K (a new one).
        """
        index = np.arange(len(self.joints))
        for i, j in self.flip_pairs:
            index[i], index[j] = j, i
        return index

    def as_dict(self) -> dict[str, Any]:
        """Return the skeleton as JSON-ready data (what a people bank's ``bank.json`` records)."""
        return {
            "name": self.name,
            "joints": list(self.joints),
            "groups": {k: list(v) for k, v in self.groups.items()},
            "flip_pairs": [list(p) for p in self.flip_pairs],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Skeleton:
        """Return the skeleton :meth:`as_dict` describes (``groups`` may be left out).

        Raises
        ------
        TypeError, ValueError
            If ``data`` is not such a mapping.
        """
        keys = {"name", "joints", "flip_pairs"}
        if not isinstance(data, Mapping) or not keys <= set(data) <= keys | {"groups"}:
            raise ValueError(
                "a skeleton must be an object with name, joints, flip_pairs and optionally "
                f"groups; got {data!r}"[:300]
            )
        return cls(
            data["name"], data["joints"], groups=data.get("groups", {}),
            flip_pairs=data["flip_pairs"],
        )  # fmt: skip

    @classmethod
    def from_names(cls, name: str, joints: Sequence[str]) -> Skeleton:
        """Return a skeleton whose flip pairs are the names that differ only by left/right.

        ``left_eye`` pairs with ``right_eye``, ``LeftHand`` with ``RightHand``; COCO's 17
        names under the name ``"coco"`` give :data:`COCO` (with its groups).
        """
        names = tuple(joints)
        for known in (COCO, H36M):
            if name == known.name and names == known.joints:
                return known
        row = {n: i for i, n in enumerate(names)}
        pairs = []
        for i, n in enumerate(names):
            for left, right in _SIDES:
                if left in n:
                    j = row.get(n.replace(left, right, 1))
                    if j is not None and j != i:
                        pairs.append((i, j))
                        break
        return cls(name, names, flip_pairs=tuple(pairs))


def _rebuild(
    name: str,
    joints: tuple[str, ...],
    groups: dict[str, tuple[int, ...]],
    flip_pairs: tuple[tuple[int, int], ...],
) -> Skeleton:
    return Skeleton(name, joints, groups=groups, flip_pairs=flip_pairs)


def _check_pairs(pairs: Any, k: int) -> tuple[tuple[int, int], ...]:
    if isinstance(pairs, str) or not isinstance(pairs, Sequence):
        raise TypeError(f"skeleton flip_pairs must be a sequence of (i, j); got {pairs!r}")
    out: list[tuple[int, int]] = []
    seen: set[int] = set()
    for pair in pairs:
        if (
            isinstance(pair, str)
            or not isinstance(pair, Sequence)
            or len(pair) != 2
            or not all(type(v) is int or isinstance(v, np.integer) for v in pair)
        ):
            raise TypeError(f"skeleton flip_pairs must hold pairs of ints; got {pair!r}")
        i, j = sorted((int(pair[0]), int(pair[1])))
        if not (0 <= i < j < k) or i in seen or j in seen:
            raise ValueError(
                f"skeleton flip_pairs must pair distinct rows in [0, {k}), each row at most "
                f"once; got {tuple(pairs)!r}"
            )
        seen.update((i, j))
        out.append((i, j))
    return tuple(sorted(out))


def _sides(left: tuple[int, ...], right: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(sorted(left + right))


_COCO_LEFT_ARM, _COCO_RIGHT_ARM = (5, 7, 9), (6, 8, 10)
_COCO_LEFT_LEG, _COCO_RIGHT_LEG = (11, 13, 15), (12, 14, 16)

_COCO_JOINTS = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip

COCO = Skeleton(
    "coco",
    _COCO_JOINTS,
    groups={
        "head": (0, 1, 2, 3, 4),
        "torso": (5, 6, 11, 12),
        "arms": _sides(_COCO_LEFT_ARM, _COCO_RIGHT_ARM),
        "left_arm": _COCO_LEFT_ARM,
        "right_arm": _COCO_RIGHT_ARM,
        "legs": _sides(_COCO_LEFT_LEG, _COCO_RIGHT_LEG),
        "left_leg": _COCO_LEFT_LEG,
        "right_leg": _COCO_RIGHT_LEG,
        "all": tuple(range(17)),
    },
    flip_pairs=((1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16)),
)
"""COCO's 17 body keypoints. The arms run from the shoulder to the wrist, the legs from the hip
to the ankle; the torso is the shoulders and hips."""

_H36M_LEFT_ARM, _H36M_RIGHT_ARM = (11, 12, 13), (14, 15, 16)
_H36M_LEFT_LEG, _H36M_RIGHT_LEG = (4, 5, 6), (1, 2, 3)

_H36M_JOINTS = (
    "pelvis", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle",
    "spine", "thorax", "neck", "head_top", "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)  # fmt: skip

H36M = Skeleton(
    "h36m",
    _H36M_JOINTS,
    groups={
        "head": (9, 10),
        "torso": (0, 1, 4, 7, 8, 11, 14),
        "arms": _sides(_H36M_LEFT_ARM, _H36M_RIGHT_ARM),
        "left_arm": _H36M_LEFT_ARM,
        "right_arm": _H36M_RIGHT_ARM,
        "legs": _sides(_H36M_LEFT_LEG, _H36M_RIGHT_LEG),
        "left_leg": _H36M_LEFT_LEG,
        "right_leg": _H36M_RIGHT_LEG,
        "all": tuple(range(17)),
    },
    flip_pairs=((1, 4), (2, 5), (3, 6), (11, 14), (12, 15), (13, 16)),
)
"""Human3.6M's 17 joints in the order most 3D pose code uses (pelvis first; joint 9 is the
neck, also called the nose, and 10 the top of the head). The torso is the pelvis, hips, spine,
thorax and shoulders."""

SKELETONS: Mapping[str, Skeleton] = MappingProxyType({"coco": COCO, "h36m": H36M})
"""The built-in skeletons by name: ``"coco"`` (:data:`COCO`) and ``"h36m"`` (:data:`H36M`)."""
