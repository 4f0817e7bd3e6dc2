"""The 17-joint Human3.6M skeleton used for training and evaluation.

Human3.6M's motion capture has 32 joints; the standard protocol keeps 17 of them (the others
are static or duplicate markers). The order here is the widely used one with the pelvis first
(VideoPose3D, Integral regression): :data:`ROOT` is 0.
"""

from __future__ import annotations

import numpy as np

H36M_SUBSET = (0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27)
"""Indices of the 17 joints into the 32-joint Human3.6M mocap skeleton, pelvis first."""

JOINT_NAMES = (
    "pelvis", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "spine", "thorax",
    "neck", "head", "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist",
)  # fmt: skip
"""Names of the 17 joints, in :data:`H36M_SUBSET` order (mocap joints 13, 14, 15 are called
thorax, neck and head here; other code bases shift these names by one)."""

N_JOINTS = len(H36M_SUBSET)
ROOT = 0
"""Index of the root joint (pelvis) in the 17-joint order."""

FLIP_PAIRS = ((1, 4), (2, 5), (3, 6), (11, 14), (12, 15), (13, 16))
"""Left/right joint pairs, swapped by a horizontal flip."""

BONES = (
    (0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6), (0, 7), (7, 8), (8, 9), (9, 10),
    (8, 11), (11, 12), (12, 13), (8, 14), (14, 15), (15, 16),
)  # fmt: skip
"""Parent-child pairs of the 17-joint skeleton (for drawing)."""


def flip_permutation() -> np.ndarray:
    """Return the joint permutation of a horizontal flip: ``joints[perm]`` swaps left and right."""
    perm = np.arange(N_JOINTS)
    for a, b in FLIP_PAIRS:
        perm[a], perm[b] = b, a
    return perm


def select_joints(poses32: np.ndarray) -> np.ndarray:
    """Return the 17 evaluated joints of ``(..., 32, 3)`` mocap poses, as ``(..., 17, 3)``."""
    poses32 = np.asarray(poses32)
    if poses32.shape[-2:] != (32, 3):
        raise ValueError(f"poses must have shape (..., 32, 3); got {poses32.shape}")
    return poses32[..., H36M_SUBSET, :]
