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
raster ANDed with the region.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class BatchRegion:
    """The regions of some of a call's samples, as runs.

    Attributes
    ----------
    masks : torch.Tensor
        (B0, H, W) bool regions of every sample of the call (shared by all selections).
    rows, starts, ends : torch.Tensor
        (B0, R) float32: the runs of every sample of the call, columns ``starts <= x < ends``
        of the image row ``rows``, as :func:`row_runs` gives them (shared likewise).
    sample : torch.Tensor
        (B,) int64: the position in ``masks`` of each sample of this selection.
    pixels : torch.Tensor
        (B,) float64: the number of pixels of each sample's region.
    """

    masks: torch.Tensor
    rows: torch.Tensor
    starts: torch.Tensor
    ends: torch.Tensor
    sample: torch.Tensor
    pixels: torch.Tensor

    @classmethod
    def of(cls, masks: torch.Tensor) -> BatchRegion:
        """Return the regions ``masks`` (B, H, W) bool, contiguous, of every sample."""
        rows, starts, ends = row_runs(masks)
        sample = torch.arange(masks.shape[0], device=masks.device)
        pixels = (ends - starts).sum(1, dtype=torch.float64)
        return cls(masks, rows, starts, ends, sample, pixels)

    @property
    def height(self) -> int:  # noqa: D102
        return int(self.masks.shape[1])

    @property
    def width(self) -> int:  # noqa: D102
        return int(self.masks.shape[2])

    def select(self, index: torch.Tensor) -> BatchRegion:
        """Return the regions of the samples at ``index`` (a 1-D long tensor): no copies."""
        return BatchRegion(
            self.masks, self.rows, self.starts, self.ends, self.sample[index], self.pixels[index]
        )

    def runs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return this selection's runs: ``rows, starts, ends``, (B, R) float32 each."""
        return self.rows[self.sample], self.starts[self.sample], self.ends[self.sample]

    def of_samples(self) -> torch.Tensor:
        """Return this selection's (B, H, W) bool regions (a copy)."""
        return self.masks[self.sample]

    def in_rects(
        self, x0: torch.Tensor, y0: torch.Tensor, x1: torch.Tensor, y1: torch.Tensor
    ) -> torch.Tensor:
        """Return (B,) float64: region pixels in each sample's rectangle (integer-valued (B,))."""
        rows, starts, ends = self.runs()
        x0, y0, x1, y1 = (t.to(torch.float32)[:, None] for t in (x0, y0, x1, y1))
        overlap = (torch.minimum(ends, x1) - torch.maximum(starts, x0)).clamp_(min=0.0)
        return torch.where((rows >= y0) & (rows < y1), overlap, 0.0).sum(1, dtype=torch.float64)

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
        rows, starts, ends = (t.to(torch.float64) for t in self.runs())
        real = ends > starts
        inf = torch.tensor(torch.inf, dtype=torch.float64, device=rows.device)
        x0 = torch.where(real, starts, inf).amin(1)
        y0 = torch.where(real, rows, inf).amin(1)
        x1 = torch.where(real, ends, -inf).amax(1)
        y1 = torch.where(real, rows + 1.0, -inf).amax(1)
        return torch.stack([x0, y0, x1, y1], 1)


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


__all__ = ["BatchRegion", "check_regions", "counts_in_boxes", "row_runs"]
