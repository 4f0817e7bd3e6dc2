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

    def spans(self, rows: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``lo, hi``: (B, R, N) float32 column ranges of each shape on ``rows``.

        Parameters
        ----------
        rows : torch.Tensor
            (B, R) or (1, R) float32 row indices (pixel ``y``; centres at ``y + 0.5``).
        scale : torch.Tensor
            (B,) float32 scale per sample; a scale of 0 or below covers nothing.

        Returns
        -------
        lo, hi : torch.Tensor
            Integer-valued float32 tensors; a shape covers columns ``lo <= x < hi`` of a row
            (empty where ``hi <= lo``). Padding shapes are empty.
        """
        lo, hi = self._spans(rows[:, :, None], scale[:, None, None])
        keep = (self.valid & (scale > 0)[:, None]).to(lo.dtype)[:, None, :]
        return lo, lo + (hi - lo).clamp(min=0.0) * keep

    def _spans(self, y: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def select(self, index: torch.Tensor) -> BatchLayout:
        """Return the layouts of the samples at ``index`` (a 1-D long tensor)."""
        fields: dict[str, Any] = {
            name: (value[index] if isinstance(value, torch.Tensor) else value)
            for name, value in self.__dict__.items()
        }
        return type(self)(**fields)


def _box_sizes(boxes: torch.Tensor) -> tuple[torch.Tensor, ...]:
    bx0, by0, bx1, by1 = boxes.unbind(1)
    return bx0, by0, bx1 - bx0, by1 - by0


def _centre_span(centre: torch.Tensor, half: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Columns whose pixel centre lies in ``[centre - half, centre + half]``."""
    return torch.ceil(centre - half - 0.5), torch.floor(centre + half - 0.5) + 1.0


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

    def _spans(self, y: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dy = y + 0.5 - self.cy[:, None, :]
        r = self.radius[:, None, :] * s
        half2 = r * r - dy * dy
        half = torch.sqrt(half2.clamp(min=0.0))
        lo, hi = _centre_span(self.cx[:, None, :], half)
        return lo, torch.where(half2 >= 0, hi, lo)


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

    def _spans(self, y: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x0, y0, x1, y1 = (t.float()[:, None, :] for t in self.rects(s[:, 0, 0]))
        inside = (y >= y0) & (y < y1)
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

    def _spans(self, y: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # With X = x + 0.5 - cx and e = y + 0.5 - cy, a pixel centre is in the bar if
        # |cos * e - sin * X| <= t / 2 (across) and |cos * X + sin * e| <= half (along).
        c, n = self.cos[:, None, :], self.sin[:, None, :]
        e = y + 0.5 - self.cy[:, None, :]
        t = 0.5 * self.thickness[:, None, :] * s
        half = self.half_length[:, None, :]
        big = torch.full_like(e, _WIDE)
        # Across: sin * X in [cos * e - t, cos * e + t].
        flat = n.abs() < 1e-9
        inv = 1.0 / torch.where(flat, 1.0, n)
        a1, a2 = (c * e - t) * inv, (c * e + t) * inv
        open_across = (c * e).abs() <= t
        lo = torch.where(flat, torch.where(open_across, -big, big), torch.minimum(a1, a2))
        hi = torch.where(flat, torch.where(open_across, big, -big), torch.maximum(a1, a2))
        # Along: cos * X in [-half - sin * e, half - sin * e].
        upright = c.abs() < 1e-9
        inv = 1.0 / torch.where(upright, 1.0, c)
        b1, b2 = (-half - n * e) * inv, (half - n * e) * inv
        open_along = (n * e).abs() <= half
        lo = torch.maximum(
            lo, torch.where(upright, torch.where(open_along, -big, big), torch.minimum(b1, b2))
        )
        hi = torch.minimum(
            hi, torch.where(upright, torch.where(open_along, big, -big), torch.maximum(b1, b2))
        )
        cx = self.cx[:, None, :]
        first, last = torch.ceil(cx + lo - 0.5), torch.floor(cx + hi - 0.5) + 1.0
        return first, torch.where(hi >= lo, last, first)


LAYOUTS: dict[type, type[BatchLayout]] = {
    Circles: CircleLayout,
    Rectangle: RectLayout,
    Rectangles: RectLayout,
    Bars: BarLayout,
}
"""The batched layout of each numpy geometric kind."""
