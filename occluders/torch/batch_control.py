"""The degree controller, batched: every sample's scale searched at once, on the tensor's device.

This is :mod:`occluders.core.control` for a batch of :class:`~occluders.torch.batch_layouts.
BatchLayout`: the same two steps, run for all samples together.

1. **Common scale.** Bracketed regula falsi (Illinois variant) on each sample's scale, in the
   same coordinates as the numpy controller (nominal area against the area ``n`` independent
   shapes need for a coverage), starting from the model's answer, with a secant through the
   points below the target until one lands above it. Coverage is *measured* at every step:
   the union of the layout's row spans inside the box (:mod:`occluders.torch.batch_spans`),
   so a step costs ``O(rows x shapes)`` per sample, not a drawing (layouts that are not spans,
   such as rectangles counted per band of rows or object segments, count themselves). Each
   step counts the samples still searching, all in one call. A sample stops once its count
   is within the tolerance; the batch stops when every sample has, or after
   :data:`MAX_EVALS` steps.
2. **Fine-tuning.** Where coverage moves in steps larger than the tolerance (an axis-aligned
   side adds a whole row at once), the search ends on a bracket ``s_lo < s_hi`` whose counts
   straddle the target: once it is one step of that staircase wide (a layout that knows its
   steps, as rectangles do, gives each count a level, and levels one apart are one row or
   column apart), or else once it has narrowed to nothing. The mask is then the shapes at
   ``s_lo`` plus, inside the box, the first missing pixels (in raster order) of those the
   shapes add up to ``s_hi``: exactly the target count, with the shapes' outline changed by
   at most part of one row or column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np
import torch

from .batch_layouts import BatchLayout, RowSpans
from .batch_spans import union_length

MAX_EVALS = 24
"""Most coverage evaluations of the common-scale search."""


def _clip(
    lo: torch.Tensor, hi: torch.Tensor, x0: torch.Tensor, x1: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Clip spans to the columns ``[x0, x1)``, empty ones to ``lo == hi``."""
    # maximum / minimum, not clamp with tensor bounds: on the CPU they are about 3x faster.
    lo = torch.minimum(torch.maximum(lo, x0), x1)
    hi = torch.maximum(torch.minimum(hi, x1), lo)
    return lo, hi


@dataclass(frozen=True)
class BoxRows:
    """The rows of each sample's box, and the columns each row is counted over.

    Boxes of different heights are padded to the tallest; a padding row's columns are
    ``[x0, x0)``, so it counts nothing.
    """

    spans: RowSpans
    x0: torch.Tensor  # (1, B, 1) float32
    x1: torch.Tensor  # (1, B, 1) or (1, B, R) float32

    @classmethod
    def of(cls, layout: BatchLayout) -> BoxRows:
        """Return the box rows of ``layout``'s samples, with its spans on them."""
        boxes = layout.boxes
        heights = boxes[:, 3] - boxes[:, 1]
        r = int(heights.max().item())
        j = torch.arange(r, device=boxes.device, dtype=torch.float64)
        rows = (boxes[:, 1:2] + j[None, :]).float()
        x0 = boxes[:, 0].float()[None, :, None]
        x1 = boxes[:, 2].float()[None, :, None]
        if int(heights.min().item()) != r:
            x1 = torch.where((j[None, :] < heights[:, None])[None], x1, x0)
        return cls(layout.at_rows(rows), x0, x1)

    def select(self, index: torch.Tensor) -> BoxRows:
        """Return the box rows of the samples at ``index``."""
        return BoxRows(self.spans.select(index), self.x0[:, index], self.x1[:, index])


def count_in_box(layout: Sizable, rows: BoxRows | None, scale: torch.Tensor) -> torch.Tensor:
    """Return (B,) float64: the number of pixels in each sample's box the layout covers.

    The union of the shapes' spans on the box's rows (``rows``, from :meth:`BoxRows.of`),
    clipped to the box's columns (:func:`union_length`). A layout with a
    ``cover_in_box(scale)`` method of its own counts itself (``rows`` is then None).
    """
    own = getattr(layout, "cover_in_box", None)
    if own is not None:
        return own(scale).to(torch.float64)
    assert rows is not None
    lo, hi = _clip(*rows.spans(scale), rows.x0, rows.x1)
    return union_length(lo, hi)


def count_and_level(
    layout: Sizable, rows: BoxRows | None, scale: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Return :func:`count_in_box`, and the staircase level of each count (None if unknown).

    A layout whose coverage moves in steps may give each count a level
    (:meth:`occluders.torch.batch_layouts.RectLayout.count_and_level`); two counts whose
    levels differ by one are one row or column apart.
    """
    own = getattr(layout, "count_and_level", None)
    if own is None:
        return count_in_box(layout, rows, scale), None
    return own(scale)


def rasterise(layout: Sizable, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Return the (B, H, W) bool masks of the layout at ``scale`` (B,) over whole images."""
    return layout.cover(scale, height, width)


def covered_in_box(masks: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Return (B,) float64: the number of True pixels of each mask inside its box.

    The batched count of :func:`occluders.core.occlusion.covered_pixels`; with the box's area it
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


class _Model:
    """The nominal area ``n`` independent shapes need to cover ``c`` pixels (exact for n == 1).

    ``y(c) = n A (1 - (1 - c / A) ** (1 / n))`` for a box of ``A`` pixels.
    """

    def __init__(self, area: Any, n: Any) -> None:
        self.inv_area, self.inv_n, self.n_area = 1.0 / area, 1.0 / n, n * area

    def __call__(self, c: Any) -> Any:
        # numpy arrays or torch tensors alike (both have clip)
        return self.n_area * (1.0 - (1.0 - c * self.inv_area).clip(min=0.0) ** self.inv_n)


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

    def select(self, index: torch.Tensor) -> BatchSolution:
        """Return the solution of the samples at ``index`` (a 1-D long tensor)."""
        return BatchSolution(*(getattr(self, f.name)[index] for f in fields(self)))


class Sizable(Protocol):
    """What the controller needs of a batch's layouts.

    A :class:`BatchLayout`, or several kinds' joined
    (:class:`occluders.torch.batch_mixture.MixedLayout`).
    """

    @property
    def boxes(self) -> torch.Tensor: ...  # noqa: D102

    @property
    def counts(self) -> torch.Tensor: ...  # noqa: D102

    @property
    def exponent(self) -> float | torch.Tensor: ...  # noqa: D102

    @property
    def nominal(self) -> torch.Tensor: ...  # noqa: D102

    @property
    def max_scale(self) -> torch.Tensor: ...  # noqa: D102

    def select(self, index: torch.Tensor) -> Sizable: ...  # noqa: D102

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor: ...  # noqa: D102


def solve(
    layout: Sizable,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    height: int,
    width: int,
) -> BatchSolution:
    """Size every layout so it covers ``target`` pixels of its box; return the (B, H, W) masks.

    Parameters
    ----------
    layout : BatchLayout or MixedLayout
        The batch's layouts.
    target : torch.Tensor
        (B,) float64 target count of occluded pixels inside each box.
    tolerance : float or torch.Tensor
        The search stops for a sample once its count is within ``tolerance`` (one number, or
        (B,) per sample) times the box's pixels of the target (at least half a pixel).
    height, width : int
        The images' size.

    Returns
    -------
    BatchSolution
    """
    if layout.boxes.device.type != "cpu":
        return _solve(layout, target, tolerance, height, width, torch)
    # Divisions by zero in branches not taken give infinities, silently as in torch.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _solve(layout, target, tolerance, height, width, np)


def _solve(
    layout: Sizable,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    height: int,
    width: int,
    xp: Any,
) -> BatchSolution:
    """:func:`solve`, its search's arithmetic done by ``xp``, numpy or torch."""
    boxes = layout.boxes

    # The search's own arithmetic is some 60 operations on (B,) vectors per step. On the CPU
    # it runs in numpy on the tensors' memory (no copies), where such an operation costs
    # about a microsecond, not torch's several; on a GPU it stays on the device.
    def host(t: torch.Tensor | float) -> Any:
        return t.detach().numpy() if xp is np and isinstance(t, torch.Tensor) else t

    def tensor(a: Any) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a)) if xp is np else a

    def where_true(a: Any) -> Any:
        return np.flatnonzero(a) if xp is np else a.nonzero()[:, 0]

    def scale_of(x: Any) -> torch.Tensor:
        return tensor((x * inv_nominal).clip(min=0.0) ** inv_p).float()

    area = host((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]))
    n = host(layout.counts.to(torch.float64))
    p = host(layout.exponent)
    nominal = host(layout.nominal)
    tol = (host(tolerance) * area).clip(min=0.5)
    target_t, target = target, host(target)
    own = getattr(layout, "cover_in_box", None) is not None
    by_kind = getattr(layout, "cover_in_box_where", None)
    rows = BoxRows.of(layout) if isinstance(layout, BatchLayout) and not own else None
    inv_p = 1.0 / p
    inv_nominal = 1.0 / nominal

    to_y = _Model(area, n)
    y_target = to_y(target)
    x_max = nominal * host(layout.max_scale) ** p
    zero = area * 0.0
    # The lower end starts at the origin (nothing covered at scale 0). The upper end is
    # unknown until a count lands above the target; until then a secant through the last two
    # points below extrapolates, as in the numpy controller. Its placeholder, max_scale,
    # covers the whole box.
    x_lo, y_lo, x_prev, y_prev = zero, zero, zero, zero
    x_hi, y_hi = x_max + 0.0, n * area
    has_hi = zero > 0
    side = zero
    x = xp.where(target <= 0, 0.0, xp.minimum(y_target, x_max))
    best_x, best_err, best_c = zero, target + 0.0, zero
    done = best_err <= tol
    c = zero
    # Staircase levels (see RectLayout.count_and_level) at the last count and at the bracket's
    # ends; NaN where the layout has none. Scale 0, the lower end's start, is level 0.
    level = zero + math.nan
    level_lo, level_hi = zero, zero + math.nan
    for _ in range(MAX_EVALS):
        # Only the samples still searching are counted, all of them in one batched count.
        active = ~done
        searching = where_true(active)
        if len(searching) == 0:
            break
        scale = scale_of(x)
        if by_kind is not None:  # several kinds: each counted whole, or not at all
            counted, levels = by_kind(scale, tensor(active), tensor(c), tensor(level))
            c, level = host(counted), host(levels)
        elif len(searching) == len(target):
            counted, levels = count_and_level(layout, rows, scale)
            c = host(counted)
            if levels is not None:
                level = host(levels)
        else:
            index = tensor(searching)
            sub = layout.select(index) if own else layout
            sub_rows = None if rows is None else rows.select(index)
            counted, levels = count_and_level(sub, sub_rows, scale[index])
            c = c + 0.0
            c[searching] = host(counted)
            if levels is not None:
                level = level + 0.0
                level[searching] = host(levels)
        err = c - target
        miss = abs(err)
        better = active & (miss < best_err)
        best_x = xp.where(better, x, best_x)
        best_c = xp.where(better, c, best_c)
        best_err = xp.where(better, miss, best_err)
        y = to_y(c)
        below = err < 0
        to_lo, to_hi = active & below, active & ~below
        # Illinois: an end that stays put twice running has its value halved toward the target.
        y_hi = xp.where(to_lo & (side < 0), 0.5 * (y_hi + y_target), y_hi)
        y_lo = xp.where(to_hi & (side > 0), 0.5 * (y_lo + y_target), y_lo)
        x_prev, y_prev = xp.where(to_lo, x_lo, x_prev), xp.where(to_lo, y_lo, y_prev)
        x_lo, y_lo = xp.where(to_lo, x, x_lo), xp.where(to_lo, y, y_lo)
        x_hi, y_hi = xp.where(to_hi, x, x_hi), xp.where(to_hi, y, y_hi)
        level_lo = xp.where(to_lo, level, level_lo)
        level_hi = xp.where(to_hi, level, level_hi)
        has_hi = has_hi | to_hi
        side = xp.where(active, xp.where(below, -1.0, 1.0), side)
        # Within the tolerance; or below the target at max_scale (the layout cannot cover
        # more); or on a bracket one step of the staircase wide.
        one_step = (level_hi - level_lo <= 1.0) | (x_hi - x_lo <= 1e-7 * x_hi)
        stuck = xp.where(has_hi, one_step, x >= x_max)
        done = done | (miss <= tol) | stuck
        dx = x_lo - x_prev
        secant = xp.where(y_lo > y_prev, (y_target - y_lo) * dx / (y_lo - y_prev), 16.0 * dx)
        outward = xp.minimum(x_lo + xp.minimum(secant, 16.0 * dx), x_max)
        inward = x_lo + (y_target - y_lo) * (x_hi - x_lo) / (y_hi - y_lo)
        inward = xp.where((inward > x_lo) & (inward < x_hi), inward, 0.5 * (x_lo + x_hi))
        x = xp.where(done, x, xp.where(has_hi, inward, outward))
    met = best_err <= tol
    scale = scale_of(xp.where(met, best_x, x_lo))
    scale_hi = scale_of(x_hi)
    masks = rasterise(layout, scale, height, width)
    counts = tensor(best_c)
    met_t = tensor(met)
    missed = (~met_t).nonzero()[:, 0]
    if missed.numel():
        masks[missed], counts[missed] = _fine_tune(
            layout.select(missed),
            masks[missed],
            scale_hi[missed],
            target_t[missed],
            height,
            width,
        )
    scale_hi = torch.where(met_t, scale, scale_hi)
    return BatchSolution(masks, counts, scale, scale_hi, ~met_t)


def _fine_tune(
    layout: Sizable,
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
