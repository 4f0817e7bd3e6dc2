"""The degree controller, per image: sizes one layout to a degree of one box.

Given a :class:`~occluders.core.layout.Layout` (shapes whose size follows one scale ``s``), find the
scale at which the shapes cover the requested fraction of the box. Coverage is always
*measured*: the shapes are rasterised and the nonzero pixels of the box counted
(:func:`~occluders.core.occlusion.covered_pixels`); models only propose where to measure next.
Shapes that may leave the box are drawn whole into the image-sized mask, so the state the
search ends on is the result, inside the box and out, drawn once; shapes that stay in the box
(:attr:`~occluders.core.layout.Shape.stays_in_box`), and every layout of ``solve(...,
outside=False)``, are drawn into a scratch canvas the size of the box, copied into the mask at
the end.

The search, its constants and its stopping rules are :mod:`occluders.core.search`, shared with
the batched controller (:mod:`occluders.torch.batch_control`); this module counts by drawing,
and adds the per-image stages. With a bounded number of rasterisations:

1. **Common scale.** The shared search (regula falsi, Illinois variant, with the outward
   secant) on the nominal area ``x = sum(area) * s**exponent`` against ``y(c) = n A (1 - (1 -
   c/A)**(1/n))``, the nominal area that ``n`` independently placed shapes need to cover ``c``
   of the box's ``A`` pixels. The first guess is the model's answer. At most
   :data:`~occluders.core.search.MAX_COARSE_EVALS` rasterisations.
2. **Fine-tuning** (per image only). Rasterised coverage is a staircase in ``s`` (an
   axis-aligned side adds a whole row at a time). If step 1 ends outside the tolerance, the
   layout's ``fine`` shape is resized on its own while the others stay fixed: exactly, if the
   shape implements :meth:`~occluders.core.layout.Shape.fit`, otherwise by the shared search
   over its own area factor in ``[0, FINE_MAX_FACTOR**exponent]`` (at most
   :data:`~occluders.core.search.MAX_FINE_EVALS` rasterisations). The batched controller has
   no such step: resizing one shape of each sample on its own would cost a count per shape.
3. **Topping up.** Where a single shape still moves coverage in steps larger than the tolerance
   (a bar a pixel thick across a small box), the box's pixels are made exact: the shapes at
   a scale covering less than the target, plus the first pixels, in raster order, of those
   the shapes add at a scale covering more. The two are found by the shared bisection
   (:func:`~occluders.core.search.top_up_point`, at most
   :data:`~occluders.core.search.MAX_TOP_UP_EVALS` rasterisations), here from steps 1 and 2's
   result and a state on the target's other side (nothing drawn, or the layout at
   ``max_scale``, drawn once more); the shapes' outline changes only there. A shape whose own
   ``fit`` fixed its geometry in step 2 is unfitted first (the bisection starts from step 1's
   scale), as a fitted geometry would not follow the scale. For kinds painted from the mask
   only (not ``Objects``). The count is then the target rounded to a pixel.

The search stops as soon as the covered pixel count is within ``tolerance * A`` of the target
(or within half a pixel, the best a count can do). Whatever happens, the best coverage seen is
the result; a target beyond what the layout covers at its ``max_scale`` ends at that maximum.

Either way the mask's count inside the box is exactly what was measured.

**A region.** Given ``region`` (a boolean mask of the person or object, inside the box),
every count is of the region's pixels only: the canvas ANDed with the region inside the box,
and ``A`` is the region's pixel count. The shapes, placed over the box, may cover pixels of the
box outside the region (the mask holds them), but they do not count; a shape's ``fit`` sees
the pixels outside the region as covered already, and the top-up adds pixels of the region only.
A lone shape whose count moves in steps of one row or column (a rectangle, its sides rounded
on a region) gives the search its staircase level (:meth:`~occluders.core.layout.Shape.level`),
and the search stops once its bracket is one level wide, as the batched one does.

A result that misses the target by more than :data:`MISS_WARNING` (or the occluder's own
tolerance, if that is larger) issues a :class:`DegreeWarning` with the degree it reached: a box
too small for the target's precision, a layout that cannot cover that much (or that little).
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass
from types import FrameType

import cv2
import numpy as np

from .layout import Layout, Shape
from .occlusion import Box, box_area, covered_pixels
from .search import (
    FINE_MAX_FACTOR,
    MAX_COARSE_EVALS,
    MAX_FINE_EVALS,
    MAX_TOP_UP_EVALS,
    PYTHON,
    Found,
    search,
    top_up_point,
)

__all__ = [
    "DEFAULT_TOLERANCE", "FINE_MAX_FACTOR", "MAX_COARSE_EVALS", "MAX_FINE_EVALS",
    "MAX_TOP_UP_EVALS", "MISS_WARNING", "SILENCE", "DegreeWarning", "Found", "Solution",
    "misses", "search", "solve", "warn_miss",
]  # fmt: skip

DEFAULT_TOLERANCE = 0.002
"""Default stopping tolerance, as a fraction of the box's pixels."""

MISS_WARNING = 0.02
"""A result farther than this from its target (a fraction of the box's pixels) warns."""


class DegreeWarning(UserWarning):
    """An occlusion's achieved degree is far from its target, farther than the pixels force.

    Issued by every kind (through the shared controller) and by ``occlude_batch`` when the
    achieved degree misses the target by more than :data:`MISS_WARNING` (0.02) or the
    occluder's ``tolerance``, whichever is larger, **and** another count of the box's pixels
    would have been closer (:func:`misses`). A box of a few pixels whose degree cannot come
    closer (a 3x3 box moves in steps of 1/9, so 30% ends at 3/9) does not warn: its result is
    the best there is. Typical causes: a kind of your own whose shapes cannot cover the target
    at their ``max_scale``, or so many shapes that even their smallest size over-covers the
    box. The message gives the achieved degree, the target and the box, and the warning points
    at the line of your code that called the library. The result is still returned, with its
    true degree. Silence it with
    ``warnings.filterwarnings("ignore", category=occluders.DegreeWarning)``.
    """


# The package's folder (this file is in occluders/core/).
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


def _caller_stacklevel() -> int:
    """Return the ``stacklevel`` that points a miss warning at the first caller outside the package.

    That is the user's call, through any kind, policy or adapter.
    """
    level = 2
    frame: FrameType | None = sys._getframe(2)  # 1 is warn_miss, 2 who calls it
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        level, frame = level + 1, frame.f_back
    return level


SILENCE = 'warnings.filterwarnings("ignore", category=occluders.DegreeWarning)'
"""How to silence :class:`DegreeWarning`, as its messages say."""


def misses(covered: int, area: int, degree: float, tolerance: float) -> bool:
    """Tell whether an occlusion's result warns: see :class:`DegreeWarning`.

    True when ``covered`` of the box's ``area`` pixels is more than ``max(MISS_WARNING,
    tolerance)`` from ``degree`` and farther from it than the closest count of pixels,
    ``floor(degree * area + 1/2)``.
    """
    if area <= 0 or abs(covered / area - degree) <= max(MISS_WARNING, tolerance):
        return False
    target = degree * area
    return abs(covered - target) > abs(math.floor(target + 0.5) - target) + 1e-9


def warn_miss(message: str) -> None:
    """Issue a :class:`DegreeWarning` with ``message``, attributed to the user's call."""
    warnings.warn(
        DegreeWarning(f"{message}; silence with {SILENCE}"), stacklevel=_caller_stacklevel()
    )


def _warn_miss(covered: int, area: int, degree: float, box: Box, region: bool = False) -> None:
    achieved = covered / area
    best = math.floor(degree * area + 0.5)
    if region:
        where = f"in the region of {area} pixels (box {box})"
    else:
        where = f"in the box {box} of {area} pixels"
    warn_miss(
        f"occlusion reached {achieved:.4f} instead of the target {degree:.4f} (a miss of "
        f"{abs(achieved - degree):.4f}) {where}: the occluder's "
        f"shapes could not be sized to cover that fraction of it ({best} of its pixels, "
        f"{best / area:.4f}, would have been closest)"
    )


@dataclass(frozen=True, slots=True)
class Solution:
    """Where the controller ended.

    Attributes
    ----------
    scale : float
        The common scale of all shapes.
    fine_scale : float
        The scale of the layout's fine shape (equal to ``scale`` if it was not fine-tuned).
    covered : int
        Occluded pixels inside the box; the mask holds exactly this many there.
    extent : tuple of int or None
        Integer region ``(x0, y0, x1, y1)`` of the image (clipped) holding every occluded
        pixel, or None if nothing is occluded (always None from ``solve(..., outside=False)``,
        which leaves the pixels outside the box to the caller).
    evaluations : int
        Number of rasterisations used by the search.
    pixels : int or None
        The pixels the degree is of: the region's where one was given, else the box's (None
        from a solution built elsewhere).
    box_covered : int or None
        With a region: the occluded pixels of the whole box, the region's and the others
        (None without a region, where that is ``covered``).
    """

    scale: float
    fine_scale: float
    covered: int
    extent: Box | None
    evaluations: int
    pixels: int | None = None
    box_covered: int | None = None


class _Canvas:
    """The canvas the search draws into, and the box's window of it, which is counted.

    With ``mask`` (the image-sized output mask, all zeros), the shapes are drawn there whole,
    so the state the search ends on is already the result, outside the box too; else into a
    scratch canvas the size of the box. With ``region`` (uint8 0/1, the box's window of the
    region), only the region's pixels are counted.
    """

    def __init__(
        self,
        layout: Layout,
        box: Box,
        mask: np.ndarray | None = None,
        region: np.ndarray | None = None,
    ) -> None:
        self.layout = layout
        self.shapes = layout.shapes
        x0, y0, x1, y1 = box
        if mask is None:
            self.work = np.zeros((y1 - y0, x1 - x0), np.uint8)
            self.inside, self.ox, self.oy = self.work, x0, y0
        else:
            self.work, self.inside, self.ox, self.oy = mask, mask[y0:y1, x0:x1], 0, 0
        self.window = (slice(y0 - self.oy, y1 - self.oy), slice(x0 - self.ox, x1 - self.ox))
        self.origin = (x0, y0)  # the image pixel of the region window's [0, 0]
        # A drawer's count of pixels turned on is the box's, not the region's.
        self.counts_turned = mask is None and region is None
        self.region = region
        if region is not None:
            self.both = np.empty_like(region)  # scratch for the canvas ANDed with the region
        # A lone shape on a region may count its region pixels without being drawn
        # (Shape.count_alone); the canvas is then stale until the state kept is drawn.
        self.alone = (
            layout.shapes[0]
            if region is not None and len(layout.shapes) == 1 and layout.drawer is None
            else None
        )
        self.stale = False
        self.evaluations = 0

    def count(self, window: np.ndarray) -> int:
        """Return the covered pixels of ``window`` (the box's window of a canvas) that count."""
        if self.region is None:
            return covered_pixels(window)
        return cv2.countNonZero(cv2.bitwise_and(window, self.region, dst=self.both))

    def fit_window(self) -> np.ndarray:
        """Return the base's box window as a fit() sees it: outside the region, covered."""
        base = self.base[self.window]
        if self.region is None:
            return base
        return cv2.bitwise_or(base, 1 - self.region)

    def count_at(self, scale: float) -> int:
        """Return the covered pixels of the box at ``scale``, drawing only where it must.

        A lone shape on a region counts itself (:meth:`Shape.count_alone`) and leaves the
        canvas :attr:`stale`; else as :meth:`render`.
        """
        if self.alone is not None:
            count = self.alone.count_alone(self.region, scale, *self.origin)  # type: ignore[arg-type]
            if count is not None:
                self.evaluations += 1
                self.stale = True
                return count
        return self.render(scale)

    def draw(self, scale: float) -> None:
        """Draw every shape at ``scale`` from scratch, without counting."""
        self.work.fill(0)
        self.layout.draw(self.work, scale, self.ox, self.oy)
        self.stale = False

    def render(self, scale: float) -> int:
        """Draw every shape at ``scale`` from scratch; return the covered pixels of the box."""
        work = self.work
        if self.evaluations:  # else the canvas is still the fresh zeros
            work.fill(0)
        turned = self.layout.draw(work, scale, self.ox, self.oy)
        self.evaluations += 1
        self.stale = False
        # From a cleared canvas, the pixels the drawing turned on are all it covers.
        if turned is None or not self.counts_turned:
            return self.count(self.inside)
        return turned

    def prepare_fine(self, fine: int, scale: float) -> int:
        """Draw all shapes but ``shapes[fine]`` at ``scale``, keep that base; return its count."""
        work = self.work
        work.fill(0)
        self.layout.draw(work, scale, self.ox, self.oy, skip=fine)
        self.base = work.copy()
        self.stale = False
        return self.count(self.inside)

    def render_fine(self, fine: int, scale: float) -> int:
        """Draw ``shapes[fine]`` at ``scale`` over the base; return the covered pixels."""
        np.copyto(self.work, self.base)
        self.shapes[fine].draw(self.work, scale, self.ox, self.oy)
        self.evaluations += 1
        self.stale = False
        return self.count(self.inside)


def _fine_tune(
    layout: Layout,
    fine: int,
    canvas: _Canvas,
    box: Box,
    s: float,
    c: int,
    target: float,
    tol: float,
) -> tuple[int, float, bool]:
    """Step 2: resize ``layout.shapes[fine]`` alone; the canvas ends with the best state.

    Returns the covered count, the fine shape's scale, and whether the shape's own ``fit``
    fixed its geometry.
    """
    p = layout.exponent
    shape = layout.shapes[fine]
    base = canvas.prepare_fine(fine, s)
    if shape.fit(canvas.fit_window(), box, target - base, s):
        fitted = canvas.render_fine(fine, s)
        if abs(fitted - target) < abs(c - target):
            return fitted, s, True
        shape.unfit()
    elif base <= target:  # else even without the fine shape the box is over-covered
        # z is the fine shape's area factor; z = 1 is where step 1 left it.
        z_max = FINE_MAX_FACTOR**p
        marginal = c - base  # what the fine shape adds to the box at z = 1
        if c < target:
            lo, hi, below = (1.0, c), None, (0.0, base)
            z0 = 1.0 + (target - c) / marginal if marginal > 0 else 2.0
        else:
            lo, hi, below = (0.0, base), (1.0, c), None
            z0 = (target - base) / marginal
        z, cz, last_z, _ = search(
            lambda z: canvas.render_fine(fine, s * z ** (1.0 / p)),
            target=target, tol=tol, start=min(z0, z_max), x_max=z_max,
            max_evals=MAX_FINE_EVALS, lo=lo, hi=hi, below=below,
        )  # fmt: skip
        if abs(cz - target) < abs(c - target):
            fine_s = s * z ** (1.0 / p)
            if last_z != z:
                canvas.render_fine(fine, fine_s)
            return cz, fine_s, False
    canvas.render_fine(fine, s)  # back to step 1's best
    return c, s, False


def _top_up(
    layout: Layout, canvas: _Canvas, s: float, fine_s: float, target: float
) -> tuple[int, float | None]:
    """Step 3: make the canvas cover ``target`` pixels (rounded).

    The canvas holds steps 1 and 2's best. Starting from it and from a state on the target's
    other side (nothing drawn, or the whole layout at ``max_scale``, which covers the box),
    bisection on the scale narrows the pair to two states, one below the target and one
    above; the one below is topped up with the first of the other's extra pixels in raster
    order. The canvas is left as it was if ``max_scale`` does not reach the target.

    Returns the count, and the scale of all shapes in the state the result is built on
    (None: steps 1 and 2's scales); a canvas of the whole image holds that state outside the
    box, so the shapes there continue those inside.
    """
    want = math.floor(target + 0.5)
    window = canvas.window
    best = canvas.work.copy()
    have = canvas.count(best[window])
    # Each state with the scale all its shapes are at (None: steps 1 and 2's own scales).
    if have < want:
        a, b = max(s, fine_s), layout.max_scale
        low, n_low, low_scale = best, have, None
        n_high = canvas.render(b)
        if n_high < want:  # the layout cannot cover that much
            np.copyto(canvas.work, best)
            return have, None
        high, high_scale = canvas.work.copy(), b
    else:
        a, b = 0.0, min(s, fine_s)
        low, n_low, low_scale = np.zeros_like(best), 0, 0.0  # nothing is below any target
        high, n_high, high_scale = best, have, None
    for _ in range(MAX_TOP_UP_EVALS):
        m, go = top_up_point(PYTHON, a, b, n_high, want)
        if not go:
            break
        count = canvas.render(m)
        if count >= want:
            b, high, n_high, high_scale = m, canvas.work.copy(), count, m
        else:
            a, low, n_low, low_scale = m, canvas.work.copy(), count, m
    if n_high == want:
        np.copyto(canvas.work, high)
        return want, high_scale
    # The first of the box's (region's) pixels, in its raster order, that the state above adds.
    inside = low[window]
    adds = (high[window] != 0) & (inside == 0)
    if canvas.region is not None:
        adds &= canvas.region.view(np.bool_)
    extra = np.flatnonzero(adds)[: want - n_low]
    inside[np.divmod(extra, inside.shape[1])] = 1
    np.copyto(canvas.work, low)
    return n_low + len(extra), low_scale


def _extent(layout: Layout, scale: float, fine_scale: float, shape: tuple[int, ...]) -> Box | None:
    shapes, fine = layout.shapes, layout.fine
    bounds = [sh.bounds(scale) for sh in shapes]
    if fine is not None and fine_scale != scale:
        bounds[fine] = shapes[fine].bounds(fine_scale)
    x0s, y0s, x1s, y1s = zip(*bounds, strict=True)
    x0, y0 = max(math.floor(min(x0s)), 0), max(math.floor(min(y0s)), 0)
    x1, y1 = min(math.ceil(max(x1s)), shape[1]), min(math.ceil(max(y1s)), shape[0])
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, y0, x1, y1)


def solve(
    layout: Layout,
    box: Box,
    degree: float,
    tolerance: float,
    mask: np.ndarray,
    *,
    outside: bool = True,
    region: np.ndarray | None = None,
    region_pixels: int | None = None,
) -> Solution:
    """Size ``layout`` so that it covers ``degree`` of ``box``, drawing the result into ``mask``.

    Parameters
    ----------
    layout : Layout
        The shapes to size.
    box : tuple of int
        The clipped person box ``(x0, y0, x1, y1)``, exclusive ends.
    degree : float
        Target degree of occlusion in (0, 1].
    tolerance : float
        Stop once the covered fraction is within this of ``degree``.
    mask : numpy.ndarray
        All-zero uint8 array of the image's (H, W). On return it holds 1 where the solution's
        shapes are and 0 elsewhere.
    outside : bool
        Also draw the shapes' pixels outside the box into ``mask`` (default). A kind whose
        compositor marks them itself while painting (``Objects``) passes False; the box's
        region of ``mask`` is filled either way, and the solution's ``extent`` is then None.
    region : numpy.ndarray, optional
        Bool (H, W) array of the image, lying inside ``box`` and not empty (checked by
        :func:`~occluders.core.occlusion.check_region`): the degree is then of the region's
        pixels, and only they are counted (the shapes are still placed over ``box``).
    region_pixels : int, optional
        The region's pixel count, if known (else it is counted).

    Returns
    -------
    Solution
        ``covered`` counts the region's pixels when a region is given.

    Raises
    ------
    TypeError
        If a shape of the layout does not set its nominal ``area``.
    ValueError
        If the shapes' total nominal area is not a positive finite number.
    """
    window = None
    if region is not None:
        window = region[box[1] : box[3], box[0] : box[2]].view(np.uint8)
        shapes = layout.shapes
        if len(shapes) > 1 or type(shapes[0]).count_alone is Shape.count_alone:
            # A contiguous copy: drawn counts against it are twice as fast as against a
            # window (a lone shape that counts itself slices the window instead).
            window = np.ascontiguousarray(window)
        area = cv2.countNonZero(window) if region_pixels is None else region_pixels
    else:
        area = box_area(box)
    target = degree * area
    tol = max(tolerance * area, 0.5)
    p = layout.exponent
    n = len(layout.shapes)
    try:
        nominal = sum([shape.area for shape in layout.shapes])
    except AttributeError:
        missing = next(shape for shape in layout.shapes if not hasattr(shape, "area"))
        raise TypeError(
            f"every Shape must set its nominal area (self.area, a number of square pixels "
            f"at scale 1); {type(missing).__name__} does not set area"
        ) from None
    if not nominal > 0 or not math.isfinite(nominal):
        raise ValueError(f"a Layout's shapes must have a positive total area; got {nominal}")
    # Shapes that may leave the box are searched whole in the mask, so they are drawn once;
    # the others in a box-sized canvas, which counts faster than a window of the mask.
    whole = outside and not all([shape.stays_in_box for shape in layout.shapes])
    canvas = _Canvas(layout, box, mask if whole else None, window)

    # A region covers, in expectation, the fraction of it the shapes cover of the box.
    n_area, inv_area, inv_n = n * box_area(box), 1.0 / area, 1.0 / n

    def to_y(c: float) -> float:
        # Nominal area n independent shapes need to cover c pixels (exact for n == 1), as
        # the batched controller's model computes it.
        return n_area * (1.0 - max(1.0 - c * inv_area, 0.0) ** inv_n)

    inv_p, x_max = 1.0 / p, nominal * layout.max_scale**p
    if region is not None and area != box_area(box):  # a region that is not the whole box
        # (an exact rectangle's sides, chosen for their product, would make its count jump)
        for shape in layout.shapes:
            shape.count_on_region()
    # A lone shape on a staircase (a rounded rectangle) stops the search on a bracket one
    # level wide, as the batched controller does: no count between its ends tells them apart.
    alone = canvas.alone
    level = None
    if alone is not None and alone.level(0.0) is not None:

        def level(x: float) -> float:
            return alone.level((x / nominal) ** inv_p)  # type: ignore[return-value]

    x, c, last_x, _ = search(
        lambda x: canvas.count_at((x / nominal) ** inv_p),
        target=target, tol=tol, start=min(to_y(target), x_max), x_max=x_max,
        max_evals=MAX_COARSE_EVALS, to_y=to_y, level=level,
    )  # fmt: skip
    s = fine_s = (x / nominal) ** inv_p
    fitted = False
    if abs(c - target) > tol and layout.fine is not None:
        c, fine_s, fitted = _fine_tune(layout, layout.fine, canvas, box, s, c, target, tol)
    elif canvas.stale:
        canvas.draw(s)  # its best was counted, not drawn
    elif last_x != x:
        canvas.render(s)  # the search's last draw was not its best
    topped = abs(c - target) > tol and outside
    if topped:
        if fitted:
            # A fitted shape keeps its geometry at every scale, so the top-up's states would
            # not grow with the scale: it starts from the common scale instead.
            layout.shapes[layout.fine].unfit()  # type: ignore[index]
            fine_s = s
            c = canvas.render(s)
        c, low_scale = _top_up(layout, canvas, s, fine_s, target)
        if low_scale is not None:  # outside the box too, the shapes of the state kept
            s = fine_s = low_scale
    extent = _extent(layout, s, fine_s, mask.shape) if outside and s > 0 else None
    if not whole:
        mask[box[1] : box[3], box[0] : box[2]] = canvas.work
    if topped and c:  # step 3's pixels may lie beyond the shapes' extent, never the box's
        extent = box if extent is None else (
            min(extent[0], box[0]), min(extent[1], box[1]),
            max(extent[2], box[2]), max(extent[3], box[3]),
        )  # fmt: skip
    if misses(c, area, degree, tolerance):  # as the caller sees it
        _warn_miss(c, area, degree, box, region is not None)
    box_covered = None
    if region is not None:  # the box's count, on the box-sized canvas where there is one
        box_covered = cv2.countNonZero(canvas.inside)
    return Solution(s, fine_s, c, extent, canvas.evaluations, area, box_covered)
