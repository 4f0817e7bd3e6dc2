"""Pinhole cameras with lens distortion, and Human3.6M's camera-parameter files.

Conventions
-----------
* World and camera coordinates are in millimetres. A camera has a rotation ``R`` (world to
  camera) and an optical centre ``t`` in world coordinates: ``X_cam = R @ (X_world - t)``.
  ``R`` is orthogonal; it may be improper (determinant -1) for a mirrored (flipped) camera.
* Camera axes: x right, y down, z forward (the optical axis).
* Pixel coordinates are continuous, with pixel ``(col, row)`` covering ``[col, col + 1) x
  [row, row + 1)`` (the convention of :mod:`occluders`): the centre of the top-left pixel is
  ``(0.5, 0.5)``. ``K`` is in this convention. OpenCV's grid functions (``remap``) put pixel
  centres at integers; :mod:`pose3d.crops` shifts by half a pixel where it calls them.
* Lens distortion uses OpenCV's model and order ``(k1, k2, p1, p2, k3)``. Human3.6M's files list
  ``k1, k2, k3, p1, p2`` (radial, then tangential); its own tangential formula differs slightly
  from OpenCV's, by well under a pixel for its coefficients (~1e-3). We use OpenCV's model for the
  image warp, as Sárándi et al.'s code does; labels come from 3D and are never distorted.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

CAMERA_IDS = ("54138969", "55011271", "58860488", "60457274")
"""Human3.6M camera ids, in the order of the calibration file."""


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera with OpenCV lens distortion (see the module conventions).

    Attributes
    ----------
    R : numpy.ndarray
        (3, 3) float64 world-to-camera rotation.
    t : numpy.ndarray
        (3,) float64 optical centre in world coordinates (mm).
    K : numpy.ndarray
        (3, 3) float64 intrinsic matrix in pixels.
    dist : numpy.ndarray
        (5,) float64 distortion ``(k1, k2, p1, p2, k3)``; zeros for none.
    """

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    dist: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (("R", (3, 3)), ("t", (3,)), ("K", (3, 3)), ("dist", (5,))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"Camera.{name} must have shape {shape}; got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"Camera.{name} must be finite")
            object.__setattr__(self, name, value)

    @classmethod
    def create(
        cls,
        R: np.ndarray | None = None,
        t: np.ndarray | None = None,
        K: np.ndarray | None = None,
        dist: np.ndarray | None = None,
    ) -> Camera:
        """Build a camera; missing parts default to identity rotation, origin, no distortion."""
        return cls(
            np.eye(3) if R is None else R,
            np.zeros(3) if t is None else t,
            np.eye(3) if K is None else K,
            np.zeros(5) if dist is None else dist,
        )

    @property
    def distorted(self) -> bool:
        """Whether the camera has any lens distortion."""
        return bool(np.any(self.dist != 0))

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` world points (mm) to camera coordinates (mm)."""
        return (np.asarray(points, np.float64) - self.t) @ self.R.T

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` camera coordinates (mm) to world points (mm)."""
        return np.asarray(points, np.float64) @ self.R + self.t  # R^-1 = R^T

    def project_camera(self, points: np.ndarray) -> np.ndarray:
        """Project ``(..., 3)`` camera-frame points (z > 0) to ``(..., 2)`` pixels."""
        p = np.asarray(points, np.float64)
        xy = p[..., :2] / p[..., 2:3]
        if self.distorted:
            xy = distort(xy, self.dist)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project ``(..., 3)`` world points to ``(..., 2)`` pixels (with distortion)."""
        return self.project_camera(self.world_to_camera(points))

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Return ``(..., 3)`` camera-frame rays ``(x, y, 1)`` through ``(..., 2)`` pixels.

        Undoes the lens distortion (OpenCV's iterative ``undistortPoints``).
        """
        uv = np.asarray(pixels, np.float64)
        flat = uv.reshape(-1, 1, 2)
        if self.distorted:
            xy = cv2.undistortPoints(flat, self.K, self.dist).reshape(-1, 2)
        else:
            xy = (flat.reshape(-1, 2) - self.K[:2, 2]) @ np.linalg.inv(self.K[:2, :2]).T
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1).reshape(*uv.shape[:-1], 3)

    def scaled(self, scale: float, offset: tuple[float, float] = (0.0, 0.0)) -> Camera:
        """Return the camera of the image resized by ``scale`` after cropping at ``offset``.

        A pixel ``p`` of this camera's image becomes ``(p - offset) * scale``. Distortion acts
        on normalised coordinates, so it is unchanged.
        """
        A = np.array([[scale, 0, -scale * offset[0]], [0, scale, -scale * offset[1]], [0, 0, 1]])
        return Camera(self.R, self.t, A @ self.K, self.dist)


def distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's lens distortion ``(k1, k2, p1, p2, k3)`` to normalised ``(..., 2)`` points."""
    k1, k2, p1, p2, k3 = np.asarray(dist, np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Return the (3, 3) intrinsic matrix of focal lengths and principal point (pixels)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def euler_rxyz(a: float, b: float, c: float) -> np.ndarray:
    """Rotation ``Rx(a) @ Ry(b) @ Rz(c)`` (radians): Human3.6M's extrinsic angles."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


CameraTable = dict[tuple[str, str], Camera]
"""Cameras by ``(subject, camera id)``, e.g. ``("S9", "54138969")``."""


def read_metadata_xml(path: str | os.PathLike[str]) -> CameraTable:
    """Read the cameras of Human3.6M's ``metadata.xml`` (from the official release code).

    Its ``<w0>`` element holds ``[n1 n2 ...]``: 264 extrinsic numbers, ``(4 cameras, 11
    subjects, 6)`` = three angles for :func:`euler_rxyz` and the optical centre (mm), then 36
    intrinsic numbers, ``(4 cameras, 9)`` = ``fx fy cx cy k1 k2 k3 p1 p2``.

    Returns
    -------
    dict
        ``{("S1", "54138969"): Camera, ...}`` for subjects S1 to S11 and the four cameras.

    Raises
    ------
    ValueError
        If the file has no ``<w0>`` element or it does not hold 300 numbers.
    """
    root = ET.parse(path).getroot()
    node = root.find(".//w0")
    if node is None or not node.text:
        raise ValueError(f"{path}: no <w0> element with camera parameters")
    numbers = np.array([float(v) for v in node.text.strip().strip("[]").split()])
    if numbers.size != 300:
        raise ValueError(f"{path}: <w0> must hold 300 numbers (264 + 36); got {numbers.size}")
    extrinsic = numbers[:264].reshape(4, 11, 6)
    intrinsic = numbers[264:].reshape(4, 9)
    table: CameraTable = {}
    for c, cam_id in enumerate(CAMERA_IDS):
        fx, fy, cx, cy, k1, k2, k3, p1, p2 = intrinsic[c]
        for s in range(11):
            R = euler_rxyz(*extrinsic[c, s, :3])
            table[(f"S{s + 1}", cam_id)] = Camera(
                R, extrinsic[c, s, 3:], intrinsics(fx, fy, cx, cy), np.array([k1, k2, p1, p2, k3])
            )
    return table


def read_camera_json(path: str | os.PathLike[str]) -> CameraTable:
    """Read the widely used ``camera-parameters.json`` (karfly/human36m-camera-parameters).

    Layout: ``{"intrinsics": {cam: {"calibration_matrix": 3x3, "distortion": [k1, k2, p1, p2,
    k3]}}, "extrinsics": {"S1": {cam: {"R": 3x3, "t": 3 or 3x1}}}}`` with ``X_cam = R X + t``
    (mm), so the optical centre is ``-R^T t``.

    Raises
    ------
    ValueError
        If the keys are missing.
    """
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    try:
        intr, extr = data["intrinsics"], data["extrinsics"]
        table: CameraTable = {}
        for subject, cams in extr.items():
            for cam_id, e in cams.items():
                R = np.asarray(e["R"], np.float64)
                t = np.asarray(e["t"], np.float64).reshape(3)
                i = intr[cam_id]
                table[(subject, cam_id)] = Camera(
                    R, -R.T @ t, np.asarray(i["calibration_matrix"]), np.asarray(i["distortion"])
                )
    except (KeyError, TypeError) as e:
        raise ValueError(
            f"{path}: not a camera-parameters JSON (needs intrinsics[cam].calibration_matrix, "
            f"intrinsics[cam].distortion, extrinsics[subject][cam].R and .t): {e!r}"
        ) from None
    return table


def read_cameras(path: str | os.PathLike[str]) -> CameraTable:
    """Read Human3.6M cameras from ``metadata.xml`` or a camera-parameters ``.json``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".xml":
        return read_metadata_xml(path)
    if suffix == ".json":
        return read_camera_json(path)
    raise ValueError(f"camera file must be metadata.xml or a .json file; got {str(path)!r}")
