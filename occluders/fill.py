"""Fills: what an occluder paints, and the compositor that paints it under the mask.

A fill is given as

* ``"black"`` (the default everywhere, the paper's solid black shapes) or ``"white"``;
* a number, or one number per channel, in the image's own units (0-255 for uint8,
  0-65535 for uint16, 0-1 for float images; others raise a ValueError at the call);
* ``"mean"``: the image's per-channel mean;
* ``"random"``: one uniformly random colour per occlusion;
* ``"noise"``: independent uniform noise per pixel and channel.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Sequence

import cv2
import numpy as np

from .occlusion import Box

FillSpec = str | float | Sequence[float]
"""What the ``fill`` arguments accept; see the module docstring."""

FILL_NAMES = ("black", "white", "mean", "random", "noise")

_CV_CHANNELS = 4  # images with more channels are composited by numpy


_VALUE_MAX = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}


def value_max(dtype: np.dtype) -> float:
    """Return the value of full intensity for an image dtype: the integer maximum, or 1.0."""
    return _VALUE_MAX.get(np.dtype(dtype), 1.0)


class Fill(ABC):
    """Makes the pixels an occluder paints."""

    spec: FillSpec

    @abstractmethod
    def pixels(
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        """Return an array of ``shape`` and ``image.dtype`` holding the fill for one region."""

    def __repr__(self) -> str:
        return repr(self.spec)


class Constant(Fill):
    """A fixed value: one number, or one per channel, in the image's units."""

    def __init__(self, spec: FillSpec, values: tuple[float, ...] | None = None) -> None:
        self.spec = spec
        self.values = values  # None means "white": the dtype's maximum
        self._resolved: dict[tuple[np.dtype, int], float | tuple[float, ...]] = {}

    def channel_values(self, image: np.ndarray) -> float | tuple[float, ...]:
        """Return the fill for ``image``: one value, or one per channel, checked against it."""
        channels = 1 if image.ndim == 2 else image.shape[2]
        key = (image.dtype, channels)
        resolved = self._resolved.get(key)
        if resolved is None:
            resolved = self._resolved[key] = self._resolve(image.dtype, channels)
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
        if dtype.kind in "ui":
            values = tuple(float(math.floor(v + 0.5)) for v in values)
        if all(v == values[0] for v in values):
            return values[0]
        return values

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        values = self.channel_values(image)
        if isinstance(values, float):
            return np.full(shape, values, image.dtype)
        out = np.empty(shape, image.dtype)
        out[...] = values
        return out


class Mean(Fill):
    """The image's per-channel mean (rounded for integer images)."""

    spec = "mean"

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        channels = 1 if image.ndim == 2 else image.shape[2]
        if channels <= 4:
            mean = np.array(cv2.mean(image)[:channels])
        else:
            mean = image.reshape(-1, channels).mean(axis=0, dtype=np.float64)
        if image.dtype.kind in "ui":
            mean = np.floor(mean + 0.5)
        out = np.empty(shape, image.dtype)
        out[...] = mean if image.ndim == 3 else mean[0]
        return out


class RandomColour(Fill):
    """One colour per occlusion, each channel uniform over the dtype's range."""

    spec = "random"

    def pixels(  # noqa: D102
        self, image: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
    ) -> np.ndarray:
        channels = 1 if image.ndim == 2 else image.shape[2]
        colour: np.ndarray
        if image.dtype.kind in "ui":
            colour = rng.integers(0, int(value_max(image.dtype)) + 1, channels)
        else:
            colour = rng.random(channels)
        out = np.empty(shape, image.dtype)
        out[...] = colour if image.ndim == 3 else colour[0]
        return out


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


def parse_fill(fill: FillSpec | Fill) -> Fill:
    """Turn a fill specification into a :class:`Fill`.

    Raises
    ------
    TypeError
        If ``fill`` is not a string, a number or a sequence of numbers.
    ValueError
        For an unknown name, an empty sequence or a non-finite value.
    """
    if isinstance(fill, Fill):
        return fill
    if isinstance(fill, str):
        if fill == "black":
            return Constant(fill, (0.0,))
        if fill == "white":
            return Constant(fill, None)
        if fill == "mean":
            return Mean()
        if fill == "random":
            return RandomColour()
        if fill == "noise":
            return Noise()
        raise ValueError(
            f"fill must be one of {', '.join(map(repr, FILL_NAMES))}, a number or one number "
            f"per channel; got {fill!r}"
        )
    if isinstance(fill, np.ndarray):
        fill = fill.tolist()
    values = (fill,) if isinstance(fill, numbers.Real) else fill
    if not isinstance(values, Sequence) or isinstance(values, bytes):
        raise TypeError(
            f"fill must be a name ({', '.join(FILL_NAMES)}), a number or a sequence of "
            f"numbers; got {type(fill).__name__}"
        )
    if len(values) == 0:
        raise ValueError("fill must not be an empty sequence")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise TypeError(f"fill values must be numbers; got {fill!r}")
        if not math.isfinite(v):
            raise ValueError(f"fill values must be finite; got {fill!r}")
    return Constant(fill, tuple(float(v) for v in values))


def composite(
    image: np.ndarray,
    mask: np.ndarray,
    extent: Box | None,
    fill: Fill,
    rng: np.random.Generator,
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
    """
    out = image.copy()
    if extent is None:
        return out
    x0, y0, x1, y1 = extent
    dst = out[y0:y1, x0:x1]
    pixels = fill.pixels(image, dst.shape, rng)
    region = mask[y0:y1, x0:x1]
    if dst.ndim == 2 or dst.shape[2] <= _CV_CHANNELS:
        cv2.copyTo(pixels, region, dst)
    else:  # OpenCV's Python arrays take at most a few hundred channels; numpy takes any number
        np.copyto(dst, pixels, where=(region != 0)[..., None])
    return out
