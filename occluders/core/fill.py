"""Fills: what an occluder paints, and the compositor that paints it under the mask.

A fill is given as

* ``"black"`` (the default everywhere, the paper's solid black shapes) or ``"white"``;
* a number, or one number per channel, in the image's own units (0-255 for uint8,
  0-65535 for uint16, 0-1 for float images; others raise a ValueError at the call);
* ``"mean"``: the image's per-channel mean; ``"box_mean"``: the mean of the person box's pixels;
* ``"random"``: one uniformly random colour per occlusion; ``"random_per_shape"``: one per
  shape (each circle, rectangle or bar its own colour);
* ``"noise"``: independent uniform noise per pixel and channel over the dtype's range;
  ``"gaussian"``: independent Gaussian noise per pixel with the image's per-channel mean and
  standard deviation (:class:`GaussianNoise` takes other statistics);
* ``"blur"``: the image itself, Gaussian-blurred (:class:`Blur` takes the sigma);
* a :class:`Fill` object: :class:`Normalized` (a constant given in a pipeline's normalised
  space), :class:`GaussianNoise`, :class:`Blur`, or a subclass of one's own;
* a dict ``{"name": NAME, **arguments}`` naming one of those classes (``"normalized"``,
  ``"gaussian"``, ``"blur"``) with its arguments: the form saved by serialisation
  (:attr:`Fill.spec`) and the one a config file can hold.

Every fill is painted only under the occlusion mask; the pixels outside it are never changed.
Statistics (``"mean"``, ``"box_mean"``, ``"gaussian"``) are those of the image before it is
occluded. Integer images get rounded values (halves up) clipped to the dtype's range.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .occlusion import Box

FillSpec = str | float | Sequence[float] | Mapping[str, Any]
"""What the ``fill`` arguments accept besides :class:`Fill` objects; see the module docstring."""

FILL_NAMES = (
    "black", "white", "mean", "box_mean", "random", "random_per_shape", "noise", "gaussian",
    "blur",
)  # fmt: skip
"""The fills given by name."""

IMAGENET_MEAN = (0.485, 0.456, 0.406)
"""ImageNet's per-channel RGB mean, in fractions of full intensity (torchvision's, timm's)."""

IMAGENET_STD = (0.229, 0.224, 0.225)
"""ImageNet's per-channel RGB standard deviation, in fractions of full intensity."""

BLUR_BOX_FRACTION = 0.05
""":class:`Blur`'s default sigma: this fraction of the person box's diagonal (at least 1 px)."""

_CV_CHANNELS = 4  # images with more channels are composited by numpy

_BLOCK_BYTES = 1 << 22  # a constant fill keeps a block of its pixels up to this size (4 MiB)


_VALUE_MAX = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}


def value_max(dtype: np.dtype) -> float:
    """Return the value of full intensity for an image dtype: the integer maximum, or 1.0."""
    return _VALUE_MAX.get(np.dtype(dtype), 1.0)


@dataclass(frozen=True, slots=True)
class FillArea:
    """Where a fill paints, and what it may read there.

    Attributes
    ----------
    extent : tuple of int
        ``(x0, y0, x1, y1)`` region of the image holding every pixel to paint (exclusive ends);
        :meth:`Fill.paint` returns the fill of exactly this region.
    box : tuple of int
        The (clipped) person box ``(x0, y0, x1, y1)``.
    mask : numpy.ndarray
        uint8 (H, W) occlusion mask of the whole image, nonzero where the fill shows.
    shapes : callable or None
        Returns an int32 array of the extent's (h, w): the index of the topmost shape over each
        painted pixel, from 0 in the layout's order (computed on demand: only per-shape fills
        ask for it). None where the occlusion is not made of shapes; such a fill then treats
        the occlusion as one shape.
    """

    extent: Box
    box: Box
    mask: np.ndarray
    shapes: Callable[[], np.ndarray] | None = None


class Fill:
    """Makes the pixels an occluder paints.

    A subclass implements :meth:`pixels` (a fill that depends only on the image's dtype,
    channels and the random generator) or, for one that reads the image or the occlusion's
    geometry, :meth:`paint`.
    """

    spec: Any
    """What the fill was given as: a name, numbers, or for a parametrised fill a dict
    ``{"name": ..., **arguments}`` that :func:`parse_fill` turns back into an equal fill."""

    def pixels(
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        """Return an array of ``shape`` and ``image.dtype`` holding the fill for one region."""
        raise NotImplementedError(f"{type(self).__name__} implements neither pixels nor paint")

    def paint(self, image: np.ndarray, area: FillArea, rng: np.random.Generator) -> np.ndarray:
        """Return the fill of ``area.extent``: an array of its shape and ``image.dtype``.

        The default asks :meth:`pixels` for the extent's shape.
        """
        x0, y0, x1, y1 = area.extent
        return self.pixels(image, (y1 - y0, x1 - x0, *image.shape[2:]), rng)

    def check(self, dtype: np.dtype, channels: int | None) -> None:
        """Raise the ValueError a call would raise for images of ``dtype`` and ``channels``.

        ``channels`` is None for (H, W) images. The default paints a one-pixel probe image.
        """
        shape = (1, 1) if channels is None else (1, 1, channels)
        probe = np.zeros(shape, dtype)
        area = FillArea((0, 0, 1, 1), (0, 0, 1, 1), np.ones((1, 1), np.uint8))
        self.paint(probe, area, np.random.default_rng(0))

    def __repr__(self) -> str:
        return repr(self.spec)


def _channels(image: np.ndarray) -> int:
    return 1 if image.ndim == 2 else image.shape[2]


def _filled(image: np.ndarray, shape: tuple[int, ...], values: Any) -> np.ndarray:
    """Return an array of ``shape`` and ``image.dtype`` filled with ``values``."""
    values = np.asarray(values)
    if image.ndim == 2 or values.ndim == 0 or values.size == 1:
        return np.full(shape, values.reshape(-1)[0], image.dtype)
    out = np.empty(shape, image.dtype)
    # One row, copied down: ~20x faster than broadcasting C values over every pixel.
    out.reshape(shape[0], -1)[:] = np.tile(values.astype(image.dtype), shape[1])
    return out


def _to_dtype(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Float ``values`` in the dtype's units, rounded (halves up) and clipped for integers."""
    if np.dtype(dtype).kind in "ui":
        return np.clip(np.floor(values + 0.5), 0, value_max(dtype)).astype(dtype)
    return np.clip(values, 0.0, 1.0).astype(dtype, copy=False)


def _per_channel(values: Any, name: str) -> tuple[float, ...]:
    """One finite number, or a non-empty sequence of them, as a tuple; ``name`` for errors."""
    if isinstance(values, np.ndarray):
        values = values.tolist()
    seq = (values,) if isinstance(values, numbers.Real) else values
    if not isinstance(seq, Sequence) or isinstance(seq, str | bytes) or len(seq) == 0:
        raise TypeError(f"{name} must be a number or a sequence of numbers; got {values!r}")
    for v in seq:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ValueError(f"{name} must hold finite numbers; got {values!r}")
    return tuple(float(v) for v in seq)


def _match_channels(values: tuple[float, ...], channels: int, what: str) -> np.ndarray:
    if len(values) not in (1, channels):
        raise ValueError(
            f"{what} has {len(values)} values but the image has {channels} channel(s); "
            f"give one value or {channels}"
        )
    return np.broadcast_to(np.array(values, np.float64), (channels,))


class Constant(Fill):
    """A fixed value: one number, or one per channel, in the image's units."""

    def __init__(self, spec: Any, values: tuple[float, ...] | None = None) -> None:
        self.spec = spec
        self.values = values  # None means "white": the dtype's maximum
        self._resolved: dict[tuple[np.dtype, int], float | tuple[float, ...]] = {}
        self._block: np.ndarray | None = None  # see _kept_pixels()

    def channel_values(self, image: np.ndarray) -> float | tuple[float, ...]:
        """Return the fill for ``image``: one value, or one per channel, checked against it."""
        key = (image.dtype, _channels(image))
        resolved = self._resolved.get(key)
        if resolved is None:
            resolved = self._resolved[key] = self._resolve(*key)
        return resolved

    def _resolve(self, dtype: np.dtype, channels: int) -> float | tuple[float, ...]:
        if self.values is None:
            return value_max(dtype)
        values = self.values
        if len(values) != 1 and len(values) != channels:
            raise ValueError(
                f"fill has {len(values)} values but the image has {channels} channel(s); "
                f"give one value or {channels}"
            )
        top = value_max(dtype)  # float images are 0..1 throughout the library
        if any(not 0 <= v <= top for v in values):
            raise ValueError(
                f"fill values must lie in [0, {top:g}] for a {dtype} image; got {self.spec!r}"
            )
        return _collapse(values, dtype)

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        values = self.channel_values(image)
        if isinstance(values, float):
            return np.full(shape, values, image.dtype)
        return _filled(image, shape, values)

    def _kept_pixels(
        self, image: np.ndarray, h: int, w: int, rng: np.random.Generator
    ) -> np.ndarray:
        """Return the fill of an ``(h, w)`` region of ``image``, a read-only view of a kept block.

        The compositor paints from it (it only reads it), so that painting allocates and fills
        nothing from call to call; blocks above :data:`_BLOCK_BYTES` are made afresh.
        """
        block = getattr(self, "_block", None)  # None too in a fill unpickled from 0.1.0
        if (
            block is None
            or block.shape[0] < h
            or block.shape[1] < w
            or block.dtype != image.dtype
            or block.shape[2:] != image.shape[2:]
        ):
            shape = (h, w, *image.shape[2:])
            if block is not None and block.dtype == image.dtype and block.shape[2:] == shape[2:]:
                shape = (max(h, block.shape[0]), max(w, block.shape[1]), *shape[2:])
            pixels = self.pixels(image, shape, rng)
            if pixels.nbytes > _BLOCK_BYTES:
                return pixels[:h, :w]
            pixels.flags.writeable = False
            self._block = block = pixels
        return block[:h, :w]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_block"] = None  # a cache, rebuilt at the first call
        return state


def _collapse(values: tuple[float, ...], dtype: np.dtype) -> float | tuple[float, ...]:
    """Round for integer dtypes (halves up); one value if all channels are equal."""
    if np.dtype(dtype).kind in "ui":
        values = tuple(float(math.floor(v + 0.5)) for v in values)
    if all(v == values[0] for v in values):
        return values[0]
    return values


class Normalized(Constant):
    """A constant given in a pipeline's normalised space, painted in the image's own units.

    A pipeline that normalises with ``(x - mean) / std`` (torchvision's ``Normalize``, timm's
    and MMPose's data preprocessors) turns the painted pixel into ``value``: the pixel is
    ``mean + value * std`` of full intensity. ``Normalized(0)`` paints the dataset's mean colour,
    which is what erasing with 0 after normalisation (timm's ``RandomErasing(mode="const")``,
    torchvision's ``RandomErasing(value=0)`` placed after ``Normalize``) paints.

    Parameters
    ----------
    value : float or sequence of float
        The normalised value, one or one per channel. Default 0.
    mean, std : float or sequence of float
        The pipeline's normalisation, in fractions of full intensity (0..1, as torchvision's
        ``Normalize`` takes them for float images), one or one per channel. Default ImageNet's
        RGB statistics (:data:`IMAGENET_MEAN`, :data:`IMAGENET_STD`); for MMPose's 0..255
        values, divide its ``mean`` and ``std`` by 255 (and list them in the image's channel
        order, B, G, R for its BGR images).

    Raises
    ------
    ValueError
        If a ``std`` is not positive, or, at the call, if the value lies outside the dtype's
        range (``mean + value * std`` outside [0, 1]) or the counts do not match the channels.
    """

    def __init__(
        self,
        value: float | Sequence[float] = 0.0,
        mean: float | Sequence[float] = IMAGENET_MEAN,
        std: float | Sequence[float] = IMAGENET_STD,
    ) -> None:
        self.value = _per_channel(value, "value")
        self.mean = _per_channel(mean, "mean")
        self.std = _per_channel(std, "std")
        if any(s <= 0 for s in self.std):
            raise ValueError(f"std must be positive; got {std!r}")
        spec = {"name": "normalized", "value": list(self.value), "mean": list(self.mean),
                "std": list(self.std)}  # fmt: skip
        super().__init__(spec, self.value)

    def _resolve(self, dtype: np.dtype, channels: int) -> float | tuple[float, ...]:
        value = _match_channels(self.value, channels, "Normalized value")
        mean = _match_channels(self.mean, channels, "Normalized mean")
        std = _match_channels(self.std, channels, "Normalized std")
        fraction = mean + value * std
        if ((fraction < -1e-9) | (fraction > 1 + 1e-9)).any():
            raise ValueError(
                f"Normalized(value={list(self.value)}) is the intensity "
                f"{np.round(fraction, 4).tolist()} of full scale, outside [0, 1]: no pixel of "
                f"the image normalises to it"
            )
        top = value_max(dtype)
        return _collapse(tuple((np.clip(fraction, 0.0, 1.0) * top).tolist()), dtype)

    def __repr__(self) -> str:
        return f"Normalized(value={self.value}, mean={self.mean}, std={self.std})"


class Mean(Fill):
    """The image's per-channel mean (rounded for integer images)."""

    spec = "mean"

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        return _filled(image, shape, _rounded(_mean(image), image.dtype))


class BoxMean(Fill):
    """The per-channel mean of the person box's pixels (rounded for integer images)."""

    spec = "box_mean"

    def paint(  # noqa: D102
        self, image: np.ndarray, area: FillArea, rng: np.random.Generator
    ) -> np.ndarray:
        x0, y0, x1, y1 = area.box
        ex0, ey0, ex1, ey1 = area.extent
        shape = (ey1 - ey0, ex1 - ex0, *image.shape[2:])
        inside = image[y0:y1, x0:x1] if x1 > x0 and y1 > y0 else image
        return _filled(image, shape, _rounded(_mean(inside), image.dtype))


def _mean(image: np.ndarray) -> np.ndarray:
    """Per-channel mean, float64 (C,)."""
    channels = _channels(image)
    if channels <= 4:
        return np.array(cv2.mean(image)[:channels])
    return image.reshape(-1, channels).mean(axis=0, dtype=np.float64)


def _rounded(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    return np.floor(values + 0.5) if np.dtype(dtype).kind in "ui" else values


class RandomColour(Fill):
    """One colour per occlusion, each channel uniform over the dtype's range."""

    spec = "random"

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        return _filled(image, shape, random_colours(rng, 1, _channels(image), image.dtype)[0])


def random_colours(rng: np.random.Generator, n: int, channels: int, dtype: np.dtype) -> np.ndarray:
    """Return ``(n, channels)`` colours, each channel uniform over the dtype's range."""
    if np.dtype(dtype).kind in "ui":
        return rng.integers(0, int(value_max(dtype)) + 1, (n, channels))
    return rng.random((n, channels))


class RandomPerShape(Fill):
    """One uniformly random colour per shape of the occlusion (per segment it is one colour)."""

    spec = "random_per_shape"

    def paint(  # noqa: D102
        self, image: np.ndarray, area: FillArea, rng: np.random.Generator
    ) -> np.ndarray:
        x0, y0, x1, y1 = area.extent
        channels = _channels(image)
        if area.shapes is None:
            labels = np.zeros((y1 - y0, x1 - x0), np.int32)
        else:
            labels = area.shapes()
        colours = random_colours(rng, int(labels.max()) + 1, channels, image.dtype)
        out = np.take(colours.astype(image.dtype), labels, axis=0)
        return out if image.ndim == 3 else out[..., 0]


class Noise(Fill):
    """Independent uniform noise per pixel and channel over the dtype's range."""

    spec = "noise"

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        if image.dtype == np.uint8:  # raw bytes are uniform and ~5x faster than integers()
            return np.frombuffer(rng.bytes(math.prod(shape)), np.uint8).reshape(shape)
        if image.dtype.kind in "ui":
            return rng.integers(0, int(value_max(image.dtype)) + 1, shape, dtype=image.dtype)
        return rng.random(shape, dtype=image.dtype)


class GaussianNoise(Fill):
    """Independent Gaussian noise per pixel and channel, clipped to the dtype's range.

    Parameters
    ----------
    mean, std : float, sequence of float, or None
        The noise's mean and standard deviation per channel (one value, or one per channel),
        in fractions of full intensity (0..1). None (the default, the fill ``"gaussian"``):
        the image's own per-channel mean and standard deviation. ``GaussianNoise(IMAGENET_MEAN,
        IMAGENET_STD)`` paints what timm's ``RandomErasing(mode="pixel")`` paints after
        normalisation (standard normal values there).

    Raises
    ------
    ValueError
        For a negative ``std`` or non-finite values; at the call, if the counts do not match
        the channels.
    """

    def __init__(
        self,
        mean: float | Sequence[float] | None = None,
        std: float | Sequence[float] | None = None,
    ) -> None:
        self.mean = None if mean is None else _per_channel(mean, "mean")
        self.std = None if std is None else _per_channel(std, "std")
        if self.std is not None and any(s < 0 for s in self.std):
            raise ValueError(f"std must not be negative; got {std!r}")
        if self.mean is None and self.std is None:
            self.spec: Any = "gaussian"
        else:
            self.spec = {"name": "gaussian",
                         "mean": None if self.mean is None else list(self.mean),
                         "std": None if self.std is None else list(self.std)}  # fmt: skip

    def statistics(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the (C,) float64 mean and standard deviation in the image's units."""
        channels, top = _channels(image), value_max(image.dtype)
        if self.mean is None or self.std is None:
            if channels <= 4:
                mean_own, std_own = cv2.meanStdDev(image)
            else:
                flat = image.reshape(-1, channels)
                mean_own, std_own = flat.mean(0, dtype=np.float64), flat.std(0, dtype=np.float64)
        if self.mean is None:
            mean = np.asarray(mean_own, np.float64).reshape(-1)[:channels]
        else:
            mean = _match_channels(self.mean, channels, "GaussianNoise mean") * top
        if self.std is None:
            std = np.asarray(std_own, np.float64).reshape(-1)[:channels]
        else:
            std = _match_channels(self.std, channels, "GaussianNoise std") * top
        return mean, std

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        return self._noise(image, math.prod(shape[:2]), rng).reshape(shape)

    def paint(  # noqa: D102
        self, image: np.ndarray, area: FillArea, rng: np.random.Generator
    ) -> np.ndarray:
        # Noise only where the mask shows it (a third of the extent, typically): the pixels
        # of the extent outside the mask are never shown, so they are left unset.
        x0, y0, x1, y1 = area.extent
        where = np.flatnonzero(area.mask[y0:y1, x0:x1])
        out = np.empty((y1 - y0, x1 - x0, *image.shape[2:]), image.dtype)
        out.reshape(len(out.reshape(-1)) // _channels(image), -1)[where] = self._noise(
            image, len(where), rng
        )
        return out

    def _noise(self, image: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """Return (n, C) noise values of the image's dtype."""
        mean, std = self.statistics(image)
        # Channel-major: each channel's values are one contiguous row (numpy broadcasts a
        # per-channel factor over a short last axis several times slower).
        values = rng.standard_normal((_channels(image), n), dtype=np.float32)
        values *= std.astype(np.float32)[:, None]
        integer = image.dtype.kind in "ui"
        values += (mean + 0.5 if integer else mean).astype(np.float32)[:, None]
        # Clipped to [0, max] after adding 1/2, truncating is rounding halves up, in the range.
        np.clip(values, 0.0, value_max(image.dtype), out=values)
        return values.T.astype(image.dtype)

    def __repr__(self) -> str:
        if self.spec == "gaussian":
            return "'gaussian'"
        return f"GaussianNoise(mean={self.mean}, std={self.std})"


class Blur(Fill):
    """The image itself, blurred: the occluded pixels show a blur of what they hide.

    Parameters
    ----------
    sigma : float or None
        Standard deviation of the blur in pixels, the same along both axes. None (the default,
        the fill ``"blur"``): :data:`BLUR_BOX_FRACTION` of the person box's diagonal, at least
        1 pixel, so that a person is blurred alike at every image size.

    Notes
    -----
    Below :data:`BOX_BLUR_MIN_SIGMA` the blur is a Gaussian kernel ``2 * ceil(3 * sigma) + 1``
    pixels wide. From it on, it is three successive box blurs whose widths approximate the
    Gaussian's variance (Kovesi's widths, :func:`box_blur_widths`: a standard deviation within
    3% of ``sigma``), at a cost that does not grow with ``sigma`` (docs/benchmarks.md). The
    image is mirrored at its borders (OpenCV's ``BORDER_REFLECT_101``) for every pass, in the
    per-image and the batched paths alike; the sums are taken in float and integer images are
    rounded (halves up) once, at the end.
    """

    def __init__(self, sigma: float | None = None) -> None:
        if sigma is not None:
            if isinstance(sigma, bool) or not isinstance(sigma, numbers.Real):
                raise TypeError(f"sigma must be a number or None; got {sigma!r}")
            if not (math.isfinite(sigma) and sigma > 0):
                raise ValueError(f"sigma must be a positive number of pixels; got {sigma!r}")
            sigma = float(sigma)
        self.sigma = sigma
        self.spec: Any = "blur" if sigma is None else {"name": "blur", "sigma": sigma}

    def sigma_for(self, box: Box) -> float:
        """Return the sigma used for a person ``box``, in pixels."""
        if self.sigma is not None:
            return self.sigma
        return max(1.0, BLUR_BOX_FRACTION * math.hypot(box[2] - box[0], box[3] - box[1]))

    def paint(  # noqa: D102
        self, image: np.ndarray, area: FillArea, rng: np.random.Generator
    ) -> np.ndarray:
        sigma = self.sigma_for(area.box)
        radius = blur_radius(sigma)
        h, w = image.shape[:2]
        x0, y0, x1, y1 = area.extent
        # The extent and every pixel its kernels read (mirrored where the image ends there).
        px0, py0 = max(x0 - radius, 0), max(y0 - radius, 0)
        px1, py1 = min(x1 + radius, w), min(y1 + radius, h)
        window = image[py0:py1, px0:px1]
        if window.ndim == 3 and window.shape[2] > 512:  # OpenCV's limit on channels
            blurred = np.stack([_blur(window[..., c], sigma) for c in range(window.shape[2])], 2)
        else:
            blurred = _blur(window, sigma).reshape(window.shape)
        return blurred[y0 - py0 : y1 - py0, x0 - px0 : x1 - px0]

    def __repr__(self) -> str:
        return "'blur'" if self.sigma is None else f"Blur(sigma={self.sigma:g})"


BOX_BLUR_MIN_SIGMA = 6.0
"""From this sigma on (in pixels), :class:`Blur` is three box blurs instead of a Gaussian kernel."""


def box_blur_widths(sigma: float) -> tuple[int, int, int]:
    """Return the widths of the three box blurs that approximate a Gaussian of ``sigma``.

    Odd widths ``wl`` and ``wl + 2``, as many of each as brings their summed variance
    ``(w**2 - 1) / 12`` closest to ``sigma**2`` (Kovesi, "Fast almost-Gaussian filtering", 2010).
    """
    ideal = math.sqrt(12.0 * sigma * sigma / 3 + 1.0)
    wl = math.floor(ideal)
    wl -= 1 if wl % 2 == 0 else 0
    m = round((12.0 * sigma * sigma - 3 * wl * wl - 12 * wl - 9) / (-4 * wl - 4))
    m = min(max(m, 0), 3)
    widths = [wl] * m + [wl + 2] * (3 - m)
    return widths[0], widths[1], widths[2]


def blur_radius(sigma: float) -> int:
    """Return how far :class:`Blur` reads around a pixel for ``sigma``, in pixels."""
    if sigma < BOX_BLUR_MIN_SIGMA:
        return max(1, math.ceil(3.0 * sigma))
    return sum((w - 1) // 2 for w in box_blur_widths(sigma))


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Blur an (H, W) or (H, W, C <= 512) image as :class:`Blur` defines it."""
    border = cv2.BORDER_REFLECT_101
    # Summed in float (float32 holds 8-bit sums exactly enough; 16-bit and float64 images are
    # summed in float64) and rounded once: OpenCV's integer blurs round in fixed point.
    work = np.float32 if image.dtype in (np.uint8, np.float32) else np.float64
    x: np.ndarray = image.astype(work)
    if sigma < BOX_BLUR_MIN_SIGMA:
        k = 2 * blur_radius(sigma) + 1
        x = cv2.GaussianBlur(x, (k, k), sigma, sigmaY=sigma, borderType=border)
    else:
        for w in box_blur_widths(sigma):
            x = cv2.blur(x, (w, w), borderType=border)
    return _to_dtype(x, image.dtype)


_NAMED: dict[str, Callable[[], Fill]] = {
    "black": lambda: Constant("black", (0.0,)),
    "white": lambda: Constant("white", None),
    "mean": Mean,
    "box_mean": BoxMean,
    "random": RandomColour,
    "random_per_shape": RandomPerShape,
    "noise": Noise,
    "gaussian": GaussianNoise,
    "blur": Blur,
}

_PARAMETRISED: dict[str, Callable[..., Fill]] = {
    "normalized": Normalized,
    "gaussian": GaussianNoise,
    "blur": Blur,
}


def parse_fill(fill: FillSpec | Fill) -> Fill:
    """Turn a fill specification into a :class:`Fill`.

    Raises
    ------
    TypeError
        If ``fill`` is not a name, a number, a sequence of numbers, a dict or a Fill.
    ValueError
        For an unknown name, an empty sequence or a non-finite value.
    """
    if isinstance(fill, Fill):
        return fill
    if isinstance(fill, str):
        make = _NAMED.get(fill)
        if make is None:
            raise ValueError(
                f"fill must be one of {', '.join(map(repr, FILL_NAMES))}, a number, one number "
                f"per channel or a Fill; got {fill!r}"
            )
        return make()
    if isinstance(fill, Mapping):
        return _from_mapping(fill)
    if isinstance(fill, np.ndarray):
        fill = fill.tolist()
    values = (fill,) if isinstance(fill, numbers.Real) else fill
    if not isinstance(values, Sequence) or isinstance(values, bytes):
        raise TypeError(
            f"fill must be a name ({', '.join(FILL_NAMES)}), a number, a sequence of "
            f"numbers, a dict or a Fill; got {type(fill).__name__}"
        )
    if len(values) == 0:
        raise ValueError("fill must not be an empty sequence")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise TypeError(f"fill values must be numbers; got {fill!r}")
        if not math.isfinite(v):
            raise ValueError(f"fill values must be finite; got {fill!r}")
    return Constant(fill, tuple(float(v) for v in values))


def _from_mapping(fill: Mapping[str, Any]) -> Fill:
    arguments = dict(fill)
    name = arguments.pop("name", None)
    make = _PARAMETRISED.get(name) if isinstance(name, str) else None
    if make is None:
        raise ValueError(
            f"a fill given as a dict needs 'name', one of {', '.join(map(repr, _PARAMETRISED))}; "
            f"got {dict(fill)!r}"
        )
    try:
        return make(**arguments)
    except TypeError as e:
        raise TypeError(f"fill {dict(fill)!r}: {e}") from None


def composite(
    image: np.ndarray,
    mask: np.ndarray,
    extent: Box | None,
    fill: Fill,
    rng: np.random.Generator,
    *,
    box: Box | None = None,
    shapes: Callable[[], np.ndarray] | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Return a copy of ``image`` with ``fill`` painted where ``mask`` is nonzero.

    Parameters
    ----------
    image : numpy.ndarray
        (H, W) or (H, W, C) image; not modified.
    mask : numpy.ndarray
        uint8 (H, W), nonzero where to paint; zero everywhere outside ``extent``.
    extent : tuple of int or None
        ``(x0, y0, x1, y1)`` region holding all of the mask's nonzero pixels; only this region is
        touched. None paints nothing.
    fill : Fill
        What to paint.
    rng : numpy.random.Generator
        Source of the random fills.
    box : tuple of int, optional
        The person box, for the fills that read it (default: the whole image).
    shapes : callable, optional
        The shape index of each pixel of ``extent`` (see :attr:`FillArea.shapes`).
    out : numpy.ndarray, optional
        A copy of ``image`` (of its shape and dtype) to paint into and return, instead of a
        new copy.
    """
    out = image.copy() if out is None else out
    if extent is None:
        return out
    if box is None:
        box = (0, 0, image.shape[1], image.shape[0])
    x0, y0, x1, y1 = extent
    dst = out[y0:y1, x0:x1]
    kind = type(fill)
    if isinstance(fill, Constant) and kind.paint is Fill.paint and kind.pixels is Constant.pixels:
        pixels = fill._kept_pixels(image, y1 - y0, x1 - x0, rng)
    else:
        pixels = fill.paint(image, FillArea(extent, box, mask, shapes), rng)
    if pixels.shape != dst.shape or pixels.dtype != dst.dtype:
        raise ValueError(
            f"{type(fill).__name__} painted an array of shape {pixels.shape} and dtype "
            f"{pixels.dtype}; the region needs {dst.shape} and {dst.dtype}"
        )
    region = mask[y0:y1, x0:x1]
    if dst.ndim == 2 or dst.shape[2] <= _CV_CHANNELS:
        cv2.copyTo(pixels, region, dst)
    else:  # OpenCV's Python arrays take at most a few hundred channels; numpy takes any number
        np.copyto(dst, pixels, where=(region != 0)[..., None])
    return out
