"""The fills of :func:`occluders.torch.occlude_batch`: each library fill, for a whole batch.

Each function returns the fill of every pixel as a tensor broadcastable to the ``(B, C, H, W)``
images, of their dtype: ``(B, C, 1, 1)`` for the one-colour fills, ``(B, C, H, W)`` for the
per-pixel ones. They follow the per-image definitions of :mod:`occluders.core.fill`: the same
statistics (of the image before occlusion), the same units (numbers in the image's units,
:class:`~occluders.core.fill.Normalized` and :class:`~occluders.core.fill.GaussianNoise` statistics
in
fractions of full intensity), the same rounding (halves up) and clipping, and the same blur
kernel and border. The random fills draw from the batch's ``torch.Generator``, so their values
differ from the per-image path's numpy streams while following the same distributions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ..core.fill import (
    BOX_BLUR_MIN_SIGMA,
    Blur,
    BoxMean,
    Constant,
    Fill,
    GaussianNoise,
    Mean,
    Noise,
    Normalized,
    RandomColour,
    RandomPerShape,
    blur_radius,
    box_blur_widths,
)
from .tensors import INTEGER_MAX

_MAX_FILL_CANVAS = 4  # as occluders.video's: a larger moving canvas is not drawn

_SUPPORTED = (Constant, Normalized, Mean, BoxMean, RandomColour, RandomPerShape, Noise,
              GaussianNoise, Blur)  # fmt: skip

_NUMPY_DTYPES = {torch.uint8: np.uint8, torch.uint16: np.uint16, torch.float64: np.float64}


def check_fill(fill: Fill) -> None:
    """Refuse, by name, a fill the batched path does not paint (a user's own Fill class).

    Raises
    ------
    TypeError
        For any fill but the library's own (a subclass of one included: it may paint
        differently, and would be painted as its base class).
    """
    if type(fill) not in _SUPPORTED:
        raise TypeError(
            f"occlude_batch paints the library's fills (black, white, numbers, Normalized, mean, "
            f"box_mean, random, random_per_shape, noise, gaussian, blur); {type(fill).__name__} "
            f"works with the per-image occluders but not in batches"
        )


def reads_pixels(fill: Fill) -> bool:
    """Tell whether ``fill`` reads the images' pixels (else only their shape and dtype)."""
    if isinstance(fill, GaussianNoise):
        return fill.mean is None or fill.std is None
    return isinstance(fill, Mean | BoxMean | Blur)


def fill_values(
    fill: Fill,
    images: torch.Tensor,
    boxes: torch.Tensor,
    generator: torch.Generator | None,
    shapes: Callable[[], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Return the fill of each pixel: a tensor broadcastable to ``images``, of their dtype.

    Parameters
    ----------
    fill : Fill
        One of the library's fills (see :func:`check_fill`).
    images : torch.Tensor
        (B, C, H, W) images; only their shape, dtype and device are read unless
        :func:`reads_pixels` says otherwise (an expanded view will do then).
    boxes : torch.Tensor
        (B, 4) clipped person boxes ``x0, y0, x1, y1`` (integer-valued).
    generator : torch.Generator or None
        Source of the random fills.
    shapes : callable, optional
        Returns the (B, H, W) int64 index of the topmost shape over each pixel, for
        ``random_per_shape`` (without it, each occlusion is one shape).
    """
    check_fill(fill)
    b, c, h, w = images.shape
    device, dtype = images.device, images.dtype
    if isinstance(fill, Constant):  # Normalized too: its values resolve per dtype and channels
        probe = np.empty((1, 1, c), _NUMPY_DTYPES.get(dtype, np.float32))
        values = fill.channel_values(probe)  # checked against the channels and the dtype's range
        v = torch.tensor(values, dtype=torch.float64, device=device).reshape(1, -1, 1, 1)
        return v.to(dtype)
    if isinstance(fill, Mean):
        return _rounded(_sums(images) / (h * w), dtype)
    if isinstance(fill, BoxMean):
        return _rounded(_box_means(images, boxes), dtype)
    if isinstance(fill, RandomColour):
        return _colours(b, 1, c, dtype, device, generator).view(b, c, 1, 1)
    if isinstance(fill, RandomPerShape):
        return _per_shape(b, c, h, w, dtype, device, generator, shapes)
    if isinstance(fill, Noise):
        return _noise(tuple(images.shape), dtype, device, generator)
    if isinstance(fill, GaussianNoise):
        return _gaussian(fill, images, generator)
    assert isinstance(fill, Blur)
    return _blur(fill, images, boxes)


def _as_float(images: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """``images`` converted to a float ``dtype`` (uint16 by way of int32: few uint16 kernels)."""
    if images.dtype == torch.uint16:
        images = images.to(torch.int32)
    return images.to(dtype)


def _sums(images: torch.Tensor) -> torch.Tensor:
    """(B, C, 1, 1) float64 sums over each image, exact for integer images."""
    top = INTEGER_MAX.get(images.dtype)
    if top is not None:  # torch has few uint16 kernels: summed from an int32 copy
        ints = images if images.dtype == torch.uint8 else images.to(torch.int32)
        # Rows first, in int32 where a row's sum fits: on the CPU about 10x faster than one
        # int64 reduction over both axes.
        rows = torch.int32 if images.shape[3] * top < 2**31 else torch.int64
        total = ints.sum(3, dtype=rows).sum(2, keepdim=True, dtype=torch.int64)
        return total[..., None].to(torch.float64)
    return images.to(torch.float64).sum((2, 3), keepdim=True)


def _rounded(values: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Float64 values in the dtype's units, rounded halves up for integer dtypes."""
    if dtype in INTEGER_MAX:
        return torch.floor(values + 0.5).to(dtype)
    return values.to(dtype)


def _box_means(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """(B, C, 1, 1) float64 mean of each image's box (its whole image where the box is empty)."""
    out = torch.empty((images.shape[0], images.shape[1], 1, 1), dtype=torch.float64,
                      device=images.device)  # fmt: skip
    for i, (x0, y0, x1, y1) in enumerate(boxes.to(torch.int64).tolist()):
        inside = images[i : i + 1, :, y0:y1, x0:x1] if x1 > x0 and y1 > y0 else images[i : i + 1]
        out[i : i + 1] = _sums(inside) / (inside.shape[2] * inside.shape[3])
    return out


def _noise(
    shape: tuple[int, ...], dtype: torch.dtype, device: torch.device,
    generator: torch.Generator | None,
) -> torch.Tensor:  # fmt: skip
    """Uniform noise of ``shape`` over the dtype's range (:class:`~occluders.core.fill.Noise`)."""
    top = INTEGER_MAX.get(dtype)
    if dtype == torch.uint8:
        return torch.randint(0, 256, shape, generator=generator, device=device, dtype=torch.uint8)
    if top is not None:
        noise = torch.randint(
            0, top + 1, shape, generator=generator, device=device, dtype=torch.int32
        )
        return noise.to(dtype)
    return torch.rand(shape, generator=generator, device=device).to(dtype)


def _colours(
    b: int, n: int, c: int, dtype: torch.dtype, device: torch.device,
    generator: torch.Generator | None,
) -> torch.Tensor:  # fmt: skip
    """(B, N, C) colours of the images' dtype, each channel uniform over the dtype's range."""
    top = INTEGER_MAX.get(dtype)
    if top is not None:
        colours = torch.randint(0, top + 1, (b, n, c), generator=generator, device=device)
    else:
        colours = torch.rand((b, n, c), generator=generator, device=device, dtype=torch.float64)
    return colours.to(dtype)


def _per_shape(
    b: int, c: int, h: int, w: int, dtype: torch.dtype, device: torch.device,
    generator: torch.Generator | None, shapes: Callable[[], torch.Tensor] | None,
) -> torch.Tensor:  # fmt: skip
    if shapes is None:
        return _colours(b, 1, c, dtype, device, generator).view(b, c, 1, 1)
    labels = shapes()  # (B, H, W) int64
    n = int(labels.max()) + 1 if labels.numel() else 1
    colours = _colours(b, n, c, dtype, device, generator)  # (B, N, C)
    # uint16 has no gather kernel in older torch: gathered as int32, then converted.
    table = colours.to(torch.int32) if dtype == torch.uint16 else colours
    index = labels.view(b, 1, h * w).expand(b, c, h * w)
    out = torch.gather(table.transpose(1, 2), 2, index)  # (B, C, H * W)
    return out.view(b, c, h, w).to(dtype)


def _gaussian(
    fill: GaussianNoise,
    images: torch.Tensor,
    generator: torch.Generator | None,
    shape: tuple[int, ...] | None = None,
) -> torch.Tensor:
    """Return noise of ``images``' own statistics (where not given), of ``shape`` (theirs)."""
    c = images.shape[1]
    device, dtype = images.device, images.dtype
    top = float(INTEGER_MAX.get(dtype, 1.0))
    work = torch.float64 if dtype == torch.float64 else torch.float32
    if fill.mean is None or fill.std is None:
        x = _as_float(images, torch.float64)
        own_mean = x.mean((2, 3), keepdim=True)
        own_std = x.std((2, 3), keepdim=True, correction=0)

    def given(
        values: tuple[float, ...] | None, own: torch.Tensor | None, what: str
    ) -> torch.Tensor:
        if values is None:
            assert own is not None
            return own
        if len(values) not in (1, c):
            raise ValueError(
                f"GaussianNoise {what} has {len(values)} values but the images have {c} "
                f"channel(s); give one value or {c}"
            )
        t = torch.tensor(values, dtype=torch.float64, device=device) * top
        return t.expand(c).reshape(1, c, 1, 1)

    own = fill.mean is None or fill.std is None
    mean = given(fill.mean, own_mean if own else None, "mean").to(work)
    std = given(fill.std, own_std if own else None, "std").to(work)
    shape = tuple(images.shape) if shape is None else shape
    noise = torch.randn(shape, generator=generator, device=device, dtype=work)
    values = noise.mul_(std).add_(mean)
    if dtype in INTEGER_MAX:
        return values.add_(0.5).floor_().clamp_(0.0, top).to(dtype)
    return values.clamp_(0.0, 1.0).to(dtype)


def clip_fill_values(
    fill: Fill,
    images: torch.Tensor,
    boxes: torch.Tensor,
    generator: torch.Generator | None,
    shapes: Callable[[], torch.Tensor] | None,
    frames: int,
    shifts: torch.Tensor,
) -> torch.Tensor:
    """:func:`fill_values` for the frames of clips, each clip's fill drawn once.

    As :class:`occluders.ClipOccluder` paints: a random colour, each shape's random colour
    and ``"mean"`` (the first frame's) are one per clip; a noise pattern is drawn once per clip,
    on a canvas larger than a frame by the group's largest move, and each frame shows it
    displaced by that frame's ``shifts`` (so it moves with the shapes; a canvas of more than
    four frames' pixels is not drawn, and the frame-sized pattern stays put instead); the
    others are per frame.

    Parameters
    ----------
    fill, boxes, generator, shapes
        As for :func:`fill_values`, for the ``(S * T, C, H, W)`` frames ``images`` of ``S``
        clips of ``frames`` frames each, clip by clip.
    frames : int
        ``T``.
    shifts : torch.Tensor
        ``(S, T, 2)`` int64 ``dx, dy``: each frame's rounded offset of its clip's group.
    """
    check_fill(fill)
    n, c, h, w = images.shape
    clips = n // frames
    first = images[::frames]  # each clip's first frame
    device, dtype = images.device, images.dtype

    def per_frame(t: torch.Tensor) -> torch.Tensor:
        return t.repeat_interleave(frames, 0)

    if isinstance(fill, Mean | RandomColour):
        return per_frame(fill_values(fill, first, boxes[::frames], generator))
    if isinstance(fill, RandomPerShape):
        if shapes is None:
            return per_frame(_colours(clips, 1, c, dtype, device, generator).view(clips, c, 1, 1))
        labels = shapes()
        top = int(labels.max()) + 1 if labels.numel() else 1
        colours = per_frame(_colours(clips, top, c, dtype, device, generator))  # (N, top, C)
        table = colours.to(torch.int32) if dtype == torch.uint16 else colours
        index = labels.view(n, 1, h * w).expand(n, c, h * w)
        return torch.gather(table.transpose(1, 2), 2, index).view(n, c, h, w).to(dtype)
    if not isinstance(fill, Noise | GaussianNoise):
        return fill_values(fill, images, boxes, generator, shapes)
    margin = shifts.abs().amax((0, 1)) + 1 if shifts.numel() else torch.ones(2, dtype=torch.int64)
    mx, my = int(margin[0]), int(margin[1])
    if (h + 2 * my) * (w + 2 * mx) > _MAX_FILL_CANVAS * h * w:
        mx = my = 0
        shifts = torch.zeros_like(shifts)
    shape = (clips, c, h + 2 * my, w + 2 * mx)
    if isinstance(fill, Noise):
        canvas = _noise(shape, dtype, device, generator)
    else:
        canvas = _gaussian(fill, first, generator, shape)
    # Frame pixel (y, x) shows canvas pixel (y - dy + my, x - dx + mx), as numpy's clips do.
    dxy = shifts.to(device).reshape(n, 2)
    rows = torch.arange(h, device=device)[None] - dxy[:, 1:] + my  # (N, H)
    cols = torch.arange(w, device=device)[None] - dxy[:, :1] + mx  # (N, W)
    clip = torch.arange(clips, device=device).repeat_interleave(frames)
    bits = canvas.view(torch.int16) if dtype == torch.uint16 else canvas
    out = bits[
        clip[:, None, None, None],
        torch.arange(c, device=device)[None, :, None, None],
        rows[:, None, :, None],
        cols[:, None, None, :],
    ]
    return out.view(dtype) if dtype == torch.uint16 else out


def _reflect_101(n: int, radius: int, device: torch.device) -> torch.Tensor:
    """Return the indices of ``n`` samples padded by ``radius`` on both sides.

    Mirrored about the ends (OpenCV's BORDER_REFLECT_101: ``dcb|abcd|cba``), repeatedly for a
    radius longer than ``n``.
    """
    i = torch.arange(-radius, n + radius, device=device)
    if n == 1:
        return torch.zeros_like(i)
    period = 2 * (n - 1)
    m = i.abs() % period
    return torch.where(m >= n, period - m, m)


def gaussian_kernel(sigma: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Return the normalised 1-D Gaussian kernel of :class:`~occluders.core.fill.Blur`."""
    r = blur_radius(sigma)
    x = torch.arange(-r, r + 1, dtype=torch.float64, device=device)
    k = torch.exp(-(x * x) / (2.0 * sigma * sigma))
    return (k / k.sum()).to(dtype)


def _box_along(x: torch.Tensor, width: int, dim: int) -> torch.Tensor:
    """Box-blur ``x`` along ``dim`` (2 or 3) by ``width`` (odd), mirrored at the ends.

    Running sums: the cost does not grow with the width.
    """
    n, r = x.shape[dim], width // 2
    padded = x.index_select(dim, _reflect_101(n, r, x.device))
    sums = padded.cumsum(dim)
    zero = torch.zeros_like(sums.narrow(dim, 0, 1))
    sums = torch.cat([zero, sums], dim)
    return (sums.narrow(dim, width, n) - sums.narrow(dim, 0, n)) / width


def _blur_float(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Blur float (B, C, H, W) images as :class:`~occluders.core.fill.Blur` defines it."""
    c = x.shape[1]
    if sigma >= BOX_BLUR_MIN_SIGMA:
        for w in box_blur_widths(sigma):  # each pass mirrored at the borders, as OpenCV's
            x = _box_along(_box_along(x, w, 3), w, 2)
        return x
    r = blur_radius(sigma)
    kernel = gaussian_kernel(sigma, x.dtype, x.device)
    x = x.index_select(3, _reflect_101(x.shape[3], r, x.device))
    x = torch.nn.functional.conv2d(x, kernel.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    x = x.index_select(2, _reflect_101(x.shape[2], r, x.device))
    return torch.nn.functional.conv2d(x, kernel.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def _blur(fill: Blur, images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    b, c, h, w = images.shape
    dtype, device = images.dtype, images.device
    # float32 sums 8-bit values exactly enough; 16-bit and float64 images are summed in float64.
    work = torch.float64 if dtype in (torch.float64, torch.uint16) else torch.float32
    out = torch.empty((b, c, h, w), dtype=dtype, device=device)
    sigmas = [fill.sigma_for((int(x0), int(y0), int(x1), int(y1)))
              for x0, y0, x1, y1 in boxes.tolist()]  # fmt: skip
    # Samples with one sigma are blurred together; the default sigma follows each box's size.
    groups: dict[float, list[int]] = {}
    for i, s in enumerate(sigmas):
        groups.setdefault(s, []).append(i)
    for sigma, members in groups.items():
        index = torch.tensor(members, device=device)
        x = _as_float(_signed_take(images, index), work)
        x = _blur_float(x, sigma)
        if dtype in INTEGER_MAX:
            x = x.add_(0.5).floor_().clamp_(0.0, float(INTEGER_MAX[dtype]))
        else:
            x = x.clamp_(0.0, 1.0)
        blurred = x.to(dtype)
        if dtype == torch.uint16:
            out.view(torch.int16)[index] = blurred.view(torch.int16)
        else:
            out[index] = blurred
    return out


def _signed_take(images: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``images[index]`` for every dtype (torch has no uint16 indexing kernels before 2.9)."""
    if images.dtype == torch.uint16:
        return images.view(torch.int16).index_select(0, index).view(torch.uint16)
    return images.index_select(0, index)


def shape_labels_from_spans(
    spans: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    scale: torch.Tensor,
    width: int,
) -> torch.Tensor:
    """(B, H, W) int64: the index of the last shape (drawn on top) over each pixel, -1 for none.

    ``spans(scale)`` gives the (B, H, N) column ranges ``lo <= x < hi`` of every shape on
    every row (a layout's ``at_rows(rows, shapes_last=True)``).
    """
    lo, hi = spans(scale)
    b, h, n = lo.shape
    cols = torch.arange(width, device=lo.device, dtype=lo.dtype)
    labels = torch.full((b, h, width), -1, dtype=torch.int64, device=lo.device)
    inside = torch.empty((b, h, width), dtype=torch.bool, device=lo.device)
    below = torch.empty_like(inside)
    for k in range(n):  # later shapes are painted over earlier ones
        torch.ge(cols, lo[:, :, k : k + 1], out=inside)
        torch.lt(cols, hi[:, :, k : k + 1], out=below)
        labels.masked_fill_(inside.logical_and_(below), k)
    return labels


__all__ = ["check_fill", "clip_fill_values", "fill_values", "gaussian_kernel", "reads_pixels"]
