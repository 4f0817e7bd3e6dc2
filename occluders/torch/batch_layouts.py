"""Batched layouts of the geometric kinds, drawn and rasterised as row spans on any device.

Each class here mirrors one numpy kind of :mod:`occluders.shapes`: it reads that kind's layout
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
from typing import Any

import torch

from ..shapes import Bars, Circles, Rectangle, Rectangles
from .batch_spans import NETWORK_MAX, row_unions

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

    @classmethod
    def draw(cls, kind: Any, boxes: torch.Tensor, generator: torch.Generator | None) -> BatchLayout:
        """Draw one layout of ``kind`` per box (each subclass for its own kind)."""
        raise NotImplementedError

    @property
    def counts(self) -> torch.Tensor:
        """(B,) number of real shapes per sample."""
        return self.valid.sum(1)

    def at_rows(self, rows: torch.Tensor) -> RowSpans:
        """Return the layout's shapes on ``rows``, ready to give their spans at any scale.

        Parameters
        ----------
        rows : torch.Tensor
            (B, R) or (1, R) float32 row indices (pixel ``y``; centres at ``y + 0.5``).
        """
        raise NotImplementedError

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Return the (B, H, W) bool masks of the layouts at ``scale`` (B,) over whole images.

        Each span adds 1 at its first column and -1 past its last in a per-row difference
        array; a running sum along the rows then counts the shapes over each pixel.
        """
        b, device = scale.shape[0], scale.device
        rows = torch.arange(height, device=device, dtype=torch.float32)[None, :]
        lo, hi = self.at_rows(rows)(scale)
        lo = lo.clamp(0.0, float(width))
        hi = torch.maximum(hi.clamp(0.0, float(width)), lo)
        n = lo.shape[0]
        # Both ends as one (B, H, 2N) index, contiguous: scatter_add_ is several times slower
        # on a permuted one.
        ends = torch.stack([lo, hi]).permute(2, 3, 0, 1)
        ends = ends.to(torch.int64, memory_format=torch.contiguous_format).view(b, height, 2 * n)
        depth = torch.int8 if n < 127 else torch.int32
        marks = torch.tensor([[1], [-1]], dtype=depth, device=device).expand(2, n)
        # A span that reaches the last column has no end to mark: its mark becomes 0.
        marks = torch.where(ends < width, marks.reshape(1, 1, 2 * n), 0).to(depth)
        # One (B, H, W) buffer, summed and clipped in place: on the CPU, a fresh image-sized
        # tensor costs its page faults, so the mask is the very buffer the marks went into.
        counts = torch.zeros((b, height, width), dtype=depth, device=device)
        counts.scatter_add_(2, ends.clamp_(max=width - 1), marks)
        counts.cumsum_(2)  # the number of shapes over each pixel, never negative
        if depth != torch.int8:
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
    the union of the spans (:func:`occluders.torch.batch_control.union_length`) works on
    contiguous ``(B, R)`` slices.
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


def _shape_major(t: torch.Tensor) -> torch.Tensor:
    """(B, N) per-shape values as (N, B, 1) float32."""
    return t.float().t()[:, :, None]


def _rows3(rows: torch.Tensor) -> torch.Tensor:
    """(B, R) or (1, R) rows as (1, B, R) or (1, 1, R) float32."""
    return rows.float()[None]


def _per_sample(scale: torch.Tensor) -> torch.Tensor:
    """(B,) scale as (1, B, 1) float32."""
    return scale.float()[None, :, None]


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
    def draw(
        cls, kind: Circles, boxes: torch.Tensor, generator: torch.Generator | None
    ) -> CircleLayout:
        """Draw one layout of ``kind`` per box, with the numpy kind's distributions."""
        b, device = boxes.shape[0], boxes.device
        n = _draw_counts(kind.count, b, generator, device)
        top = kind.count[1]
        valid = torch.arange(top, device=device)[None, :] < n[:, None]
        u = _uniform((b, top, 3), generator, device)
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

    def at_rows(self, rows: torch.Tensor) -> CircleSpans:  # noqa: D102
        dy = _rows3(rows) + 0.5 - _shape_major(self.cy)
        return CircleSpans(
            dy2=dy * dy,
            left=_shape_major(self.cx) - 0.5,
            right=_shape_major(self.cx) + 0.5,
            r2=_shape_major(torch.where(self.valid, self.radius * self.radius, -1.0)),
        )


@dataclass(frozen=True)
class CircleSpans(RowSpans):
    """Circles on fixed rows: a pixel centre is in a disk if ``dx**2 <= (r s)**2 - dy**2``."""

    dy2: torch.Tensor  # (N, B, R) squared row offsets of the pixel centres from each centre
    left: torch.Tensor  # (N, B, 1) cx - 0.5
    right: torch.Tensor  # (N, B, 1) cx + 0.5
    r2: torch.Tensor  # (N, B, 1) squared radius at scale 1; -1 for padding

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        s = _per_sample(scale)
        half2 = torch.where(s > 0, self.r2 * (s * s), -1.0) - self.dy2
        # A row that misses the disk gets a negative half-width, so hi < lo. (Not sqrt of a
        # clamped square: on the CPU, torch's sqrt of zeros is several times slower.)
        half = torch.copysign(torch.sqrt(half2.abs()), half2)
        return torch.ceil(self.left - half), torch.floor(self.right + half)


def _rect_sides(
    area: torch.Tensor, q: torch.Tensor, bw: torch.Tensor, bh: torch.Tensor, exact: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer sides of a box-clamped rectangle of ``area`` and ratio ``q = h / w``.

    The batched form of :meth:`occluders.layout.Rect._sides`: the long side is clamped to the
    box and the other grows to keep the area; ``exact`` picks, among heights within 16 of the
    ideal one, the integer sides whose product is closest to the area.
    """
    h = torch.sqrt(area * q)
    w = torch.where(h > 0, area / h.clamp(min=1e-30), 0.0)
    over = w > bw
    w, h = torch.where(over, bw, w), torch.where(over, area / bw, h)
    over = h > bh
    h, w = torch.where(over, bh, h), torch.where(over, torch.minimum(area / bh, bw), w)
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


@dataclass(frozen=True)
class RectLayout(BatchLayout):
    """Axis-aligned rectangles kept in the box (see :class:`occluders.Rectangles`).

    ``width * height`` is a rectangle's area at scale 1; its relative position ``u, v`` places
    it as :class:`occluders.layout.Rect` does (left edge at ``x0 + u * (box width - width)``).
    """

    u: torch.Tensor = None  # type: ignore[assignment]
    v: torch.Tensor = None  # type: ignore[assignment]
    area: torch.Tensor = None  # type: ignore[assignment]
    ratio: torch.Tensor = None  # type: ignore[assignment]
    exact: bool = False

    @classmethod
    def draw(
        cls, kind: Rectangles | Rectangle, boxes: torch.Tensor, generator: torch.Generator | None
    ) -> RectLayout:
        """Draw one layout of ``kind`` per box, with the numpy kind's distributions."""
        b, device = boxes.shape[0], boxes.device
        single = isinstance(kind, Rectangle)
        if isinstance(kind, Rectangle):
            n, top = torch.ones(b, dtype=torch.int64, device=device), 1
        else:
            n, top = _draw_counts(kind.count, b, generator, device), kind.count[1]
        valid = torch.arange(top, device=device)[None, :] < n[:, None]
        # Zhong et al. draw the ratio height / width uniformly from the aspect range.
        a_lo, a_hi = kind.aspect
        ratio = a_lo + (a_hi - a_lo) * _uniform((b, top), generator, device)
        u = _uniform((b, top, 3), generator, device)
        _, _, bw, bh = _box_sizes(boxes)
        unit2 = (bw * bh)[:, None]  # relative size 1 -> the box's area at scale 1
        if isinstance(kind, Rectangle):
            size = torch.ones((b, 1), dtype=torch.float64, device=device)
        else:
            lo, hi = kind.size
            size = (lo + (hi - lo) * u[..., 2]) / hi  # the largest relative size is 1
        size = torch.where(valid, size, 0.0)
        area = unit2 * size * size
        return cls(
            boxes=boxes,
            valid=valid,
            exponent=2.0,
            nominal=area.sum(1),
            # The largest rectangle alone covers the box once its area reaches the box's.
            max_scale=(torch.sqrt(bw * bh) + 1.0) / torch.sqrt(area.amax(1)),
            u=u[..., 0],
            v=u[..., 1],
            area=area,
            ratio=ratio,
            exact=single,
        )

    def rects(self, scale: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Return ``x0, y0, x1, y1``, (B, N) float64 integer pixel bounds at ``scale`` (B,)."""
        bx0, by0, bw, bh = (t[:, None] for t in _box_sizes(self.boxes))
        s = scale.to(torch.float64)[:, None]
        w, h = _rect_sides(self.area * s * s, self.ratio, bw, bh, self.exact)
        w = torch.where(self.valid & (s > 0), w, 0.0)
        x0 = bx0 + torch.floor(self.u * (bw - w) + 0.5)
        y0 = by0 + torch.floor(self.v * (bh - h) + 0.5)
        return x0, y0, x0 + w, y0 + h

    def at_rows(self, rows: torch.Tensor) -> RectSpans:  # noqa: D102
        return RectSpans(layout=self, y=_rows3(rows))

    def cover_in_box(self, scale: torch.Tensor) -> torch.Tensor:
        """Return (B,) float64: the box pixels the rectangles cover at ``scale``.

        Rectangles stay in their box, and the set of rectangles a row meets changes only at
        their top and bottom edges: the union is measured once per band between consecutive
        edges (at most ``2N - 1`` of them) and weighted by the band's height, instead of once
        per row of the box.
        """
        x0, y0, x1, y1 = self.rects(scale)  # (B, N)
        edges = torch.cat([y0, y1], 1).sort(1).values  # (B, 2N)
        top, height = edges[:, :-1], edges[:, 1:] - edges[:, :-1]  # (B, K) bands
        meets = (y0[:, None, :] <= top[:, :, None]) & (top[:, :, None] < y1[:, None, :])
        lo = x0[:, None, :].expand(meets.shape)
        hi = torch.where(meets, x1[:, None, :], lo)
        unions = row_unions(lo.permute(2, 0, 1), hi.permute(2, 0, 1))  # (B, K)
        return (unions * height).sum(1)

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:  # noqa: D102
        n = self.valid.shape[1]
        if n > NETWORK_MAX:
            return super().cover(scale, height, width)
        # Each rectangle is its rows times its columns; their union needs no running sum.
        # On uint8, not bool: torch's CPU kernels do not vectorise bool operands.
        x0, y0, x1, y1 = (t.t()[:, :, None] for t in self.rects(scale))  # (N, B, 1)
        device = scale.device
        ys = torch.arange(height, device=device, dtype=torch.float64)
        xs = torch.arange(width, device=device, dtype=torch.float64)
        rows, cols = ((ys >= y0) & (ys < y1)).byte(), ((xs >= x0) & (xs < x1)).byte()
        mask = rows[0, :, :, None] & cols[0, :, None, :]
        if n > 1:  # summed in place (no image-sized temporary), then clipped to 0/1
            for k in range(1, n):  # a loop over the shapes, never over the samples
                mask.addcmul_(rows[k, :, :, None], cols[k, :, None, :])
            mask.clamp_(max=1)
        return mask.view(torch.bool)


@dataclass(frozen=True)
class RectSpans(RowSpans):
    """Rectangles on fixed rows: each covers ``[x0, x1)`` on the rows ``y0 <= y < y1``."""

    layout: RectLayout
    y: torch.Tensor  # (1, B, R) or (1, 1, R) rows

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        x0, y0, x1, y1 = (_shape_major(t) for t in self.layout.rects(scale))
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
    """Batched :func:`occluders.layout.segment_length_in_box` (Liang-Barsky)."""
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
    def draw(cls, kind: Bars, boxes: torch.Tensor, generator: torch.Generator | None) -> BarLayout:
        """Draw one layout of ``kind`` per box, with the numpy kind's distributions."""
        b, device = boxes.shape[0], boxes.device
        n = _draw_counts(kind.count, b, generator, device)
        top = kind.count[1]
        valid = torch.arange(top, device=device)[None, :] < n[:, None]
        u = _uniform((b, top, 4), generator, device)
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
        thickness = diag[:, None] * (lo + (hi - lo) * u[..., 3]) / hi  # thickest: diag at s=1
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

    def at_rows(self, rows: torch.Tensor) -> BarSpans:  # noqa: D102
        # With X = x + 0.5 - cx and e = y + 0.5 - cy, a pixel centre is in the bar if
        # |cos * e - sin * X| <= t / 2 (across) and |cos * X + sin * e| <= half (along).
        # Only the first depends on the scale, and only through t.
        c, n = _shape_major(self.cos), _shape_major(self.sin)
        cx, half = _shape_major(self.cx), _shape_major(self.half_length)
        e = _rows3(rows) + 0.5 - _shape_major(self.cy)
        flat = n.abs() < 1e-9  # horizontal: the across test does not depend on X
        inv = 1.0 / torch.where(flat, 1.0, n)
        centre = c * e * inv
        upright = c.abs() < 1e-9  # vertical: the along test does not depend on X
        inv_c = 1.0 / torch.where(upright, 1.0, c)
        b1, b2 = (-half - n * e) * inv_c, (half - n * e) * inv_c
        open_along = (n * e).abs() <= half
        big = torch.full_like(e, _WIDE)
        along_lo = torch.where(upright, torch.where(open_along, -big, big), torch.minimum(b1, b2))
        along_hi = torch.where(upright, torch.where(open_along, big, -big), torch.maximum(b1, b2))
        return BarSpans(
            left=cx - 0.5 + centre,
            right=cx + 0.5 + centre,
            along_left=cx - 0.5 + along_lo,
            along_right=cx + 0.5 + along_hi,
            half_thick=_shape_major(0.5 * self.thickness),
            real=self.valid.t()[:, :, None],
            inv=inv.abs(),
            flat=flat if bool(flat.any()) else None,
            across=(c * e).abs(),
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
    across: torch.Tensor  # (N, B, R) |cos * e|, for horizontal bars

    def __call__(self, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: D102
        s = _per_sample(scale)
        # Far below zero for padding and for a scale of 0: an empty span on every row.
        t = torch.where(self.real & (s > 0), self.half_thick * s, -_WIDE)
        w = t * self.inv
        lo, hi = self.left - w, self.right + w
        if self.flat is not None:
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
