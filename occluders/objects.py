"""Object occluders: real object segments from a bank, pasted with alpha blending.

:class:`Objects` draws 1-7 segments (the paper's count), their relative sizes, positions and
flips; the shared degree controller (:func:`occluders.control.solve`) then finds the one scale at
which the union of their occluded pixels (opacity >= 0.5) covers the requested fraction of the
box, and the segments are alpha-blended at that scale, later ones on top.

Each segment is a :class:`Segment` shape: it is scaled about its *anchor*, the opaque pixel
deepest inside the object (stored in the bank), which sits at a uniform position in the box.
Because a disk around the anchor stays opaque at every scale, a large enough scale covers the
whole box, so every degree is reachable. Scaling is a sub-pixel affine warp (bilinear, after
an area-averaged power-of-two reduction when shrinking by more than 2x), so coverage grows
smoothly with the scale and the controller meets the degree tightly.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import cv2
import numpy as np

from . import params
from .bank import OPAQUE, SegmentBank, as_bank
from .control import DEFAULT_TOLERANCE, FINE_MAX_FACTOR, MAX_FINE_EVALS, search, solve
from .layout import Layout, Shape
from .occluder import Occluder, register
from .occlusion import Box, Occlusion, box_area

_MIN_MAGNIFICATION = 0.5  # bilinear warps shrink by at most 2x; below, a reduced level is used
_CACHE = 4  # patches remembered per segment (the search revisits its last few scales)

FIT_ANGLES = tuple(math.radians(a) for a in (3.0, -3.0, 6.0, -6.0, 10.0, -10.0))
"""Tilts (radians) :meth:`Segment.fit` tries, in order, when scaling alone misses the degree."""


class Segment(Shape):
    """An RGBA object segment whose size follows the scale, anchored at a fixed image point.

    At scale ``s`` one stored pixel spans ``factor * s`` image pixels, and the segment's
    anchor pixel ``anchor`` (column, row of the stored segment) lies at the image point
    ``(cx, cy)``. The shape covers the pixels where the warped alpha is at least 128
    (opacity >= 0.5).

    Parameters
    ----------
    rgba : numpy.ndarray
        uint8 (h, w, 4) straight-alpha segment (not modified).
    cx, cy : float
        Image position of the anchor, in pixels (continuous coordinates: pixel ``(i, j)``
        spans ``[i, i + 1) x [j, j + 1)``).
    factor : float
        Image pixels per stored pixel at scale 1.
    anchor : (int, int)
        The anchor's column and row in the stored segment.
    opaque : int
        Stored pixels with alpha >= 128 (for the nominal area).
    flip : bool
        Mirror the segment left to right (about the anchor).
    clip : (int, int, int, int), optional
        Image region ``(x0, y0, x1, y1)`` outside which nothing is ever computed (the image).
    tolerance : float
        Pixels within which :meth:`fit` may stop.

    Notes
    -----
    Coverage grows smoothly with the scale except where a straight, axis-aligned edge (a box,
    or an object cut by its image's border) crosses a whole row of the box at once. :meth:`fit`
    therefore fine-tunes the scale first and, only if that cannot meet the tolerance, also
    tilts the segment by a few degrees (at most :data:`FIT_ANGLES`), which spreads such an edge
    over several rows.
    """

    __slots__ = (
        "_cache",
        "_levels",
        "anchor",
        "clip",
        "cx",
        "cy",
        "factor",
        "fixed",
        "flip",
        "rgba",
        "tolerance",
    )

    def __init__(
        self,
        rgba: np.ndarray,
        cx: float,
        cy: float,
        factor: float,
        anchor: tuple[int, int],
        opaque: int,
        flip: bool = False,
        clip: Box | None = None,
        tolerance: float = 0.5,
    ) -> None:
        self.rgba, self.cx, self.cy, self.factor = rgba, cx, cy, factor
        self.anchor, self.flip, self.clip, self.tolerance = anchor, flip, clip, tolerance
        self.area = opaque * factor * factor
        self.fixed: tuple[float, float] | None = None  # (scale, angle) set by fit()
        self._levels: dict[int, list[Any]] = {}
        self._cache: dict[tuple[float, float], tuple[Any, ...] | None] = {}

    # -- geometry ---------------------------------------------------------------------------

    def _level(self, m: int) -> list[Any]:
        """Level ``m``: ``[alpha, None, rgba]`` at 2**-m of the stored size."""
        level = self._levels.get(m)
        if level is None:
            rgba = self.rgba
            if m > 0:
                rgba = cv2.resize(rgba, _level_size(rgba.shape, m), interpolation=cv2.INTER_AREA)
            level = [np.ascontiguousarray(rgba[..., 3]), None, rgba]
            self._levels[m] = level
        return level

    def _geometry(self, scale: float, angle: float = 0.0) -> tuple[Any, ...] | None:
        """Return ``(m, matrix, x0, y0, x1, y1)`` of the patch, or None if it is empty.

        ``angle`` tilts the segment about its anchor (radians, clockwise on screen).
        """
        k = self.factor * scale
        h, w = self.rgba.shape[:2]
        if not k > 0 or k * min(h, w) < 0.25:
            return None
        if k >= _MIN_MAGNIFICATION:
            m, wl, hl, kx, ky = 0, w, h, k, k
            ax, ay = self.anchor[0] + 0.5, self.anchor[1] + 0.5
        else:
            m = min(math.ceil(math.log2(_MIN_MAGNIFICATION / k)), 30)
            wl, hl = _level_size(self.rgba.shape, m)
            gx, gy = wl / w, hl / h
            kx, ky = k / gx, k / gy
            ax, ay = (self.anchor[0] + 0.5) * gx, (self.anchor[1] + 0.5) * gy
        sx = -kx if self.flip else kx
        cx, cy = self.cx, self.cy
        # Level continuous coordinates p map to image ones as (cx, cy) + L (p - anchor).
        if angle == 0.0:
            l00, l01, l10, l11 = sx, 0.0, 0.0, ky
            if self.flip:
                x0, x1 = math.floor(cx - kx * (wl - ax)), math.ceil(cx + kx * ax)
            else:
                x0, x1 = math.floor(cx - kx * ax), math.ceil(cx + kx * (wl - ax))
            y0, y1 = math.floor(cy - ky * ay), math.ceil(cy + ky * (hl - ay))
        else:
            c, s = math.cos(angle), math.sin(angle)
            l00, l01, l10, l11 = c * sx, -s * ky, s * sx, c * ky
            # Extent of the level rectangle [0, wl] x [0, hl]: per axis, a sum of two ranges.
            ex0, ex1 = sorted((-l00 * ax, l00 * (wl - ax)))
            ey0, ey1 = sorted((-l01 * ay, l01 * (hl - ay)))
            fx0, fx1 = sorted((-l10 * ax, l10 * (wl - ax)))
            fy0, fy1 = sorted((-l11 * ay, l11 * (hl - ay)))
            x0, x1 = math.floor(cx + ex0 + ey0), math.ceil(cx + ex1 + ey1)
            y0, y1 = math.floor(cy + fx0 + fy0), math.ceil(cy + fx1 + fy1)
        clip = self.clip
        if clip is not None:
            x0, y0 = max(x0, clip[0]), max(y0, clip[1])
            x1, y1 = min(x1, clip[2]), min(y1, clip[3])
        if x1 <= x0 or y1 <= y0:
            return None
        # Pixel indices: image pixel x0 + j has centre x0 + j + 0.5, level pixel i centre i + 0.5.
        dx, dy = 0.5 - ax, 0.5 - ay
        tx = cx + l00 * dx + l01 * dy - x0 - 0.5
        ty = cy + l10 * dx + l11 * dy - y0 - 0.5
        matrix = np.array([[l00, l01, tx], [l10, l11, ty]])
        return (m, matrix, x0, y0, x1, y1)

    def _patch_at(self, key: tuple[float, float]) -> tuple[Any, ...] | None:
        cache = self._cache
        if key in cache:
            return cache[key]
        geo = self._geometry(*key)
        if geo is None:
            entry = None
        else:
            m, matrix, x0, y0, x1, y1 = geo
            alpha = cv2.warpAffine(
                self._level(m)[0],
                matrix,
                (x1 - x0, y1 - y0),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            covered = cv2.threshold(alpha, OPAQUE - 1, 1, cv2.THRESH_BINARY)[1]
            entry = (x0, y0, alpha, covered, m, matrix)
        if len(cache) >= _CACHE:
            del cache[next(iter(cache))]
        cache[key] = entry
        return entry

    def _key(self, scale: float) -> tuple[float, float]:
        return self.fixed if self.fixed is not None else (scale, 0.0)

    def patch(self, scale: float) -> tuple[Any, ...] | None:
        """Return ``(x0, y0, alpha, covered, m, matrix)`` at ``scale``, or None if empty.

        ``alpha`` is the warped uint8 alpha of the image region ``x0 : x0 + width``,
        ``y0 : y0 + height``, ``covered`` its 0/1 map of alpha >= 128. Results are cached, so
        the controller's repeated scales and the final composite warp once. After
        :meth:`fit`, the fitted geometry is used whatever the scale.
        """
        return self._patch_at(self._key(scale))

    def colour(self, scale: float, bgr: bool = False) -> tuple[Any, ...] | None:
        """Return ``(x0, y0, alpha, colour)`` at ``scale``: also the warped uint8 RGB (or BGR)."""
        p = self.patch(scale)
        if p is None:
            return None
        x0, y0, alpha, _, m, matrix = p
        # Warping the 4 interleaved channels is faster than 3; the warped alpha is not used
        # (the blend uses ``alpha``, the one the mask was measured on).
        rgba = cv2.warpAffine(
            self._level(m)[2],
            matrix,
            (alpha.shape[1], alpha.shape[0]),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        colour = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR if bgr else cv2.COLOR_RGBA2RGB)
        return x0, y0, alpha, colour

    # -- Shape interface ----------------------------------------------------------------------

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:  # noqa: D102
        p = self._patch_at(self.fixed if self.fixed is not None else (scale, 0.0))
        if p is None:
            return
        px, py, covered = p[0] - ox, p[1] - oy, p[3]
        ph, pw = covered.shape
        ch, cw = canvas.shape
        x0, y0 = max(px, 0), max(py, 0)
        x1, y1 = min(px + pw, cw), min(py + ph, ch)
        if x1 > x0 and y1 > y0:
            sub = canvas[y0:y1, x0:x1]
            cv2.bitwise_or(sub, covered[y0 - py : y1 - py, x0 - px : x1 - px], dst=sub)

    def bounds(self, scale: float) -> tuple[float, float, float, float]:  # noqa: D102
        p = self.patch(scale)
        if p is None:
            return (self.cx, self.cy, self.cx, self.cy)
        h, w = p[2].shape
        return (p[0], p[1], p[0] + w, p[1] + h)

    def fit(self, canvas: np.ndarray, box: Box, added: float, scale: float) -> bool:
        """Find the scale (and if needed a small tilt) at which the segment adds ``added`` pixels.

        ``canvas`` holds the other shapes in exactly ``box``. The scale is searched in
        ``[0, 3 * scale]`` first; if no scale is within :attr:`tolerance`, each tilt of
        :data:`FIT_ANGLES` is tried with a short search of its own. The best geometry is kept.
        """
        free = np.subtract(1, canvas, dtype=np.uint8)  # pixels the other shapes leave free
        ox, oy = box[0], box[1]
        tol = self.tolerance

        def adds(z: float, angle: float) -> int:
            p = self._patch_at((scale * math.sqrt(z), angle))
            if p is None:
                return 0
            sub, src = _overlap(free, ox, oy, p[0], p[1], p[3])
            return 0 if sub is None else cv2.countNonZero(cv2.bitwise_and(sub, src))

        z_max = FINE_MAX_FACTOR**2
        c1 = adds(1.0, 0.0)
        if c1 < added:
            lo, hi, below = (1.0, c1), None, (0.0, 0)
            z0 = 1.0 + (added - c1) / c1 if c1 > 0 else 2.0
        else:
            lo, hi, below = (0.0, 0), (1.0, c1), None
            z0 = max(added, 0.0) / c1 if c1 > 0 else 0.0
        z, cz, _, _ = search(
            lambda z: adds(z, 0.0), float, added, tol, lo, hi, min(z0, z_max), z_max,
            MAX_FINE_EVALS, below,
        )  # fmt: skip
        best = (abs(c1 - added), 1.0, 0.0)
        if z == z and abs(cz - added) < best[0]:
            best = (abs(cz - added), z, 0.0)
        for angle in FIT_ANGLES:
            if best[0] <= tol:
                break
            za, ca, _, _ = search(
                lambda z, a=angle: adds(z, a), float, added, tol, (0.0, 0), None, best[1],
                z_max, 4,
            )  # fmt: skip
            if za == za and abs(ca - added) < best[0]:
                best = (abs(ca - added), za, angle)
        self.fixed = (scale * math.sqrt(best[1]), best[2])
        return True

    def unfit(self) -> None:  # noqa: D102
        self.fixed = None


def _level_size(shape: tuple[int, ...], m: int) -> tuple[int, int]:
    d = float(1 << m)
    return max(math.floor(shape[1] / d + 0.5), 1), max(math.floor(shape[0] / d + 0.5), 1)


def _overlap(
    canvas: np.ndarray, ox: int, oy: int, px: int, py: int, patch: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Return the overlapping views of ``canvas`` (origin ``ox, oy``) and ``patch`` (``px, py``)."""
    ph, pw = patch.shape
    ch, cw = canvas.shape
    x0, y0 = max(px - ox, 0), max(py - oy, 0)
    x1, y1 = min(px + pw - ox, cw), min(py + ph - oy, ch)
    if x1 <= x0 or y1 <= y0:
        return None, None
    src = patch[y0 + oy - py : y1 + oy - py, x0 + ox - px : x1 + ox - px]
    return canvas[y0:y1, x0:x1], src


# ---------------------------------------------------------------------------------------------
# Compositing


def _blend(region: np.ndarray, alpha: np.ndarray, colour: np.ndarray) -> None:
    """Alpha-blend the uint8 RGB/BGR ``colour`` into ``region`` (any supported dtype) in place."""
    dtype = region.dtype
    if dtype == np.uint8 and region.ndim == 3 and region.shape[2] == 3:
        # (colour * a + region * (255 - a)) / 255 in 16 bits, rounded once.
        a3 = cv2.merge((alpha, alpha, alpha))
        total = cv2.add(
            cv2.multiply(colour, a3, dtype=cv2.CV_16U),
            cv2.multiply(region, cv2.bitwise_not(a3), dtype=cv2.CV_16U),
        )
        region[...] = cv2.convertScaleAbs(total, alpha=1.0 / 255.0)
        return
    channels = 1 if region.ndim == 2 else region.shape[2]
    if channels >= 3:
        values = colour.astype(np.float32)
        if channels > 3:  # further channels (an alpha, ...) become fully opaque/intense
            values = np.concatenate(
                [values, np.full((*values.shape[:2], channels - 3), 255.0, np.float32)], axis=2
            )
    else:
        gray = cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY).astype(np.float32)
        if channels == 2:
            values = np.stack([gray, np.full_like(gray, 255.0)], axis=2)
        else:
            values = gray if region.ndim == 2 else gray[..., None]
    work = np.float64 if dtype == np.float64 else np.float32
    if dtype == np.uint16:
        values *= 257.0
    elif dtype.kind == "f":
        values *= 1.0 / 255.0
    a = alpha.astype(work) * (1.0 / 255.0)
    if values.ndim == 3:
        a = a[..., None]
    base = region.astype(work)
    mixed = base + a * (values.astype(work) - base)
    if dtype.kind in "ui":
        np.floor(mixed + 0.5, out=mixed)
    region[...] = mixed.astype(dtype)


def _meta_table(bank: SegmentBank) -> np.ndarray:
    """Per segment of ``bank``: opaque pixels, anchor column, anchor row, inradius (float64)."""
    return np.stack(
        [
            bank.column("opaque").astype(np.float64),
            bank.column("anchor_x").astype(np.float64),
            bank.column("anchor_y").astype(np.float64),
            bank.column("inradius"),
        ],
        axis=1,
    )


@register
class Objects(Occluder):
    """Real object segments from a bank, alpha-blended, sized to the requested degree.

    Each occlusion draws ``count`` segments uniformly from the bank (with replacement), a
    relative size for each from ``size``, a position (the segment's anchor, its deepest opaque
    pixel, uniform in the box; segments may extend past the box) and, with ``flip``, a
    left-right mirror with probability 1/2. The controller then scales them all by one factor
    until the union of their pixels with opacity >= 0.5 covers the degree, fine-tuning the
    largest. Pixels no segment touches are unchanged; pixels under a segment's soft edge with
    opacity below 0.5 are blended but not counted as occluded.

    Parameters
    ----------
    bank : SegmentBank or path
        The segments (see ``occluders voc extract``).
    count : int or (int, int)
        Number of segments, uniform in this inclusive range. Default (1, 7), as the paper.
    size : float or (float, float)
        Range of relative linear sizes (square root of the opaque area), drawn uniformly, then
        scaled by the common factor; only ``hi / lo`` matters. Default (0.2, 1.0), the
        paper's scale range.
    flip : bool
        Mirror each segment left-right with probability 1/2. Default True.
    classes : str or sequence of str, optional
        Use only segments of these classes.
    split : {"train", "test"}, optional
        Use only segments of this split of the bank (see ``occluders bank split``).
    bgr : bool
        The images are BGR (e.g. read with OpenCV); the RGB segments are swapped to match.
    tolerance : float
        See :class:`~occluders.Occluder`.

    Notes
    -----
    Images may be uint8, uint16 or float (0..1), with 1 channel (the segment's luminance is
    pasted), 2 (luminance, then full intensity), 3 (RGB) or more (RGB, then full intensity, so
    an RGBA image becomes opaque under the objects).

    Examples
    --------
    >>> objects = Objects("voc_bank", split="train")  # doctest: +SKIP
    >>> res = objects(image, bbox=(20, 10, 200, 250), degree=0.3, rng=0)  # doctest: +SKIP
    """

    name = "objects"

    def __init__(
        self,
        bank: SegmentBank | str | os.PathLike[str],
        count: int | Sequence[int] = (1, 7),
        size: float | Sequence[float] = (0.2, 1.0),
        *,
        flip: bool = True,
        classes: str | Iterable[str] | None = None,
        split: str | None = None,
        bgr: bool = False,
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(tolerance=tolerance)
        self.count = params.count_range(count, "count")
        self.size = params.positive_range(size, "size")
        if not isinstance(flip, bool):
            raise TypeError(f"flip must be True or False; got {flip!r}")
        if not isinstance(bgr, bool):
            raise TypeError(f"bgr must be True or False; got {bgr!r}")
        self.flip, self.bgr = flip, bgr
        full = as_bank(bank)
        self.classes = (
            None
            if classes is None
            else ((classes,) if isinstance(classes, str) else tuple(classes))
        )
        self.split = split
        self.bank = full.filter(classes=self.classes, split=split)
        if len(self.bank) == 0:
            raise ValueError(
                f"bank {str(full.path)!r} has no segments"
                + (f" of classes {list(self.classes)}" if self.classes else "")
                + (f" in split {split!r}" if split else "")
            )
        self._meta = _meta_table(self.bank)

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:
        """Draw the segments of one occlusion of ``box``; see the class docstring."""
        return self._layout(rng, box, None)

    def _layout(self, rng: np.random.Generator, box: Box, clip: Box | None) -> Layout:
        n = int(rng.integers(self.count[0], self.count[1] + 1))
        picks = rng.integers(0, len(self.bank), n)
        u = rng.random((n, 4)).tolist()
        meta = self._meta[picks].tolist()
        bx0, by0, bx1, by1 = box
        bw, bh = bx1 - bx0, by1 - by0
        diag = math.hypot(bw, bh)
        unit = math.sqrt(bw * bh)  # relative size 1: opaque area equal to the box's at scale 1
        lo, hi = self.size
        tol = max(self.tolerance * bw * bh, 0.5)
        shapes, reach = [], []
        for j, ((a, b, c, f), (opaque, ax, ay, inradius)) in enumerate(zip(u, meta, strict=True)):
            rel = (lo + (hi - lo) * c) / hi
            factor = unit * rel / math.sqrt(opaque)
            seg = Segment(
                self.bank.read_at(int(picks[j])),  # a copy: workers keep no mapped pages
                bx0 + a * bw,
                by0 + b * bh,
                factor,
                (int(ax), int(ay)),
                int(opaque),
                flip=self.flip and f < 0.5,
                clip=clip,
                tolerance=tol,
            )
            shapes.append(seg)
            reach.append(max(inradius - 1.0, 0.5) * factor)  # opaque radius at scale 1
        fine = max(range(n), key=lambda i: shapes[i].area)
        # A segment's opaque disk around its anchor (inside the box) covers the box once its
        # radius reaches the box diagonal.
        max_scale = (diag + 2.0) / max(reach)
        return Layout(tuple(shapes), exponent=2.0, max_scale=max_scale, fine=fine)

    def _occlude(
        self, image: np.ndarray, box: Box, degree: float, rng: np.random.Generator
    ) -> Occlusion:
        h, w = image.shape[:2]
        layout = self._layout(rng, box, (0, 0, w, h))
        mask = np.zeros((h, w), np.uint8)
        solution = solve(layout, box, degree, self.tolerance, mask)
        out = image.copy()
        for i, seg in enumerate(layout.shapes):
            scale = solution.fine_scale if i == layout.fine else solution.scale
            painted = seg.colour(scale, self.bgr)  # type: ignore[attr-defined]
            if painted is None:
                continue
            x0, y0, alpha, colour = painted
            ph, pw = alpha.shape
            _blend(out[y0 : y0 + ph, x0 : x0 + pw], alpha, colour)
        achieved = solution.covered / box_area(box)
        return Occlusion(out, mask.view(np.bool_), achieved, box, degree, self.name)

    def _params(self) -> dict[str, Any]:
        return {
            "bank": str(self.bank.path),
            "count": self.count,
            "size": self.size,
            "flip": self.flip,
            "classes": self.classes,
            "split": self.split,
            "bgr": self.bgr,
            "tolerance": self.tolerance,
        }
