"""Cutting segments out of images (shared by the VOC, COCO and folder sources)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, slots=True)
class CutOptions:
    """How object pixels become a stored segment.

    Attributes
    ----------
    scale : float
        Storage scale (the paper stores VOC objects at 0.5). Shrinking uses area averaging,
        enlarging bilinear interpolation.
    border : int
        Diameter in pixels of the elliptical structuring element whose erosion marks the soft
        border band (the paper: 8, a band about 4 px wide). 0: no soft border.
    border_opacity : float
        Opacity of the border band (the paper: 0.75, alpha 192).
    """

    scale: float = 0.5
    border: int = 8
    border_opacity: float = 0.75

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and 0 < self.scale <= 4):
            raise ValueError(f"scale must be in (0, 4]; got {self.scale}")
        if isinstance(self.border, bool) or not isinstance(self.border, int) or self.border < 0:
            raise ValueError(f"border must be a non-negative int (pixels); got {self.border!r}")
        if not 0.0 <= self.border_opacity <= 1.0:
            raise ValueError(f"border_opacity must be in [0, 1]; got {self.border_opacity}")


@dataclass(frozen=True)
class SourceRules:
    """What every source's rules share: the smallest object kept, and how objects are stored.

    Attributes
    ----------
    min_area : int
        Smallest object, in pixels of its mask at full resolution.
    scale, border, border_opacity
        As in :class:`CutOptions`.
    """

    min_area: int = 500
    scale: float = 0.5
    border: int = 8
    border_opacity: float = 0.75

    def __post_init__(self) -> None:
        if isinstance(self.min_area, bool) or not isinstance(self.min_area, int):
            raise TypeError(f"min_area must be an int (pixels); got {self.min_area!r}")
        if self.min_area < 1:
            raise ValueError(f"min_area must be at least 1 pixel; got {self.min_area}")
        self.cut_options()  # validates scale and border

    def cut_options(self) -> CutOptions:
        """Return the storage options as :class:`CutOptions`."""
        return CutOptions(self.scale, self.border, self.border_opacity)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Return the tight box ``(x0, y0, x1, y1)`` (exclusive ends) of a mask's nonzero pixels."""
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8) if mask.dtype == np.bool_ else mask)
    if w == 0 or h == 0:
        return None
    return (x, y, x + w, y + h)


def bleed(rgb: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Return ``rgb`` with each pixel outside ``inside`` set to the nearest inside pixel's colour.

    Transparent pixels then carry object colours, so resizing straight RGBA mixes no background
    colour into the edge.
    """
    from scipy import ndimage

    if inside.all() or not inside.any():
        return rgb
    iy, ix = ndimage.distance_transform_edt(~inside, return_distances=False, return_indices=True)
    return rgb[iy, ix]


def soft_alpha(hard: np.ndarray, border: int, opacity: float) -> np.ndarray:
    """Return the alpha of a hard mask with a soft border: 255 inside, ``opacity`` on the band.

    The band is what an erosion with a ``border`` x ``border`` ellipse removes (about
    ``border / 2`` pixels wide). Its alpha is the smallest whose opacity is at least
    ``opacity`` (0.75 gives 192, as in the paper). Pixels outside the array count as
    background, so edges at the array's border soften too. ``border`` 0 gives a hard edge.
    """
    hard = hard.astype(np.uint8)
    alpha = hard * np.uint8(255)
    if border > 0:
        # From every pixel, an ellipse this wide reaches past the array (background) along an
        # axis, so it erodes everything, as any wider one does: a huge border costs no more.
        border = min(border, 2 * max(hard.shape) + 1)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (border, border))
        eroded = cv2.erode(hard, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        alpha[hard > eroded] = min(math.ceil(opacity * 255 - 1e-9), 255)
    return alpha


def cut_segment(
    rgb: np.ndarray,
    alpha: np.ndarray,
    options: CutOptions,
    soften: bool = True,
) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """Cut an object out of an image as a stored RGBA segment.

    Parameters
    ----------
    rgb : numpy.ndarray
        uint8 (H, W, 3) source image.
    alpha : numpy.ndarray
        uint8 (H, W) opacity of the object: 255 (or any nonzero value with ``soften``) on the
        object, 0 elsewhere.
    options : CutOptions
        Storage scale and soft border.
    soften : bool
        Treat ``alpha`` as a hard mask (nonzero = object) and give it the soft border of
        ``options``; False keeps ``alpha`` as the opacity (cut-outs that have their own).

    Returns
    -------
    (rgba, box) or None
        The segment, cropped to the tight box of the object's nonzero pixels and scaled, and
        that box in the source image; None for an empty mask.
    """
    box = mask_box(alpha)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    a = alpha[y0:y1, x0:x1]
    c = rgb[y0:y1, x0:x1]
    if soften:
        a = soft_alpha(a > 0, options.border, options.border_opacity)
    c = bleed(c, a > 0)
    rgba = np.dstack([c, a])
    if options.scale != 1.0:
        h, w = a.shape
        size = (
            max(math.floor(w * options.scale + 0.5), 1),
            max(math.floor(h * options.scale + 0.5), 1),
        )
        interp = cv2.INTER_AREA if options.scale < 1 else cv2.INTER_LINEAR
        rgba = cv2.resize(rgba, size, interpolation=interp)
    return np.ascontiguousarray(rgba), box


def cut_keypoints(
    keypoints: np.ndarray, box: tuple[int, int, int, int], stored: tuple[int, ...]
) -> np.ndarray:
    """Return keypoints of a source image in the coordinates of a segment cut from it.

    Parameters
    ----------
    keypoints : numpy.ndarray
        ``(K, 3)`` ``x, y, v`` in the source image's pixel coordinates (pixel ``(i, j)`` spans
        ``[i, i + 1) x [j, j + 1)``); rows with ``v = 0`` are NaN.
    box : tuple of int
        The segment's box in the source image (what :func:`cut_segment` returns).
    stored : tuple of int
        The stored segment's shape ``(h, w, ...)``: the box resized (by ``options.scale``).

    Returns
    -------
    numpy.ndarray
        float64 ``(K, 3)``: ``x, y`` relative to the box and scaled as the pixels were, ``v``
        unchanged.
    """
    x0, y0, x1, y1 = box
    out = np.array(keypoints, dtype=np.float64, copy=True)
    out[:, 0] = (out[:, 0] - x0) * (stored[1] / (x1 - x0))
    out[:, 1] = (out[:, 1] - y0) * (stored[0] / (y1 - y0))
    return out
