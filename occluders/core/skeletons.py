"""Built-in skeletons: the names of the joints of COCO-17 and Human3.6M-17, and their groups.

``left`` and ``right`` are the person's own sides, as both datasets label them (for a person
facing the camera, the left joints appear on the image's right).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType


@dataclass(frozen=True, slots=True)
class Skeleton:
    """The names of a keypoint layout: one per joint (by index), and named groups of joints.

    Attributes
    ----------
    name : str
        Short name of the skeleton (``"coco"``, ``"h36m"``).
    joints : tuple of str
        The name of each joint, in keypoint order: ``joints[i]`` is row ``i`` of a (K, 2) or
        (K, 3) keypoint array.
    groups : mapping of str to tuple of int
        Named sets of joint indices (``"head"``, ``"left_leg"``, ``"all"``, ...), each sorted.
    """

    name: str
    joints: tuple[str, ...]
    groups: Mapping[str, tuple[int, ...]]

    def __post_init__(self) -> None:
        clash = sorted(set(self.joints) & set(self.groups))
        if clash or len(set(self.joints)) != len(self.joints):
            raise ValueError(f"skeleton {self.name!r}: joint and group names must be unique")
        frozen = {k: tuple(sorted(set(v))) for k, v in self.groups.items()}
        object.__setattr__(self, "groups", MappingProxyType(frozen))

    def names(self) -> dict[str, tuple[int, ...]]:
        """Return every name the skeleton knows, groups first, each mapped to its indices."""
        return {**self.groups, **{name: (i,) for i, name in enumerate(self.joints)}}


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
    {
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
    {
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
)
"""Human3.6M's 17 joints in the order most 3D pose code uses (pelvis first; joint 9 is the
neck, also called the nose, and 10 the top of the head). The torso is the pelvis, hips, spine,
thorax and shoulders."""

SKELETONS: Mapping[str, Skeleton] = MappingProxyType({"coco": COCO, "h36m": H36M})
"""The built-in skeletons by name: ``"coco"`` (:data:`COCO`) and ``"h36m"`` (:data:`H36M`)."""
