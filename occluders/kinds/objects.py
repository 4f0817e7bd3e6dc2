"""Object occluders: real object segments from a bank, pasted with alpha blending.

:class:`Objects` draws 1-7 segments (the paper's count), their relative sizes, positions and
flips; the shared degree controller (:func:`occluders.core.control.solve`) then finds the one scale
at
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

import functools
import importlib
import math
import os
import warnings
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar

import cv2
import numpy as np

from ..bank import OPAQUE, SegmentBank, as_bank
from ..core import params
from ..core.aim import Targets
from ..core.control import DEFAULT_TOLERANCE, Solution, solve
from ..core.layout import Layout, Shape
from ..core.occluder import Occluder, finish, register
from ..core.occlusion import Box, Occlusion, covered_pixels
from ..core.search import FINE_MAX_FACTOR, MAX_FINE_EVALS, search

_kernels: Any
try:
    _kernels = importlib.import_module("occluders.kinds._segment_kernels")
except ImportError:  # installed without a C compiler: the same kernels in numpy, slower
    from . import _segment_kernels_numpy as _kernels

NUMPY_SLOWDOWN = 25
"""How many times slower ``Objects`` runs on the numpy kernels (docs/benchmarks.md measures it)."""

_warned_numpy = False


def _warn_numpy_kernels() -> None:
    """Warn, once per process, that ``Objects`` runs on the numpy kernels (no C compiler)."""
    global _warned_numpy
    if _warned_numpy or _kernels.__name__ != "occluders.kinds._segment_kernels_numpy":
        return
    _warned_numpy = True
    warnings.warn(
        "occluders was installed without its compiled kernels (occluders/kinds/_segment_kernels.c; "
        f"no C compiler?), so occ.Objects uses their numpy version: the same results, about "
        f"{NUMPY_SLOWDOWN} times slower. Install a C compiler and the Python headers, then "
        "reinstall.",
        RuntimeWarning,
        stacklevel=3,
    )


_MIN_MAGNIFICATION = 0.5  # bilinear warps shrink by at most 2x; below, a reduced level is used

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
        Image region ``(x0, y0, x1, y1)`` the segment's bounds are clipped to (the image).
    tolerance : float
        Pixels within which :meth:`fit` may stop.

    Notes
    -----
    Warping is bilinear at the preimage of each pixel centre (16.16 fixed point, 8-bit
    weights, zero outside the segment), from an area-averaged power-of-two reduction of the
    segment when it shrinks by more than 2x. One compiled kernel samples, thresholds and counts
    (``occluders.kinds._segment_kernels``), and the same sampling gives the pasted opacity, so the
    mask and the blend always agree.

    Coverage grows smoothly with the scale except where a straight, axis-aligned edge (a box,
    or an object cut by its image's border) crosses a whole row of the box at once. :meth:`fit`
    therefore fine-tunes the scale first and, only if that cannot meet the tolerance, also
    tilts the segment by a few degrees (at most :data:`FIT_ANGLES`), which spreads such an edge
    over several rows.
    """

    __slots__ = (
        "_ax",
        "_ay",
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
        # The kernels read C-contiguous pixels (a bank's segments are).
        self.rgba = rgba if rgba.flags.c_contiguous else np.ascontiguousarray(rgba)
        self.cx, self.cy, self.factor = cx, cy, factor
        self.anchor, self.flip, self.clip, self.tolerance = anchor, flip, clip, tolerance
        self.area = opaque * factor * factor
        self._ax, self._ay = anchor[0] + 0.5, anchor[1] + 0.5  # continuous coordinates
        self.fixed: tuple[float, float] | None = None  # (scale, angle) set by fit()
        self._levels: dict[int, np.ndarray] | None = None  # reduced copies, made when needed

    # -- geometry ---------------------------------------------------------------------------

    def _warp(self, key: tuple[float, float]) -> tuple[Any, ...] | None:
        """Return the kernels' segment arguments at ``key = (scale, angle)``, or None if empty."""
        k = self.factor * key[0]
        if k >= _MIN_MAGNIFICATION and k < math.inf:  # the common case: the stored segment
            return (self.rgba, self._ax, self._ay, k, k, self.cx, self.cy, key[1], self.flip)
        return self._reduced(k, key[1])

    def _reduced(self, k: float, angle: float) -> tuple[Any, ...] | None:
        """Kernel arguments for a magnification ``k`` below 0.5: from a reduced level."""
        h, w = self.rgba.shape[:2]
        if not k > 0 or k * min(h, w) < 0.25 or not math.isfinite(k):
            return None
        m = min(math.ceil(math.log2(_MIN_MAGNIFICATION / k)), 30)
        level = self._level(m)
        d = float(1 << m)  # a level-m pixel is exactly a d x d block of stored pixels
        ax, ay = (self.anchor[0] + 0.5) / d, (self.anchor[1] + 0.5) / d
        return (level, ax, ay, k * d, k * d, self.cx, self.cy, angle, self.flip)

    def _level(self, m: int) -> np.ndarray:
        """Return the segment reduced 2**m times by area averaging (levels are cached)."""
        if m == 0:
            return self.rgba
        if self._levels is None:
            self._levels = {}
        level = self._levels.get(m)
        if level is None:
            level = _halve(self._level(m - 1))
            self._levels[m] = level
        return level

    def _key(self, scale: float) -> tuple[float, float]:
        return self.fixed if self.fixed is not None else (scale, 0.0)

    def to_image(self, points: np.ndarray, scale: float) -> np.ndarray:
        """Return where stored points of the segment land in the image at ``scale``.

        ``points`` is ``(..., 2)`` ``x, y`` in the stored segment's continuous pixel
        coordinates (pixel ``(i, j)`` spans ``[i, i + 1) x [j, j + 1)``); the result is the
        same points in image pixels, by the warp that pastes the segment (its scale, flip about
        the anchor and, after :meth:`fit`, tilt), as float64.
        """
        s, angle = self._key(scale)
        k = self.factor * s
        c, sn = (math.cos(angle), math.sin(angle)) if angle != 0.0 else (1.0, 0.0)
        p = np.asarray(points, dtype=np.float64)
        x, y = warp_points(p[..., 0], p[..., 1], self._ax, self._ay, self.cx, self.cy, k,
                           self.flip, c, sn)  # fmt: skip
        return np.stack([x, y], axis=-1)

    def _extent(self, scale: float) -> Box | None:
        """Return the clipped pixel box ``(x0, y0, x1, y1)`` of the patch at ``scale``, or None."""
        args = self._warp(self._key(scale))
        geo = None if args is None else _kernels.geometry(*args)
        if geo is None:
            return None
        x0, y0, x1, y1 = geo
        if self.clip is not None:
            x0, y0 = max(x0, self.clip[0]), max(y0, self.clip[1])
            x1, y1 = min(x1, self.clip[2]), min(y1, self.clip[3])
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def patch(self, scale: float) -> tuple[int, int, np.ndarray, np.ndarray] | None:
        """Return ``(x0, y0, alpha, rgb)`` at ``scale``, or None if the segment is empty there.

        ``alpha`` (uint8, h x w) and ``rgb`` (uint8, h x w x 3) are the warped segment over the
        image region ``x0 : x0 + w``, ``y0 : y0 + h`` (clipped to ``clip``); the shape covers
        the pixels where ``alpha >= 128``. After :meth:`fit`, the fitted geometry is used
        whatever the scale.
        """
        extent = self._extent(scale)
        if extent is None:
            return None
        x0, y0, x1, y1 = extent
        alpha = np.empty((y1 - y0, x1 - x0), np.uint8)
        rgb = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
        warp = self._warp(self._key(scale))
        if warp is None:
            return None
        _kernels.sample(alpha, rgb, x0, y0, False, *warp)
        return x0, y0, alpha, rgb

    def paste(
        self, image: np.ndarray, scale: float, bgr: bool = False, mask: np.ndarray | None = None
    ) -> None:
        """Alpha-blend the segment at ``scale`` into ``image`` in place (any supported dtype).

        If ``mask`` (uint8, the image's (H, W), C-contiguous) is given, the covered pixels
        (opacity >= 0.5) are also set to 1 in it.
        """
        args = self._warp(self._key(scale))
        if args is None:
            return
        if _blends_in_kernel(image):
            _kernels.paste(image, mask, bgr, *args)
            return
        h, w = image.shape[:2]
        geo = _kernels.geometry(*args)
        if geo is None:
            return
        x0, y0, x1, y1 = max(geo[0], 0), max(geo[1], 0), min(geo[2], w), min(geo[3], h)
        if x1 <= x0 or y1 <= y0:
            return
        alpha = np.empty((y1 - y0, x1 - x0), np.uint8)
        colour = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
        _kernels.sample(alpha, colour, x0, y0, bgr, *args)
        _blend(image[y0:y1, x0:x1], alpha, colour)
        if mask is not None:
            mask[y0:y1, x0:x1] |= alpha >= OPAQUE

    # -- Shape interface ----------------------------------------------------------------------

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:  # noqa: D102
        args = self._warp(self.fixed if self.fixed is not None else (scale, 0.0))
        if args is None:
            return
        if _rows_contiguous(canvas):
            _kernels.cover(canvas, ox, oy, 0, *args)
        else:  # the kernels write canvases with contiguous rows only
            work = np.ascontiguousarray(canvas)
            _kernels.cover(work, ox, oy, 0, *args)
            canvas[...] = work

    @classmethod
    def draw_group(  # noqa: D102
        cls,
        shapes: Sequence[Shape],
        canvas: np.ndarray,
        scale: float,
        ox: int = 0,
        oy: int = 0,
    ) -> int | None:
        if not _rows_contiguous(canvas):
            return super().draw_group(shapes, canvas, scale, ox, oy)
        return _kernels.cover_all(canvas, ox, oy, 0, _warps(shapes, scale))  # type: ignore[arg-type]

    def bounds(self, scale: float) -> tuple[float, float, float, float]:  # noqa: D102
        extent = self._extent(scale)
        return (self.cx, self.cy, self.cx, self.cy) if extent is None else extent

    def fit(self, canvas: np.ndarray, box: Box, added: float, scale: float) -> bool:
        """Find the scale (and if needed a small tilt) at which the segment adds ``added`` pixels.

        ``canvas`` holds the other shapes in exactly ``box``. The scale is searched in
        ``[0, 3 * scale]`` first; if no scale is within :attr:`tolerance`, each tilt of
        :data:`FIT_ANGLES` is tried with a short search of its own. The best geometry is kept.
        """
        canvas = np.ascontiguousarray(canvas)
        ox, oy = box[0], box[1]
        tol = self.tolerance
        cover = _kernels.cover

        def adds(z: float, angle: float) -> int:
            args = self._warp((scale * math.sqrt(z), angle))
            return 0 if args is None else cover(canvas, ox, oy, 1, *args)

        z_max = FINE_MAX_FACTOR**2
        c1 = adds(1.0, 0.0)
        if c1 < added:
            lo, hi, below = (1.0, c1), None, (0.0, 0)
            z0 = 1.0 + (added - c1) / c1 if c1 > 0 else 2.0
        else:
            lo, hi, below = (0.0, 0), (1.0, c1), None
            z0 = max(added, 0.0) / c1 if c1 > 0 else 0.0
        z, cz, _, _ = search(
            lambda z: adds(z, 0.0), target=added, tol=tol, start=min(z0, z_max), x_max=z_max,
            max_evals=MAX_FINE_EVALS, lo=lo, hi=hi, below=below,
        )  # fmt: skip
        best = (abs(c1 - added), 1.0, 0.0)
        if z == z and abs(cz - added) < best[0]:
            best = (abs(cz - added), z, 0.0)
        for angle in FIT_ANGLES:
            if best[0] <= tol:
                break
            za, ca, _, _ = search(
                functools.partial(adds, angle=angle), target=added, tol=tol, start=best[1],
                x_max=z_max, max_evals=4,
            )  # fmt: skip
            if za == za and abs(ca - added) < best[0]:
                best = (abs(ca - added), za, angle)
        self.fixed = (scale * math.sqrt(best[1]), best[2])
        return True

    def unfit(self) -> None:  # noqa: D102
        self.fixed = None


def warp_points(
    x: Any,
    y: Any,
    ax: Any,
    ay: Any,
    cx: Any,
    cy: Any,
    k: Any,
    flip: Any,
    cos: Any = 1.0,
    sin: Any = 0.0,
) -> tuple[Any, Any]:
    """Return where stored points of a segment land in the image: the warp that pastes it.

    The one definition of the paste's geometry for points, which both executions call
    (:meth:`Segment.to_image` per image, :mod:`occluders.torch.batch_people` per batch): the
    kernels' map ``image = centre + R(angle) diag(sx, k) (p - anchor)``, with ``sx = -k`` for
    a mirrored segment and ``k`` otherwise. Elementwise arithmetic only, so floats, numpy
    arrays and torch tensors all broadcast.

    Parameters
    ----------
    x, y : float, numpy.ndarray or torch.Tensor
        The points in the stored segment's continuous pixel coordinates (pixel ``(i, j)``
        spans ``[i, i + 1) x [j, j + 1)``).
    ax, ay : float, array or tensor
        The anchor's continuous coordinates in the stored segment (its pixel's centre).
    cx, cy : float, array or tensor
        Where the anchor lands in the image, in pixels.
    k : float, array or tensor
        Image pixels per stored pixel (the segment's factor times the scale).
    flip : bool, array or tensor of bool
        Whether the segment is mirrored left to right about its anchor.
    cos, sin : float
        The cosine and sine of the paste's tilt (1 and 0: none).

    Returns
    -------
    (x, y)
        The points in image pixels, of the inputs' broadcast shape.
    """
    sx = k * (1 - 2 * flip)  # -k where mirrored
    dx, dy = x - ax, y - ay
    return cx + cos * sx * dx - sin * k * dy, cy + sin * sx * dx + cos * k * dy


def _warps(segments: Sequence[Segment], scale: float) -> list[tuple[Any, ...]]:
    """Return the kernels' arguments of ``segments`` at ``scale`` (or as fitted), if not empty."""
    args = []
    for s in segments:  # Segment._warp, inlined for the common case
        k = s.factor * scale
        if s.fixed is None and _MIN_MAGNIFICATION <= k < math.inf:
            args.append((s.rgba, s._ax, s._ay, k, k, s.cx, s.cy, 0.0, s.flip))
        else:
            a = s._warp((scale, 0.0) if s.fixed is None else s.fixed)
            if a is not None:
                args.append(a)
    return args


class _Drawer:
    """A layout's segments prepared once: each draw or paste of them all is one compiled call.

    The kernels' :class:`Group` applies :meth:`Segment._warp`'s rule (the stored segment, or
    a reduced level below a magnification of 0.5) itself; segments with a fitted geometry, and
    canvases the kernels cannot write, go the way of :meth:`Segment.draw_group`.
    """

    __slots__ = ("group", "segments")

    def __init__(self, segments: tuple[Segment, ...]) -> None:
        self.segments = segments
        self.group = _kernels.Group(
            [(s.rgba, s._ax, s._ay, s.factor, s.cx, s.cy, s.flip) for s in segments]
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return (_Drawer, (self.segments,))  # the compiled group is made again

    def _direct(self) -> bool:
        for s in self.segments:
            if s.fixed is not None:
                return False
        return True

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> int | None:
        """Draw all segments at ``scale``; return how many pixels turned from 0 to 1."""
        if self._direct() and _rows_contiguous(canvas):
            return int(self.group.cover(canvas, ox, oy, 0, scale))
        return Segment.draw_group(self.segments, canvas, scale, ox, oy)

    def paste(self, image: np.ndarray, mask: np.ndarray | None, bgr: bool, scale: float) -> None:
        """Blend all segments at ``scale`` into ``image``, marking covered pixels in ``mask``."""
        if self._direct() and _blends_in_kernel(image):
            self.group.paste(image, mask, bgr, scale)
        elif _blends_in_kernel(image):
            _kernels.paste_all(image, mask, bgr, _warps(self.segments, scale))
        else:
            for s in self.segments:
                s.paste(image, scale, bgr, mask)


def _rows_contiguous(canvas: np.ndarray) -> bool:
    """Tell whether the kernels can draw into ``canvas`` (each row contiguous, as in a window)."""
    return canvas.strides[1] == 1 and canvas.strides[0] >= canvas.shape[1]


def _blends_in_kernel(image: np.ndarray) -> bool:
    """Tell whether the paste kernels blend into ``image`` directly (C-contiguous uint8, 3 ch)."""
    return (
        image.dtype == np.uint8
        and image.ndim == 3
        and image.shape[2] == 3
        and image.flags.c_contiguous
    )


def _halve(rgba: np.ndarray) -> np.ndarray:
    """Average 2x2 blocks (ceil(h / 2) x ceil(w / 2)); odd sides get a transparent row or column.

    Each output pixel is exactly one 2x2 block, rounded as OpenCV's area interpolation rounds
    an exact factor of 2.
    """
    h, w = rgba.shape[:2]
    out = np.empty(((h + 1) // 2, (w + 1) // 2, 4), np.uint8)
    _kernels.halve(rgba, out)
    return out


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
    values = values.astype(work)
    with np.errstate(invalid="ignore"):  # inf - inf, 0 * inf: repaired below
        mixed = base + a * (values - base)
    if dtype.kind == "f":
        # An infinity or NaN stays what it was wherever the segment is not fully opaque (the
        # blend above makes it NaN, even at opacity 0); at full opacity the segment replaces it.
        nonfinite = ~np.isfinite(base)
        if nonfinite.any():
            opaque = alpha == 255
            if values.ndim == 3:
                opaque = opaque[..., None]
            np.copyto(mixed, np.where(opaque, values, base), where=nonfinite)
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
        The segments (see ``occluders bank from-voc``).
    count : int or (int, int)
        Number of segments, uniform in this inclusive range, at most 100
        (:attr:`MAX_COUNT`). Default (1, 7), as the paper.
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

    MAX_COUNT: ClassVar[int] = 100
    """Largest ``count`` accepted (a larger one raises a ValueError)."""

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
        _warn_numpy_kernels()  # where it is used, not at `import occluders`
        self.count = params.count_range(count, "count", maximum=self.MAX_COUNT)
        self.size = params.positive_range(size, "size")
        if not isinstance(flip, bool):
            raise TypeError(f"flip must be True or False; got {flip!r}")
        if not isinstance(bgr, bool):
            raise TypeError(f"bgr must be True or False; got {bgr!r}")
        self.flip, self.bgr = flip, bgr
        full = as_bank(bank)
        names = (classes,) if isinstance(classes, str) else classes
        if names is not None:
            names = tuple(names) if isinstance(names, Iterable) else None
            if names is None or not all(isinstance(c, str) for c in names):
                raise TypeError(
                    f"classes must be a class name or a sequence of class names; got {classes!r}"
                )
        self.classes = names
        self.split = split
        self.bank = full.filter(classes=self.classes, split=split)
        if len(self.bank) == 0:
            raise ValueError(
                f"bank {str(full.path)!r} has no segments"
                + (f" of classes {list(self.classes)}" if self.classes else "")
                + (f" in split {split!r}" if split else "")
            )
        self._meta = _meta_table(self.bank)

    @property
    def segment_table(self) -> np.ndarray:
        """Per segment of :attr:`bank`: opaque pixels, anchor column, anchor row, inradius.

        An (N, 4) float64 array, what a layout reads of each segment it draws; the occluder's
        own (not a copy): do not modify it.
        """
        return self._meta

    DRAWS: ClassVar[tuple[str, ...]] = ("x", "y", "size", "flip", "pick")
    """The uniform numbers each segment draws, in [0, 1): its anchor's position across and down
    the box, its relative size, its flip (below 1/2 mirrors it, with ``flip``) and which
    segment of the bank it is."""

    def draws(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the random numbers of one layout: ``(n, 5)`` uniforms (see :attr:`DRAWS`)."""
        lo_n, hi_n = self.count
        # One call for the count and each possible segment's position (2), size, flip and pick.
        u = rng.random(1 + 5 * hi_n)
        n = lo_n + min(int(u[0] * (hi_n - lo_n + 1)), hi_n - lo_n)
        return u[1 : 1 + 5 * n].reshape(n, 5)

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:
        """Draw the segments of one occlusion of ``box``; see the class docstring."""
        return self.layout_of(box, self.draws(rng))

    def layout_of(
        self,
        box: Box,
        draws: np.ndarray,
        *,
        centred: bool = False,
        clip: Box | None = None,
        counted: int | None = None,
    ) -> Layout:
        """Build the layout of :meth:`draws`' numbers for ``box``, reading the picked segments.

        ``x``, ``y`` place each segment's anchor, its deepest opaque pixel, whether
        ``centred`` (an aimed layout) or not. ``clip`` is the image region the segments'
        bounds are clipped to; ``counted`` the number of pixels the degree counts (a
        region's; default the box's), which the segments' :meth:`~Segment.fit` tolerance is
        a fraction of.
        """
        n = len(draws)
        picks = self.picks_of(draws)
        pixels = self.bank.read_many_at(picks)  # copies: workers keep no mapped pages
        bx0, by0, bx1, by1 = box
        bw, bh = bx1 - bx0, by1 - by0
        unit = math.sqrt(bw * bh)  # relative size 1: opaque area equal to the box's at scale 1
        lo, hi = self.size
        tol = max(self.tolerance * (bw * bh if counted is None else counted), 0.5)
        flip = self.flip
        shapes, reach, fine, largest = [], 0.0, 0, -1.0
        for j, (x, y, c, f, _), (opaque, ax, ay, inradius), rgba in zip(
            range(n), draws.tolist(), self._meta[picks].tolist(), pixels, strict=True
        ):
            factor = unit * ((lo + (hi - lo) * c) / hi) / math.sqrt(opaque)
            seg = Segment(rgba, bx0 + x * bw, by0 + y * bh, factor, (int(ax), int(ay)), int(opaque),
                          flip and f < 0.5, clip, tol)  # fmt: skip
            shapes.append(seg)
            reach = max(reach, max(inradius - 1.0, 0.5) * factor)  # opaque radius at scale 1
            if seg.area > largest:
                fine, largest = j, seg.area
        # A segment's opaque disk around its anchor (inside the box) covers the box once its
        # radius reaches the box diagonal.
        max_scale = (math.hypot(bw, bh) + 2.0) / reach
        segments = tuple(shapes)
        return Layout(segments, 2.0, max_scale, fine, drawer=_Drawer(segments))

    def picks_of(self, draws: np.ndarray) -> np.ndarray:
        """Return the bank index of each segment of :meth:`draws`' numbers (their ``pick``)."""
        return (draws[:, 4] * len(self.bank)).astype(np.intp)

    def _occlude(
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None = None,
        aim: Targets | None = None,
    ) -> Occlusion:
        out, mask, _, solution, _, aimed = self._paste(image, box, degree, rng, region, aim)
        return finish(
            out, mask, box, degree, self.name, solution.covered, region, aimed,
            region_pixels=solution.pixels,  # the box is counted after the pastes marked the mask
        )  # fmt: skip

    def _paste(
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None,
        aim: Targets | None = None,
    ) -> tuple[np.ndarray, np.ndarray, Layout, Solution, np.ndarray, tuple[int, ...] | None]:
        """Draw, size and paste one occlusion.

        Returns the image, the uint8 mask, the layout, the solution, the bank index of each
        segment and the joints the segments were aimed at (None: placed over the box).
        """
        h, w = image.shape[:2]
        draws, aimed = self.draws(rng), None
        if aim is not None:
            draws, aimed = aim.place(draws, (0, 1), box, rng)  # DRAWS' "x", "y"
        counted = None if region is None else covered_pixels(region)
        layout = self.layout_of(box, draws, clip=(0, 0, w, h), counted=counted)
        mask = np.zeros((h, w), np.uint8)
        # The pastes below mark the covered pixels outside the box (inside it, the controller's
        # count is already in the mask; the kernels sample the same alpha, so they agree).
        solution = solve(layout, box, degree, self.tolerance, mask, outside=False, region=region,
                         region_pixels=counted)  # fmt: skip
        out = image.copy()
        # Segment.fit fixes the fine segment's own geometry, so the scales are all one.
        layout.drawer.paste(out, mask, self.bgr, solution.scale)  # type: ignore[union-attr]
        return out, mask, layout, solution, self.picks_of(draws), aimed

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
