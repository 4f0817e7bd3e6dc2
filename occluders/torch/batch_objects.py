"""Object segments on the device: :class:`occluders.Objects` for :func:`occlude_batch`.

A bank's segments are uploaded once per bank and device into an *atlas*: one
``(S, 4, T, T)`` uint8 tensor holding every segment's premultiplied RGBA pixels at the top-left
of a ``T x T`` tile (:data:`ATLAS_SIDE`; larger segments are reduced by area averaging to fit,
which keeps their shape but limits their detail when pasted large). A batch's layouts are drawn
with the distributions of :meth:`occluders.Objects.layout` (count, relative sizes, anchor
positions uniform in the box, flips, picks with replacement). At a scale, each segment slot of
every sample is resampled into the image with :func:`torch.nn.functional.grid_sample`
(bilinear, zero outside the segment), one call per slot and footprint size class: a segment is
resampled over a crop shared only with segments whose footprints have about its area (within
:data:`FOOTPRINT_RATIO`), and padding slots not at all. A pixel is covered where the resampled
opacity is at least 0.5; the pasted colours are alpha-blended from the same samples
(premultiplied, so no colour bleeds in from transparent pixels), later segments on top. Unlike
the numpy kind, segments shrunk by more than 2x are resampled without an area-averaged
reduction first, and the top-up adds part of the next scale's pixels rather than tilting a
segment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from ..bank import OPAQUE
from ..kinds.objects import Objects
from .batch_layouts import BatchLayout, _box_sizes
from .batch_regions import BatchRegion
from .tensors import INTEGER_MAX

ATLAS_SIDE = 160
"""Side in pixels of each segment's tile in the device atlas."""

FOOTPRINT_RATIO = 1.4
"""Segments of one slot are resampled together if their footprints' areas differ by less."""


@dataclass(frozen=True)
class Atlas:
    """A bank's segments on one device.

    Attributes
    ----------
    tiles : torch.Tensor
        ``(S, 4, T, T)`` uint8 premultiplied RGBA, each segment at the top-left of its tile;
        ``T`` is :data:`ATLAS_SIDE` or the bank's largest segment side if smaller.
    alpha : torch.Tensor
        ``(S, 1, T, T)`` float32 opacity in 0..255 (what the degree controller resamples).
    ratios : torch.Tensor
        ``(S, 2)`` float64 tile pixels per stored pixel along x and y (1 unless reduced).
    sizes : torch.Tensor
        ``(S, 2)`` float64 stored width and height of each segment, in pixels.
    """

    tiles: torch.Tensor
    alpha: torch.Tensor
    ratios: torch.Tensor
    sizes: torch.Tensor


_ATLASES: dict[tuple[str, bytes, str], Atlas] = {}


def atlas(kind: Objects, device: torch.device) -> Atlas:
    """Return the :class:`Atlas` of ``kind``'s bank on ``device``.

    Built once per bank view and device, then reused.
    """
    bank = kind.bank
    key = (str(bank.path), np.asarray(bank.rows).tobytes(), str(device))
    cached = _ATLASES.get(key)
    if cached is not None:
        return cached
    heights, widths = bank.column("height"), bank.column("width")
    side = int(min(ATLAS_SIDE, max(heights.max(), widths.max()))) if len(bank) else 1
    tiles = np.zeros((len(bank), side, side, 4), np.uint8)
    ratios = np.ones((len(bank), 2), np.float64)
    for j in range(len(bank)):  # once per bank and device
        rgba = bank.rgba_at(j)
        h, w = rgba.shape[:2]
        if max(h, w) > side:
            f = side / max(h, w)
            nw, nh = max(1, min(side, round(w * f))), max(1, min(side, round(h * f)))
            rgba = cv2.resize(rgba, (nw, nh), interpolation=cv2.INTER_AREA)
            ratios[j] = (nw / w, nh / h)
        # Premultiplied colour: resampling then mixes no colour in from transparent pixels.
        a = rgba[..., 3:].astype(np.float32) / 255.0
        rgba = np.concatenate([np.floor(rgba[..., :3] * a + 0.5), rgba[..., 3:]], 2)
        tiles[j, : rgba.shape[0], : rgba.shape[1]] = rgba.astype(np.uint8)
    upload = torch.from_numpy(tiles).permute(0, 3, 1, 2).contiguous().to(device)
    sizes = np.stack([widths, heights], 1).astype(np.float64).reshape(-1, 2)
    result = Atlas(
        upload,
        upload[:, 3:4].float(),
        torch.from_numpy(ratios).to(device),
        torch.from_numpy(sizes).to(device),
    )
    _ATLASES[key] = result
    return result


@dataclass(frozen=True)
class ObjectLayout(BatchLayout):
    """Segments of a bank (see :class:`occluders.Objects`), anchored in the box.

    At scale ``s`` one stored pixel of a segment spans ``factor * s`` image pixels, and the
    segment's anchor (its deepest opaque pixel) sits at ``cx, cy``.
    """

    COUNTING: ClassVar[str] = "itself"

    atlas: Atlas = None  # type: ignore[assignment]
    picks: torch.Tensor = None  # type: ignore[assignment]
    cx: torch.Tensor = None  # type: ignore[assignment]
    cy: torch.Tensor = None  # type: ignore[assignment]
    factor: torch.Tensor = None  # type: ignore[assignment]
    ax: torch.Tensor = None  # type: ignore[assignment]
    ay: torch.Tensor = None  # type: ignore[assignment]
    flip: torch.Tensor = None  # type: ignore[assignment]

    @classmethod
    def build(
        cls, kind: Objects, boxes: torch.Tensor, valid: torch.Tensor, u: torch.Tensor,
        centred: bool | torch.Tensor = False,
    ) -> ObjectLayout:  # fmt: skip
        """Build the layouts of the numbers :meth:`draws` drew, with the numpy kind's reading.

        ``u``'s columns are :attr:`occluders.Objects.DRAWS` (``x``, ``y``, ``size``, ``flip``,
        ``pick``); ``x``, ``y`` place each segment's anchor whether ``centred`` (an aimed
        layout) or not.
        """
        device = boxes.device
        segments = atlas(kind, device)
        # opaque, anchor x, anchor y, inradius
        meta = torch.from_numpy(kind.segment_table).to(device)
        picks = (u[..., 4] * len(kind.bank)).long().clamp(max=len(kind.bank) - 1)
        opaque, ax, ay, inradius = meta[picks].unbind(-1)
        bx0, by0, bw, bh = (t[:, None] for t in _box_sizes(boxes))
        lo, hi = kind.size
        unit = torch.sqrt(bw * bh)  # relative size 1: opaque area equal to the box's at scale 1
        factor = unit * ((lo + (hi - lo) * u[..., 2]) / hi) / torch.sqrt(opaque)
        factor = torch.where(valid, factor, 0.0)
        reach = (torch.clamp(inradius - 1.0, min=0.5) * factor).amax(1)
        return cls(
            boxes=boxes,
            valid=valid,
            exponent=2.0,
            nominal=(opaque * factor * factor).sum(1),
            # The opaque disk around an anchor covers the box once it reaches the diagonal.
            max_scale=(torch.hypot(bw, bh)[:, 0] + 2.0) / reach,
            atlas=segments,
            picks=picks,
            cx=bx0 + u[..., 0] * bw,
            cy=by0 + u[..., 1] * bh,
            factor=factor,
            ax=ax + 0.5,
            ay=ay + 0.5,
            flip=(u[..., 3] < 0.5) & kind.flip,
        )

    def select(self, index: torch.Tensor) -> ObjectLayout:  # noqa: D102
        fields: dict[str, Any] = {
            name: (value[index] if isinstance(value, torch.Tensor) else value)
            for name, value in self.__dict__.items()
            if name != "atlas"
        }
        return type(self)(atlas=self.atlas, **fields)

    def _sample(
        self, j: int, members: torch.Tensor, scale: torch.Tensor, x0: torch.Tensor,
        y0: torch.Tensor, h: int, w: int, alpha_only: bool,
    ) -> torch.Tensor:  # fmt: skip
        """Resample slot ``j`` of the samples ``members`` over windows ``(x0, y0)`` of ``h x w``.

        ``x0, y0`` are the members' window origins. Returns ``(M, 1, h, w)`` opacity
        (``alpha_only``) or ``(M, 4, h, w)`` premultiplied RGBA, float32 in 0..255, zero
        outside the segment. Each output pixel depends only on its own sample and position,
        not on the window or on the other members.
        """
        device = scale.device
        picks = self.picks[members, j]
        k = (self.factor[members, j] * scale[members].double()).clamp(min=1e-12)
        r = self.atlas.ratios[picks]
        side = self.atlas.tiles.shape[-1]
        sign = torch.where(self.flip[members, j], -1.0, 1.0)
        px = x0[:, None] + torch.arange(w, device=device, dtype=torch.float64)[None, :] + 0.5
        py = y0[:, None] + torch.arange(h, device=device, dtype=torch.float64)[None, :] + 0.5
        # Image point -> stored segment point (about the anchor) -> tile -> grid_sample's [-1, 1].
        cx, cy = self.cx[members, j, None], self.cy[members, j, None]
        qx = self.ax[members, j, None] + sign[:, None] * (px - cx) / k[:, None]
        qy = self.ay[members, j, None] + (py - cy) / k[:, None]
        gx = (2.0 * qx * r[:, 0:1] / side - 1.0).float()
        gy = (2.0 * qy * r[:, 1:2] / side - 1.0).float()
        grid = torch.stack(torch.broadcast_tensors(gx[:, None, :], gy[:, :, None]), -1)
        tiles = self.atlas.alpha[picks] if alpha_only else self.atlas.tiles[picks].float()
        return F.grid_sample(
            tiles, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )

    def _groups(
        self, j: int, scale: torch.Tensor, x0: torch.Tensor, y0: torch.Tensor, h: int, w: int
    ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, int, int]]:
        """Where slot ``j`` can be nonzero inside windows ``(x0, y0, h, w)``, in size classes.

        Samples whose slot ``j`` is padding, or at a scale of 0, are left out. The others are
        grouped by the area of their footprint (the segment's extent plus the reach of
        bilinear sampling, clipped to the window), each class within a factor of
        :data:`FOOTPRINT_RATIO` of the largest: one crop size per class, so a small segment
        is not resampled over the largest segment's footprint. Returns per class the member
        samples, their crop origins (absolute, float64) and the crop's height and width;
        resampling outside the crop gives zeros anyway.
        """
        k = self.factor[:, j] * scale.double()
        r = self.atlas.ratios[self.picks[:, j]].amin(1)
        sw, sh = self.atlas.sizes[self.picks[:, j]].unbind(1)
        ax, ay = self.ax[:, j], self.ay[:, j]
        left = torch.where(self.flip[:, j], sw - ax, ax)
        margin = k / r + 2.0  # bilinear reach of the segment's border pixels, and rounding
        fx0 = torch.floor(self.cx[:, j] - left * k - margin)
        fx1 = torch.ceil(self.cx[:, j] + (sw - left) * k + margin)
        fy0 = torch.floor(self.cy[:, j] - ay * k - margin)
        fy1 = torch.ceil(self.cy[:, j] + (sh - ay) * k + margin)
        fx0, fx1 = torch.maximum(fx0, x0), torch.minimum(fx1, x0 + w)
        fy0, fy1 = torch.maximum(fy0, y0), torch.minimum(fy1, y0 + h)
        live = self.valid[:, j] & (scale > 0)
        fw = torch.where(live, fx1 - fx0, 0.0).clamp(0, w)
        fh = torch.where(live, fy1 - fy0, 0.0).clamp(0, h)
        # The classes are picked on the host: one transfer per slot.
        sizes = torch.stack([fw, fh]).cpu().numpy()
        area = sizes[0] * sizes[1]
        present = np.flatnonzero(area > 0)
        if present.size == 0:
            return []
        steps = np.floor(np.log(area.max() / area[present]) / np.log(FOOTPRINT_RATIO))
        groups = []
        for step in np.unique(steps):
            mine = present[steps == step]
            cw, ch = (int(v) for v in sizes[:, mine].max(1))
            members = torch.from_numpy(mine).to(scale.device)
            gx0, gy0 = x0[members], y0[members]
            # The crop holds the footprint and stays in the window.
            ox = torch.maximum(torch.minimum(fx0[members], gx0 + w - cw), gx0)
            oy = torch.maximum(torch.minimum(fy0[members], gy0 + h - ch), gy0)
            groups.append((members, ox, oy, ch, cw))
        return groups

    def _crops(
        self, j: int, scale: torch.Tensor, x0: torch.Tensor, y0: torch.Tensor, h: int, w: int,
        channels: int | None = None,
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:  # fmt: skip
        """Slot ``j`` resampled over its crops, each with its pixels' flat indices.

        With ``channels`` None, the opacity ``(M, 1, h, w)`` and indices into the windows'
        flattened pixels ``(B, h, w)``; with ``channels = C``, the premultiplied RGBA and, for
        each of the C channels, indices into flattened ``(B, C, h, w)`` images, laid out
        ``(M, C, h, w)``.
        """
        device = scale.device
        planes = 1 if channels is None else channels
        crops = []
        for members, ox, oy, ch, cw in self._groups(j, scale, x0, y0, h, w):
            ry, rx = (oy - y0[members]).long(), (ox - x0[members]).long()  # window-relative
            rows = ry[:, None, None, None] + torch.arange(ch, device=device)[None, None, :, None]
            cols = rx[:, None, None, None] + torch.arange(cw, device=device)[None, None, None, :]
            plane = members[:, None, None, None] * planes
            plane = plane + torch.arange(planes, device=device)[None, :, None, None]
            index = (plane * (h * w) + rows * w + cols).reshape(-1)
            rgba = self._sample(j, members, scale, ox, oy, ch, cw, channels is None)
            crops.append((index, rgba))
        return crops

    def _covered(self, scale: torch.Tensor, x0, y0, h: int, w: int) -> torch.Tensor:
        # The number of segments over each pixel, by a scatter-add: on the CPU it costs less
        # than reading, or-ing and writing back bools. uint8 holds it: Objects.MAX_COUNT
        # (100) caps the slots.
        depth = torch.zeros((scale.shape[0], h, w), dtype=torch.uint8, device=scale.device)
        flat = depth.view(-1)
        for j in range(self.valid.shape[1]):  # every sample at once
            for index, alpha in self._crops(j, scale, x0, y0, h, w):
                flat.scatter_add_(0, index, (alpha.reshape(-1) >= OPAQUE - 0.5).view(torch.uint8))
        return depth.clamp_(max=1).view(torch.bool)

    def cover_in_box(self, scale: torch.Tensor, region: BatchRegion | None = None) -> torch.Tensor:
        """Return (B,) int64: the box pixels whose opacity at ``scale`` is at least 0.5.

        With ``region`` (the same samples'), the region's pixels only.
        """
        x0, y0, bw, bh = _box_sizes(self.boxes)
        h, w = int(bh.max()), int(bw.max())
        covered = self._covered(scale, x0, y0, h, w)
        device = scale.device
        if region is not None:  # the region lies in the box: its pixels of each window
            return _count_on_windows(covered, region, x0, y0)
        rows = torch.arange(h, device=device)[None, :] < bh[:, None]
        cols = torch.arange(w, device=device)[None, :] < bw[:, None]
        per_row = torch.bmm(covered.float(), cols.float()[:, :, None])[:, :, 0]
        return (per_row * rows.float()).sum(1).round().to(torch.int64)

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Return (B, H, W) bool: the pixels whose opacity at ``scale`` is at least 0.5."""
        zero = torch.zeros_like(self.boxes[:, 0])
        return self._covered(scale, zero, zero, height, width)

    def cover_each(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Return (B, N, H, W) bool: each slot's pixels whose opacity at ``scale`` is >= 0.5.

        Their union over the slots is :meth:`cover` (the same samples, the same threshold);
        padding slots cover nothing.
        """
        b, n = self.valid.shape
        zero = torch.zeros_like(self.boxes[:, 0])
        slots = []
        for j in range(n):
            flat = torch.zeros(b * height * width, dtype=torch.bool, device=scale.device)
            for index, alpha in self._crops(j, scale, zero, zero, height, width):
                flat[index] = alpha.reshape(-1) >= OPAQUE - 0.5  # a slot's crops do not overlap
            slots.append(flat.view(b, height, width))
        if not slots:
            return torch.zeros((b, 0, height, width), dtype=torch.bool, device=scale.device)
        return torch.stack(slots, 1)

    def paste(self, images: torch.Tensor, scale: torch.Tensor, bgr: bool) -> torch.Tensor:
        """Return ``images`` with the segments at ``scale`` alpha-blended in, later on top."""
        c, h, w = images.shape[1:]
        zero = torch.zeros_like(self.boxes[:, 0])
        work = torch.float64 if images.dtype == torch.float64 else torch.float32
        top = float(INTEGER_MAX.get(images.dtype, 1.0))
        # (B, C, H, W), a new contiguous tensor: blended in place, rounded once at the end
        out = images.to(work, memory_format=torch.contiguous_format, copy=True)
        for j in range(self.valid.shape[1]):
            for index, rgba in self._crops(j, scale, zero, zero, h, w, c):
                _blend(out, index, rgba.to(work), top, bgr)
        if images.dtype in INTEGER_MAX:
            out.add_(0.5).floor_()
        return out.to(images.dtype)


def _count_on_windows(
    covered: torch.Tensor, region: BatchRegion, x0: torch.Tensor, y0: torch.Tensor
) -> torch.Tensor:
    """Return (B,) int64: the pixels of ``covered`` (B, h, w), windows at ``x0, y0``, in the region.

    A window may reach past the image (where a smaller box than the largest lies at its
    edge); no region pixel is there.
    """
    _, h, w = covered.shape
    height, width = region.height, region.width
    device = covered.device
    ys = y0.to(torch.int64)[:, None] + torch.arange(h, device=device)[None, :]  # (B, h)
    xs = x0.to(torch.int64)[:, None] + torch.arange(w, device=device)[None, :]  # (B, w)
    ys_in, xs_in = ys < height, xs < width
    rows = (region.sample[:, None] * height + ys.clamp(max=height - 1)) * width
    index = rows[:, :, None] + xs.clamp(max=width - 1)[:, None, :]
    inside = region.masks.view(-1)[index] & ys_in[:, :, None] & xs_in[:, None, :]
    both = (covered & inside).view(torch.uint8)
    return both.sum((1, 2), dtype=torch.int64)


def _blend(
    out: torch.Tensor, index: torch.Tensor, rgba: torch.Tensor, top: float, bgr: bool
) -> None:
    """Blend premultiplied ``rgba`` (M, 4, h, w) into ``out`` at ``index`` (M, C, h, w)."""
    alpha = rgba[:, 3:4]
    rgb = rgba[:, :3].flip(1) if bgr else rgba[:, :3]
    colour = _to_channels(rgb, alpha, out.shape[1]) * (top / 255.0)  # premultiplied
    flat = out.view(-1)
    pixels = flat.index_select(0, index).view(colour.shape)
    flat.index_copy_(0, index, (pixels * (1.0 - alpha / 255.0) + colour).reshape(-1))


def _to_channels(rgb: torch.Tensor, alpha: torch.Tensor, channels: int) -> torch.Tensor:
    """Premultiplied RGB (B, 3, H, W) as the image's channels, as ``Objects`` pastes.

    One channel gets the luminance, two the luminance and full intensity, more than three RGB
    and full intensity (premultiplied, full intensity is the opacity itself).
    """
    if channels >= 3:
        if channels == 3:
            return rgb
        return torch.cat([rgb, alpha.expand(-1, channels - 3, -1, -1)], 1)
    weights = torch.tensor([0.299, 0.587, 0.114], dtype=rgb.dtype, device=rgb.device)
    gray = (rgb * weights[None, :, None, None]).sum(1, keepdim=True)
    return gray if channels == 1 else torch.cat([gray, alpha], 1)


__all__ = ["ATLAS_SIDE", "Atlas", "ObjectLayout", "atlas"]
