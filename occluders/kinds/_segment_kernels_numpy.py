"""The segment kernels in numpy, for installs whose compiled module could not be built.

``occluders/kinds/_segment_kernels.c`` is compiled at install; where that fails (no C compiler),
:mod:`occluders.kinds.objects` runs on this module instead. It has the same functions with the same
arguments and gives the same bits (``tests/test_segment_kernels.py`` runs every kernel test on
both), only slower. The sampling rule is the C file's: bilinear interpolation of the RGBA segment
at the preimage of each pixel centre, in 16.16 fixed point with 8-bit weights, zero outside the
segment; a pixel is covered where the rounded alpha is >= 128.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

_ONE = 1 << 16
_HALF_A = 1 << 15
_MAX_LEVEL = 30

Map = tuple[int, int, int, int, int, int, int, int, int, int]
"""A segment's patch box ``x0, y0, x1, y1`` and fixed-point map ``u0, v0, dux, duy, dvx, dvy``."""


def _llround(v: float) -> int:
    """C's llround: the nearest integer, halves away from zero."""
    a = abs(v)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1
    return -r if v < 0 else r


def _real(v: Any) -> float:
    if isinstance(v, str | bytes):
        raise TypeError(f"must be real number, not {type(v).__name__}")
    return float(v)


def _rgba(rgba: Any, name: str = "rgba") -> np.ndarray:
    if not (
        isinstance(rgba, np.ndarray)
        and rgba.dtype == np.uint8
        and rgba.ndim == 3
        and rgba.shape[2] == 4
        and rgba.flags.c_contiguous
    ):
        raise TypeError(f"{name} must be a C-contiguous (h, w, 4) uint8 array")
    return rgba


def _plane(a: Any, ndim: int, name: str) -> np.ndarray:
    if not (
        isinstance(a, np.ndarray)
        and a.dtype == np.uint8
        and a.ndim == ndim
        and a.flags.c_contiguous
        and a.flags.writeable
    ):
        raise TypeError(f"{name} must be a writable C-contiguous uint8 array")
    return a


def _canvas(a: Any) -> np.ndarray:
    if not (
        isinstance(a, np.ndarray)
        and a.dtype == np.uint8
        and a.ndim == 2
        and a.flags.writeable
        and a.strides[1] == 1
        and a.strides[0] >= a.shape[1]
    ):
        raise TypeError("canvas must be a writable 2-D uint8 array whose rows are contiguous")
    return a


def _setup(
    h: int, w: int, ax: float, ay: float, kx: float, ky: float, cx: float, cy: float,
    angle: float, flip: bool,
) -> Map | None:  # fmt: skip
    """Return the C file's setup_warp: the patch box and map, or None if the patch is empty."""
    finite = math.isfinite
    if not (kx > 0.0 and ky > 0.0) or not all(finite(t) for t in (kx, ky, cx, cy, angle)):
        return None
    if w == 0 or h == 0:
        return None
    sx = -kx if flip else kx
    c, s = (math.cos(angle), math.sin(angle)) if angle != 0.0 else (1.0, 0.0)
    l00, l01, l10, l11 = c * sx, -s * ky, s * sx, c * ky
    qx, qy = [], []
    for k in range(4):
        dx = (float(w) if k & 1 else 0.0) - ax
        dy = (float(h) if k & 2 else 0.0) - ay
        qx.append(cx + l00 * dx + l01 * dy)
        qy.append(cy + l10 * dx + l11 * dy)
    minx, maxx, miny, maxy = min(qx), max(qx), min(qy), max(qy)
    if not (maxx - minx < 1e8) or not (maxy - miny < 1e8) or abs(minx) > 1e8 or abs(miny) > 1e8:
        return None  # absurd scales cover nothing that can be stored
    x0, x1, y0, y1 = math.floor(minx), math.ceil(maxx), math.floor(miny), math.ceil(maxy)
    if x1 <= x0 or y1 <= y0:
        return None
    det = l00 * l11 - l01 * l10
    i00, i01, i10, i11 = l11 / det, -l01 / det, -l10 / det, l00 / det
    px0, py0 = float(x0) + 0.5 - cx, float(y0) + 0.5 - cy
    u = ax + i00 * px0 + i01 * py0 - 0.5
    v = ay + i10 * px0 + i11 * py0 - 0.5
    fixed = (_llround(t * _ONE) for t in (u, v, i00, i01, i10, i11))
    return (x0, y0, x1, y1, *fixed)  # type: ignore[return-value]


def _parse(seg: tuple[Any, ...]) -> tuple[np.ndarray, Map | None]:
    """Parse the nine segment arguments into the pixels and their map."""
    rgba = _rgba(seg[0])
    ax, ay, kx, ky, cx, cy, angle = (_real(t) for t in seg[1:8])
    h, w = rgba.shape[:2]
    return rgba, _setup(h, w, ax, ay, kx, ky, cx, cy, angle, bool(seg[8]))


def _clip(m: Map, x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, int, int] | None:
    xa, ya, xb, yb = max(m[0], x0), max(m[1], y0), min(m[2], x1), min(m[3], y1)
    return (xa, ya, xb, yb) if xa < xb and ya < yb else None


def _values(rgba: np.ndarray, m: Map, window: tuple[int, int, int, int], alpha_only: bool):
    """Return the rounded RGBA (or alpha) of the image pixels ``window`` of the patch (int32)."""
    x0, y0, _, _, u0, v0, dux, duy, dvx, dvy = m
    xa, ya, xb, yb = window
    h, w = rgba.shape[:2]
    xs = np.arange(xa - x0, xb - x0, dtype=np.int64)
    ys = np.arange(ya - y0, yb - y0, dtype=np.int64)[:, None]
    src = rgba[..., 3:] if alpha_only else rgba
    padded = np.zeros((h + 2, w + 2, src.shape[2]), np.int32)  # zero outside the segment
    padded[1:-1, 1:-1] = src
    if duy == 0 and dvx == 0:  # untilted: a column fixes the horizontal taps, a row the vertical
        u, v = u0 + xs * dux, v0 + ys[:, 0] * dvy
        i, j = u >> 16, v >> 16
        fx, fy = ((u >> 8) & 255).astype(np.int32), ((v >> 8) & 255).astype(np.int32)
        rows = np.clip(np.concatenate([j + 1, j + 2]), 0, h + 1)
        used, where = np.unique(rows, return_inverse=True)  # each source row interpolated once
        picked = padded[used]
        gx, fx3 = (256 - fx)[:, None], fx[:, None]
        across = (
            picked[:, np.clip(i + 1, 0, w + 1)] * gx + picked[:, np.clip(i + 2, 0, w + 1)] * fx3
        )
        top, bot = across[where[: len(j)]], across[where[len(j) :]]
        fy3 = fy[:, None, None]
        return (top * (256 - fy3) + bot * fy3 + _HALF_A) >> 16
    u = u0 + xs * dux + ys * duy
    v = v0 + xs * dvx + ys * dvy
    i, j = u >> 16, v >> 16
    fx = ((u >> 8) & 255).astype(np.int32)[..., None]
    fy = ((v >> 8) & 255).astype(np.int32)[..., None]
    i0, i1 = np.clip(i + 1, 0, w + 1), np.clip(i + 2, 0, w + 1)
    j0, j1 = np.clip(j + 1, 0, h + 1), np.clip(j + 2, 0, h + 1)
    top = padded[j0, i0] * (256 - fx) + padded[j0, i1] * fx
    bot = padded[j1, i0] * (256 - fx) + padded[j1, i1] * fx
    return (top * (256 - fy) + bot * fy + _HALF_A) >> 16


def _cover_map(canvas: np.ndarray, ox: int, oy: int, mode: int, rgba: np.ndarray, m: Map) -> int:
    window = _clip(m, ox, oy, ox + canvas.shape[1], oy + canvas.shape[0])
    if window is None:
        return 0
    hit = _values(rgba, m, window, True)[..., 0] >= 128
    xa, ya, xb, yb = window
    c = canvas[ya - oy : yb - oy, xa - ox : xb - ox]
    count = int(np.count_nonzero(hit & (c == 0)))
    if mode == 0:
        c |= hit.view(np.uint8)
    return count


def _paste_map(
    image: np.ndarray, mask: np.ndarray | None, bgr: bool, rgba: np.ndarray, m: Map
) -> None:
    window = _clip(m, 0, 0, image.shape[1], image.shape[0])
    if window is None:
        return
    val = _values(rgba, m, window, False)
    xa, ya, xb, yb = window
    a = val[..., 3:]
    colour = val[..., 2::-1] if bgr else val[..., :3]
    region = image[ya:yb, xa:xb]
    total = colour * a + region.astype(np.int32) * (255 - a) + 128
    region[...] = (total + (total >> 8)) >> 8  # round(total / 255), as the C file's div255
    if mask is not None:
        mask[ya:yb, xa:xb] |= (a[..., 0] >= 128).view(np.uint8)


def _cover_args(canvas: Any, ox: Any, oy: Any, mode: Any) -> tuple[np.ndarray, int, int, int]:
    ox, oy, mode = operator.index(ox), operator.index(oy), operator.index(mode)
    if mode not in (0, 1):
        raise ValueError("mode must be 0 (draw) or 1 (count)")
    return _canvas(canvas), ox, oy, mode


def _paste_args(image: Any, mask: Any, bgr: Any) -> tuple[np.ndarray, np.ndarray | None, bool]:
    bgr = bool(bgr)
    image = _plane(image, 3, "image")
    if image.shape[2] != 3:
        raise ValueError("image must have 3 channels")
    if mask is not None:
        mask = _plane(mask, 2, "mask")
        if mask.shape != image.shape[:2]:
            raise ValueError("mask must have the image's (H, W)")
    return image, mask, bgr


def geometry(*seg: Any) -> tuple[int, int, int, int] | None:
    """``geometry(rgba, ax, ay, kx, ky, cx, cy, angle, flip)``: the patch box, or None."""
    if len(seg) != 9:
        raise TypeError("geometry() takes 9 arguments")
    m = _parse(seg)[1]
    return None if m is None else m[:4]


def cover(canvas: Any, ox: Any, oy: Any, mode: Any, *seg: Any) -> int:
    """Draw (mode 0: OR in 1) or count (mode 1) the covered pixels that are 0 in ``canvas``."""
    if len(seg) != 9:
        raise TypeError("cover() takes 13 arguments")
    canvas, ox, oy, mode = _cover_args(canvas, ox, oy, mode)
    rgba, m = _parse(seg)
    return 0 if m is None else _cover_map(canvas, ox, oy, mode, rgba, m)


def cover_all(canvas: Any, ox: Any, oy: Any, mode: Any, segments: Any) -> int:
    """:func:`cover` summed over a list of 9-tuples, in order."""
    if not isinstance(segments, list):
        raise TypeError("cover_all() takes a canvas, ox, oy, mode and a list")
    canvas, ox, oy, mode = _cover_args(canvas, ox, oy, mode)
    count = 0
    for seg in segments:
        if not isinstance(seg, tuple) or len(seg) != 9:
            raise TypeError("each segment must be a 9-tuple")
        rgba, m = _parse(seg)
        if m is not None:
            count += _cover_map(canvas, ox, oy, mode, rgba, m)
    return count


def sample(alpha: Any, rgb: Any, x0: Any, y0: Any, bgr: Any, *seg: Any) -> None:
    """Write the warped alpha (h, w) and colour (h, w, 3) of the window at pixel (x0, y0)."""
    if len(seg) != 9:
        raise TypeError("sample() takes 14 arguments")
    x0, y0 = operator.index(x0), operator.index(y0)
    bgr = bool(bgr)
    alpha, rgb = _plane(alpha, 2, "alpha"), _plane(rgb, 3, "rgb")
    if rgb.shape != (*alpha.shape, 3):
        raise ValueError("rgb must have shape (h, w, 3) of alpha's (h, w)")
    alpha[...] = 0
    rgb[...] = 0
    rgba, m = _parse(seg)
    window = None if m is None else _clip(m, x0, y0, x0 + alpha.shape[1], y0 + alpha.shape[0])
    if window is None:
        return
    val = _values(rgba, m, window, False)  # type: ignore[arg-type]
    xa, ya, xb, yb = window
    alpha[ya - y0 : yb - y0, xa - x0 : xb - x0] = val[..., 3]
    rgb[ya - y0 : yb - y0, xa - x0 : xb - x0] = val[..., 2::-1] if bgr else val[..., :3]


def paste(image: Any, mask: Any, bgr: Any, *seg: Any) -> None:
    """Alpha-blend the segment into an (H, W, 3) uint8 image; OR 1 into ``mask`` where covered."""
    if len(seg) != 9:
        raise TypeError("paste() takes 12 arguments")
    image, mask, bgr = _paste_args(image, mask, bgr)
    rgba, m = _parse(seg)
    if m is not None:
        _paste_map(image, mask, bgr, rgba, m)


def paste_all(image: Any, mask: Any, bgr: Any, segments: Any) -> None:
    """:func:`paste` for each 9-tuple of a list, in order."""
    if not isinstance(segments, list):
        raise TypeError("paste_all() takes an image, a mask, bgr and a list")
    image, mask, bgr = _paste_args(image, mask, bgr)
    for seg in segments:
        if not isinstance(seg, tuple) or len(seg) != 9:
            raise TypeError("each segment must be a 9-tuple")
        rgba, m = _parse(seg)
        if m is not None:
            _paste_map(image, mask, bgr, rgba, m)


def _halve(src: np.ndarray) -> np.ndarray:
    h, w = src.shape[:2]
    s = np.zeros((h + h % 2, w + w % 2, 4), np.int32)  # odd sides pad with zero pixels
    s[:h, :w] = src
    blocks = s[0::2, 0::2] + s[1::2, 0::2] + s[0::2, 1::2] + s[1::2, 1::2]
    return ((blocks + 2) >> 2).astype(np.uint8)


def halve(src: Any, dst: Any) -> None:
    """2x2 block means of an RGBA image, rounded, odd sides zero-padded, into ``dst``."""
    src = _rgba(src, "src")
    dst = _plane(dst, 3, "dst")
    h, w = src.shape[:2]
    if dst.shape != ((h + 1) // 2, (w + 1) // 2, 4):
        raise ValueError("dst must have shape (ceil(h / 2), ceil(w / 2), 4)")
    dst[...] = _halve(src)


class Group:
    """Untilted segments drawn and pasted at a common scale (see the C file's ``Group``)."""

    def __init__(self, segments: list[tuple[Any, ...]]) -> None:
        if not isinstance(segments, list):
            raise TypeError("Group() takes a list")
        self._segs = []
        for seg in segments:
            if not isinstance(seg, tuple) or len(seg) != 7:
                raise TypeError(
                    "each segment must be a 7-tuple (rgba, ax, ay, factor, cx, cy, flip)"
                )
            rgba = _rgba(seg[0])
            ax, ay, factor, cx, cy = (_real(t) for t in seg[1:6])
            self._segs.append(({0: rgba}, ax, ay, factor, cx, cy, bool(seg[6])))

    def __len__(self) -> int:
        return len(self._segs)

    def _maps(self, scale: float):
        """Each segment's (pixels, map) at ``scale``, reduced levels made when first needed."""
        for levels, ax, ay, factor, cx, cy, flip in self._segs:
            k = factor * scale
            h, w = levels[0].shape[:2]
            if k >= 0.5 and k < math.inf:
                m, px = _setup(h, w, ax, ay, k, k, cx, cy, 0.0, flip), levels[0]
            elif not k > 0.0 or k * min(h, w) < 0.25 or not math.isfinite(k):
                continue
            else:
                lv = min(math.ceil(math.log2(0.5 / k)), _MAX_LEVEL)
                for j in range(1, lv + 1):  # keyed, so that threads sharing a group agree
                    if j not in levels:
                        levels.setdefault(j, _halve(levels[j - 1]))
                px, d = levels[lv], float(1 << lv)
                m = _setup(
                    px.shape[0], px.shape[1], ax / d, ay / d, k * d, k * d, cx, cy, 0.0, flip
                )
            if m is not None:
                yield px, m

    def cover(self, canvas: Any, ox: Any, oy: Any, mode: Any, *scale: Any) -> int:
        """:func:`cover_all` of the segments at ``scale``."""
        if len(scale) != 1:
            raise TypeError("cover() takes a canvas, ox, oy, mode and a scale")
        s = _real(scale[0])
        canvas, ox, oy, mode = _cover_args(canvas, ox, oy, mode)
        return sum(_cover_map(canvas, ox, oy, mode, px, m) for px, m in self._maps(s))

    def paste(self, image: Any, mask: Any, bgr: Any, *scale: Any) -> None:
        """:func:`paste_all` of the segments at ``scale``."""
        if len(scale) != 1:
            raise TypeError("paste() takes an image, a mask, bgr and a scale")
        s = _real(scale[0])
        image, mask, bgr = _paste_args(image, mask, bgr)
        for px, m in self._maps(s):
            _paste_map(image, mask, bgr, px, m)
