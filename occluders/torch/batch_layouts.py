"""Batched layouts of the geometric kinds, drawn and rasterised as row spans on any device.

Each class here mirrors one numpy kind of :mod:`occluders.kinds.geometric`: it reads that kind's
layout
parameters (count, size, aspect, thickness) and draws, for a whole batch at once, the same
random layout :meth:`~occluders.Occluder.layout` draws for one box: the number of shapes, their
relative positions, sizes, aspect ratios or angles, with the same distributions. Samples with
fewer shapes than the batch's largest count carry padding shapes that cover nothing.

Every geometric shape is convex, so each pixel row meets it in one run of pixels. A layout
therefore rasterises itself as *spans*: for rows ``y`` it returns, per shape, the half-open
column range ``[lo, hi)`` of pixels whose centres ``(x + 0.5, y + 0.5)`` lie in the shape at a
scale ``s`` (one scale per sample). Counting covered pixels in a box is then a union of at most
``count`` intervals per row, and the degree controller (:mod:`occluders.torch.batch_control`)
can evaluate every sample's coverage at a new scale without drawing an image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from ..kinds.geometric import Bars, Circles, Rectangle, Rectangles
from .batch_memory import zeros
from .batch_regions import BatchRegion
from .batch_spans import NETWORK_MAX, row_unions, union_length

_WIDE = 1.0e7  # a column bound standing for "unbounded" in span arithmetic


def _uniform(
    shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device
) -> torch.Tensor:
    return torch.rand(shape, generator=generator, device=device, dtype=torch.float64)


def _draw_counts(
    count: tuple[int, int], b: int, generator: torch.Generator | None, device: torch.device
) -> torch.Tensor:
    """Draw counts uniform in the inclusive range ``count``, as ``rng.integers(lo, hi + 1)``."""
    lo, hi = count
    u = _uniform((b,), generator, device)
    return (lo + torch.floor(u * (hi - lo + 1))).clamp(max=hi).to(torch.int64)


COUNTINGS = {
    "spans": "the union of the shapes' row spans in each box (from at_rows), by the controller",
    "itself": "the layout's own cover_in_box(scale)",
    "levels": "the layout's own count_and_level(scale): a count and its staircase level",
    "kinds": "a mixture: each kind counted as it counts itself (cover_in_box_where)",
}
"""The ways a batched layout's coverage is counted, by the values of ``COUNTING``."""


@dataclass(frozen=True)
class BatchLayout:
    """The random layouts of a batch: shape parameters of every sample, padded to one count.

    Attributes
    ----------
    boxes : torch.Tensor
        (B, 4) float64 integer-valued clipped boxes ``x0, y0, x1, y1`` (exclusive ends).
    valid : torch.Tensor
        (B, N) bool, True for the sample's real shapes (False for padding).
    exponent : float
        Each shape's nominal area grows as ``scale ** exponent``.
    nominal : torch.Tensor
        (B,) float64 nominal area of the sample's shapes at scale 1, in pixels.
    max_scale : torch.Tensor
        (B,) float64 scale at which the layout covers its whole box.
    """

    boxes: torch.Tensor
    valid: torch.Tensor
    exponent: float
    nominal: torch.Tensor
    max_scale: torch.Tensor

    COUNTING: ClassVar[str] = "spans"
    """How the controller counts the layout's coverage of its boxes (see :data:`COUNTINGS`)."""

    @classmethod
    def draw(cls, kind: Any, boxes: torch.Tensor, generator: torch.Generator | None) -> BatchLayout:
        """Draw one layout of ``kind`` per box: :meth:`draws`, then :meth:`build`."""
        valid, u = cls.draws(kind, boxes.shape[0], generator, boxes.device)
        return cls.build(kind, boxes, valid, u)

    @classmethod
    def draws(
        cls, kind: Any, b: int, generator: torch.Generator | None, device: torch.device
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw the random numbers of ``b`` layouts: ``valid`` (B, N) and uniforms (B, N, K).

        The uniforms of a sample's real shapes are those the numpy kind's ``draws`` returns
        (its ``DRAWS`` names them), from torch's generator instead of numpy's.
        """
        n = _draw_counts(kind.count, b, generator, device)
        top = kind.count[1]
        valid = torch.arange(top, device=device)[None, :] < n[:, None]
        return valid, _uniform((b, top, len(kind.DRAWS)), generator, device)

    @classmethod
    def build(
        cls, kind: Any, boxes: torch.Tensor, valid: torch.Tensor, u: torch.Tensor,
        centred: bool | torch.Tensor = False,
    ) -> BatchLayout:  # fmt: skip
        """Build the layouts of the numbers :meth:`draws` drew (each subclass for its kind).

        ``centred`` (True, or (B,) bool per sample) says that the centre columns ``"x"``,
        ``"y"`` of ``u`` are the shapes' centres, as the numpy kind's ``layout_of(box, draws,
        centred=True)`` reads them (an aimed layout, :mod:`occluders.torch.batch_aim`).
        """
        raise NotImplementedError

    @property
    def counts(self) -> torch.Tensor:
        """(B,) number of real shapes per sample."""
        return self.valid.sum(1)

    def cover_in_box(self, scale: torch.Tensor, region: BatchRegion | None = None) -> torch.Tensor:
        """Return (B,) the box pixels covered at ``scale``: layouts that count themselves.

        With ``region`` (the same samples' regions), the covered pixels of the region only.
        Layouts counted by their row spans (``COUNTING == "spans"``) do not implement it.
        """
        raise NotImplementedError(f"{type(self).__name__} is counted by its row spans")

    def count_and_level(
        self, scale: torch.Tensor, region: BatchRegion | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Return :meth:`cover_in_box` at ``scale`` and its staircase level (None: no levels)."""
        return self.cover_in_box(scale, region), None

    def at_rows(self, rows: torch.Tensor, shapes_last: bool = False) -> RowSpans:
        """Return the layout's shapes on ``rows``, ready to give their spans at any scale.

        Parameters
        ----------
        rows : torch.Tensor
            (B, R) or (1, R) float32 row indices (pixel ``y``; centres at ``y + 0.5``).
        shapes_last : bool
            Give the spans as (B, R, N) instead of (N, B, R): the order a per-row drawing
            indexes them in.
        """
        raise NotImplementedError

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Return the (B, H, W) bool masks of the layouts at ``scale`` (B,) over whole images.

        Each span adds 1 at its first column and -1 past its last in a per-row difference
        array; a running sum along the rows then counts the shapes over each pixel.
        """
        b, device = scale.shape[0], scale.device
        rows = torch.arange(height, device=device, dtype=torch.float32)[None, :]
        lo, hi = self.at_rows(rows, shapes_last=True)(scale)  # (B, H, N)
        lo = lo.clamp(0.0, float(width))
        hi = torch.maximum(hi.clamp(0.0, float(width)), lo)
        n = lo.shape[2]
        # Marks at flat positions, each row after the last: a span's end past the last
        # column lands on the next row's first pixel, where a running sum over the whole
        # buffer still subtracts it at the right place (each row's marks sum to zero).
        first = torch.arange(b * height, device=device).view(b, height, 1) * width
        ends = (torch.cat([lo, hi], 2).to(torch.int64) + first).view(-1)  # (B * H * 2N,)
        # Counted modulo 256 in uint8 (-1 is 255): exact, as no pixel is under more than
        # n < 256 shapes, and on the CPU torch's uint8 running sum is 1.5x its int8 one.
        depth, down = (torch.uint8, 255) if n < 256 else (torch.int32, -1)
        marks = torch.tensor([[1], [down]], dtype=depth, device=device).expand(2, n)
        marks = marks.reshape(1, 2 * n).expand(b * height, 2 * n).reshape(-1)
        # One buffer (and one spare element), summed and clipped in place: the mask is this
        # very buffer, not a fresh image-sized tensor.
        counts = zeros((b * height * width + 1,), depth, device)
        counts.scatter_add_(0, ends, marks)
        counts.cumsum_(0)  # the number of shapes over each pixel
        counts = counts[:-1].view(b, height, width)
        if depth != torch.uint8:
            return counts.bool()
        return counts.clamp_(max=1).view(torch.bool)

    def select(self, index: torch.Tensor) -> BatchLayout:
        """Return the layouts of the samples at ``index`` (a 1-D long tensor)."""
        fields: dict[str, Any] = {
            name: (value[index] if isinstance(value, torch.Tensor) else value)
            for name, value in self.__dict__.items()
        }
        return type(self)(**fields)


@dataclass(frozen=True)
class RowSpans:
    """A batch's shapes on fixed rows: each shape's column span on each row, at any scale.

    What does not depend on the scale (a circle's ``dy``, a bar's extent along its length) is
    worked out once, when the rows are given; a call then costs a few elementwise operations.
    Tensors are shape-major, ``(N, B, R)`` (shape, sample, row) or broadcastable to it, so that
    the union of the spans (:mod:`occluders.torch.batch_spans`) works on contiguous ``(B, R)``
    slices; or, with ``last``, ``(B, R, N)``, the order a per-row drawing indexes them in.
    """

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``lo, hi``: (N, B, R) float32 column ranges of every shape on every row.

        Parameters
        ----------
        scale : torch.Tensor
            (B,) float32 scale per sample; a scale of 0 or below covers nothing.

        Returns
        -------
        lo, hi : torch.Tensor
            Integer-valued float32 tensors; a shape covers columns ``lo <= x < hi`` of a row,
            none where ``hi <= lo`` (as padding shapes do).
        """
        raise NotImplementedError

    def select(self, index: torch.Tensor) -> RowSpans:
        """Return the spans of the samples at ``index`` (a 1-D long tensor)."""
        fields: dict[str, Any] = {}
        for name, value in self.__dict__.items():
            if isinstance(value, BatchLayout):
                value = value.select(index)
            elif isinstance(value, torch.Tensor) and value.ndim == 3 and value.shape[1] != 1:
                value = value.index_select(1, index)
            fields[name] = value
        return type(self)(**fields)


def _per_shape(t: torch.Tensor, last: bool) -> torch.Tensor:
    """(B, N) per-shape values as (N, B, 1), or as (B, 1, N) with the shapes last."""
    return t[:, None, :] if last else t.t()[:, :, None]


def _rows3(rows: torch.Tensor, last: bool) -> torch.Tensor:
    """(B, R) or (1, R) rows as (1, B or 1, R), or as (B or 1, R, 1) with the shapes last."""
    return rows.float()[:, :, None] if last else rows.float()[None]


def _per_sample(scale: torch.Tensor, last: bool) -> torch.Tensor:
    """(B,) scale as (1, B, 1), or as (B, 1, 1) with the shapes last."""
    return scale.float()[:, None, None] if last else scale.float()[None, :, None]


def _box_sizes(boxes: torch.Tensor) -> tuple[torch.Tensor, ...]:
    bx0, by0, bx1, by1 = boxes.unbind(1)
    return bx0, by0, bx1 - bx0, by1 - by0


@dataclass(frozen=True)
class CircleLayout(BatchLayout):
    """Circles (see :class:`occluders.Circles`): centres and radii at scale 1, in pixels."""

    cx: torch.Tensor = None  # type: ignore[assignment]
    cy: torch.Tensor = None  # type: ignore[assignment]
    radius: torch.Tensor = None  # type: ignore[assignment]

    @classmethod
    def build(
        cls, kind: Circles, boxes: torch.Tensor, valid: torch.Tensor, u: torch.Tensor,
        centred: bool | torch.Tensor = False,
    ) -> CircleLayout:  # fmt: skip
        """Build the layouts of ``u``, as :meth:`occluders.Circles.layout_of` does.

        ``x``, ``y`` are the circles' centres whether ``centred`` or not.
        """
        bx0, by0, bw, bh = _box_sizes(boxes)
        lo, hi = kind.size
        unit = torch.sqrt(bw * bh) / hi  # the largest relative radius -> sqrt(box area)
        radius = unit[:, None] * (lo + (hi - lo) * u[..., 2])
        radius = torch.where(valid, radius, 0.0)
        largest = radius.amax(1)
        diag = torch.hypot(bw, bh)
        return cls(
            boxes=boxes,
            valid=valid,
            exponent=2.0,
            nominal=(math.pi * radius * radius).sum(1),
            max_scale=(diag + 2.0) / largest,  # the largest disk alone then covers the box
            cx=(bx0[:, None] + u[..., 0] * bw[:, None]).float(),
            cy=(by0[:, None] + u[..., 1] * bh[:, None]).float(),
            radius=radius.float(),
        )

    def at_rows(self, rows: torch.Tensor, shapes_last: bool = False) -> CircleSpans:  # noqa: D102
        last = shapes_last
        dy = _rows3(rows, last) + 0.5 - _per_shape(self.cy, last)
        return CircleSpans(
            dy2=dy * dy,
            left=_per_shape(self.cx, last) - 0.5,
            right=_per_shape(self.cx, last) + 0.5,
            r2=_per_shape(torch.where(self.valid, self.radius * self.radius, -1.0), last),
            last=last,
        )


@dataclass(frozen=True)
class CircleSpans(RowSpans):
    """Circles on fixed rows: a pixel centre is in a disk if ``dx**2 <= (r s)**2 - dy**2``."""

    dy2: torch.Tensor  # (N, B, R) squared row offsets of the pixel centres from each centre
    left: torch.Tensor  # (N, B, 1) cx - 0.5
    right: torch.Tensor  # (N, B, 1) cx + 0.5
    r2: torch.Tensor  # (N, B, 1) squared radius at scale 1; -1 for padding
    last: bool = False  # the shapes on the last axis: (B, R, N) and (B, 1, N)

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        s = _per_sample(scale, self.last)
        half2 = torch.where(s > 0, self.r2 * (s * s), -1.0) - self.dy2
        # A row that misses the disk gets a negative half-width, so hi < lo. (Not sqrt of a
        # clamped square: on the CPU, torch's sqrt of zeros is several times slower.)
        half = torch.copysign(torch.sqrt(half2.abs()), half2)
        return torch.ceil(self.left - half), torch.floor(self.right + half)


def _rect_sides(
    area: torch.Tensor,
    q: torch.Tensor,
    bw: torch.Tensor,
    bh: torch.Tensor,
    exact: bool | torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer sides of a box-clamped rectangle of ``area`` and ratio ``q = h / w``.

    The batched form of :meth:`occluders.core.layout.Rect._sides`: the long side is clamped to the
    box and the other grows to keep the area; ``exact`` picks, among heights within 16 of the
    ideal one, the integer sides whose product is closest to the area.
    """
    # Clamping the width to the box raises the height to area / bw, and so on: with
    # w * h == area throughout, each clamp is a minimum and a maximum.
    w = torch.minimum(torch.sqrt(area / q), bw)
    h = torch.maximum(torch.sqrt(area * q), area / bw)
    w = torch.maximum(w, torch.minimum(area / bh, bw))
    h = torch.minimum(h, bh)
    if isinstance(exact, torch.Tensor):  # (B,): exact for some samples only
        rounded = _rect_sides(area, q, bw, bh, False)
        exactly = _rect_sides(area, q, bw, bh, True)
        on = exact[:, None]
        return torch.where(on, exactly[0], rounded[0]), torch.where(on, exactly[1], rounded[1])
    if not exact:
        return torch.minimum(torch.floor(w + 0.5), bw), torch.minimum(torch.floor(h + 0.5), bh)
    hc = torch.minimum(torch.floor(h + 0.5).clamp(min=1.0), bh)
    offsets = torch.arange(-16, 17, device=area.device, dtype=area.dtype)
    hs = hc[..., None] + offsets
    usable = (hs >= 1) & (hs <= bh[..., None])
    hs = hs.clamp(min=1.0)
    ws = torch.minimum(torch.floor(area[..., None] / hs + 0.5), bw[..., None])
    cost = (ws * hs - area[..., None]).abs() + 1e-6 * (hs - h[..., None]).abs()
    k = torch.where(usable, cost, math.inf).argmin(-1, keepdim=True)
    w, h = ws.gather(-1, k)[..., 0], hs.gather(-1, k)[..., 0]
    zero = area <= 0
    return torch.where(zero, 0.0, w), torch.where(zero, 0.0, h)


def _centred_offset(u: torch.Tensor, side: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """Return a centred rectangle's offset in its box, as :class:`~occluders.core.layout.Rect`.

    The centre ``u * side`` less half the rectangle's ``length``, rounded to a pixel, then
    clamped to ``[0, side - length]``: a rectangle that would stick out of the box is pushed
    back in, so it still covers its centre.
    """
    return torch.minimum(torch.floor(u * side - length / 2 + 0.5).clamp(min=0.0), side - length)


@dataclass(frozen=True)
class RectLayout(BatchLayout):
    """Axis-aligned rectangles kept in the box (see :class:`occluders.Rectangles`).

    ``width * height`` is a rectangle's area at scale 1; its relative position ``u, v`` places
    it as :class:`occluders.core.layout.Rect` does (left edge at ``x0 + u * (box width - width)``).

    ``exact`` (:class:`occluders.Rectangle`'s) picks the sides whose product is closest to the
    area, so that the box's count lands on its target. :func:`~occluders.torch.occlude_batch`
    turns it off for the samples whose region does not fill its box (``exact`` then a (B,)
    bool tensor), whose count that product is not: their sides, rounded, grow in a staircase
    the controller can bracket (:meth:`count_and_level`).

    ``centred`` (True, or (B,) bool per sample: an aimed layout) places each rectangle by its
    centre instead, as :class:`occluders.core.layout.Rect` does with ``centred``.
    """

    COUNTING: ClassVar[str] = "levels"

    u: torch.Tensor = None  # type: ignore[assignment]
    v: torch.Tensor = None  # type: ignore[assignment]
    area: torch.Tensor = None  # type: ignore[assignment]
    ratio: torch.Tensor = None  # type: ignore[assignment]
    frame: torch.Tensor = None  # type: ignore[assignment]  # (B, 4, 1) box x0, y0, width, height
    exact: bool | torch.Tensor = False
    centred: bool | torch.Tensor = False  # (B,) bool: per sample

    @classmethod
    def draws(
        cls, kind: Rectangles | Rectangle, b: int, generator: torch.Generator | None,
        device: torch.device,
    ) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """Draw the numbers of ``b`` layouts: one rectangle for ``Rectangle``, as numpy does."""
        if isinstance(kind, Rectangle):
            valid = torch.ones((b, 1), dtype=torch.bool, device=device)
            return valid, _uniform((b, 1, len(kind.DRAWS)), generator, device)
        return super().draws(kind, b, generator, device)

    @classmethod
    def build(
        cls, kind: Rectangles | Rectangle, boxes: torch.Tensor, valid: torch.Tensor,
        u: torch.Tensor, centred: bool | torch.Tensor = False,
    ) -> RectLayout:  # fmt: skip
        """Build the layouts of ``u``, as the numpy kinds' ``layout_of`` does.

        Sizes are relative, as there: the largest rectangle has area 1 at scale 1. With
        ``centred``, ``u``'s ``x``, ``y`` are the rectangles' centres (see :meth:`rects`).
        """
        b, device = boxes.shape[0], boxes.device
        single = isinstance(kind, Rectangle)
        # Zhong et al. draw the ratio height / width uniformly from the aspect range.
        a_lo, a_hi = kind.aspect
        ratio = a_lo + (a_hi - a_lo) * u[..., 0]
        _, _, bw, bh = _box_sizes(boxes)
        if isinstance(kind, Rectangle):
            size = torch.ones((b, 1), dtype=torch.float64, device=device)
        else:
            lo, hi = kind.size
            size = (lo + (hi - lo) * u[..., 3]) / hi  # the largest relative size is 1
        size = torch.where(valid, size, 0.0)
        area = size * size
        return cls(
            boxes=boxes,
            valid=valid,
            exponent=2.0,
            nominal=area.sum(1),
            # The largest rectangle alone covers the box once its area reaches the box's.
            max_scale=(torch.sqrt(bw * bh) + 1.0) / torch.sqrt(area.amax(1)),
            u=u[..., 1],
            v=u[..., 2],
            area=area,
            ratio=ratio,
            frame=torch.stack(_box_sizes(boxes), 1)[:, :, None],
            exact=single,
            centred=centred,
        )

    def sides(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``w, h``, (B, N) float64 integer sides of the rectangles at ``scale`` (B,).

        With one rectangle per sample, ``scale`` may also be (B, M), M scales per sample: the
        sides are then (B, M), the rectangle's at each.
        """
        _, _, bw, bh = self.frame.unbind(1)
        # Padding has no area, and neither has any rectangle at a scale of 0 or below.
        s = scale.to(torch.float64)
        s = (s if s.dim() == 2 else s[:, None]).clamp(min=0.0)
        return _rect_sides(self.area * (s * s), self.ratio, bw, bh, self.exact)

    def rects(self, scale: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Return ``x0, y0, x1, y1``, (B, N) float64 integer pixel bounds at ``scale`` (B,).

        (B, M) with a (B, M) ``scale`` and one rectangle per sample (see :meth:`sides`).

        Placed as :class:`occluders.core.layout.Rect` places them: the left edge at ``x0 + u *
        (box width - width)``, rounded, or, :attr:`centred`, the centre at ``x0 + u * box
        width``, the edges rounded to pixels and the rectangle pushed back into the box.
        """
        bx0, by0, bw, bh = self.frame.unbind(1)
        w, h = self.sides(scale)
        centred = self.centred
        if centred is True:
            x, y = _centred_offset(self.u, bw, w), _centred_offset(self.v, bh, h)
        else:
            x = torch.floor(self.u * (bw - w) + 0.5)
            y = torch.floor(self.v * (bh - h) + 0.5)
            if isinstance(centred, torch.Tensor):  # (B,): centred for some samples only
                on = centred[:, None]
                x = torch.where(on, _centred_offset(self.u, bw, w), x)
                y = torch.where(on, _centred_offset(self.v, bh, h), y)
        x0, y0 = bx0 + x, by0 + y
        return x0, y0, x0 + w, y0 + h

    def at_rows(self, rows: torch.Tensor, shapes_last: bool = False) -> RectSpans:  # noqa: D102
        return RectSpans(layout=self, y=_rows3(rows, shapes_last), last=shapes_last)

    def _bands(
        self, x0: torch.Tensor, y0: torch.Tensor, x1: torch.Tensor, y1: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """Return the bands between consecutive edges of the rectangles ``x0, y0, x1, y1``.

        Returns ``edges`` (B, 2N) sorted rows, and ``lo, hi`` (B, 2N - 1, N) float64: the
        column span of each rectangle on the band that starts at ``edges[:, k]`` (empty on
        the bands it does not meet).
        """
        edges = torch.cat([y0, y1], 1).sort(1).values
        top = edges[:, :-1, None]
        meets = (y0[:, None, :] <= top) & (top < y1[:, None, :])
        lo = x0[:, None, :].expand(meets.shape)
        return edges, lo, torch.where(meets, x1[:, None, :], lo)

    def cover_in_box(self, scale: torch.Tensor, region: BatchRegion | None = None) -> torch.Tensor:
        """Return (B,) float64: the box pixels the rectangles cover at ``scale``.

        Rectangles stay in their box, and the set of rectangles a row meets changes only at
        their top and bottom edges: the union is measured once per band between consecutive
        edges (at most ``2N - 1`` of them) and weighted by the band's height, instead of once
        per row of the box. On a ``region``, the union is measured on the region's runs
        (:mod:`occluders.torch.batch_regions`).
        """
        return self.count_and_level(scale, region)[0]

    def count_and_level(
        self, scale: torch.Tensor, region: BatchRegion | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Return :meth:`cover_in_box` at ``scale``, and where on its staircase that scale is.

        Coverage moves in steps: a side one pixel longer adds one row or column to its
        rectangle (whose position follows its sides). The level, (B,) float64, is the sum of
        all sides. Sides never shrink as the scale grows, so two scales whose levels differ
        by one are one row or column of one rectangle apart, and the controller stops
        narrowing a bracket that narrow. The exactly sized single rectangle
        (:class:`occluders.Rectangle`), whose sides are picked for their product, has no
        level (None).
        """
        x0, y0, x1, y1 = self.rects(scale)  # (B, N)
        w, h = x1 - x0, y1 - y0
        exact = self.exact
        level: torch.Tensor | None
        if isinstance(exact, torch.Tensor):  # no level for the samples sized exactly
            level = torch.where(exact, math.nan, (w + h).sum(1))
        else:
            level = None if exact else (w + h).sum(1)
        if region is not None:
            return self._count_in_region(x0, y0, x1, y1, region), level
        if self.valid.shape[1] == 1:  # one rectangle, in the box: its area
            return (w * h)[:, 0], level
        edges, lo, hi = self._bands(x0, y0, x1, y1)
        unions = row_unions(lo.permute(2, 0, 1), hi.permute(2, 0, 1))  # (B, K)
        return (unions * (edges[:, 1:] - edges[:, :-1])).sum(1), level

    def _count_in_region(
        self,
        x0: torch.Tensor,
        y0: torch.Tensor,
        x1: torch.Tensor,
        y1: torch.Tensor,
        region: BatchRegion,
    ) -> torch.Tensor:
        """Return (B,) float64: the region pixels the rectangles ``x0, y0, x1, y1`` cover.

        One rectangle: :meth:`BatchRegion.in_rects`. Several: each one's span on each of the
        region's runs, clipped to the run: their union, summed over the runs.
        """
        if self.valid.shape[1] == 1:
            return region.in_rects(x0[:, 0], y0[:, 0], x1[:, 0], y1[:, 0])
        rows, starts, ends = (t[None] for t in region.runs())  # (1, B, R)
        x0, y0, x1, y1 = (_per_shape(t.float(), False) for t in (x0, y0, x1, y1))
        inside = (rows >= y0) & (rows < y1)
        lo = torch.minimum(torch.maximum(x0, starts), ends)
        hi = torch.maximum(torch.minimum(torch.where(inside, x1, x0), ends), lo)
        return union_length(lo, hi)

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:  # noqa: D102
        n = self.valid.shape[1]
        if n > NETWORK_MAX:
            return super().cover(scale, height, width)
        b, device = scale.shape[0], scale.device
        if n == 1:  # its rows times its columns (on uint8: torch does not vectorise bool)
            x0, y0, x1, y1 = (t[:, :1] for t in self.rects(scale))
            ys = torch.arange(height, device=device, dtype=torch.float64)
            xs = torch.arange(width, device=device, dtype=torch.float64)
            rows, cols = ((ys >= y0) & (ys < y1)).byte(), ((xs >= x0) & (xs < x1)).byte()
            return (rows[:, :, None] & cols[:, None, :]).view(torch.bool)
        # Every row of a band is the same: draw one row per band (a difference array and a
        # running sum over (B, 2N, W) only), and copy each image row from its band's.
        edges, lo, hi = self._bands(*self.rects(scale))
        k = lo.shape[1] + 1  # the bands, and one empty row for the rows outside them all
        ends = torch.cat([lo, hi], 2).clamp(0, width).to(torch.int64)  # (B, K - 1, 2N)
        marks = torch.tensor([[1], [255]], dtype=torch.uint8, device=device).expand(2, n)
        marks = marks.reshape(1, 1, 2 * n).expand(ends.shape)
        band_rows = torch.zeros((b, k, width + 1), dtype=torch.uint8, device=device)
        band_rows[:, :-1].scatter_add_(2, ends, marks)
        band_rows = band_rows.cumsum_(2)[:, :, :width].clamp(max=1)  # modulo 256, as above
        ys = torch.arange(height, device=device, dtype=edges.dtype).expand(b, height)
        band = torch.searchsorted(edges, ys.contiguous(), right=True) - 1  # (B, H)
        band = torch.where((band >= 0) & (band < k - 1), band, k - 1)
        band += torch.arange(b, device=device)[:, None] * k
        mask = band_rows.reshape(b * k, width).index_select(0, band.view(-1))
        return mask.view(b, height, width).view(torch.bool)


@dataclass(frozen=True)
class RectSpans(RowSpans):
    """Rectangles on fixed rows: each covers ``[x0, x1)`` on the rows ``y0 <= y < y1``."""

    layout: RectLayout
    y: torch.Tensor  # (1, B, R) or (1, 1, R) rows
    last: bool = False  # the shapes on the last axis

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        x0, y0, x1, y1 = (_per_shape(t.float(), self.last) for t in self.layout.rects(scale))
        inside = (self.y >= y0) & (self.y < y1)
        return x0.expand(inside.shape), torch.where(inside, x1, x0)


def _segment_in_box(
    cx: torch.Tensor,
    cy: torch.Tensor,
    dx: torch.Tensor,
    dy: torch.Tensor,
    half: torch.Tensor,
    boxes: torch.Tensor,
) -> torch.Tensor:
    """Batched :func:`occluders.core.layout.segment_length_in_box` (Liang-Barsky)."""
    t0, t1 = -half, half.clone()
    missed = torch.zeros_like(half, dtype=torch.bool)
    for p, q in (
        (-dx, cx - boxes[:, None, 0]),
        (dx, boxes[:, None, 2] - cx),
        (-dy, cy - boxes[:, None, 1]),
        (dy, boxes[:, None, 3] - cy),
    ):
        flat = p == 0
        missed |= flat & (q < 0)
        t = q / torch.where(flat, 1.0, p)
        t0 = torch.where(~flat & (p < 0), torch.maximum(t0, t), t0)
        t1 = torch.where(~flat & (p > 0), torch.minimum(t1, t), t1)
    return torch.where(missed, 0.0, (t1 - t0).clamp(min=0.0))


@dataclass(frozen=True)
class BarLayout(BatchLayout):
    """Long straight bars crossing the box (see :class:`occluders.Bars`).

    A bar is the set of points within ``thickness * scale / 2`` of its centre line (through
    ``cx, cy`` at ``angle``) and within ``half_length`` of its centre along that line.
    """

    cx: torch.Tensor = None  # type: ignore[assignment]
    cy: torch.Tensor = None  # type: ignore[assignment]
    cos: torch.Tensor = None  # type: ignore[assignment]
    sin: torch.Tensor = None  # type: ignore[assignment]
    half_length: torch.Tensor = None  # type: ignore[assignment]
    thickness: torch.Tensor = None  # type: ignore[assignment]

    @classmethod
    def build(
        cls, kind: Bars, boxes: torch.Tensor, valid: torch.Tensor, u: torch.Tensor,
        centred: bool | torch.Tensor = False,
    ) -> BarLayout:  # fmt: skip
        """Build the layouts of ``u``, as :meth:`occluders.Bars.layout_of` does.

        Thicknesses are relative, as there: the thickest bar is 1 pixel thick at scale 1.
        ``x``, ``y`` are the bars' centres whether ``centred`` or not.
        """
        bx0, by0, bw, bh = (t[:, None] for t in _box_sizes(boxes))
        cx, cy = bx0 + u[..., 0] * bw, by0 + u[..., 1] * bh
        angle = math.pi * u[..., 2]
        dx, dy = torch.cos(angle), torch.sin(angle)
        # Long enough to cross the box from edge to edge, whatever the angle.
        half = 1.0 + torch.stack(
            [
                torch.hypot(x - cx, y - cy)
                for x in (boxes[:, None, 0], boxes[:, None, 2])
                for y in (boxes[:, None, 1], boxes[:, None, 3])
            ]
        ).amax(0)
        lo, hi = kind.thickness
        diag = torch.hypot(bw, bh)[:, 0]
        thickness = (lo + (hi - lo) * u[..., 3]) / hi  # the thickest is 1
        thickness = torch.where(valid, thickness, 0.0)
        inside = _segment_in_box(cx, cy, dx, dy, half, boxes)
        return cls(
            boxes=boxes,
            valid=valid,
            exponent=1.0,
            nominal=(inside * thickness).sum(1),
            # Any bar covers the box once it is twice the diagonal thick (thickest first).
            max_scale=(2.0 * diag + 2.0) / thickness.amax(1),
            cx=cx.float(),
            cy=cy.float(),
            cos=dx.float(),
            sin=dy.float(),
            half_length=half.float(),
            thickness=thickness.float(),
        )

    def at_rows(self, rows: torch.Tensor, shapes_last: bool = False) -> BarSpans:  # noqa: D102
        # With X = x + 0.5 - cx and e = y + 0.5 - cy, a pixel centre is in the bar if
        # |cos * e - sin * X| <= t / 2 (across) and |cos * X + sin * e| <= half (along).
        # Only the first depends on the scale, and only through t. Per row, each is a range
        # of X: centre -+ width. Terms of one shape, (N, B, 1), are folded first, so each
        # (N, B, R) term costs one operation.
        last = shapes_last
        c, n = _per_shape(self.cos, last), _per_shape(self.sin, last)
        cx, half = _per_shape(self.cx, last), _per_shape(self.half_length, last)
        e = _rows3(rows, last) + 0.5 - _per_shape(self.cy, last)
        flat = n.abs() < 1e-9  # horizontal: the across test does not depend on X
        inv = 1.0 / torch.where(flat, 1.0, n)
        upright = c.abs() < 1e-9  # vertical: the along test does not depend on X
        inv_c = 1.0 / torch.where(upright, 1.0, c)
        along = half * inv_c.abs()  # the along range: X in -n e / c -+ half / |c|
        centre = (c * inv) * e  # the across range's centre, X = c e / n
        start = (-n * inv_c) * e  # the along range's centre
        along_left = start + (cx - 0.5 - along)
        along_right = start + (cx + 0.5 + along)
        if bool(upright.any()):  # the along test holds on a whole row or on none of it
            whole = (n * e).abs() <= half
            along_left = torch.where(upright, torch.where(whole, -_WIDE, _WIDE), along_left)
            along_right = torch.where(upright, torch.where(whole, _WIDE, -_WIDE), along_right)
        has_flat = bool(flat.any())
        return BarSpans(
            left=centre + (cx - 0.5),
            right=centre + (cx + 0.5),
            along_left=along_left,
            along_right=along_right,
            half_thick=_per_shape(0.5 * self.thickness, last),
            real=_per_shape(self.valid, last),
            inv=inv.abs(),
            flat=flat if has_flat else None,
            across=(c * e).abs() if has_flat else None,
            last=last,
        )


@dataclass(frozen=True)
class BarSpans(RowSpans):
    """Bars on fixed rows: the across range ``centre -+ t / (2 |sin|)`` within the along range."""

    left: torch.Tensor  # (N, B, R) cx - 0.5 + the across range's centre
    right: torch.Tensor  # (N, B, R) cx + 0.5 + the across range's centre
    along_left: torch.Tensor  # (N, B, R) cx - 0.5 + the along range's start
    along_right: torch.Tensor  # (N, B, R) cx + 0.5 + the along range's end
    half_thick: torch.Tensor  # (N, B, 1) half the thickness at scale 1
    real: torch.Tensor  # (N, B, 1) bool, False for padding shapes
    inv: torch.Tensor  # (N, B, 1) 1 / |sin| (1 for horizontal bars)
    flat: torch.Tensor | None  # (N, B, 1) True for horizontal bars, None if there are none
    across: torch.Tensor | None  # (N, B, R) |cos * e|, for horizontal bars (None likewise)
    last: bool = False  # the shapes on the last axis: (B, R, N) and (B, 1, N)

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        s = _per_sample(scale, self.last)
        # Far below zero for padding and for a scale of 0: an empty span on every row.
        t = torch.where(self.real & (s > 0), self.half_thick * s, -_WIDE)
        w = t * self.inv
        lo, hi = self.left - w, self.right + w
        if self.flat is not None and self.across is not None:
            inside = self.across <= t
            lo = torch.where(self.flat, torch.where(inside, -_WIDE, _WIDE), lo)
            hi = torch.where(self.flat, torch.where(inside, _WIDE, -_WIDE), hi)
        return torch.ceil(torch.maximum(lo, self.along_left)), torch.floor(
            torch.minimum(hi, self.along_right)
        )


LAYOUTS: dict[type, type[BatchLayout]] = {
    Circles: CircleLayout,
    Rectangle: RectLayout,
    Rectangles: RectLayout,
    Bars: BarLayout,
}
"""The batched layout of each numpy geometric kind."""
