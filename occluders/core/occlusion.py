"""The occlusion result, box handling and the one definition of the degree of occlusion.

Conventions used throughout the library:

* A box is ``(x0, y0, x1, y1)`` in pixels, ``x1`` and ``y1`` exclusive, so the box's pixels are
  ``image[y0:y1, x0:x1]``.
* The *degree of occlusion* of a box is the fraction of its pixels that are occluded, where a pixel
  is occluded if the occluder's opacity there is at least 0.5; the degree of a *region* (a
  boolean (H, W) mask of a person or object) is the fraction of the region's pixels that are
  occluded. :func:`degree_of_occlusion` is the only place that computes either.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

Box = tuple[int, int, int, int]
"""An integer pixel box ``(x0, y0, x1, y1)``, ``x1`` and ``y1`` exclusive."""

SUPPORTED_DTYPES = (np.uint8, np.uint16, np.float32, np.float64)
"""Image dtypes the occluders accept. Integer images span 0..max, float images 0..1."""

_SUPPORTED = frozenset(np.dtype(d) for d in SUPPORTED_DTYPES)


_NO_VALUE: Any = object()  # a keyword argument that was not given


@dataclass(frozen=True, slots=True, eq=False, repr=False, init=False)
class Occlusion:
    """The result of occluding one image.

    Attributes
    ----------
    image : numpy.ndarray
        The occluded image: a new array with the input's shape and dtype.
    mask : numpy.ndarray
        Bool array of shape (H, W), True where a pixel is occluded (opacity >= 0.5).
    degree : float
        The achieved degree of occlusion: ``mask[y0:y1, x0:x1].mean()`` over :attr:`box`, or,
        when the occlusion was asked for on a :attr:`region`, ``mask[region].mean()``.
    box : tuple of int
        The clipped pixel box ``(x0, y0, x1, y1)`` (exclusive ends) the shapes were placed in:
        the box given, else the region's bounding box, else the whole image.
    requested : float
        The requested degree of occlusion (0 when nothing was requested).
    kind : str
        Name of the occluder kind that made this result (``"none"`` when nothing was applied).
    box_degree : float
        The fraction of :attr:`box`'s pixels that are occluded; equal to :attr:`degree` when
        no region was given. A keyword-only constructor argument (default: ``degree``).
    region : numpy.ndarray or None
        The region the degree was measured on, as a read-only bool (H, W) array, or None for
        the box. A keyword-only constructor argument (default None).
    aimed : tuple of int or None
        The joint (keypoint index) each shape was centred on, one per shape in the order they
        were drawn, when the occlusion was aimed at joints (:class:`~occluders.Aim`); None when
        the shapes were placed over the box: no aim was given, nothing was occluded, or none of
        the aim's joints was labelled inside the box. A keyword-only constructor argument
        (default None).
    target : float
        Deprecated name of :attr:`requested` (also as a constructor keyword); warns with a
        DeprecationWarning.
    """

    image: np.ndarray
    mask: np.ndarray
    degree: float
    box: Box
    requested: float
    kind: str
    box_degree: float
    region: np.ndarray | None
    aimed: tuple[int, ...] | None

    def __init__(
        self,
        image: np.ndarray,
        mask: np.ndarray,
        degree: float,
        box: Box,
        requested: float = _NO_VALUE,
        kind: str = _NO_VALUE,
        *,
        target: float = _NO_VALUE,
        box_degree: float | None = None,
        region: np.ndarray | None = None,
        aimed: tuple[int, ...] | None = None,
    ) -> None:
        if target is not _NO_VALUE:
            requested = _deprecated_keyword("Occlusion", requested, target)
        if requested is _NO_VALUE or kind is _NO_VALUE:
            missing = [n for n, v in (("requested", requested), ("kind", kind)) if v is _NO_VALUE]
            raise TypeError(f"Occlusion() missing argument(s): {', '.join(missing)}")
        setattr_ = object.__setattr__  # frozen: set once, here
        setattr_(self, "image", image)
        setattr_(self, "mask", mask)
        setattr_(self, "degree", degree)
        setattr_(self, "box", box)
        setattr_(self, "requested", requested)
        setattr_(self, "kind", kind)
        setattr_(self, "box_degree", degree if box_degree is None else box_degree)
        setattr_(self, "region", region)
        setattr_(self, "aimed", aimed)

    @property
    def region_pixels(self) -> int:
        """The number of pixels the degree refers to: the region's, or else the box's."""
        if self.region is None:
            return box_area(self.box)
        return covered_pixels(self.region)

    @property
    def target(self) -> float:
        """Deprecated name of :attr:`requested`."""
        warnings.warn(
            "Occlusion.target is deprecated; the requested degree is Occlusion.requested",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.requested

    def __repr__(self) -> str:
        image, mask = self.image, self.mask
        region = (
            ""
            if self.region is None
            else f"region=<{self.region_pixels} pixels>, box_degree={self.box_degree:.4f}, "
        )
        aimed = "" if self.aimed is None else f"aimed={self.aimed!r}, "
        return (
            f"Occlusion(kind={self.kind!r}, degree={self.degree:.4f}, "
            f"requested={self.requested:.4f}, box={tuple(self.box)}, {region}{aimed}"
            f"image=<{image.dtype} {tuple(image.shape)}>, "
            f"mask=<{mask.dtype} {tuple(mask.shape)}, {int(np.count_nonzero(mask))} occluded>)"
        )

    def occluded(self, keypoints: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
        """Return, per keypoint, whether the occlusion mask covers it.

        See :func:`keypoints_occluded` for the conventions.
        """
        return keypoints_occluded(self.mask, keypoints)


def _deprecated_keyword(owner: str, requested: Any, target: Any) -> Any:
    """Return the value of the deprecated ``target=`` keyword of ``owner``, with a warning."""
    if requested is not _NO_VALUE:
        raise TypeError(f"{owner} takes requested or target (its deprecated name), not both")
    warnings.warn(
        f"{owner}(target=...) is deprecated; the requested degree is {owner}(requested=...)",
        DeprecationWarning,
        stacklevel=3,
    )
    return target


def keypoints_occluded(
    mask: np.ndarray, keypoints: np.ndarray | Sequence[Sequence[float]]
) -> np.ndarray:
    """Return, per keypoint, whether ``mask`` is True at the keypoint's pixel.

    Parameters
    ----------
    mask : numpy.ndarray
        Bool or uint8 occlusion mask of shape (H, W), or a batch of masks (B, H, W).
    keypoints : array_like
        Shape (K, D) with D >= 2, or batched (..., K, D) such as COCO's (persons, joints, 3):
        ``x, y`` in pixels first, further columns ignored. With a batch of masks, keypoints
        are (B, ..., K, D): ``keypoints[b]`` is looked up in ``mask[b]``. Pixel ``(col, row)`` spans
        ``[col, col + 1) x [row, row + 1)``, so a keypoint lies in pixel
        ``(floor(x), floor(y))``.

    Returns
    -------
    numpy.ndarray
        Bool array of shape ``keypoints.shape[:-1]``. Keypoints outside the image, or with a
        non-finite coordinate (e.g. NaN for unlabelled joints), are not occluded.

    Raises
    ------
    ValueError
        If ``keypoints`` does not have at least 2 dimensions with 2 or more columns (an empty
        list is taken as no keypoints), ``mask`` is not (H, W) or (B, H, W), or a batch of
        masks comes with keypoints that are not (B, ..., K, D).
    """
    if mask.ndim not in (2, 3):
        raise ValueError(f"mask must have shape (H, W) or (B, H, W); got {tuple(mask.shape)}")
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape == (0,) and mask.ndim == 2:
        return np.zeros(0, np.bool_)
    if kp.ndim < 2 or kp.shape[-1] < 2:
        raise ValueError(
            f"keypoints must have shape (K, D) or (..., K, D) with D >= 2 columns x, y, ...; "
            f"got {kp.shape}"
        )
    if mask.ndim == 3 and (kp.ndim < 3 or kp.shape[0] != mask.shape[0]):
        raise ValueError(
            f"mask must have shape (H, W), or (B, H, W) with keypoints (B, ..., K, D); got a "
            f"batch of {mask.shape[0]} masks and keypoints of shape {kp.shape}"
        )
    h, w = mask.shape[-2:]
    x, y = kp[..., 0], kp[..., 1]
    inside = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
    flags = np.zeros(kp.shape[:-1], np.bool_)
    cols = np.floor(x[inside]).astype(np.intp)
    rows = np.floor(y[inside]).astype(np.intp)
    if mask.ndim == 2:
        flags[inside] = mask[rows, cols] != 0
    else:
        batch = np.nonzero(inside)[0]  # the sample of each keypoint inside its image
        flags[inside] = mask[batch, rows, cols] != 0
    return flags


def box_area(box: Box) -> int:
    """Return the number of pixels in an integer box ``(x0, y0, x1, y1)``."""
    return (box[2] - box[0]) * (box[3] - box[1])


def covered_pixels(mask: np.ndarray, box: Box | None = None) -> int:
    """Count the occluded (nonzero) pixels of ``mask`` inside ``box``.

    Parameters
    ----------
    mask : numpy.ndarray
        Bool or uint8 array of shape (H, W); nonzero means occluded.
    box : tuple of int, optional
        Integer box ``(x0, y0, x1, y1)`` lying inside the mask, exclusive ends. Default: the
        whole mask.

    Returns
    -------
    int
        The number of nonzero pixels in ``mask[y0:y1, x0:x1]``.
    """
    if box is not None:
        mask = mask[box[1] : box[3], box[0] : box[2]]
    if mask.dtype == np.bool_:
        mask = mask.view(np.uint8)
    return cv2.countNonZero(mask)


def degree_of_occlusion(mask: np.ndarray, box: Box, region: np.ndarray | None = None) -> float:
    """Return the degree of occlusion: the fraction of ``box``'s (or ``region``'s) pixels occluded.

    This is the library's single definition of the degree; every occluder reports
    ``degree_of_occlusion(result.mask, result.box, result.region)``.

    Parameters
    ----------
    mask : numpy.ndarray
        Bool or uint8 array of shape (H, W); nonzero means occluded.
    box : tuple of int
        Integer box ``(x0, y0, x1, y1)`` inside the mask, exclusive ends, not empty.
    region : numpy.ndarray, optional
        Bool (or uint8 0/1) array of the mask's shape, not empty, lying inside ``box``
        (see :func:`check_region`). Given, the degree is the fraction of the region's pixels
        that are occluded, ``mask[region].mean()``; else of the box's.

    Returns
    -------
    float
        A value in [0, 1].

    Raises
    ------
    TypeError, ValueError
        If ``mask`` is not an (H, W) array, ``box`` is not a non-empty integer box inside it
        (clip a person box with :func:`clip_box` first), or ``region`` is not a valid region
        of the mask inside the box.
    """
    if not isinstance(mask, np.ndarray):
        raise TypeError(f"mask must be a numpy array (H, W); got {type(mask).__name__}")
    if mask.ndim != 2:
        raise ValueError(f"mask must have shape (H, W); got {mask.shape}")
    if len(box) != 4 or not all(isinstance(v, numbers.Integral) for v in box):
        raise TypeError(f"box must be 4 integers (x0, y0, x1, y1); got {box!r}")
    x0, y0, x1, y1 = box
    h, w = mask.shape
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"box must be non-empty (x1 > x0, y1 > y0; exclusive ends); got {box!r}")
    if not (0 <= x0 and 0 <= y0 and x1 <= w and y1 <= h):
        raise ValueError(
            f"box {box!r} must lie inside the {w}x{h} mask; clip it with occluders.clip_box"
        )
    if region is None:
        return covered_pixels(mask, box) / box_area(box)
    region, area = check_region(region, mask.shape, box)
    window = (slice(y0, y1), slice(x0, x1))
    inside = mask[window]
    if inside.dtype == np.bool_:
        inside = inside.view(np.uint8)
    both = cv2.bitwise_and(inside, region[window].view(np.uint8))
    return cv2.countNonZero(both) / area


def as_region(region: Any, shape: tuple[int, ...], name: str = "region") -> np.ndarray:
    """Return ``region`` as a read-only bool (H, W) array (it may be empty).

    A bool array of the image's (H, W) is returned as a read-only view; an integer array of 0s
    and 1s as a bool copy. :func:`check_region` checks a region for a call on top of this.

    Raises
    ------
    TypeError
        If ``region`` is not a numpy array of dtype bool or integer (the message names
        ``name``).
    ValueError
        If its shape is not the image's (H, W), or an integer region holds values other than 0
        and 1.
    """
    if not isinstance(region, np.ndarray):
        raise TypeError(
            f"{name} must be a numpy array of dtype bool (or 0/1 integers) of shape (H, W); "
            f"got {type(region).__name__}"
        )
    hw = tuple(shape[:2])
    if region.shape != hw:
        raise ValueError(
            f"{name} must have the image's shape (H, W) = {hw}; got {tuple(region.shape)}"
        )
    if region.dtype != np.bool_:
        if not np.issubdtype(region.dtype, np.integer):
            raise TypeError(
                f"{name} must be of dtype bool or an integer dtype holding 0 and 1; "
                f"got {region.dtype}"
            )
        if region.size and (region.min() < 0 or region.max() > 1):
            raise ValueError(
                f"{name} must hold only 0 and 1 (or be bool); got values in "
                f"[{region.min()}, {region.max()}]"
            )
        region = region.astype(np.bool_)
    region = region.view()
    region.flags.writeable = False  # the caller's array, shared: never written
    return region


def check_region(
    region: np.ndarray, shape: tuple[int, ...], box: Box | None = None
) -> tuple[np.ndarray, int]:
    """Check a region (a boolean mask of a person or object) and return it as bool, and its size.

    Parameters
    ----------
    region : numpy.ndarray
        A bool array of shape (H, W), or an integer array of 0s and 1s (uint8 0/1, ...):
        True (1) where the region is. It is never modified.
    shape : tuple of int
        The image shape; only ``(H, W)`` is used.
    box : tuple of int, optional
        A clipped box ``(x0, y0, x1, y1)``: every pixel of the region must lie inside it.

    Returns
    -------
    region : numpy.ndarray
        The region as a read-only bool (H, W) array (a view of a bool input, else a copy).
    pixels : int
        The number of pixels in the region, at least 1.

    Raises
    ------
    TypeError
        If ``region`` is not a numpy array of dtype bool or integer.
    ValueError
        If its shape is not the image's (H, W), an integer region holds values other than 0
        and 1, it is empty, or it has pixels outside ``box``.
    """
    region = as_region(region, shape)
    as_u8 = region.view(np.uint8)
    pixels = cv2.countNonZero(as_u8)
    if pixels == 0:
        raise ValueError("region must have at least one pixel (it is all False)")
    if box is not None:
        x0, y0, x1, y1 = box
        inside = cv2.countNonZero(as_u8[y0:y1, x0:x1])
        if inside != pixels:
            raise ValueError(
                f"region has {pixels - inside} of its {pixels} pixels outside the box {box}; "
                f"a region given with a box must lie inside it (pass region & the box's "
                f"pixels, or no box: the region's bounding box is then used)"
            )
    return region, pixels


def region_box(region: np.ndarray) -> Box:
    """Return the bounding box ``(x0, y0, x1, y1)`` (exclusive ends) of a non-empty bool region."""
    x, y, w, h = cv2.boundingRect(region.view(np.uint8))
    return (x, y, x + w, y + h)


def _round_half_up(v: float) -> int:
    return math.floor(v + 0.5)


def clip_box(bbox: Sequence[float] | np.ndarray | None, shape: tuple[int, ...]) -> Box:
    """Validate a person box, round it to integers and clip it to the image.

    Parameters
    ----------
    bbox : sequence of 4 numbers, or None
        ``(x0, y0, x1, y1)`` in pixels, ``x1`` and ``y1`` exclusive. Floats are rounded to the
        nearest integer (halves round up). ``None`` means the whole image.
    shape : tuple of int
        The image shape; only ``(H, W)`` is used.

    Returns
    -------
    tuple of int
        The clipped box, never empty.

    Raises
    ------
    TypeError
        If ``bbox`` is not a sequence of four real numbers.
    ValueError
        If a coordinate is not finite, the box is reversed (``x1 < x0`` or ``y1 < y0``) or
        empty (``x1 <= x0`` or ``y1 <= y0`` after rounding), or it does not overlap the image.
    """
    h, w = shape[0], shape[1]
    if bbox is None:
        return (0, 0, w, h)
    if type(bbox) is tuple and len(bbox) == 4:
        # The common case, four ints, is checked the same way below but faster.
        x0, y0, x1, y1 = bbox
        if (
            type(x0) is int
            and type(y0) is int
            and type(x1) is int
            and type(y1) is int
            and x0 < x1
            and y0 < y1
            and x0 < w
            and y0 < h
            and x1 > 0
            and y1 > 0
        ):
            return (max(x0, 0), max(y0, 0), min(x1, w), min(y1, h))
    if isinstance(bbox, np.ndarray):
        if bbox.shape != (4,) or not (
            np.issubdtype(bbox.dtype, np.integer) or np.issubdtype(bbox.dtype, np.floating)
        ):
            raise TypeError(
                f"bbox must be 4 numbers (x0, y0, x1, y1); got an array of shape {bbox.shape} "
                f"and dtype {bbox.dtype}"
            )
        bbox = bbox.tolist()
    elif isinstance(bbox, str | bytes) or not isinstance(bbox, Sequence):
        raise TypeError(f"bbox must be 4 numbers (x0, y0, x1, y1) or None; got {bbox!r}")
    if len(bbox) != 4:
        raise TypeError(f"bbox must be 4 numbers (x0, y0, x1, y1); got {len(bbox)} values")
    for v in bbox:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise TypeError(f"bbox must be 4 real numbers (x0, y0, x1, y1); got {bbox!r}")
        if not math.isfinite(v):
            raise ValueError(f"bbox coordinates must be finite; got {tuple(bbox)!r}")
    if bbox[2] < bbox[0] or bbox[3] < bbox[1]:
        axes = [a for a, bad in (("x1 < x0", bbox[2] < bbox[0]), ("y1 < y0", bbox[3] < bbox[1]))
                if bad]  # fmt: skip
        raise ValueError(
            f"bbox (x0, y0, x1, y1) = {tuple(bbox)!r} is reversed ({' and '.join(axes)}): it "
            "needs x1 > x0 and y1 > y0 (x1, y1 exclusive)"
        )
    x0, y0, x1, y1 = (_round_half_up(float(v)) for v in bbox)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(
            f"bbox (x0, y0, x1, y1) = {tuple(bbox)!r} is empty after rounding to "
            f"{(x0, y0, x1, y1)}: it needs x1 > x0 and y1 > y0 (x1, y1 exclusive)"
        )
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if cx1 <= cx0 or cy1 <= cy0:
        raise ValueError(
            f"bbox {(x0, y0, x1, y1)} does not overlap the {w}x{h} image "
            f"(valid pixels: x in [0, {w}), y in [0, {h}))"
        )
    return (cx0, cy0, cx1, cy1)


CHANNEL_FIRST_LEADING = (1, 3, 4)
"""A 3-D image whose first axis has one of these lengths and whose last axis is longer than
:data:`CHANNEL_FIRST_MAX_CHANNELS` is taken for a channel-first (C, H, W) array and refused."""

CHANNEL_FIRST_MAX_CHANNELS = 4
"""Most channels an image 1, 3 or 4 pixels high may have before it is taken for channel-first."""


def check_image(image: np.ndarray) -> np.ndarray:
    """Check that ``image`` is an image array the occluders accept and return it.

    Accepted: a numpy array of shape (H, W) or (H, W, C) with H, W, C >= 1 (any number of
    channels) and one of the dtypes in :data:`SUPPORTED_DTYPES`.

    A 3-D array whose first axis is 1, 3 or 4 long and whose last axis is longer than 4, such
    as ``(3, 224, 224)``, is refused as channel-first (the layout of PyTorch tensors): pass
    ``np.moveaxis(image, 0, -1)``, its (H, W, C) view, instead. An image 1, 3 or 4 pixels
    high with more than 4 channels is refused by the same rule.

    Raises
    ------
    TypeError
        If ``image`` is not a numpy array or has an unsupported dtype.
    ValueError
        If its shape is not (H, W) or (H, W, C), a dimension is zero, or it looks
        channel-first.
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a numpy.ndarray; got {type(image).__name__}")
    if image.dtype not in _SUPPORTED:
        names = ", ".join(np.dtype(d).name for d in SUPPORTED_DTYPES)
        raise TypeError(f"image dtype must be one of {names}; got {image.dtype}")
    shape = image.shape
    if len(shape) not in (2, 3) or 0 in shape:
        raise ValueError(
            f"image must have shape (H, W) or (H, W, C) with no zero dimension; got {shape}"
        )
    if (
        len(shape) == 3
        and shape[2] > CHANNEL_FIRST_MAX_CHANNELS
        and shape[0] in CHANNEL_FIRST_LEADING
    ):
        raise ValueError(
            f"image of shape {shape} looks channel-first (C, H, W); the occluders take "
            f"(H, W) or (H, W, C) images: pass np.moveaxis(image, 0, -1) instead (an image "
            f"1, 3 or 4 pixels high with more than {CHANNEL_FIRST_MAX_CHANNELS} channels is "
            f"refused by the same rule)"
        )
    return image


def check_fraction(value: float, name: str) -> float:
    """Check that ``value`` is a real number in [0, 1] and return it as a float.

    Raises
    ------
    TypeError
        If it is not a real number.
    ValueError
        If it is not finite or outside [0, 1].
    """
    if type(value) is float and 0.0 <= value <= 1.0:  # the common case, checked faster
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number in [0, 1]; got {value!r}")
    value = float(value)
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1]; got {value!r}")
    return value


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` for ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator, int, numpy.random.SeedSequence or None
        A generator is used as is (and advanced); an int seed or a seed sequence makes a new
        one, deterministically; ``None`` makes one seeded from the operating system. The
        global ``random`` and ``numpy.random`` states are never used.

    Raises
    ------
    TypeError
        For any other type.
    ValueError
        For a negative seed.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"rng seed must be a non-negative integer; got {rng}")
        return np.random.default_rng(int(rng))
    raise TypeError(
        f"rng must be a numpy.random.Generator, a non-negative int seed or None; "
        f"got {type(rng).__name__}"
    )


def empty_occlusion(
    image: np.ndarray, box: Box, requested: float = 0.0, *, target: float = _NO_VALUE
) -> Occlusion:
    """Return the result of not occluding ``image``: a copy, an empty mask and degree 0.

    ``requested`` is the degree that was requested (and not applied); ``target`` is its
    deprecated name.
    """
    if target is not _NO_VALUE:
        requested = _deprecated_keyword("empty_occlusion", _NO_VALUE, target)
    return Occlusion(image.copy(), np.zeros(image.shape[:2], np.bool_), 0.0, box, requested, "none")
