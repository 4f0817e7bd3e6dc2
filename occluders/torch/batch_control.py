"""The degree controller, batched: every sample's scale searched at once, on the tensor's device.

This is :mod:`occluders.control` for a batch of :class:`~occluders.torch.batch_layouts.
BatchLayout`: the same two steps, run for all samples together.

1. **Common scale.** Bracketed regula falsi (Illinois variant) on each sample's scale, in the
   same coordinates as the numpy controller (nominal area against the area ``n`` independent
   shapes need for a coverage), starting from the model's answer. Coverage is *measured* at
   every step: the layout's row spans inside the box are merged and counted, so a step costs
   ``O(rows x shapes)`` per sample, not a drawing (layouts that are not spans, such as object
   segments, count and draw themselves). A sample stops once its count is within the
   tolerance; the batch stops when every sample has, or after :data:`MAX_EVALS` steps.
2. **Fine-tuning.** Where coverage moves in steps larger than the tolerance (an axis-aligned
   side adds a whole row at once), the search ends on a bracket ``s_lo < s_hi`` whose counts
   straddle the target. The mask is then the shapes at ``s_lo`` plus, inside the box, the first
   missing pixels (in raster order) of those the shapes add up to ``s_hi``: exactly the target
   count, with the shapes' outline changed by at most part of one row or column.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .batch_layouts import BatchLayout

MAX_EVALS = 24
"""Most coverage evaluations of the common-scale search."""


def _rows(layout: BatchLayout) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Rows of each sample's box, padded to the tallest: (B, R) indices and validity.

    The validity is None where every box has the same height (no row is padding).
    """
    boxes = layout.boxes
    heights = boxes[:, 3] - boxes[:, 1]
    r = int(heights.max().item())
    j = torch.arange(r, device=boxes.device, dtype=torch.float64)
    rows = boxes[:, 1:2] + j[None, :]
    if int(heights.min().item()) == r:
        return rows.float(), None
    return rows.float(), j[None, :] < heights[:, None]


def count_in_box(
    layout: BatchLayout,
    rows: torch.Tensor,
    row_valid: torch.Tensor | None,
    scale: torch.Tensor,
) -> torch.Tensor:
    """Return (B,) the number of pixels in each sample's box the layout covers at ``scale``.

    The union of the shapes' spans per row clipped to the box's columns, summed over the box's
    rows (``row_valid``, (B, R) bool or None for all, marks the rows that are in the box).
    With the spans sorted by start and ``reach`` the running maximum of their ends, a row's
    union is ``reach[-1] - lo[0]`` less the gaps ``lo[i] - reach[i - 1]`` that are positive.
    A layout with a ``cover_in_box(scale)`` method of its own counts itself.
    """
    own = getattr(layout, "cover_in_box", None)
    if own is not None:
        return own(scale)
    lo, hi = layout.spans(rows, scale.float())  # hi >= lo
    x0 = layout.boxes[:, 0, None, None].float()
    x1 = layout.boxes[:, 2, None, None].float()
    lo = torch.clamp(lo, x0, x1)
    hi = torch.clamp(hi, x0, x1)
    if row_valid is not None:
        hi = torch.where(row_valid[:, :, None], hi, lo)
    if lo.shape[2] == 1:
        return (hi - lo).sum((1, 2)).to(torch.int64)
    lo, order = lo.sort(2)
    reach = hi.gather(2, order).cummax(2).values
    gaps = (lo[:, :, 1:] - reach[:, :, :-1]).clamp_(min=0.0).sum((1, 2))
    return ((reach[:, :, -1] - lo[:, :, 0]).sum(1) - gaps).to(torch.int64)


def rasterise(layout: BatchLayout, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Return the (B, H, W) bool masks of the layout at ``scale`` (B,) over whole images.

    Each span adds 1 at its first column and -1 past its last in a per-row difference array;
    a running sum along the rows then counts the shapes over each pixel. A layout with a
    ``cover(scale, height, width)`` method of its own draws itself.
    """
    own = getattr(layout, "cover", None)
    if own is not None:
        return own(scale, height, width)
    b = scale.shape[0]
    device = scale.device
    rows = torch.arange(height, device=device, dtype=torch.float32)[None, :]
    lo, hi = layout.spans(rows, scale.float())
    lo = lo.clamp(0.0, float(width)).to(torch.int64)
    hi = torch.maximum(hi.clamp(0.0, float(width)).to(torch.int64), lo)
    depth = torch.int8 if lo.shape[2] < 127 else torch.int32
    # One (B, H, W) buffer, summed and clipped in place (a span ending at the last column
    # has no end to mark): on the CPU, every fresh image-sized tensor costs its page faults.
    counts = torch.zeros((b, height, width), dtype=depth, device=device)
    one = torch.ones(lo.shape, dtype=depth, device=device)
    counts.scatter_add_(2, lo.clamp(max=width - 1), torch.where(lo < width, one, 0))
    counts.scatter_add_(2, hi.clamp(max=width - 1), torch.where(hi < width, -one, 0))
    counts.cumsum_(2)  # the number of shapes over each pixel, never negative
    if depth != torch.int8:
        return counts.bool()
    return counts.clamp_(max=1).view(torch.bool)


def covered_in_box(masks: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Return (B,) float64: the number of True pixels of each mask inside its box.

    The batched count of :func:`occluders.occlusion.covered_pixels`; with the box's area it
    gives the degree of occlusion exactly as :func:`occluders.degree_of_occlusion` defines it.
    """
    _, height, width = masks.shape
    device = masks.device
    exact = torch.float32 if height * width < 1 << 24 else torch.float64
    ys = torch.arange(height, device=device)[None, :]
    xs = torch.arange(width, device=device)[None, :]
    b = boxes.to(torch.int64)
    rows = ((ys >= b[:, 1:2]) & (ys < b[:, 3:4])).to(exact)
    cols = ((xs >= b[:, 0:1]) & (xs < b[:, 2:3])).to(exact)
    per_row = torch.bmm(masks.to(exact), cols[:, :, None])[:, :, 0]
    return (per_row * rows).sum(1, dtype=torch.float64)


def in_box(boxes: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Return (B, H, W) bool, True on the pixels of each sample's box."""
    device = boxes.device
    ys = torch.arange(height, device=device)[None, :]
    xs = torch.arange(width, device=device)[None, :]
    b = boxes.to(torch.int64)
    rows = (ys >= b[:, 1:2]) & (ys < b[:, 3:4])
    cols = (xs >= b[:, 0:1]) & (xs < b[:, 2:3])
    return rows[:, :, None] & cols[:, None, :]


def _to_y(c: torch.Tensor, area: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    # Nominal area n independent shapes need to cover c pixels (exact for n == 1).
    return n * area * (1.0 - (1.0 - c / area).clamp(min=0.0) ** (1.0 / n))


@dataclass(frozen=True)
class BatchSolution:
    """Where the batched controller ended.

    Attributes
    ----------
    masks : torch.Tensor
        (B, H, W) bool masks; inside its box, each holds the measured count the search ended
        on (or, where it fine-tuned, the target count rounded to a pixel).
    counts : torch.Tensor
        (B,) float64: the number of True pixels of each mask inside its box. The mask is drawn
        from the very shapes that were counted, so this is its count exactly.
    scale : torch.Tensor
        (B,) float32 scale the masks were drawn at (``s_lo`` where fine-tuned).
    scale_hi : torch.Tensor
        (B,) float32 scale whose extra pixels fine-tuning took (equal to ``scale`` elsewhere).
    tuned : torch.Tensor
        (B,) bool, True where fine-tuning added pixels of ``scale_hi``.
    """

    masks: torch.Tensor
    counts: torch.Tensor
    scale: torch.Tensor
    scale_hi: torch.Tensor
    tuned: torch.Tensor


def solve(
    layout: BatchLayout, target: torch.Tensor, tolerance: float, height: int, width: int
) -> BatchSolution:
    """Size every layout so it covers ``target`` pixels of its box; return the (B, H, W) masks.

    Parameters
    ----------
    layout : BatchLayout
        The batch's layouts.
    target : torch.Tensor
        (B,) float64 target count of occluded pixels inside each box.
    tolerance : float
        The search stops for a sample once its count is within ``tolerance`` times the box's
        pixels of the target (at least half a pixel).
    height, width : int
        The images' size.

    Returns
    -------
    BatchSolution
    """
    boxes = layout.boxes
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    n = layout.counts.to(torch.float64)
    p = layout.exponent
    nominal = layout.nominal
    tol = torch.clamp(tolerance * area, min=0.5)
    rows, row_valid = _rows(layout)

    def scale_of(x: torch.Tensor) -> torch.Tensor:
        return (x / nominal).clamp(min=0.0) ** (1.0 / p)

    y_target = _to_y(target, area, n)
    x_max = nominal * layout.max_scale**p
    # Bracket: nothing covered at 0, the whole box at max_scale.
    x_lo, y_lo, c_lo = torch.zeros_like(area), torch.zeros_like(area), torch.zeros_like(area)
    x_hi, y_hi, c_hi = x_max.clone(), n * area, area.clone()
    side = torch.zeros_like(area)
    x = torch.minimum(y_target, x_max)
    x = torch.where(target <= 0, 0.0, x)
    best_x, best_err, best_c = torch.zeros_like(area), target.clone(), torch.zeros_like(area)
    done = best_err <= tol
    for _ in range(MAX_EVALS):
        c = count_in_box(layout, rows, row_valid, scale_of(x).float()).to(torch.float64)
        err = c - target
        better = err.abs() < best_err
        best_x = torch.where(better, x, best_x)
        best_c = torch.where(better, c, best_c)
        best_err = torch.where(better, err.abs(), best_err)
        done = done | (err.abs() <= tol)
        y = _to_y(c, area, n)
        below = err < 0
        # Illinois: an end that stays put twice running has its value halved toward the target.
        y_hi = torch.where(below & (side == -1), y_target + 0.5 * (y_hi - y_target), y_hi)
        y_lo = torch.where(~below & (side == 1), y_target + 0.5 * (y_lo - y_target), y_lo)
        x_lo, y_lo, c_lo = (torch.where(below, a, b) for a, b in ((x, x_lo), (y, y_lo), (c, c_lo)))
        x_hi, y_hi, c_hi = (torch.where(below, b, a) for a, b in ((x, x_hi), (y, y_hi), (c, c_hi)))
        side = torch.where(below, -1.0, 1.0)
        done = done | (x_hi - x_lo <= 1e-7 * x_hi)  # the bracket is on one step of coverage
        if bool(done.all()):
            break
        step = torch.where(y_hi > y_lo, (y_target - y_lo) / (y_hi - y_lo), 0.5)
        x_new = x_lo + step * (x_hi - x_lo)
        x_new = torch.where((x_new > x_lo) & (x_new < x_hi), x_new, 0.5 * (x_lo + x_hi))
        x = torch.where(done, x, x_new)
    met = best_err <= tol
    scale = torch.where(met, scale_of(best_x), scale_of(x_lo)).float()
    masks = rasterise(layout, scale, height, width)
    counts = best_c
    missed = (~met).nonzero()[:, 0]
    if missed.numel():
        masks[missed], counts[missed] = _fine_tune(
            layout.select(missed),
            masks[missed],
            scale_of(x_hi)[missed].float(),
            target[missed],
            height,
            width,
        )
    scale_hi = torch.where(met, scale, scale_of(x_hi).float())
    return BatchSolution(masks, counts, scale, scale_hi, ~met)


def _fine_tune(
    layout: BatchLayout,
    masks: torch.Tensor,
    scale_hi: torch.Tensor,
    target: torch.Tensor,
    height: int,
    width: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 2: add to ``masks`` (the shapes at ``s_lo``) the target's missing pixels in the box."""
    inside = in_box(layout.boxes, height, width)
    have = covered_in_box(masks, layout.boxes).to(torch.int64)
    want = torch.floor(target + 0.5).to(torch.int64)
    extra = rasterise(layout, scale_hi, height, width) & inside & ~masks
    order = extra.flatten(1).cumsum(1)
    take = extra.flatten(1) & (order <= (want - have)[:, None])
    return masks | take.view_as(masks), (have + take.sum(1)).to(torch.float64)
