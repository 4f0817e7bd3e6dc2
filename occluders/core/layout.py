"""Layouts: the random part of an occluder, as shapes whose size follows one scalar.

A kind's :meth:`~occluders.Occluder.layout` draws everything random about the occluder (how
many shapes, where, their relative sizes and orientations) and returns a :class:`Layout`. The
degree controller (:mod:`occluders.core.control`) then searches the one remaining number, the
*scale*, so that the shapes cover the requested fraction of the box.

Every shape draws itself as 1s into a uint8 canvas; shapes keep image pixel coordinates and
the canvas may be a window of the image whose top-left pixel is ``(ox, oy)`` (OpenCV clips at
the canvas border). Its size at scale ``s`` is its size at scale 1 times ``s``, so its nominal
area grows as ``s ** layout.exponent``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, cast

import cv2
import numpy as np

from .occlusion import Box

_SHIFT = 4  # fractional bits for sub-pixel drawing in OpenCV
_ONE = 1 << _SHIFT
_DISK_EDGE = 0.4
"""How much smaller (pixels) a sub-pixel disk is drawn than its radius (OpenCV's edge pixels)."""
_THINNEST_BAR = 0.5
"""Bars thinner than this (pixels) are not drawn: OpenCV's thinnest line, one pixel wide, would
cover more than twice the pixel centres they hold."""


def pixels_in_rect(window: np.ndarray, rect: tuple[int, int, int, int]) -> int:
    """Return the nonzero pixels of the 2-D uint8 ``window`` inside ``rect``.

    ``rect`` is ``(x0, y0, x1, y1)`` in the window's pixels (columns ``x0 <= x < x1``, rows
    ``y0 <= y < y1``), clipped to the window: it may reach past it, or be empty.
    """
    h, w = window.shape
    x0, y0, x1, y1 = rect
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return 0
    return cv2.countNonZero(window[y0:y1, x0:x1])


class Shape(ABC):
    """One occluding shape: draws itself at a scale and knows its extent and nominal area.

    Attributes
    ----------
    area : float
        Nominal area at scale 1 in square pixels (inside the box where that is cheap to
        know). The controller uses it only for its first guess, never for the degree.
    """

    __slots__ = ("area",)
    area: float

    @abstractmethod
    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:
        """Set the shape's pixels at ``scale`` to 1 in the uint8 2-D ``canvas``.

        The canvas's pixel ``[0, 0]`` is the image's pixel ``(x, y) = (ox, oy)``.
        """

    @abstractmethod
    def bounds(self, scale: float) -> tuple[float, float, float, float]:
        """Return ``(x0, y0, x1, y1)`` bounding every pixel :meth:`draw` may set at ``scale``."""

    @classmethod
    def draw_group(
        cls, shapes: Sequence[Shape], canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0
    ) -> int | None:
        """Draw ``shapes`` (all of this class) at ``scale``, as :meth:`draw` one by one would.

        A class whose shapes draw faster together (one compiled call) overrides this; it may
        return how many canvas pixels it turned from 0 to 1 (else None), which saves the
        controller a count.
        """
        for shape in shapes:
            shape.draw(canvas, scale, ox, oy)
        return None

    fits_in_box: bool = False
    """True if :meth:`fit` is implemented; a fitted shape stays inside the box."""

    stays_in_box: bool = False
    """True if the shape never sets a pixel outside the box, at any scale.

    The controller then searches a layout of such shapes in a box-sized canvas; else it draws
    the shapes whole into the image-sized mask.
    """

    def fit(self, canvas: np.ndarray, box: Box, added: float, scale: float) -> bool:
        """Fix the shape's own geometry near its size at ``scale`` so it adds ``added`` pixels.

        ``canvas`` is a uint8 window of exactly ``box`` holding the layout's other shapes.
        Shapes whose coverage moves in coarse steps (axis-aligned sides) implement this
        exactly; the default returns False, and the controller then searches the shape's scale
        instead. :meth:`unfit` undoes it.
        """
        return False

    def unfit(self) -> None:  # noqa: B027 (optional hook, a no-op unless fit() is)
        """Forget the geometry set by :meth:`fit`."""

    def count_alone(self, window: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> int | None:
        """Return the nonzero pixels of ``window`` this shape alone covers at ``scale``, or None.

        ``window`` is a uint8 0/1 array whose pixel ``[0, 0]`` is the image's ``(ox, oy)``
        (the box's window of a region). The controller counts a layout of this one shape on a
        region with it, drawing only the state it ends on; None (the default) makes it draw
        every count.
        """
        return None

    def level(self, scale: float) -> float | None:
        """Return this shape's level on its staircase at ``scale``, or None (no staircase).

        A shape whose coverage moves in steps of one row or column (a :class:`Rect` with
        rounded sides) gives the sum of its sides: two scales whose levels differ by one are
        one row or column apart, and no count between them differs from both, so the
        controller's search stops on a bracket that narrow (:mod:`occluders.core.search`).
        """
        return None

    def count_on_region(self) -> None:  # noqa: B027 (optional hook)
        """Prepare to be counted on a region's pixels rather than on the box's.

        Called by the controller before it sizes the shape against a region. A shape that
        tunes its geometry to the box's count (an exact :class:`Rect`) stops doing so, since
        on a region that tuning would make the count jump back and forth with the scale.
        """


class Disk(Shape):
    """A filled circle around a fixed centre; the radius grows with the scale.

    Parameters
    ----------
    cx, cy : float
        Centre in pixels.
    radius : float
        Radius at scale 1, in pixels.
    subpixel : bool
        Draw with 1/16-pixel precision (slower). The controller fine-tunes a sub-pixel disk.
    """

    __slots__ = ("_cx", "_cy", "_fcx", "_fcy", "cx", "cy", "radius", "subpixel")

    def __init__(self, cx: float, cy: float, radius: float, subpixel: bool = False) -> None:
        self.cx, self.cy, self.radius, self.subpixel = cx, cy, radius, subpixel
        self.area = math.pi * radius * radius
        # OpenCV's coordinates are these less half a pixel (its pixel centres are integers),
        # rounded half up: to whole pixels, and to 1/16 pixel for a sub-pixel disk.
        self._cx, self._cy = math.floor(cx), math.floor(cy)
        self._fcx = math.floor((cx - 0.5) * _ONE + 0.5)
        self._fcy = math.floor((cy - 0.5) * _ONE + 0.5)

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:  # noqa: D102
        r = self.radius * scale
        if self.subpixel:
            # OpenCV's sub-pixel disk takes in pixels up to about half a pixel beyond its
            # radius; drawn 0.4 pixel smaller it covers the pixels whose centres are inside but
            # for about 1 % of them (radii of 5 to 30 pixels; tests/test_rasterisation.py).
            rf = math.floor((r - _DISK_EDGE) * _ONE + 0.5)
            if rf > 0:
                centre = (self._fcx - ox * _ONE, self._fcy - oy * _ONE)
                cv2.circle(canvas, centre, rf, 1, -1, cv2.LINE_8, _SHIFT)
        else:
            ri = math.floor(r + 0.5)
            if ri > 0:  # OpenCV draws a dot for radius 0; a zero-size disk covers nothing
                cv2.circle(canvas, (self._cx - ox, self._cy - oy), ri, 1, -1)

    def bounds(self, scale: float) -> tuple[float, float, float, float]:  # noqa: D102
        r = self.radius * scale + 1.0
        return (self.cx - r, self.cy - r, self.cx + r, self.cy + r)

    @classmethod
    def draw_group(
        cls, shapes: Sequence[Shape], canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0
    ) -> int | None:
        """Draw ``shapes`` at ``scale`` as :meth:`draw` one by one would, in one loop."""
        if cls.draw is not Disk.draw:  # a subclass draws its own way
            return super().draw_group(shapes, canvas, scale, ox, oy)
        circle, floor = cv2.circle, math.floor
        for disk in cast("Sequence[Disk]", shapes):
            if disk.subpixel:
                disk.draw(canvas, scale, ox, oy)
                continue
            ri = floor(disk.radius * scale + 0.5)
            if ri > 0:
                circle(canvas, (disk._cx - ox, disk._cy - oy), ri, 1, -1)
        return None


class Rect(Shape):
    """An axis-aligned rectangle kept inside the box, as in random erasing (RE-0).

    The rectangle has a fixed aspect ratio and relative position; the scale sets its area
    (``width * height * scale**2``). Where a side would outgrow the box it is clamped to the box
    side and the other side grows to keep the area, so the rectangle never leaves the box and a
    large enough scale covers the whole box.

    Parameters
    ----------
    box : tuple of int
        The (clipped) person box the rectangle lives in.
    u, v : float
        Relative position in [0, 1]: the rectangle's left edge is at
        ``x0 + u * (box width - rectangle width)``, likewise ``v`` for the top edge.
        With ``centred``, ``(x0 + u * box width, y0 + v * box height)`` is the rectangle's
        centre instead, its edges rounded to pixels and the rectangle pushed back into the
        box where it would stick out (so it still covers that point).
    width, height : float
        Size at scale 1, in pixels.
    exact : bool
        Choose the integer side lengths whose product is closest to the area (searching a few
        heights near the ideal one) instead of rounding each side. Rounding makes the area
        jump by a whole row or column; the controller fine-tunes an exact rectangle.
    centred : bool
        ``u, v`` place the rectangle's centre rather than its offset in the box (an aimed
        rectangle, :class:`~occluders.Aim`). Default False.
    """

    __slots__ = (
        "_cache", "_q", "_size", "box", "centred", "exact", "fixed", "height", "u", "v",
        "width",
    )  # fmt: skip

    fits_in_box = True
    stays_in_box = True

    def __init__(
        self,
        box: Box,
        u: float,
        v: float,
        width: float,
        height: float,
        exact: bool = False,
        centred: bool = False,
    ) -> None:
        self.box, self.u, self.v = box, u, v
        self.width, self.height, self.exact, self.centred = width, height, exact, centred
        self.area = width * height
        self._q = height / width
        bx0, by0, bx1, by1 = box
        self._size = (bx0, by0, bx1 - bx0, by1 - by0)  # the box's origin and sides
        self._cache: tuple[float, tuple[int, int, int, int]] | None = None
        self.fixed: tuple[int, int, int, int] | None = None  # set by fit()

    def _sides(self, a: float) -> tuple[int, int]:
        bw, bh = self._size[2], self._size[3]
        h = math.sqrt(a * self._q)
        w = a / h if h > 0 else 0.0
        if w > bw:
            w, h = bw, a / bw
        if h > bh:
            h, w = bh, min(a / bh, bw)
        if not self.exact:
            return min(math.floor(w + 0.5), bw), min(math.floor(h + 0.5), bh)
        # Among heights within 16 of the ideal one, take the one for which the product of the
        # two integer sides is closest to the area (ties: closest to the ideal height).
        hc = min(max(math.floor(h + 0.5), 1), bh)
        hs = np.arange(max(hc - 16, 1), min(hc + 16, bh) + 1, dtype=np.float64)
        ws = np.minimum(np.floor(a / hs + 0.5), bw)
        k = int((np.abs(ws * hs - a) + 1e-6 * np.abs(hs - h)).argmin())
        return int(ws[k]), int(hs[k])

    def _rect(self, scale: float) -> tuple[int, int, int, int]:
        if self.fixed is not None:
            return self.fixed
        cache = self._cache
        if cache is not None and cache[0] == scale:
            return cache[1]
        w, h = self._sides(self.area * scale * scale)
        bx0, by0, bw, bh = self._size
        if self.centred:
            x0 = bx0 + min(max(math.floor(self.u * bw - w / 2 + 0.5), 0), bw - w)
            y0 = by0 + min(max(math.floor(self.v * bh - h / 2 + 0.5), 0), bh - h)
        else:
            x0 = bx0 + math.floor(self.u * (bw - w) + 0.5)
            y0 = by0 + math.floor(self.v * (bh - h) + 0.5)
        rect = (x0, y0, x0 + w, y0 + h)
        self._cache = (scale, rect)
        return rect

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:  # noqa: D102
        x0, y0, x1, y1 = self._rect(scale)
        canvas[max(y0 - oy, 0) : max(y1 - oy, 0), max(x0 - ox, 0) : max(x1 - ox, 0)] = 1

    @classmethod
    def draw_group(
        cls, shapes: Sequence[Shape], canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0
    ) -> int | None:
        """Draw ``shapes`` at ``scale`` as :meth:`draw` one by one would, in one loop."""
        if cls.draw is not Rect.draw:  # a subclass draws its own way
            return super().draw_group(shapes, canvas, scale, ox, oy)
        for rect in cast("Sequence[Rect]", shapes):
            x0, y0, x1, y1 = rect._rect(scale)
            canvas[max(y0 - oy, 0) : max(y1 - oy, 0), max(x0 - ox, 0) : max(x1 - ox, 0)] = 1
        return None

    def bounds(self, scale: float) -> tuple[float, float, float, float]:  # noqa: D102
        return self._rect(scale)

    def count_alone(self, window: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> int | None:
        """Return the nonzero pixels of ``window`` inside the rectangle at ``scale``: no drawing."""
        if type(self).draw is not Rect.draw:  # a subclass draws its own way
            return None
        x0, y0, x1, y1 = self._rect(scale)
        return pixels_in_rect(window, (x0 - ox, y0 - oy, x1 - ox, y1 - oy))

    def level(self, scale: float) -> float | None:
        """Return ``width + height`` at ``scale`` for rounded sides (see :meth:`Shape.level`).

        None for exact sides (chosen for their product, they do not only grow) and for a
        geometry fixed by :meth:`fit`, or by a subclass that draws its own way.
        """
        if self.exact or self.fixed is not None or type(self).draw is not Rect.draw:
            return None
        x0, y0, x1, y1 = self._rect(scale)
        return float(x1 - x0 + y1 - y0)

    def count_on_region(self) -> None:
        """Round each side instead of choosing sides for their product (see :attr:`exact`)."""
        if self.exact:
            self.exact, self._cache = False, None

    def fit(self, canvas: np.ndarray, box: Box, added: float, scale: float) -> bool:
        """Pick the sides within 8 pixels of those at ``scale`` that add closest to ``added``.

        A summed-area table of the other shapes inside the box gives each candidate's added
        coverage exactly, overlaps included; near-ties go to the candidate closest in size.
        """
        bx0, by0, bx1, by1 = self.box
        bw, bh = bx1 - bx0, by1 - by0
        x0, y0, x1, y1 = self._rect(scale)
        w0, h0 = x1 - x0, y1 - y0
        table = cv2.integral(canvas)
        ws = np.arange(max(w0 - 8, 1), min(w0 + 8, bw) + 1)
        hs = np.arange(max(h0 - 8, 1), min(h0 + 8, bh) + 1)[:, None]
        if self.centred:  # as _rect places a centred rectangle, for each candidate side
            xs = np.clip(np.floor(self.u * bw - ws / 2 + 0.5), 0, bw - ws).astype(np.intp)
            ys = np.clip(np.floor(self.v * bh - hs / 2 + 0.5), 0, bh - hs).astype(np.intp)
        else:
            xs = np.floor(self.u * (bw - ws) + 0.5).astype(np.intp)
            ys = np.floor(self.v * (bh - hs) + 0.5).astype(np.intp)
        xe, ye = xs + ws, ys + hs
        covered = table[ye, xe] - table[ys, xe] - table[ye, xs] + table[ys, xs]
        cost = np.abs(ws * hs - covered - added) + 0.01 * (np.abs(ws - w0) + np.abs(hs - h0))
        i, j = np.unravel_index(np.argmin(cost), cost.shape)
        left, top = bx0 + int(xs[j]), by0 + int(ys[i, 0])
        self.fixed = (left, top, left + int(ws[j]), top + int(hs[i, 0]))
        return True

    def unfit(self) -> None:  # noqa: D102
        self.fixed = None


class Bar(Shape):
    """A long, straight bar of fixed length; the scale sets its thickness.

    Parameters
    ----------
    cx, cy : float
        Centre in pixels.
    angle : float
        Direction of the long axis in radians (0 is along +x, image y points down).
    half_length : float
        Half the bar's length in pixels (fixed).
    thickness : float
        Thickness at scale 1, in pixels.
    inside_length : float
        Length of the bar's centre line inside the box, in pixels; with ``thickness`` it gives
        the nominal in-box area.
    """

    __slots__ = ("_ends", "_normal", "_reach", "_spread", "thickness")

    def __init__(
        self,
        cx: float,
        cy: float,
        angle: float,
        half_length: float,
        thickness: float,
        inside_length: float,
    ) -> None:
        self.thickness = thickness
        dx, dy = math.cos(angle), math.sin(angle)
        lx, ly = half_length * dx, half_length * dy
        # Fixed-point ends of the centre line, and the unit normal scaled for half a thickness.
        self._ends = ((cx - lx) * _ONE, (cy - ly) * _ONE, (cx + lx) * _ONE, (cy + ly) * _ONE)
        self._normal = (-0.5 * dy * _ONE, 0.5 * dx * _ONE)
        self.area = inside_length * thickness
        # For bounds(): the centre line's extremes, and half a unit thickness's reach across
        # x and y, in pixels (dividing by _ONE, a power of two, is exact).
        ax, ay, bx, by = self._ends
        self._reach = (
            min(ax, bx) / _ONE,
            min(ay, by) / _ONE,
            max(ax, bx) / _ONE,
            max(ay, by) / _ONE,
        )
        self._spread = (abs(self._normal[0]) / _ONE, abs(self._normal[1]) / _ONE)

    @property
    def centre_line(self) -> tuple[float, float, float, float]:
        """The ends ``(x0, y0, x1, y1)`` of the bar's centre line, in pixels (image coordinates)."""
        ax, ay, bx, by = self._ends
        return (ax / _ONE, ay / _ONE, bx / _ONE, by / _ONE)

    def _corners(self, scale: float) -> tuple[float, ...]:
        """Fixed-point corners ``(x, y) * 4`` in drawing order."""
        k = self.thickness * scale
        tx, ty = k * self._normal[0], k * self._normal[1]
        ax, ay, bx, by = self._ends
        return (ax - tx, ay - ty, bx - tx, by - ty, bx + tx, by + ty, ax + tx, ay + ty)

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> None:  # noqa: D102
        k = self.thickness * scale
        if k < _THINNEST_BAR:
            return  # OpenCV would still draw a 1-pixel line
        # OpenCV fills a polygon's edge pixels too, about half a pixel beyond each side: a
        # polygon a pixel thinner keeps the pixels whose centres are inside the bar (down to
        # a zero-width polygon, which OpenCV draws as the 1-pixel centre line).
        k = max(k - 1.0, 0.0)
        nx, ny = self._normal
        tx, ty = k * nx, k * ny
        ax, ay, bx, by = self._ends
        # Subtract the origin and half a pixel (OpenCV's pixel centres are integers), round
        # half up.
        fx, fy = (ox + 0.5) * _ONE - 0.5, (oy + 0.5) * _ONE - 0.5
        floor = math.floor
        pts = np.array(  # the corners of _corners(), less the origin, rounded half up
            (
                floor(ax - tx - fx), floor(ay - ty - fy),
                floor(bx - tx - fx), floor(by - ty - fy),
                floor(bx + tx - fx), floor(by + ty - fy),
                floor(ax + tx - fx), floor(ay + ty - fy),
            ),
            np.int32,
        ).reshape(4, 2)  # fmt: skip
        cv2.fillConvexPoly(canvas, pts, 1, cv2.LINE_8, _SHIFT)

    def bounds(self, scale: float) -> tuple[float, float, float, float]:  # noqa: D102
        # The extremes of _corners(): min(a - t, a + t, b - t, b + t) is min(a, b) - |t|.
        k = self.thickness * scale
        tx, ty = k * self._spread[0], k * self._spread[1]
        x0, y0, x1, y1 = self._reach
        return (x0 - tx - 1.0, y0 - ty - 1.0, x1 + tx + 1.0, y1 + ty + 1.0)


def segment_length_in_box(
    cx: float, cy: float, dx: float, dy: float, half_length: float, box: Box
) -> float:
    """Length of the segment ``c +- t * d``, ``|t| <= half_length``, inside ``box`` (Liang-Barsky).

    ``(dx, dy)`` must be a unit vector. Returns 0 when the segment misses the box.
    """
    t0, t1 = -half_length, half_length
    for p, q in (
        (-dx, cx - box[0]),
        (dx, box[2] - cx),
        (-dy, cy - box[1]),
        (dy, box[3] - cy),
    ):
        if p == 0.0:
            if q < 0.0:
                return 0.0
            continue
        t = q / p
        if p < 0.0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    return max(t1 - t0, 0.0)


class LayoutDrawer(Protocol):
    """Draws the shapes of one layout at once (see :attr:`Layout.drawer`)."""

    def draw(self, canvas: np.ndarray, scale: float, ox: int = 0, oy: int = 0) -> int | None:
        """Draw every shape at ``scale``, as :meth:`Layout.draw` would shape by shape.

        Returns how many canvas pixels it turned from 0 to 1, or None if it does not count.
        """


@dataclass(frozen=True, slots=True)
class Layout:
    """The shapes of one occlusion, whose common scale the degree controller searches.

    Attributes
    ----------
    shapes : tuple of Shape
        The shapes, drawn in order.
    exponent : float
        Each shape's nominal area grows as ``scale ** exponent`` (2 when the scale multiplies
        lengths, 1 when it multiplies only a thickness).
    max_scale : float
        The largest scale the controller may use. At this scale the layout should cover the
        whole box; if it does not, degrees above what it covers are not reachable.
    fine : int or None
        Index of the shape that the controller fine-tunes on its own once the common scale is
        found (draw it with sub-pixel or exact-area precision), or None for no fine-tuning.
    drawer : LayoutDrawer or None
        An object prepared once for exactly these shapes that draws them all faster than
        shape by shape (e.g. one compiled call); :meth:`draw` uses it to draw the whole layout.
    """

    shapes: tuple[Shape, ...]
    exponent: float
    max_scale: float
    fine: int | None = None
    drawer: LayoutDrawer | None = field(default=None, repr=False, compare=False)
    _group: type[Shape] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.shapes:
            raise ValueError("a Layout needs at least one shape")
        if self.exponent <= 0 or not math.isfinite(self.exponent):
            raise ValueError(f"Layout exponent must be a positive number; got {self.exponent}")
        if not self.max_scale > 0 or not math.isfinite(self.max_scale):
            raise ValueError(f"Layout max_scale must be a positive number; got {self.max_scale}")
        if self.fine is not None and not 0 <= self.fine < len(self.shapes):
            raise ValueError(
                f"Layout fine must be None or a shape index in [0, {len(self.shapes)}); "
                f"got {self.fine}"
            )
        kinds = {type(shape) for shape in self.shapes}
        object.__setattr__(self, "_group", kinds.pop() if len(kinds) == 1 else None)

    def draw(
        self,
        canvas: np.ndarray,
        scale: float,
        ox: int = 0,
        oy: int = 0,
        skip: int | None = None,
    ) -> int | None:
        """Draw every shape (but the one at index ``skip``) at ``scale``; see :meth:`Shape.draw`.

        The whole layout is drawn by its :attr:`drawer` if it has one; else shapes all of one
        class are drawn by its :meth:`Shape.draw_group`. Their count of pixels turned from 0
        to 1 is returned when they give one (else None).
        """
        if skip is None and self.drawer is not None:
            return self.drawer.draw(canvas, scale, ox, oy)
        shapes = self.shapes if skip is None else self.shapes[:skip] + self.shapes[skip + 1 :]
        if self._group is not None:
            return self._group.draw_group(shapes, canvas, scale, ox, oy)
        for shape in shapes:
            shape.draw(canvas, scale, ox, oy)
        return None
