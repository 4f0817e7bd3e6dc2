"""A 17-joint human skeleton in the Human3.6M layout, random plausible poses, and a pinhole camera.

Joint order is the common Human3.6M 17-joint order (VideoPose3D, Integral, 3DMPPE), pelvis first:

====  =========  ====  ==========  ====  ==========
  0   pelvis       6   l_ankle      12   l_elbow
  1   r_hip        7   spine        13   l_wrist
  2   r_knee       8   thorax       14   r_shoulder
  3   r_ankle      9   neck_nose    15   r_elbow
  4   l_hip       10   head_top     16   r_wrist
  5   l_knee      11   l_shoulder
====  =========  ====  ==========  ====  ==========

Units: millimetres for 3D, pixels for 2D. Camera coordinates: x right, y down, z forward (into
the scene). Pixel coordinates are continuous with pixel ``(col, row)`` covering
``[col, col + 1) x [row, row + 1)``, the library's convention; so a point at ``(u, v)`` lies in
pixel ``(floor(u), floor(v))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

JOINT_NAMES = (
    "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "thorax",
    "neck_nose", "head_top", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
)  # fmt: skip
PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
ROOT = 0
N_JOINTS = 17
FLIP_PAIRS = ((1, 4), (2, 5), (3, 6), (11, 14), (12, 15), (13, 16))
"""Left/right joint pairs."""

# Mean Human3.6M bone lengths (mm), rounded.
_HIP, _THIGH, _SHIN = 133.0, 454.0, 451.0
_LUMBAR, _CHEST, _NECK, _HEAD = 233.0, 257.0, 121.0, 115.0
_SHOULDER, _UPPER_ARM, _FOREARM = 151.0, 279.0, 250.0


def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the x axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the y axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the z axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_DOWN = np.array([0.0, -1.0, 0.0])
_UP = np.array([0.0, 1.0, 0.0])


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """Draw a plausible random pose in the body frame; return (17, 3) joints in mm.

    Body frame: x to the person's left, y up, z forward (the way they face); the pelvis at
    the origin. Joint angles are drawn uniformly from ranges a human can reach: hip flexion
    -25..95 degrees and abduction -8..35, knee 0..125, shoulder flexion -35..120 and abduction
    0..135, elbow 0..140, trunk flexion -10..35, lateral bend and twist, neck flexion and turn.
    ``scale`` scales all bone lengths (body size).
    """
    deg = math.radians
    u = lambda lo, hi: float(rng.uniform(deg(lo), deg(hi)))  # noqa: E731
    j = np.zeros((N_JOINTS, 3))
    # Lower body: pelvis frame is the body frame.
    for hip, knee, ankle, side in ((1, 2, 3, -1.0), (4, 5, 6, 1.0)):
        j[hip] = (side * _HIP, -12.0, 0.0)
        thigh = rot_z(side * u(-8, 35)) @ rot_x(-u(-25, 95))
        j[knee] = j[hip] + thigh @ (_DOWN * _THIGH)
        shin = thigh @ rot_x(u(0, 125))
        j[ankle] = j[knee] + shin @ (_DOWN * _SHIN)
    # Upper body: lumbar bend, then the chest frame.
    trunk = rot_y(u(-35, 35)) @ rot_z(u(-15, 15)) @ rot_x(u(-10, 35))
    j[7] = trunk @ (_UP * _LUMBAR)
    chest = trunk @ rot_x(u(-5, 15))
    j[8] = j[7] + chest @ (_UP * _CHEST)
    neck = chest @ rot_y(u(-60, 60)) @ rot_x(u(-20, 35))
    j[9] = j[8] + neck @ np.array([0.0, _NECK * 0.9, _NECK * 0.43])
    j[10] = j[9] + neck @ (_UP * _HEAD)
    for sho, elb, wri, side in ((11, 12, 13, 1.0), (14, 15, 16, -1.0)):
        j[sho] = j[8] + chest @ np.array([side * _SHOULDER, -15.0, 0.0])
        upper = chest @ rot_z(side * u(0, 135)) @ rot_x(-u(-35, 120))
        j[elb] = j[sho] + upper @ (_DOWN * _UPPER_ARM)
        fore = upper @ rot_x(-u(0, 140))
        j[wri] = j[elb] + fore @ (_DOWN * _FOREARM)
    return j * scale


# Body frame (x left, y up, z forward) to the camera frame of a person facing the camera
# (x right, y down, z away): the person's left appears on the image's right.
BODY_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera without distortion.

    Attributes
    ----------
    K : numpy.ndarray
        (3, 3) intrinsics ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` in pixels.
    """

    K: np.ndarray

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project (N, 3) camera-frame points (mm, z > 0) to (N, 2) pixel coordinates."""
        p = points @ self.K.T
        return p[:, :2] / p[:, 2:3]

    def back_project(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Invert :meth:`project`: (N, 2) pixels at (N,) depths (mm) -> (N, 3) points."""
        f, cx, cy = self.K[0, 0], self.K[0, 2], self.K[1, 2]
        x = (uv[:, 0] - cx) * depth / f
        y = (uv[:, 1] - cy) * depth / self.K[1, 1]
        return np.stack([x, y, depth], axis=-1)


def place_in_view(
    joints_body: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Turn and tilt a body-frame pose and put it in front of the camera.

    The pose gets a random yaw (any viewpoint), a small pitch and roll (camera elevation,
    leaning), and its pelvis is placed 3.5..6.5 m in front of the camera, on the optical axis.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        (17, 3) joints in camera coordinates (mm) and the (3, 3) body-to-camera rotation.
    """
    yaw = float(rng.uniform(-math.pi, math.pi))
    pitch = float(rng.uniform(-0.3, 0.3))
    roll = float(rng.uniform(-0.12, 0.12))
    rot = rot_x(pitch) @ rot_z(roll) @ BODY_TO_CAMERA @ rot_y(yaw)
    depth = float(rng.uniform(3500.0, 6500.0))
    return joints_body @ rot.T + np.array([0.0, 0.0, depth]), rot


def root_relative(joints: np.ndarray, root: int = ROOT) -> np.ndarray:
    """Subtract the root joint: (..., 17, 3) -> (..., 17, 3)."""
    return joints - joints[..., root : root + 1, :]


def mpjpe_per_joint(pred: np.ndarray, true: np.ndarray, root: int = ROOT) -> np.ndarray:
    """Per-joint position error after root alignment (protocol #1), in the input's units.

    Both (17, 3) or (N, 17, 3); returns (17,) or (N, 17). The root's error is 0 and MPJPE is
    the mean over all 17 joints, root included, as in the Human3.6M protocol.
    """
    return np.linalg.norm(root_relative(pred, root) - root_relative(true, root), axis=-1)
