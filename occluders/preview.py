"""Preview grids: one image showing several occluder kinds at several degrees."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from skimage import data

from .occlusion import Box, clip_box

DEFAULT_IMAGE_BOX: Box = (18, 12, 368, 512)
"""Person box of :func:`default_image` (scikit-image's astronaut photograph), x1/y1 exclusive."""

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BOX_COLOUR = (0, 220, 0)
_TEXT_COLOUR = (20, 20, 20)
_BACKGROUND = 255


def default_image() -> tuple[np.ndarray, Box]:
    """Return the embedded default: the astronaut photograph (512x512 RGB) and its person box."""
    return data.astronaut(), DEFAULT_IMAGE_BOX


def _text(canvas: np.ndarray, text: str, x: int, y: int, scale: float = 0.5) -> None:
    cv2.putText(canvas, text, (x, y), _FONT, scale, _TEXT_COLOUR, 1, cv2.LINE_AA)


def _fit(image: np.ndarray, box: Box, side: int) -> tuple[np.ndarray, Box]:
    """Resize ``image`` so that its longer side is ``side``; scale ``box`` with it."""
    h, w = image.shape[:2]
    f = side / max(h, w)
    size = (max(round(w * f), 1), max(round(h * f), 1))
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    small = cv2.resize(image, size, interpolation=interp)
    return small, tuple(round(v * f) for v in box)  # type: ignore[return-value]


def to_rgb8(image: np.ndarray) -> np.ndarray:
    """Convert an image of any supported dtype and channel count to uint8 RGB for display."""
    if image.dtype != np.uint8:
        top = 65535.0 if image.dtype == np.uint16 else 1.0
        image = np.clip(image.astype(np.float64) / top * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        image = image[..., None]
    c = image.shape[2]
    if c == 1:
        return np.repeat(image, 3, axis=2)
    if c == 2:
        return np.concatenate([image, image[..., :1]], axis=2)
    return np.ascontiguousarray(image[..., :3])


def preview_grid(
    image: np.ndarray,
    bbox: Sequence[float] | None,
    occluders: Sequence[tuple[str, object]],
    degrees: Sequence[float],
    seed: int = 0,
    cell: int = 256,
) -> np.ndarray:
    """Render a grid: rows are occluders, columns are target degrees.

    Each cell shows the occluded image with the person box drawn and is labelled with the
    target and the achieved degree. Cell ``(row, col)`` uses the generator
    ``numpy.random.default_rng((seed, row, col))``, so a cell does not change when other rows
    or columns are added.

    Parameters
    ----------
    image : numpy.ndarray
        Any image the occluders accept.
    bbox : sequence of 4 numbers or None
        Person box ``(x0, y0, x1, y1)``, exclusive ends; None for the whole image.
    occluders : sequence of (str, occluder)
        Row label and occluder (anything called as ``occ(image, bbox, degree=, rng=)``).
    degrees : sequence of float
        Target degrees, one column each.
    seed : int
        Base seed.
    cell : int
        Longer side of each cell's image, in pixels.

    Returns
    -------
    numpy.ndarray
        The grid as a uint8 RGB image.
    """
    box = clip_box(bbox, image.shape)
    label_w, header_h, caption_h, pad = 110, 28, 22, 6
    first, _ = _fit(to_rgb8(image), box, cell)
    ch, cw = first.shape[:2]
    rows, cols = len(occluders), len(degrees)
    grid = np.full(
        (header_h + rows * (ch + caption_h + pad), label_w + cols * (cw + pad), 3),
        _BACKGROUND,
        np.uint8,
    )
    for c, degree in enumerate(degrees):
        _text(grid, f"degree {degree:.0%}", label_w + c * (cw + pad) + 4, header_h - 9)
    for r, (name, occluder) in enumerate(occluders):
        top = header_h + r * (ch + caption_h + pad)
        _text(grid, name, 6, top + caption_h + ch // 2)
        for c, degree in enumerate(degrees):
            rng = np.random.default_rng((seed, r, c))
            res = occluder(image, box, degree=degree, rng=rng)
            small, sbox = _fit(to_rgb8(res.image), res.box, cell)
            small = np.ascontiguousarray(small)
            cv2.rectangle(small, sbox[:2], (sbox[2] - 1, sbox[3] - 1), _BOX_COLOUR, 2)
            left = label_w + c * (cw + pad)
            _text(grid, f"achieved {res.degree:.1%}", left + 4, top + caption_h - 7, 0.45)
            grid[top + caption_h : top + caption_h + ch, left : left + cw] = small
    return grid
