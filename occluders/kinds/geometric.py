"""The geometric occluder kinds: circles, one random-erasing rectangle, rectangles and bars.

Each kind only draws a random :class:`~occluders.core.layout.Layout`; the shared controller sizes
it.
Size parameters are therefore *relative*: their ranges set how different the shapes of one
occlusion are from each other, while one common factor, found by the controller, sets their
absolute size so that the requested degree is met.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from ..core import params
from ..core.control import DEFAULT_TOLERANCE
from ..core.fill import Fill, FillSpec
from ..core.layout import Bar, Disk, Layout, Rect, segment_length_in_box
from ..core.occluder import Occluder, register
from ..core.occlusion import Box

GEOMETRIC_KINDS = ("circles", "rectangle", "rectangles", "bars")
"""Names of the geometric kinds, in the order the library lists them."""


def _draw_count(rng: np.random.Generator, count: tuple[int, int]) -> int:
    return int(rng.integers(count[0], count[1] + 1))


def _box_geometry(box: Box) -> tuple[int, int, float]:
    bw, bh = box[2] - box[0], box[3] - box[1]
    return bw, bh, math.hypot(bw, bh)


@register
class Circles(Occluder):
    """Several filled circles with centres uniform in the box; they may extend past it.

    Parameters
    ----------
    count : int or (int, int)
        Number of circles, drawn uniformly from this inclusive range, at most 1000
        (:attr:`MAX_COUNT`). Default (1, 8).
    size : (float, float)
        Range of relative radii: each circle's radius is drawn uniformly from it, then all
        radii are multiplied by the common factor that meets the degree. Only the ratio
        ``hi / lo`` matters. Default (0.3, 1.0).
    fill, tolerance
        See :class:`~occluders.Occluder`.

    Examples
    --------
    >>> import numpy as np, occluders as occ
    >>> image = np.full((256, 256, 3), 200, np.uint8)
    >>> res = occ.Circles()(image, bbox=(26, 26, 230, 230), degree=0.3, rng=0)
    >>> abs(res.degree - 0.3) <= 0.005
    True
    """

    name = "circles"

    MAX_COUNT: ClassVar[int] = 1000
    """Largest ``count`` accepted (a larger one raises a ValueError)."""

    PARAMS: ClassVar[tuple[params.Param, ...]] = (
        params.Param("count", (1, 8), params.counts(MAX_COUNT), "number of circles, 1 to 1000"),
        params.Param("size", (0.3, 1.0), params.positive_range, "relative radii, positive"),
    )
    count: tuple[int, int]
    size: tuple[float, float]

    def __init__(
        self,
        count: int | Sequence[int] = (1, 8),
        size: float | Sequence[float] = (0.3, 1.0),
        *,
        fill: FillSpec | Fill = "black",
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(fill=fill, tolerance=tolerance)
        self._set_params(count=count, size=size)

    DRAWS: ClassVar[tuple[str, ...]] = ("x", "y", "size")
    """The uniform numbers each circle draws, in [0, 1): centre across and down the box, radius."""

    def draws(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the random numbers of one layout: ``(n, 3)`` uniforms (see :attr:`DRAWS`)."""
        n = _draw_count(rng, self.count)
        return rng.random((n, 3))

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:  # noqa: D102
        return self.layout_of(box, self.draws(rng))

    def layout_of(self, box: Box, draws: np.ndarray, *, centred: bool = False) -> Layout:
        """Build the layout of :meth:`draws`' numbers for ``box`` (no randomness).

        ``x``, ``y`` are the shapes' centres whether ``centred`` (an aimed layout) or not.
        """
        n = len(draws)
        bw, bh, diag = _box_geometry(box)
        lo, hi = self.size
        u = draws.tolist()
        unit = math.sqrt(bw * bh) / hi  # largest relative radius -> radius sqrt(bw * bh)
        radii = [unit * (lo + (hi - lo) * c) for _, _, c in u]
        fine = max(range(n), key=radii.__getitem__)  # the largest can correct the most
        shapes = tuple(
            Disk(box[0] + a * bw, box[1] + b * bh, r, subpixel=(i == fine))
            for i, ((a, b, _), r) in enumerate(zip(u, radii, strict=True))
        )
        # A disk centred in the box covers it all once its radius reaches the diagonal.
        return Layout(shapes, exponent=2.0, max_scale=(diag + 2.0) / radii[fine], fine=fine)


def _aspect(aspect: tuple[float, float], u: float) -> float:
    """Return the ratio ``height / width`` of a uniform number ``u`` in [0, 1).

    Zhong et al. draw it uniformly from ``[r1, 1/r1]``; computed as ``rng.uniform(lo, hi)``
    computes it, so the numbers are those of earlier versions.
    """
    return aspect[0] + (aspect[1] - aspect[0]) * u


@register
class Rectangle(Occluder):
    """One axis-aligned rectangle inside the box: the random-erasing shape RE-0 of Zhong et al.

    As in random erasing, the aspect ratio ``height / width`` is drawn uniformly from
    ``aspect`` and the rectangle is placed uniformly among the positions where it fits in the
    box; its area is what the degree asks for. Where the drawn ratio does not fit the box at
    that area, the long side is clamped to the box and the short side grows.

    Parameters
    ----------
    aspect : (float, float)
        Range of ``height / width``. Default ``(0.3, 1 / 0.3)``.
    fill, tolerance
        See :class:`~occluders.Occluder`.
    """

    name = "rectangle"

    PARAMS: ClassVar[tuple[params.Param, ...]] = (
        params.Param("aspect", (0.3, 1 / 0.3), params.positive_range, "height / width, positive"),
    )
    aspect: tuple[float, float]

    def __init__(
        self,
        aspect: float | Sequence[float] = (0.3, 1 / 0.3),
        *,
        fill: FillSpec | Fill = "black",
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(fill=fill, tolerance=tolerance)
        self._set_params(aspect=aspect)

    DRAWS: ClassVar[tuple[str, ...]] = ("aspect", "x", "y")
    """The uniform numbers the rectangle draws, in [0, 1): aspect ratio, position in the box."""

    def draws(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the random numbers of one layout: ``(1, 3)`` uniforms (see :attr:`DRAWS`)."""
        # The aspect first, as rng.uniform(lo, hi) draws it, then the position.
        return rng.random((1, 3))

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:  # noqa: D102
        return self.layout_of(box, self.draws(rng))

    def layout_of(self, box: Box, draws: np.ndarray, *, centred: bool = False) -> Layout:
        """Build the layout of :meth:`draws`' numbers for ``box`` (no randomness).

        ``x``, ``y`` place the rectangle as random erasing does, or, ``centred`` (an aimed
        layout), its centre (see :class:`~occluders.Rect`).
        """
        a, u, v = draws[0].tolist()
        q = _aspect(self.aspect, a)
        bw, bh, _ = _box_geometry(box)
        # Area 1 at scale 1.
        rect = Rect(box, u, v, 1.0 / math.sqrt(q), math.sqrt(q), exact=True, centred=centred)
        return Layout((rect,), exponent=2.0, max_scale=math.sqrt(bw * bh) + 1.0, fine=0)


@register
class Rectangles(Occluder):
    """Several axis-aligned rectangles, each placed inside the box as in random erasing.

    Parameters
    ----------
    count : int or (int, int)
        Number of rectangles, uniform in this inclusive range, at most 1000
        (:attr:`MAX_COUNT`). Default (2, 8).
    size : (float, float)
        Range of relative sizes (square root of the area), drawn uniformly, then scaled by the
        common factor. Default (0.3, 1.0).
    aspect : (float, float)
        Range of ``height / width``, drawn uniformly. Default ``(0.3, 1 / 0.3)``.
    fill, tolerance
        See :class:`~occluders.Occluder`.
    """

    name = "rectangles"

    MAX_COUNT: ClassVar[int] = 1000
    """Largest ``count`` accepted (a larger one raises a ValueError)."""

    PARAMS: ClassVar[tuple[params.Param, ...]] = (
        params.Param("count", (2, 8), params.counts(MAX_COUNT), "number of rectangles, 1 to 1000"),
        params.Param("size", (0.3, 1.0), params.positive_range, "relative sizes, positive"),
        params.Param("aspect", (0.3, 1 / 0.3), params.positive_range, "height / width, positive"),
    )
    count: tuple[int, int]
    size: tuple[float, float]
    aspect: tuple[float, float]

    def __init__(
        self,
        count: int | Sequence[int] = (2, 8),
        size: float | Sequence[float] = (0.3, 1.0),
        aspect: float | Sequence[float] = (0.3, 1 / 0.3),
        *,
        fill: FillSpec | Fill = "black",
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(fill=fill, tolerance=tolerance)
        self._set_params(count=count, size=size, aspect=aspect)

    DRAWS: ClassVar[tuple[str, ...]] = ("aspect", "x", "y", "size")
    """The uniform numbers each rectangle draws, in [0, 1): aspect ratio, position, size."""

    def draws(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the random numbers of one layout: ``(n, 4)`` uniforms (see :attr:`DRAWS`)."""
        n = _draw_count(rng, self.count)
        # All aspects first (as rng.uniform(lo, hi, n) draws them), then the rest row by row.
        u = rng.random(4 * n)
        out = np.empty((n, 4))
        out[:, 0] = u[:n]
        out[:, 1:] = u[n:].reshape(n, 3)
        return out

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:  # noqa: D102
        return self.layout_of(box, self.draws(rng))

    def layout_of(self, box: Box, draws: np.ndarray, *, centred: bool = False) -> Layout:
        """Build the layout of :meth:`draws`' numbers for ``box`` (no randomness).

        ``x``, ``y`` place each rectangle as random erasing does, or, ``centred`` (an aimed
        layout), its centre (see :class:`~occluders.Rect`).
        """
        n = len(draws)
        aspects = [_aspect(self.aspect, a) for a in draws[:, 0].tolist()]
        u = draws[:, 1:].tolist()
        bw, bh, _ = _box_geometry(box)
        lo, hi = self.size
        sizes = [(lo + (hi - lo) * c) / hi for _, _, c in u]  # largest relative size 1
        fine = max(range(n), key=sizes.__getitem__)
        shapes = tuple(
            Rect(box, a, b, z / math.sqrt(q), z * math.sqrt(q), centred=centred)
            for i, ((a, b, _), z, q) in enumerate(zip(u, sizes, aspects, strict=True))
        )
        # The largest rectangle alone fills the box once its area reaches the box's.
        max_scale = (math.sqrt(bw * bh) + 1.0) / sizes[fine]
        return Layout(shapes, exponent=2.0, max_scale=max_scale, fine=fine)


@register
class Bars(Occluder):
    """Several long straight bars at random angles, each crossing the whole box.

    A bar's centre is uniform in the box and its direction uniform over all angles; it is long
    enough to cross the box from edge to edge (twice the distance from its centre to the
    farthest box corner). The degree sets the thickness.

    Parameters
    ----------
    count : int or (int, int)
        Number of bars, uniform in this inclusive range, at most 100 (:attr:`MAX_COUNT`;
        more bars, each crossing the whole box, over-cover small boxes even at their thinnest).
        Default (2, 5).
    thickness : (float, float)
        Range of relative thicknesses, drawn uniformly, then scaled by the common factor.
        Default (0.5, 1.0).
    fill, tolerance
        See :class:`~occluders.Occluder`.
    """

    name = "bars"

    MAX_COUNT: ClassVar[int] = 100
    """Largest ``count`` accepted (a larger one raises a ValueError)."""

    PARAMS: ClassVar[tuple[params.Param, ...]] = (
        params.Param("count", (2, 5), params.counts(MAX_COUNT), "number of bars, 1 to 100"),
        params.Param("thickness", (0.5, 1.0), params.positive_range, "relative thicknesses"),
    )
    count: tuple[int, int]
    thickness: tuple[float, float]

    def __init__(
        self,
        count: int | Sequence[int] = (2, 5),
        thickness: float | Sequence[float] = (0.5, 1.0),
        *,
        fill: FillSpec | Fill = "black",
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(fill=fill, tolerance=tolerance)
        self._set_params(count=count, thickness=thickness)

    DRAWS: ClassVar[tuple[str, ...]] = ("x", "y", "angle", "thickness")
    """The uniform numbers each bar draws, in [0, 1): centre, angle (times pi), thickness."""

    def draws(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the random numbers of one layout: ``(n, 4)`` uniforms (see :attr:`DRAWS`)."""
        n = _draw_count(rng, self.count)
        return rng.random((n, 4))

    def layout(self, rng: np.random.Generator, box: Box) -> Layout:  # noqa: D102
        return self.layout_of(box, self.draws(rng))

    def layout_of(self, box: Box, draws: np.ndarray, *, centred: bool = False) -> Layout:
        """Build the layout of :meth:`draws`' numbers for ``box`` (no randomness).

        ``x``, ``y`` are the shapes' centres whether ``centred`` (an aimed layout) or not.
        """
        n = len(draws)
        bw, bh, diag = _box_geometry(box)
        lo, hi = self.thickness
        u = draws.tolist()
        shapes, obliqueness, thickest = [], [], 0.0
        for a, b, c, t in u:
            cx, cy = box[0] + a * bw, box[1] + b * bh
            angle = math.pi * c
            dx, dy = math.cos(angle), math.sin(angle)
            # The farthest corner: hypot grows with each of its arguments' magnitudes.
            half = 1.0 + math.hypot(max(cx - box[0], box[2] - cx), max(cy - box[1], box[3] - cy))
            inside = segment_length_in_box(cx, cy, dx, dy, half, box)
            thickness = (lo + (hi - lo) * t) / hi
            thickest = max(thickest, thickness)
            shapes.append(Bar(cx, cy, angle, half, thickness, inside))
            obliqueness.append(abs(math.sin(2.0 * angle)))
        # Fine-tune the bar farthest from the pixel axes: its edges add pixels one at a time.
        fine = max(range(n), key=obliqueness.__getitem__)
        # Any bar covers the box once it is twice the diagonal thick (thickest first).
        max_scale = (2.0 * diag + 2.0) / thickest
        return Layout(tuple(shapes), exponent=1.0, max_scale=max_scale, fine=fine)
