"""Regions of a batch: each sample's degree measured on a boolean mask of its person or object.

With ``occlude_batch(..., region=)`` every count the degree controller makes is of the
region's pixels only, as in the per-image controller (:mod:`occluders.core.control`, "A
region"). The batched counts stay counts of intervals, not drawings. Each row of a region is
one or a few *runs*, stretches of region pixels (:class:`BatchRegion`): the union of a row's
spans clipped to a run's columns, summed over all runs, is the region's covered pixels. So a
layout counted by its row spans (circles, bars, and rectangles on a region) is counted on the
region's runs instead of the box's rows, with the very code that counts a box. A convex
region has one run per row (never more rows than its box), so such a count costs what a
count of the box does, or less. Object segments, counted on a raster of each box, count that
raster ANDed with the region. A lone rectangle counts a region by its *summed-area table*
(:func:`summed_area_tables`), four lookups per rectangle, which lets it count many steps of
its staircase at once (:mod:`occluders.torch.batch_levels`); the table costs four bytes per
pixel of the batch while the call runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch


def check_regions(region: object, images: torch.Tensor) -> torch.Tensor:
    """Validate ``occlude_batch``'s ``region`` and return it as a (B, H, W) bool tensor.

    The batched form of :func:`occluders.core.occlusion.check_region`'s checks of type, shape
    and values (emptiness and the box are :meth:`BatchRegion.check`'s). The result is on the
    images' device and contiguous: ``region`` itself where it already is so, else a copy.
    ``region`` is never written to.

    Raises
    ------
    TypeError
        If ``region`` is not a tensor or numpy array of dtype bool or an integer dtype.
    ValueError
        If its shape is not the images' ``(B, H, W)`` or an integer region holds values other
        than 0 and 1.
    """
    b, _, h, w = images.shape
    if not isinstance(region, torch.Tensor | np.ndarray):
        raise TypeError(
            f"region must be a (B, H, W) torch.Tensor or a numpy array of dtype bool (or of 0/1 "
            f"integers), one region per image, or None; got {type(region).__name__}"
        )
    if tuple(region.shape) != (b, h, w):
        raise ValueError(
            f"region must have shape (B, H, W) = ({b}, {h}, {w}), one region per image; got "
            f"{tuple(region.shape)}"
        )
    if isinstance(region, np.ndarray):
        integer = np.issubdtype(region.dtype, np.integer)
        if region.dtype != np.bool_ and not integer:
            raise TypeError(_DTYPE.format(region.dtype))
        if integer:  # checked and turned to bool here: torch lacks some unsigned dtypes' ops
            _check_values(region)
            region = region != 0
        region = torch.from_numpy(np.ascontiguousarray(region))
    elif region.dtype != torch.bool:
        if region.is_floating_point() or region.is_complex():
            raise TypeError(_DTYPE.format(region.dtype))
        region = region.to(images.device)
        _check_values(region if region.dtype in _SIGNED_OR_BYTE else region.to(torch.int64))
        region = region != 0
    return region.to(images.device).contiguous()


_DTYPE = "region must be of dtype bool or an integer dtype holding 0 and 1; got {}"
_SIGNED_OR_BYTE = (torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64)


def _check_values(region: torch.Tensor | np.ndarray) -> None:
    if (region.size if isinstance(region, np.ndarray) else region.numel()) == 0:
        return
    lo, hi = int(region.min()), int(region.max())
    if lo < 0 or hi > 1:
        raise ValueError(f"region must hold only 0 and 1 (or be bool); got values in [{lo}, {hi}]")


COUNTINGS = ("runs", "table")
"""How a call's regions are prepared first (:meth:`BatchRegion.of`): the other on first use."""


class _Forms:
    """The regions of every sample of a call, as runs and as summed-area tables, made on use.

    Shared by all selections of a :class:`BatchRegion`; a table is made only for the samples
    whose counts ask for one.
    """

    def __init__(self, masks: torch.Tensor) -> None:
        self.masks = masks
        self.runs: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self.table: torch.Tensor | None = None  # (B0, H + 1, W + 1) int32
        self.tabled = torch.zeros(masks.shape[0], dtype=torch.bool, device=masks.device)

    def row_runs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.runs is None:
            self.runs = row_runs(self.masks)
        return self.runs

    def tables(self, sample: torch.Tensor) -> torch.Tensor:
        """Return the tables of all samples, those of ``sample`` made (the others unread)."""
        b, h, w = self.masks.shape
        if self.table is None:
            self.table = _empty_tables(b, h, w, self.masks.device)
        missing = sample[~self.tabled[sample]]
        if missing.numel():
            missing = missing.unique()
            summed_area_tables(self.masks, missing, self.table)
            self.tabled[missing] = True
        return self.table


def _empty_tables(b: int, h: int, w: int, device: torch.device) -> torch.Tensor:
    # torch's allocation, not numpy's huge pages (batch_memory.empty): allocated and freed
    # on every call, a huge-page table left later calls, on boxes too, taking 1,500 or more
    # page faults each in about half of the processes measured; torch's, none.
    return torch.empty((b, h + 1, w + 1), dtype=torch.int32, device=device)


def summed_area_tables(
    masks: torch.Tensor, index: torch.Tensor, out: torch.Tensor, torch_ops: bool = False
) -> None:
    """Write into ``out[index]`` the summed-area tables of the (B, H, W) bool ``masks[index]``.

    ``out`` is (B, H + 1, W + 1) int32: ``out[i, y, x]`` is the number of True pixels of
    ``masks[i]`` above row ``y`` and left of column ``x`` (a first row and column of zeros),
    so any rectangle's count is four lookups (:meth:`BatchRegion.in_rects`). On the CPU,
    OpenCV's ``integral`` per sample (22 to 25 microseconds for 256x256); ``torch_ops``: by
    torch's running sums there too, as on other devices.
    """
    if masks.device.type != "cpu" or torch_ops:
        sums = masks[index].to(torch.int32).cumsum(1, dtype=torch.int32)
        sums = sums.cumsum(2, dtype=torch.int32)
        out[index, 0] = 0
        out[index, 1:, 0] = 0
        out[index, 1:, 1:] = sums
        return
    u8 = masks.numpy().view(np.uint8)
    table = out.numpy()
    for i in index.tolist():
        cv2.integral(u8[i], table[i], sdepth=cv2.CV_32S)


@dataclass(frozen=True)
class BatchRegion:
    """The regions of some of a call's samples.

    Counted as *runs* (:func:`row_runs`), stretches of region pixels per row, by the layouts
    counted by their row spans, or by *summed-area tables* (:func:`summed_area_tables`), four
    lookups per rectangle, by the rectangles; each form is made on first use, for the whole
    call (a table only for the samples that use one).

    Attributes
    ----------
    masks : torch.Tensor
        (B0, H, W) bool regions of every sample of the call (shared by all selections).
    sample : torch.Tensor
        (B,) int64: the position in ``masks`` of each sample of this selection.
    pixels : torch.Tensor
        (B,) float64: the number of pixels of each sample's region.
    bounds : torch.Tensor
        (B0, 4) float64 bounding boxes ``x0, y0, x1, y1`` (exclusive ends) of every sample's
        region (shared).
    """

    masks: torch.Tensor
    sample: torch.Tensor
    pixels: torch.Tensor
    bounds: torch.Tensor
    forms: _Forms = field(repr=False, compare=False)
    counting: str = "runs"

    @classmethod
    def of(cls, masks: torch.Tensor, counting: str = "runs") -> BatchRegion:
        """Return the regions ``masks`` (B, H, W) bool, contiguous, of every sample.

        ``counting`` (one of :data:`COUNTINGS`) is the form made now, which gives each
        region's pixels and bounding box and which :meth:`in_rects` counts on: ``"table"``
        where every layout of the call is rectangles.
        """
        if counting not in COUNTINGS:
            raise ValueError(f"counting must be one of {COUNTINGS}; got {counting!r}")
        forms = _Forms(masks)
        b, h, w = masks.shape
        sample = torch.arange(b, device=masks.device)
        if counting == "table":
            pixels, bounds = _table_stats(forms.tables(sample), h, w)
        else:
            rows, starts, ends = forms.row_runs()
            pixels = (ends - starts).sum(1, dtype=torch.float64)
            bounds = _run_bounds(rows, starts, ends)
        return cls(masks, sample, pixels, bounds, forms, counting)

    @property
    def height(self) -> int:  # noqa: D102
        return int(self.masks.shape[1])

    @property
    def width(self) -> int:  # noqa: D102
        return int(self.masks.shape[2])

    def select(self, index: torch.Tensor) -> BatchRegion:
        """Return the regions of the samples at ``index`` (a 1-D long tensor): no copies."""
        return dataclasses.replace(self, sample=self.sample[index], pixels=self.pixels[index])

    def runs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return this selection's runs: ``rows, starts, ends``, (B, R) float32 each."""
        rows, starts, ends = self.forms.row_runs()
        return rows[self.sample], starts[self.sample], ends[self.sample]

    def of_samples(self) -> torch.Tensor:
        """Return this selection's (B, H, W) bool regions (a copy)."""
        return self.masks[self.sample]

    def in_rects(
        self, x0: torch.Tensor, y0: torch.Tensor, x1: torch.Tensor, y1: torch.Tensor
    ) -> torch.Tensor:
        """Return (B,) float64: region pixels in each sample's rectangle (integer-valued (B,))."""
        if self.counting == "table":
            return self.in_table(x0, y0, x1, y1)
        rows, starts, ends = self.runs()
        x0, y0, x1, y1 = (t.to(torch.float32)[:, None] for t in (x0, y0, x1, y1))
        overlap = (torch.minimum(ends, x1) - torch.maximum(starts, x0)).clamp_(min=0.0)
        return torch.where((rows >= y0) & (rows < y1), overlap, 0.0).sum(1, dtype=torch.float64)

    def in_table(
        self, x0: torch.Tensor, y0: torch.Tensor, x1: torch.Tensor, y1: torch.Tensor
    ) -> torch.Tensor:
        """Return float64 region pixels of the rectangles ``[x0, x1) x [y0, y1)``, by the table.

        The bounds are integer-valued, (B, ...) of any trailing shape (sample first), with
        ``x0 <= x1`` and ``y0 <= y1``; each is clamped to the image. Four lookups each.
        """
        h, w = self.height, self.width
        flat = self.forms.tables(self.sample).view(-1)
        base = self.sample.view(-1, *([1] * (x0.dim() - 1))) * ((h + 1) * (w + 1))
        xa, xb = (t.to(torch.int64).clamp(0, w) for t in (x0, x1))
        ya, yb = ((t.to(torch.int64).clamp(0, h) * (w + 1) + base) for t in (y0, y1))
        corners = torch.stack([yb + xb, ya + xb, yb + xa, ya + xa])
        # index_select on the flat table: several times faster than indexing by a tensor.
        got = flat.index_select(0, corners.view(-1)).view(corners.shape).to(torch.float64)
        return got[0] - got[1] - got[2] + got[3]

    def check(self, boxes: torch.Tensor | None) -> None:
        """Refuse an empty region, or one with pixels outside its (clipped) box.

        Raises
        ------
        ValueError
            Naming the first such sample, with the messages of
            :func:`occluders.core.occlusion.check_region`.
        """
        empty = self.pixels == 0
        if bool(empty.any()):
            i = int(empty.nonzero()[0, 0])
            raise ValueError(f"region[{i}] must have at least one pixel (it is all False)")
        if boxes is None:
            return
        inside = self.in_rects(*boxes.unbind(1))
        out = inside != self.pixels
        if bool(out.any()):
            i = int(out.nonzero()[0, 0])
            pixels, box = int(self.pixels[i]), tuple(int(v) for v in boxes[i].tolist())
            raise ValueError(
                f"region[{i}] has {pixels - int(inside[i])} of its {pixels} pixels outside the "
                f"box {box}; a region given with a box must lie inside it (pass region & the "
                f"box's pixels, or no box: each region's bounding box is then used)"
            )

    def bounding_boxes(self) -> torch.Tensor:
        """Return (B, 4) float64 boxes ``x0, y0, x1, y1`` (exclusive ends) of non-empty regions."""
        return self.bounds[self.sample]


def _run_bounds(rows: torch.Tensor, starts: torch.Tensor, ends: torch.Tensor) -> torch.Tensor:
    """Return the (B, 4) float64 bounding boxes of each sample's runs (infinite where none)."""
    rows, starts, ends = (t.to(torch.float64) for t in (rows, starts, ends))
    real = ends > starts
    inf = torch.tensor(torch.inf, dtype=torch.float64, device=rows.device)
    x0 = torch.where(real, starts, inf).amin(1)
    y0 = torch.where(real, rows, inf).amin(1)
    x1 = torch.where(real, ends, -inf).amax(1)
    y1 = torch.where(real, rows + 1.0, -inf).amax(1)
    return torch.stack([x0, y0, x1, y1], 1)


def _table_stats(table: torch.Tensor, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Return each sample's pixels (B,) float64 and bounding box (B, 4) float64, by its table.

    The table's last column holds the pixels above each row, its last row those left of each
    column: the box's first row is the number of leading rows with none, its end the first
    row with all. (An empty region gets the box ``(W, H, 1, 1)``: the check refuses it.) On
    the CPU in numpy, on the table's memory (a few microseconds an operation, not torch's
    tens on these small arrays).
    """
    xp: Any = np if table.device.type == "cpu" else torch
    t = table.numpy() if xp is np else table
    pixels = t[:, h, w]
    above, left = t[:, 1:, w], t[:, h, 1:]  # (B, H), (B, W): running totals
    total = pixels[:, None]
    x0, y0 = (left == 0).sum(1), (above == 0).sum(1)
    x1, y1 = (left < total).sum(1) + 1, (above < total).sum(1) + 1
    stats = xp.stack([pixels, x0, y0, x1, y1], 1)
    stats = torch.from_numpy(stats.astype(np.float64)) if xp is np else stats.double()
    return stats[:, 0], stats[:, 1:]


def row_runs(
    masks: torch.Tensor, torch_ops: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return the runs of each of the (B, H, W) bool ``masks``: ``rows, starts, ends``.

    Each is (B, R) float32; a run is a row's maximal stretch of True pixels, columns
    ``starts <= x < ends`` of the image row ``rows``. Empty runs (``starts == ends == 0``)
    pad the samples with fewer.

    The first run of every row from a sample's first row with a pixel to its last comes
    first, in row order (a row without pixels, an empty run); then the further runs of the
    rows that have several. Most rows of a region are one run (a convex region's all are):
    its first pixel and its pixel count give it, and only the rows with several runs are
    searched for their transitions. On the CPU, numpy's and OpenCV's operations do part of
    the work; ``torch_ops`` makes torch do it there too, as on other devices (the same runs).
    """
    b, h, w = masks.shape
    device = masks.device
    rows = masks.reshape(b * h, w)
    first, count, n_runs = _row_stats(rows, torch_ops)
    start, end = first, first + count  # a row's run, where it has one
    extra_row = extra_start = extra_end = torch.zeros(0, dtype=torch.int64, device=device)
    many = (n_runs > 1).nonzero()[:, 0]
    if many.numel():
        edges = _transitions(rows, many, torch_ops)  # row-major: start, end, start, ...
        which, run_start, run_end = edges[0::2, 0], edges[0::2, 1], edges[1::2, 1]
        n_many = n_runs[many]
        rank = torch.arange(which.numel(), device=device)
        rank = rank - (torch.cumsum(n_many, 0) - n_many).repeat_interleave(n_many)
        end = end.clone()
        end[many] = run_end[rank == 0]  # the first run's end; its start is the first pixel
        later = rank > 0
        extra_row, extra_start, extra_end = many[which[later]], run_start[later], run_end[later]
    start = torch.where(count > 0, start, 0).view(b, h)
    end = torch.where(count > 0, end, 0).view(b, h)
    # Each sample's rows from its first with a pixel to its last.
    filled = (count > 0).view(b, h)
    top = filled.to(torch.uint8).argmax(1)
    bottom = h - filled.flip(1).to(torch.uint8).argmax(1)
    tall = int((bottom - top).max()) if b else 0
    j = torch.arange(max(tall, 1), device=device)
    at = top[:, None] + j[None, :]
    inside = at < bottom[:, None]
    at = at.clamp_(max=h - 1)
    runs = [
        torch.where(inside, at, 0),
        torch.where(inside, start.gather(1, at), 0),
        torch.where(inside, end.gather(1, at), 0),
    ]
    if extra_row.numel():  # the further runs, per sample after its rows' first runs
        sample = torch.div(extra_row, h, rounding_mode="floor")
        per_sample = torch.bincount(sample, minlength=b)
        place = torch.arange(sample.numel(), device=device)
        place = place - (torch.cumsum(per_sample, 0) - per_sample)[sample]
        more = torch.zeros((3, b, int(per_sample.max())), dtype=torch.int64, device=device)
        more[0, sample, place] = extra_row - sample * h
        more[1, sample, place] = extra_start
        more[2, sample, place] = extra_end
        runs = [torch.cat([r, m], 1) for r, m in zip(runs, more, strict=True)]
    rows_, starts, ends = (r.to(torch.float32) for r in runs)
    return rows_, starts, ends


def _transitions(rows: torch.Tensor, some: torch.Tensor, torch_ops: bool = False) -> torch.Tensor:
    """Return (T, 2) int64: where the rows ``some`` of the bool ``rows`` (N, W) change.

    Each is ``(i, x)``, ``rows[some[i]]`` True from ``x`` on after False before it (``x = 0``
    at the left edge), or the reverse (``x = W`` at the right edge), in row-major order: a
    run's start and end alternate. ``torch_ops``: with torch's operations on the CPU too.
    """
    if rows.device.type != "cpu" or torch_ops:
        padded = torch.zeros(
            (some.numel(), rows.shape[1] + 2), dtype=torch.bool, device=rows.device
        )
        padded[:, 1:-1] = rows[some]
        return (padded[:, 1:] != padded[:, :-1]).nonzero()
    # On the CPU, OpenCV's findNonZero is several times torch's nonzero.
    wide = np.zeros((some.numel(), rows.shape[1] + 2), np.uint8)
    wide[:, 1:-1] = rows.numpy().view(np.uint8)[some.numpy()]
    points = cv2.findNonZero(cv2.compare(wide[:, 1:], wide[:, :-1], cv2.CMP_NE))
    xy = torch.from_numpy(points.reshape(-1, 2).astype(np.int64))  # x, y: column, row
    return xy.flip(1)


def _row_stats(
    rows: torch.Tensor, torch_ops: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per row of the (N, W) bool ``rows``: its first True column, its Trues and its runs.

    (N,) int64 each (the first column of a row without any is 0). On the CPU, numpy's argmax
    on bool and OpenCV's reductions, a few times faster than torch's; ``torch_ops`` makes it
    use torch's there too, as on other devices.
    """
    if rows.device.type != "cpu" or torch_ops:
        first = rows.to(torch.uint8).argmax(1)
        count = rows.sum(1)
        n_runs = (rows[:, 1:] & ~rows[:, :-1]).sum(1) + rows[:, 0]
        return first, count, n_runs.to(torch.int64)
    u8 = rows.numpy().view(np.uint8)
    at_first = np.argmax(u8.view(np.bool_), 1)
    pixels = cv2.reduce(u8, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[:, 0]
    runs = u8[:, 0].astype(np.int64)  # a run at the first column, and one after each gap
    if rows.shape[1] > 1:
        rises = cv2.compare(u8[:, 1:], u8[:, :-1], cv2.CMP_GT)  # 255 where a run starts
        starts = cv2.reduce(rises, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[:, 0] // 255
        runs = runs + starts.astype(np.int64)
    return (
        torch.from_numpy(at_first.astype(np.int64)),
        torch.from_numpy(pixels.astype(np.int64)),
        torch.from_numpy(runs),
    )


def counts_in_boxes(
    masks: torch.Tensor, boxes: torch.Tensor, torch_ops: bool = False
) -> torch.Tensor:
    """Return (B,) float64: the True pixels of each (B, H, W) bool mask inside its box.

    ``boxes`` are (B, 4) integer-valued ``x0, y0, x1, y1`` (exclusive ends) inside the masks.
    On the CPU, OpenCV counts each mask's window of its box, one call per sample (a few
    microseconds each; a whole-batch operation reads every pixel of the masks, three to four
    times slower at 64 masks of 256x256). ``torch_ops``: with torch's operations on the CPU
    too, as on other devices.
    """
    b, h, w = masks.shape
    device = masks.device
    if device.type != "cpu" or torch_ops or b == 0:
        x0, y0, x1, y1 = (v.to(torch.int64)[:, None] for v in boxes.unbind(1))
        xs, ys = torch.arange(w, device=device), torch.arange(h, device=device)
        cols, rows = (xs >= x0) & (xs < x1), (ys >= y0) & (ys < y1)  # (B, W), (B, H)
        inside = masks & cols[:, None, :] & rows[:, :, None]
        return inside.sum((1, 2), dtype=torch.int64).to(torch.float64)
    u8 = masks.contiguous().numpy().view(np.uint8)
    count = cv2.countNonZero
    per_sample = [
        count(u8[i, y0:y1, x0:x1]) if x1 > x0 and y1 > y0 else 0
        for i, (x0, y0, x1, y1) in enumerate(boxes.to(torch.int64).tolist())
    ]
    return torch.tensor(per_sample, dtype=torch.float64)


__all__ = [
    "COUNTINGS",
    "BatchRegion",
    "check_regions",
    "counts_in_boxes",
    "row_runs",
    "summed_area_tables",
]
