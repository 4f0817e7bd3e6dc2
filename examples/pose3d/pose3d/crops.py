"""Person crops through a virtual camera, and person boxes from 3D joints.

A crop is the image seen by a *virtual camera* that shares the original camera's optical centre,
turns to look at the person box centre (so the person is seen with correct perspective, not
sheared as in an affine crop) and zooms so the box's larger side covers ``box_fraction`` (80 %)
of the crop. Its principal point is the crop centre and it has no lens distortion. Because the
optical centre is shared, the warp is exact for every scene depth: output pixel ray -> rotate into
the original camera -> distort -> original pixel.

Training augmentation acts on the virtual camera (zoom, roll about the optical axis, shift of the
looked-at point, horizontal mirror), so image and labels are transformed by the same camera.
See :mod:`pose3d.cameras` for the coordinate and pixel conventions.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .cameras import Camera, intrinsics

DEFAULT_SIDE = 256
DEFAULT_BOX_FRACTION = 0.8
DEFAULT_PAD_MM = 100.0
"""Margin around each joint for :func:`person_box` (mm): joints sit inside the body's outline."""


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def look_at_rotation(camera: Camera, pixel: Sequence[float]) -> np.ndarray:
    """Rotation of a camera at ``camera``'s centre whose optical axis goes through ``pixel``.

    The new camera keeps ``camera``'s downward (y) axis as far as possible: no roll relative to
    the original camera, whatever the world's orientation.
    """
    ray = camera.pixel_rays(np.asarray(pixel, np.float64)[None])[0]
    z = _unit(camera.R.T @ ray)  # viewing direction in world coordinates
    y = _unit(camera.R[1] - (camera.R[1] @ z) * z)
    x = np.cross(y, z)
    return np.stack([x, y, z])


def _box_side_points(box: Sequence[float]) -> np.ndarray:
    """The midpoints of the two ends of a box's larger side, ``(2, 2)`` pixels."""
    x0, y0, x1, y1 = (float(v) for v in box)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    if x1 - x0 >= y1 - y0:
        return np.array([[x0, cy], [x1, cy]])
    return np.array([[cx, y0], [cx, y1]])


def crop_camera(
    camera: Camera,
    box: Sequence[float],
    side: int = DEFAULT_SIDE,
    box_fraction: float = DEFAULT_BOX_FRACTION,
    *,
    zoom: float = 1.0,
    roll: float = 0.0,
    shift: Sequence[float] = (0.0, 0.0),
    flip: bool = False,
) -> Camera:
    """Return the virtual camera of a ``side`` x ``side`` crop around ``box``.

    Parameters
    ----------
    camera : Camera
        The camera of the image the box is in.
    box : sequence of 4 float
        Person box ``(x0, y0, x1, y1)`` in that image's pixels.
    side : int
        Crop side in pixels.
    box_fraction : float
        Fraction of the crop side that the box's larger side covers (at ``zoom`` 1), measured
        between the midpoints of the box's two shorter edges, seen by the virtual camera.
    zoom : float
        Extra magnification (augmentation; > 1 zooms in).
    roll : float
        Rotation of the virtual camera about its optical axis, in degrees (augmentation).
    shift : (float, float)
        Offset of the looked-at point from the box centre, as fractions of the box's larger side
        (augmentation).
    flip : bool
        Mirror the crop horizontally (negates the camera's x axis; swap left and right joint
        labels with :func:`pose3d.skeleton.flip_permutation`).

    Returns
    -------
    Camera
        Same optical centre as ``camera``; square pixels, principal point at the crop centre
        ``(side / 2, side / 2)``, no distortion.
    """
    if side < 1:
        raise ValueError(f"side must be a positive number of pixels; got {side}")
    if not 0 < box_fraction <= 1:
        raise ValueError(f"box_fraction must be in (0, 1]; got {box_fraction}")
    if zoom <= 0:
        raise ValueError(f"zoom must be positive; got {zoom}")
    x0, y0, x1, y1 = (float(v) for v in box)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"box must have x1 > x0 and y1 > y0; got {tuple(box)}")
    larger = max(x1 - x0, y1 - y0)
    centre = np.array([(x0 + x1) / 2 + shift[0] * larger, (y0 + y1) / 2 + shift[1] * larger])
    R = look_at_rotation(camera, centre)
    # The box's extent as seen by the new camera, in normalised image units.
    rays = camera.pixel_rays(_box_side_points(box)) @ camera.R  # world directions
    p = rays @ R.T
    xy = p[:, :2] / p[:, 2:3]
    extent = float(np.linalg.norm(xy[1] - xy[0]))
    f = side * box_fraction * zoom / extent
    if roll:
        a = np.deg2rad(roll)
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ R
    if flip:
        R = R * np.array([[-1.0], [1.0], [1.0]])
    return Camera(R, camera.t, intrinsics(f, f, side / 2, side / 2), np.zeros(5))


def _opencv_K(K: np.ndarray) -> np.ndarray:
    """The intrinsics in OpenCV's grid convention (pixel centres at integers)."""
    out = K.copy()
    out[:2, 2] -= 0.5
    return out


def reproject_image(
    image: np.ndarray,
    src: Camera,
    dst: Camera,
    shape: tuple[int, int],
    *,
    interpolation: int = cv2.INTER_LINEAR,
    border_value: float | tuple[float, ...] = 0,
) -> np.ndarray:
    """Render what camera ``dst`` sees of ``image``, taken by camera ``src``.

    Parameters
    ----------
    image : numpy.ndarray
        (H, W) or (H, W, C) image of camera ``src``.
    src, dst : Camera
        Cameras with the same optical centre (the warp is then exact at every depth).
    shape : (int, int)
        Output ``(height, width)``.
    interpolation : int
        OpenCV interpolation flag. Before sampling, the source is halved with ``cv2.pyrDown``
        while the output is more than 2x smaller than it, against aliasing.
    border_value : number or tuple
        Value of pixels that ``src`` did not see.

    Returns
    -------
    numpy.ndarray
        ``shape`` (plus channels) array of ``image``'s dtype.
    """
    if not np.allclose(src.t, dst.t, atol=1e-6):
        raise ValueError("src and dst must share the optical centre (t) for an exact warp")
    scale = float(np.sqrt(abs(np.linalg.det(dst.K[:2, :2]) / np.linalg.det(src.K[:2, :2]))))
    while scale < 0.5 and min(image.shape[:2]) >= 2:
        image = cv2.pyrDown(image)  # a pixel p becomes p / 2 (pixel areas halve exactly)
        src = src.scaled(0.5)
        scale *= 2
    h, w = shape
    R_rel = dst.R @ src.R.T  # src camera frame -> dst camera frame
    map1, map2 = cv2.initUndistortRectifyMap(
        _opencv_K(src.K), src.dist, R_rel, _opencv_K(dst.K), (w, h), cv2.CV_16SC2
    )
    return cv2.remap(
        image,
        map1,
        map2,
        interpolation,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border_value,
    )


def person_box(
    points_cam: np.ndarray, camera: Camera, pad_mm: float = DEFAULT_PAD_MM
) -> np.ndarray:
    """Return the box around a person's joints as ``camera`` sees them.

    Each joint is padded by a disc of radius ``pad_mm`` at its depth (joints lie inside the
    body, so the joints' own box is too tight). Used for training crops and for the degree of
    occlusion inside a crop; it approximates Human3.6M's ground-truth box masks.

    Parameters
    ----------
    points_cam : numpy.ndarray
        (J, 3) joints in ``camera``'s frame (mm), all in front of the camera.
    camera : Camera
    pad_mm : float

    Returns
    -------
    numpy.ndarray
        ``(x0, y0, x1, y1)`` float64 pixels.
    """
    p = np.asarray(points_cam, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (J, 3); got {p.shape}")
    if not (p[:, 2] > 0).all():
        raise ValueError("all joints must be in front of the camera (z > 0)")
    uv = camera.project_camera(p)
    f = float(np.sqrt(abs(np.linalg.det(camera.K[:2, :2]))))
    r = f * pad_mm / p[:, 2]
    return np.array(
        [(uv[:, 0] - r).min(), (uv[:, 1] - r).min(), (uv[:, 0] + r).max(), (uv[:, 1] + r).max()]
    )
