"""The procedural dataset: random figures with known 3D joints, their camera, image and box.

Each sample is a ``size`` x ``size`` RGB image from a *crop camera*: a pinhole camera whose
focal length and principal point put the person's box at the image centre (with a small random
shift) and make its longer side 65..85 % of the image, like the 256 px crops of Sárándi et al.
(2018) in which the box fills about 80 %. Sample ``i`` of seed ``s`` depends only on ``(s, i)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .render import HEAD_RADIUS, LIMBS, background, render_figure
from .skeleton import ROOT, Camera, mpjpe_per_joint, place_in_view, random_pose

_MARGIN_MM = 110.0  # room for limb thickness and the head around the joints when framing


@dataclass(frozen=True)
class PoseSet:
    """A set of rendered samples (arrays share the first axis, one entry per sample).

    Attributes
    ----------
    images : numpy.ndarray
        (N, S, S, 3) uint8 RGB.
    boxes : numpy.ndarray
        (N, 4) int64 person boxes ``(x0, y0, x1, y1)``, exclusive ends: the tight box of the
        figure's pixels.
    joints : numpy.ndarray
        (N, 17, 3) float64 joints in camera coordinates (mm).
    keypoints : numpy.ndarray
        (N, 17, 2) float64 projected joints (pixels, continuous convention).
    K : numpy.ndarray
        (N, 3, 3) float64 camera intrinsics.
    masks : numpy.ndarray or None
        (N, S, S) bool figure masks, when asked for.
    """

    images: np.ndarray
    boxes: np.ndarray
    joints: np.ndarray
    keypoints: np.ndarray
    K: np.ndarray
    masks: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.images)

    def camera(self, i: int) -> Camera:
        """Return sample ``i``'s camera."""
        return Camera(self.K[i])


def render_sample(
    seed: int, index: int, size: int = 64, supersample: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render sample ``index`` of dataset ``seed``.

    Returns
    -------
    image, mask, joints, keypoints, K
        (S, S, 3) uint8, (S, S) bool, (17, 3) mm, (17, 2) pixels, (3, 3).
    """
    rng = np.random.default_rng([seed, index])
    pose = random_pose(rng, scale=float(rng.uniform(0.9, 1.1)))
    joints, _ = place_in_view(pose, rng)
    # Frame the figure: normalised image coordinates of the joints, with a margin.
    z = joints[:, 2]
    xy = joints[:, :2] / z[:, None]
    pad = (_MARGIN_MM / z)[:, None]
    lo, hi = (xy - pad).min(0), (xy + pad).max(0)
    f = float(rng.uniform(0.65, 0.85)) * size / float((hi - lo).max())
    centre = 0.5 * (lo + hi)
    shift = rng.uniform(-0.04, 0.04, 2) * size
    cx, cy = size / 2.0 - f * centre + shift
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    camera = Camera(K)
    # The figure is drawn on black at the drawing resolution and reduced with its coverage;
    # anti-aliased edges are then blended with black, so the reduced figure is premultiplied.
    hi = size * supersample
    figure, coverage = render_figure(
        np.zeros((hi, hi, 3), np.uint8), joints, camera, rng, supersample
    )
    figure = cv2.resize(figure, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)
    alpha = cv2.resize(coverage, (size, size), interpolation=cv2.INTER_AREA)
    a = alpha.astype(np.float32)[..., None] / 255.0
    image = background(rng, size).astype(np.float32) * (1.0 - a) + figure
    image = np.clip(image + rng.normal(0.0, 4.0, image.shape), 0, 255).astype(np.uint8)
    return image, alpha >= 128, joints, camera.project(joints), K


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """Tight box ``(x0, y0, x1, y1)`` (exclusive ends) of a non-empty bool mask."""
    cols = np.flatnonzero(mask.any(0))
    rows = np.flatnonzero(mask.any(1))
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def make_set(
    n: int, seed: int, size: int = 64, *, start: int = 0, masks: bool = False, supersample: int = 4
) -> PoseSet:
    """Render samples ``start .. start + n - 1`` of dataset ``seed`` into a :class:`PoseSet`."""
    images = np.empty((n, size, size, 3), np.uint8)
    boxes = np.empty((n, 4), np.int64)
    joints = np.empty((n, 17, 3))
    keypoints = np.empty((n, 17, 2))
    Ks = np.empty((n, 3, 3))
    all_masks = np.empty((n, size, size), np.bool_) if masks else None
    for k in range(n):
        image, mask, j, kp, K = render_sample(seed, start + k, size, supersample)
        images[k], joints[k], keypoints[k], Ks[k] = image, j, kp, K
        boxes[k] = mask_box(mask)
        if all_masks is not None:
            all_masks[k] = mask
    return PoseSet(images, boxes, joints, keypoints, Ks, all_masks)


def back_project(pred: np.ndarray, K: np.ndarray, root_depth: float) -> np.ndarray:
    """Map a model output (17, 3) ``(u, v, z - z_root)`` to camera-frame joints (mm).

    The paper's test-time setting: the root's true depth is known, the joints' depths are the
    root's plus the predicted relative depths, and ``X = Z K^-1 (u, v, 1)``.
    """
    return Camera(K).back_project(pred[:, :2], root_depth + pred[:, 2])


def mpjpe_error(prediction: np.ndarray, sample: Any) -> np.ndarray:
    """Per-joint error (mm, root-aligned, 17 values with the root's 0) of one model output.

    ``sample.target`` is ``(joints, K)`` (see :func:`robust.samples`). The ``error`` function of
    the robustness evaluation; its mean is MPJPE (protocol #1).
    """
    joints, K = sample.target
    pred = back_project(np.asarray(prediction, np.float64), K, float(joints[ROOT, 2]))
    return mpjpe_per_joint(pred, joints)


__all__ = [
    "HEAD_RADIUS",
    "PoseSet",
    "back_project",
    "hidden_joints",
    "make_set",
    "mask_box",
    "mpjpe_error",
    "render_sample",
]


def hidden_joints(joints: np.ndarray, K: np.ndarray, margin_mm: float = 50.0) -> np.ndarray:
    """Which joints a nearer body part hides (self-occlusion), from the geometry alone.

    Joint ``j`` counts as hidden when its projection lies inside the drawn capsule of a limb
    (:data:`render.LIMBS`) that does not end at ``j`` and whose mean depth is at least
    ``margin_mm`` nearer than ``j``. A measure of how hard a clean image is, independent of any
    model.

    Returns
    -------
    numpy.ndarray
        (17,) bool.
    """
    camera = Camera(K)
    uv = camera.project(joints)
    z = joints[:, 2]
    f = float(K[0, 0])
    hidden = np.zeros(len(joints), bool)
    for a, b, radius, _ in LIMBS:
        depth = 0.5 * (z[a] + z[b])
        seg = uv[b] - uv[a]
        t = np.clip(((uv - uv[a]) @ seg) / max(float(seg @ seg), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(uv - (uv[a] + t[:, None] * seg), axis=1)
        covered = (dist < radius * f / depth) & (depth < z - margin_mm)
        covered[[a, b]] = False
        hidden |= covered
    return hidden
