"""The degree controller, batched: every sample's scale searched at once, on the tensor's device.

The per-image controller (:mod:`occluders.core.control`) for a batch of :class:`~occluders.
torch.batch_layouts.BatchLayout`: the same search, run for all samples together. The search
itself, its constants and its stopping rules are :mod:`occluders.core.search`, here on ``(B,)``
vectors (numpy arrays on the tensors' memory for CPU tensors, torch tensors on a GPU: the
namespaces :data:`~occluders.core.search.NUMPY` and :data:`TORCH`). What this module adds is
how it counts and its exact last step:

1. **Common scale.** The shared search on each sample's nominal area, in the per-image
   controller's coordinates, from the model's answer, for at most
   :data:`~occluders.core.search.MAX_COARSE_EVALS` counts. Coverage is *measured* at every
   step: the union of the layout's row spans inside the box (:mod:`occluders.torch.batch_spans`),
   so a step costs ``O(rows x shapes)`` per sample, not a drawing (layouts that are not spans,
   such as rectangles counted per band of rows or object segments, count themselves). Each
   step counts the samples still searching, all in one call. A layout whose coverage moves in
   steps may give each count a staircase level
   (:meth:`occluders.torch.batch_layouts.RectLayout.count_and_level`): the search then also
   stops once its bracket is one step wide.
2. **No fine-tuning.** The per-image controller's resizing of one shape on its own has no
   batched counterpart (it would cost a count per shape); samples it would have served go
   straight to the top-up, so their outline changes by at most part of one row or column.
3. **Topping up.** For the samples the search left outside their tolerance, the shared
   bisection (:func:`~occluders.core.search.top_up_point`, at most
   :data:`~occluders.core.search.MAX_TOP_UP_EVALS` counts, all such samples at once) narrows
   the search's bracket (its upper end ``max_scale`` where no count above was found) to a
   pair of scales ``s_lo < s_hi`` whose counts straddle the target. The mask is then the
   shapes at ``s_lo`` plus, inside the box, the first missing pixels (in raster order) of those
   the shapes add up to ``s_hi``: exactly the target count (or the shapes at ``s_hi`` alone,
   where those cover the target count exactly).

**A region.** Given a :class:`~occluders.torch.batch_regions.BatchRegion`, every count is of
the region's pixels only, as in the per-image controller: row spans are counted on the
region's runs instead of the box's rows (:meth:`BoxRows.of`), the other layouts measure their
own coverage on the region (:mod:`occluders.torch.batch_regions`); each sample's pixel total
is its region's, and the top-up adds pixels of the region only. The shapes are still placed
over the box, and the masks hold them there whole. A lone rectangle (:class:`occluders.
Rectangle`) on a region is not searched: every step of its staircase is known in closed form,
so its target is bracketed between two consecutive steps in two batched counts on the
regions' summed-area tables (:mod:`occluders.torch.batch_levels`), where the search would
end, and topped up from there.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol, cast

import numpy as np
import torch

from ..core.search import (
    MAX_COARSE_EVALS,
    MAX_TOP_UP_EVALS,
    NUMPY,
    Ops,
    SearchState,
    top_up_point,
)
from .batch_layouts import BatchLayout, RectLayout, RowSpans
from .batch_levels import solve_levels, top_up_strips
from .batch_regions import BatchRegion, counts_in_boxes
from .batch_spans import union_length

TORCH = Ops.of(torch.where, torch.minimum, torch.logical_not)
"""The search's namespace on torch tensors (any device)."""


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
    ``[x0, x0)``, so it counts nothing. On a region, the rows are the region's runs, each
    counted over its own columns.
    """

    spans: RowSpans
    x0: torch.Tensor  # (1, B, 1) float32
    x1: torch.Tensor  # (1, B, 1) or (1, B, R) float32
    rows: torch.Tensor  # (B, R) float32 image rows (padding rows past the box's last)

    @classmethod
    def of(cls, layout: BatchLayout, region: BatchRegion | None = None) -> BoxRows:
        """Return the box rows of ``layout``'s samples, with its spans on them.

        With ``region`` (of the same samples), the rows of the region's runs
        (:meth:`~occluders.torch.batch_regions.BatchRegion.runs`): a run's pixels are the
        region's pixels of its row, and the runs of a row are disjoint, so the union of the
        spans clipped to each run, summed over the runs, counts the region's covered pixels.
        """
        if region is not None:
            run_rows, starts, ends = region.runs()
            return cls(layout.at_rows(run_rows), starts[None], ends[None], run_rows)
        boxes = layout.boxes
        heights = boxes[:, 3] - boxes[:, 1]
        r = int(heights.max().item())
        j = torch.arange(r, device=boxes.device, dtype=torch.float64)
        rows = (boxes[:, 1:2] + j[None, :]).float()
        x0 = boxes[:, 0].float()[None, :, None]
        x1 = boxes[:, 2].float()[None, :, None]
        if int(heights.min().item()) != r:
            x1 = torch.where((j[None, :] < heights[:, None])[None], x1, x0)
        return cls(layout.at_rows(rows), x0, x1, rows)

    def select(self, index: torch.Tensor) -> BoxRows:
        """Return the box rows of the samples at ``index``."""
        return BoxRows(
            self.spans.select(index), self.x0[:, index], self.x1[:, index], self.rows[index]
        )


def count_in_box(
    layout: Sizable,
    rows: BoxRows | None,
    scale: torch.Tensor,
    region: BatchRegion | None = None,
) -> torch.Tensor:
    """Return (B,) float64: the number of pixels in each sample's box the layout covers.

    The union of the shapes' spans on the box's rows (``rows``, from :meth:`BoxRows.of`),
    clipped to the box's columns (:func:`union_length`). A layout that counts itself
    (``COUNTING`` other than ``"spans"``) gives its ``cover_in_box(scale)`` (``rows`` is then
    None), or with ``region`` (of the same samples) ``cover_in_box(scale, region)``, the
    pixels of the region only. Spans count what their ``rows`` are of: a region's runs where
    ``rows`` was made with the region (:meth:`BoxRows.of`).
    """
    if layout.COUNTING != "spans":
        if region is None:
            return layout.cover_in_box(scale).to(torch.float64)
        return layout.cover_in_box(scale, region).to(torch.float64)
    assert rows is not None
    lo, hi = _clip(*rows.spans(scale), rows.x0, rows.x1)
    return union_length(lo, hi)


def count_and_level(
    layout: Sizable,
    rows: BoxRows | None,
    scale: torch.Tensor,
    region: BatchRegion | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Return :func:`count_in_box`, and the staircase level of each count (None if unknown).

    A layout whose coverage moves in steps may give each count a level
    (:meth:`occluders.torch.batch_layouts.RectLayout.count_and_level`); two counts whose
    levels differ by one are one row or column apart (which, on a region too, no count
    between them can tell apart).
    """
    if layout.COUNTING != "levels":
        if region is None:
            return count_in_box(layout, rows, scale), None
        return count_in_box(layout, rows, scale, region), None
    if region is None:
        return layout.count_and_level(scale)
    return layout.count_and_level(scale, region)


def rasterise(layout: Sizable, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Return the (B, H, W) bool masks of the layout at ``scale`` (B,) over whole images."""
    return layout.cover(scale, height, width)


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

    def __init__(self, area: Any, n: Any, box_area: Any = None) -> None:
        # On a region of ``area`` pixels in a box of ``box_area``: the shapes cover, in
        # expectation, the fraction of the region they cover of the box.
        self.inv_area, self.inv_n = 1.0 / area, 1.0 / n
        self.n_area = n * (area if box_area is None else box_area)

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
        on (or, where it was topped up, the target count rounded to a pixel).
    counts : torch.Tensor
        (B,) float64: the number of True pixels of each mask inside its box. The mask is drawn
        from the very shapes that were counted, so this is its count exactly.
    scale : torch.Tensor
        (B,) float32 scale the masks were drawn at (``s_lo`` where topped up).
    scale_hi : torch.Tensor
        (B,) float32 scale whose extra pixels the top-up took (equal to ``scale`` elsewhere).
    tuned : torch.Tensor
        (B,) bool, True where the top-up added pixels of ``scale_hi``.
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

    COUNTING: ClassVar[str]
    """How its coverage is counted: a key of :data:`~occluders.torch.batch_layouts.COUNTINGS`."""

    def select(self, index: torch.Tensor) -> Sizable: ...  # noqa: D102

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor: ...  # noqa: D102

    def cover_in_box(  # noqa: D102
        self, scale: torch.Tensor, region: BatchRegion | None = None
    ) -> torch.Tensor: ...

    def count_and_level(  # noqa: D102
        self, scale: torch.Tensor, region: BatchRegion | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]: ...


def solve(
    layout: Sizable,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    height: int,
    width: int,
    region: BatchRegion | None = None,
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
    region : BatchRegion, optional
        The samples' regions, each inside its box and not empty: ``target`` and every count
        are then of the region's pixels, and ``tolerance`` is a fraction of them.

    Returns
    -------
    BatchSolution
    """
    if layout.boxes.device.type != "cpu":
        return _solve(layout, target, tolerance, height, width, torch, region)
    # Divisions by zero in branches not taken give infinities, silently as in torch.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _solve(layout, target, tolerance, height, width, np, region)


def _solve(
    layout: Sizable,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    height: int,
    width: int,
    xp: Any,
    region: BatchRegion | None = None,
    by_levels: bool = True,
) -> BatchSolution:
    """:func:`solve`, its search's arithmetic done by ``xp``, numpy or torch.

    ``by_levels``: a lone rectangle on a region by :func:`_solve_by_levels`.
    """
    if by_levels and region is not None and _lone_rectangles(layout):
        return _solve_by_levels(layout, target, tolerance, height, width, xp, region)  # type: ignore[arg-type]
    boxes = layout.boxes
    ops = NUMPY if xp is np else TORCH

    # The search's own arithmetic is some 60 operations on (B,) vectors per step. On the CPU
    # it runs in numpy on the tensors' memory (no copies), where such an operation costs
    # about a microsecond, not torch's several; on a GPU it stays on the device.
    def host(t: torch.Tensor | float) -> Any:
        return t.detach().numpy() if xp is np and isinstance(t, torch.Tensor) else t

    def tensor(a: Any) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a)) if xp is np else a

    def scale_of(x: Any) -> Any:
        return host(tensor((x * inv_nominal).clip(min=0.0) ** inv_p).float())

    area = host((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]))
    box_area = None
    if region is not None:  # counts, target and tolerance are of the region's pixels
        area, box_area = host(region.pixels), area
    n = host(layout.counts.to(torch.float64))
    p = host(layout.exponent)
    nominal = host(layout.nominal)
    tol = (host(tolerance) * area).clip(min=0.5)
    target_t, target = target, host(target)
    inv_p, inv_nominal = 1.0 / p, 1.0 / nominal
    count = _Counter(layout, target, xp, host, tensor, region)

    to_y = _Model(area, n, box_area)
    x_max = nominal * host(layout.max_scale) ** p
    zero = area * 0.0
    # The lower end starts at the origin: nothing is covered at scale 0, staircase level 0.
    search = SearchState.start(
        ops, to_y, target=target, tol=tol, start=ops.minimum(to_y(target), x_max), x_max=x_max,
        lo=(zero, zero), level_lo=zero,
    )  # fmt: skip
    for _ in range(MAX_COARSE_EVALS):
        active = ops.logical_not(search.done)
        if not count.at(scale_of(search.x), active):
            break
        search.record(count.counts, active)
        search.advance(count.counts, count.levels, active)
    met = search.best_error <= tol

    # The top-up's bisection, for the samples the search left outside their tolerance: from
    # the search's bracket (its upper end, while none is known, is max_scale), narrowed to a
    # pair of scales one below and one at least at the target count.
    want = xp.floor(target + 0.5)
    a, b = scale_of(search.x_lo), scale_of(search.x_hi)
    level_a, level_b = search.level_lo, search.level_hi
    n_high = zero + math.inf  # unknown; above the target (the search's hi) or never reached
    bisecting = ops.logical_not(met)
    for _ in range(MAX_TOP_UP_EVALS):
        m, go = top_up_point(ops, a, b, n_high, want, level_a, level_b)
        go = bisecting & go
        if not count.at(m, go):
            break
        covered = count.counts
        up, down = go & (covered >= want), go & (covered < want)
        b, n_high = ops.where(up, m, b), ops.where(up, covered, n_high)
        a = ops.where(down, m, a)
        level_b = ops.where(up, count.levels, level_b)
        level_a = ops.where(down, count.levels, level_a)
    exact = n_high == want  # at b: the target count without a top-up
    scale = ops.where(met, scale_of(search.best_x), ops.where(exact, b, a))
    scale_hi = ops.where(met | exact, scale, b)
    scale_t, scale_hi_t = tensor(scale), tensor(scale_hi)
    masks = rasterise(layout, scale_t, height, width)
    counts = tensor(ops.where(met, search.best_count, ops.where(exact, n_high, zero)) + 0.0)
    tuned = tensor(bisecting & ops.logical_not(exact))
    topped = tuned.nonzero()[:, 0]
    if topped.numel():
        masks[topped], counts[topped] = _top_up(
            layout.select(topped),
            masks[topped],
            scale_hi_t[topped],
            target_t[topped],
            height,
            width,
            None if region is None else region.select(topped),
        )
    return BatchSolution(masks, counts, scale_t, scale_hi_t, tuned)


def _lone_rectangles(layout: Sizable) -> bool:
    """Whether ``layout`` is one rectangle per sample (:class:`occluders.Rectangle`)."""
    return isinstance(layout, RectLayout) and layout.valid.shape[1] == 1


def _solve_by_levels(
    layout: RectLayout,
    target: torch.Tensor,
    tolerance: float | torch.Tensor,
    height: int,
    width: int,
    xp: Any,
    region: BatchRegion,
) -> BatchSolution:
    """:func:`solve` for one rectangle per sample on a region: by its levels.

    The samples whose sides are rounded grow in a staircase, bracketed at once
    (:func:`~occluders.torch.batch_levels.solve_levels`) and topped up as after the search;
    those sized exactly (a region that is its box) are searched as on a box.
    """
    exact = layout.exact
    b = target.shape[0]
    if exact is True or (isinstance(exact, torch.Tensor) and bool(exact.all())):
        return _solve(dataclasses.replace(layout, exact=True), target, tolerance, height,
                      width, xp, region, False)  # fmt: skip
    per_sample = torch.as_tensor(tolerance, dtype=torch.float64, device=target.device)
    per_sample = per_sample.expand(b) if per_sample.dim() == 0 else per_sample
    stairs = torch.arange(b, device=target.device)
    solutions = []
    if isinstance(exact, torch.Tensor) and bool(exact.any()):
        exactly = exact.nonzero()[:, 0]
        stairs = (~exact).nonzero()[:, 0]
        sub = dataclasses.replace(cast(RectLayout, layout.select(exactly)), exact=True)
        solutions.append((exactly, _solve(sub, target[exactly], per_sample[exactly], height,
                                          width, xp, region.select(exactly), False)))  # fmt: skip
    sub = dataclasses.replace(cast(RectLayout, layout.select(stairs)), exact=False)
    sub_region, sub_target = region.select(stairs), target[stairs]
    scale, scale_hi, counts, tuned = solve_levels(sub, sub_target, per_sample[stairs], sub_region)
    masks = rasterise(sub, scale, height, width)
    topped = tuned.nonzero()[:, 0]
    if topped.numel():  # one row or column apart: the strip's first pixels
        topped = top_up_strips(sub, masks, counts, scale, scale_hi, sub_target, sub_region, topped)
    if topped.numel():  # two sides apart (rare): as after the search
        masks[topped], counts[topped] = _top_up(
            sub.select(topped), masks[topped], scale_hi[topped], sub_target[topped], height,
            width, sub_region.select(topped),
        )  # fmt: skip
    solution = BatchSolution(masks, counts, scale, scale_hi, tuned)
    if not solutions:
        return solution
    solutions.append((stairs, solution))
    return _joined(b, solutions)


def _joined(b: int, parts: list[tuple[torch.Tensor, BatchSolution]]) -> BatchSolution:
    """One solution of ``b`` samples from the solutions of the samples at each index."""
    first = parts[0][1]
    out = BatchSolution(*(
        torch.empty((b, *v.shape[1:]), dtype=v.dtype, device=v.device)
        for v in (getattr(first, f.name) for f in fields(first))
    ))  # fmt: skip
    for index, part in parts:
        for f in fields(part):
            getattr(out, f.name)[index] = getattr(part, f.name)
    return out


class _Counter:
    """Counts the covered pixels of a batch's samples at a scale, only those asked for.

    After :meth:`at`, :attr:`counts` and :attr:`levels` hold (B,) values (``xp`` arrays); a
    sample not asked for keeps its last value, or has its count at that scale (several kinds
    count a kind whole).
    """

    def __init__(
        self,
        layout: Sizable,
        target: Any,
        xp: Any,
        host: Any,
        tensor: Any,
        region: BatchRegion | None = None,
    ) -> None:
        self.region = region
        self.own = layout.COUNTING != "spans"
        # A mixture counts each kind its own way (MixedLayout.cover_in_box_where), on the
        # region if there is one.
        mixed: Any = layout
        if layout.COUNTING == "kinds" and region is not None:
            mixed = layout = mixed.on_region(region)
        self.layout, self.xp, self.host, self.tensor = layout, xp, host, tensor
        self.by_kind = mixed.cover_in_box_where if layout.COUNTING == "kinds" else None
        self.rows = (
            BoxRows.of(layout, region) if isinstance(layout, BatchLayout) and not self.own else None
        )
        self.counts = target * 0.0
        # Staircase levels (see RectLayout.count_and_level); NaN where the layout has none.
        self.levels = self.counts + math.nan

    def at(self, scale: Any, active: Any) -> bool:
        """Count the ``active`` samples at ``scale`` (B,), all in one batched count.

        Returns False, counting nothing, if no sample is active.
        """
        xp, host, tensor = self.xp, self.host, self.tensor
        index = np.flatnonzero(active) if xp is np else active.nonzero()[:, 0]
        if len(index) == 0:
            return False
        scale_t = tensor(scale)
        if self.by_kind is not None:  # several kinds: each counted whole, or not at all
            counted, levels = self.by_kind(
                scale_t, tensor(active), tensor(self.counts), tensor(self.levels)
            )
            self.counts, self.levels = host(counted), host(levels)
        elif len(index) == len(self.counts):
            counted, levels = count_and_level(self.layout, self.rows, scale_t, self.region)
            self.counts = host(counted)
            if levels is not None:
                self.levels = host(levels)
        else:
            index_t = tensor(index)
            sub = self.layout.select(index_t) if self.own else self.layout
            sub_rows = None if self.rows is None else self.rows.select(index_t)
            sub_region = None if self.region is None else self.region.select(index_t)
            counted, levels = count_and_level(sub, sub_rows, scale_t[index_t], sub_region)
            self.counts = self.counts + 0.0
            self.counts[index] = host(counted)
            if levels is not None:
                self.levels = self.levels + 0.0
                self.levels[index] = host(levels)
        return True


def _top_up(
    layout: Sizable,
    masks: torch.Tensor,
    scale_hi: torch.Tensor,
    target: torch.Tensor,
    height: int,
    width: int,
    region: BatchRegion | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Add to ``masks`` (the shapes below the target) the missing pixels in the box.

    They are the first, in raster order, of those the shapes add at ``scale_hi``; with
    ``region``, of those in the region (which the count is then of).
    """
    if region is None:
        inside = in_box(layout.boxes, height, width)
        have = counts_in_boxes(masks, layout.boxes).to(torch.int64)
    else:  # a region lies in its box: its pixels are the box's that count
        inside = region.of_samples()
        have = counts_in_boxes(masks & inside, layout.boxes).to(torch.int64)
    want = torch.floor(target + 0.5).to(torch.int64)
    extra = rasterise(layout, scale_hi, height, width) & inside & ~masks
    take = extra.flatten(1) & (_running_count(extra.flatten(1)) <= (want - have)[:, None])
    return masks | take.view_as(masks), (have + take.sum(1)).to(torch.float64)


def _running_count(flags: torch.Tensor) -> torch.Tensor:
    """Return (B, N) int: the number of True ``flags`` (B, N) up to and including each.

    On the CPU by numpy, in int32: torch's running sum of bools, in int64, is several times
    slower there.
    """
    if flags.device.type != "cpu" or flags.shape[1] >= 1 << 31:
        return flags.cumsum(1)
    return torch.from_numpy(np.cumsum(flags.numpy(), 1, dtype=np.int32))


def __getattr__(name: str) -> Any:
    if name == "MAX_EVALS":
        warnings.warn(
            "occluders.torch.batch_control.MAX_EVALS is occluders.core.search.MAX_COARSE_EVALS "
            "since occluders 0.2.0 (one budget for both controllers); import that instead "
            "(MAX_EVALS goes in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return MAX_COARSE_EVALS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
