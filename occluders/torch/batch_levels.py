"""A lone rectangle on a region, sized by its staircase of levels instead of a search.

On a box, :class:`occluders.Rectangle`'s one rectangle is sized in one count (the count is its
area). On a region its count moves in steps: as the scale grows, the rounded sides grow one
pixel at a time (:meth:`~occluders.torch.batch_layouts.RectLayout.count_and_level`), and each
step adds one row or column of the rectangle, whose region pixels no scale between two steps
can tell apart. The scales where a side steps are known in closed form (the inverse of the
sides' clamped growth, :func:`step_scales`), at most ``box width + box height`` of them per
sample. So the steps are counted many at once, on the regions' summed-area tables (four
lookups per step): every :data:`BLOCK`-th step of each side, then the block where the target
lies, and each sample's target lies between two consecutive steps. The search and its
bisection, a dozen or more batched counts whose cost is mostly their operations' fixed
overhead, become two.

The result is what the controller's search gives where it brackets its target between two
consecutive levels (:mod:`occluders.torch.batch_control`): the closer of the two counts where
it is within the tolerance, else the lower rectangle topped up, in raster order, with the
first region pixels of the row or column the next step adds.
"""

from __future__ import annotations

import math
from typing import cast

import torch

from .batch_layouts import RectLayout
from .batch_regions import BatchRegion

BLOCK = 16
"""Steps per block of the two-pass bracketing (:func:`solve_levels`)."""


def step_scales(layout: RectLayout, k_width: torch.Tensor, k_height: torch.Tensor) -> torch.Tensor:
    """Return float32 scales at which a lone rectangle's width reaches ``k_width + 1``, and so on.

    :func:`~occluders.torch.batch_layouts._rect_sides` without ``exact``: at scale ``s`` the
    area is ``A s^2``, the width ``w~ = max(min(s sqrt(A / q), bw), min(A s^2 / bh, bw))`` and
    the height ``h~ = min(max(s sqrt(A q), A s^2 / bw), bh)``, each rounded half up and at most
    the box's side. So the width reaches ``k + 1`` where ``w~`` reaches ``k + 1/2``, at
    ``s = min((k + 1/2) / sqrt(A / q), sqrt((k + 1/2) bh / A))``, and the height likewise.
    ``k_width`` and ``k_height`` are (B, J) step indices; the result is (B, 2J), the width's
    steps then the height's, ``inf`` for an index at or past the box's side. Each scale is
    rounded up to float32 (the controller's scales), so that the rectangle at it has taken
    its step.
    """
    _, _, bw, bh = layout.frame.unbind(1)  # (B, 1)
    area, q = layout.area[:, :1], layout.ratio[:, :1]
    tw, th = k_width + 0.5, k_height + 0.5
    by_width = torch.minimum(tw / torch.sqrt(area / q), torch.sqrt(tw * bh / area))
    by_height = torch.minimum(th / torch.sqrt(area * q), torch.sqrt(th * bw / area))
    steps = torch.cat(
        [torch.where(tw < bw, by_width, math.inf), torch.where(th < bh, by_height, math.inf)], 1
    )
    up = steps.float()
    return torch.where(up.double() < steps, torch.nextafter(up, up.new_tensor(math.inf)), up)


def _counts(layout: RectLayout, region: BatchRegion, steps: torch.Tensor) -> torch.Tensor:
    """Return the region pixels of the rectangle at each of the (B, M) ``steps`` (0 at inf)."""
    finite = torch.isfinite(steps)
    counts = region.in_table(*layout.rects(torch.where(finite, steps, 0.0)))
    return torch.where(finite, counts, 0.0)


def solve_levels(
    layout: RectLayout,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    region: BatchRegion,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Bracket each sample's target count between two consecutive steps of its rectangle.

    ``layout`` holds one rectangle per sample with rounded sides (``exact`` False for all
    samples); ``target`` (B,) float64 counts of the region's pixels; ``tolerance`` a
    fraction of each region's pixels (at least half a pixel), as for
    :func:`~occluders.torch.batch_control.solve`.

    A rectangle grows without shrinking or moving off its pixels (its offset follows its
    sides by 0 or -1), so its count never falls as the scale grows, and each side's steps are
    in order. Two passes find, for each side, the last step below the target count and the
    first at or above it: every :data:`BLOCK`-th step of each side, then the block after the
    last of those below. Of both sides' steps, the one below with the largest scale and the
    one at or above with the smallest are consecutive steps of the rectangle.

    Returns
    -------
    scale, scale_hi : torch.Tensor
        (B,) float32: the scale to draw at, and the next step's (equal where no top-up is
        needed).
    counts : torch.Tensor
        (B,) float64 region pixels covered at ``scale``.
    tuned : torch.Tensor
        (B,) bool: the samples to top up with pixels of ``scale_hi``.
    """
    device = target.device
    _, _, bw, bh = layout.frame.unbind(1)
    want = torch.floor(target + 0.5)[:, None]
    top = int(max(float(bw.max()), float(bh.max())))
    coarse = torch.arange(0, top, BLOCK, device=device, dtype=torch.float64)[None, :]
    steps1 = step_scales(layout, coarse, coarse)  # (B, 2J)
    counts1 = _counts(layout, region, steps1)
    j = coarse.shape[1]
    below = (torch.isfinite(steps1) & (counts1 < want)).view(-1, 2, j).sum(2)  # (B, 2)
    first = (below - 1).clamp(min=0).double() * BLOCK  # each side's block to search
    within = torch.arange(BLOCK + 1, device=device, dtype=torch.float64)[None, :]
    steps2 = step_scales(layout, first[:, :1] + within, first[:, 1:] + within)
    counts2 = _counts(layout, region, steps2)
    steps, counts = torch.cat([steps1, steps2], 1), torch.cat([counts1, counts2], 1)
    finite = torch.isfinite(steps)
    lower = finite & (counts < want)
    upper = finite & ~lower
    s_lo = torch.where(lower, steps, 0.0).amax(1)  # scale 0 covers nothing
    n_lo = torch.where(lower, counts, 0.0).amax(1)
    s_hi = torch.where(upper, steps, math.inf).amin(1)
    n_hi = torch.where(upper, counts, math.inf).amin(1)
    tol = (torch.as_tensor(tolerance, dtype=torch.float64, device=device)
           * region.pixels).clamp(min=0.5)  # fmt: skip
    e_lo, e_hi = (target - n_lo).abs(), (n_hi - target).abs()
    high = e_hi < e_lo
    met = torch.minimum(e_lo, e_hi) <= tol
    scale = torch.where(met & high, s_hi, s_lo)
    counts_at = torch.where(met & high, n_hi, n_lo)
    tuned = ~met
    return scale, torch.where(tuned, s_hi, scale), counts_at, tuned


def top_up_strips(
    layout: RectLayout,
    masks: torch.Tensor,
    counts: torch.Tensor,
    scale: torch.Tensor,
    scale_hi: torch.Tensor,
    target: torch.Tensor,
    region: BatchRegion,
    index: torch.Tensor,
) -> torch.Tensor:
    """Top up, in place, the samples at ``index`` whose next step adds one row or column.

    ``masks`` (B, H, W) hold the rectangles at ``scale`` and ``counts`` their region pixels;
    the rectangle at ``scale_hi`` is one row or column larger, or more. For the samples of
    ``index`` where it is one row or column, the mask gets the strip's first region pixels
    (left to right along a row, top to bottom along a column: the raster order of
    :func:`~occluders.torch.batch_control._top_up`) up to the target count, rounded, and
    ``counts`` that count. Returns the samples of ``index`` left (a larger step).
    """
    part = cast(RectLayout, layout.select(index))
    lo = torch.stack(part.rects(scale[index]), 0)[..., 0]  # (4, K)
    hi = torch.stack(part.rects(scale_hi[index]), 0)[..., 0]
    grew = hi - lo  # x0, y0 move by -1 or 0; x1, y1 by 0 or +1
    moved = grew.abs().sum(0)
    row = (moved == 1) & (grew[0] == 0) & (grew[2] == 0)  # one row more, above or below
    column = (moved == 1) & (grew[1] == 0) & (grew[3] == 0)
    need = (torch.floor(target[index] + 0.5) - counts[index]).to(torch.int64)
    h, w = region.height, region.width
    for strips, along, is_row in ((row, w, True), (column, h, False)):
        at = strips.nonzero()[:, 0]
        if not at.numel():
            continue
        k = index[at]
        x0, y0, x1, y1 = (v.to(torch.int64) for v in hi[:, at])
        if is_row:  # the new row: above the old top, or below the old bottom
            line = torch.where(grew[1, at] < 0, y0, y1 - 1)
            first, last = x0, x1
            pixels = region.masks[region.sample[k], line]  # (K, W)
        else:
            line = torch.where(grew[0, at] < 0, x0, x1 - 1)
            first, last = y0, y1
            pixels = region.masks[region.sample[k], :, line]  # (K, H)
        span = torch.arange(along, device=masks.device)[None, :]
        pixels = pixels & (span >= first[:, None]) & (span < last[:, None])
        taken = pixels & (pixels.cumsum(1) <= need[at, None])
        if is_row:
            masks[k, line] |= taken
        else:
            masks[k, :, line] |= taken
        counts[k] += taken.sum(1, dtype=torch.float64)
    return index[~(row | column)]


__all__ = ["solve_levels", "step_scales", "top_up_strips"]
