"""Several kinds in one batch, sized by one run of the batched controller.

Under a mixture each sample has its own kind. :class:`MixedLayout` holds one batched layout per
kind, for that kind's samples, and presents them to :func:`occluders.torch.batch_control.solve`
as one layout: a count or a drawing asks each kind for its own samples. The controller's
search then runs once for the whole batch instead of once per kind.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import torch

from .batch_control import BoxRows, count_and_level
from .batch_layouts import BatchLayout
from .batch_regions import BatchRegion


@dataclass(frozen=True)
class MixedLayout:
    """The layouts of a batch whose samples have different kinds.

    Attributes
    ----------
    boxes : torch.Tensor
        (B, 4) float64 clipped boxes of all samples.
    parts : tuple of BatchLayout
        One layout per kind, of that kind's samples.
    members : tuple of torch.Tensor
        The batch positions of each part's samples (1-D long, ascending).
    rows : tuple of BoxRows or None
        Each part's box rows (None for a part that counts itself).
    part_of, local : torch.Tensor
        (B,) long: each sample's part, and its position among that part's samples.
    exponent, nominal, max_scale, counts : torch.Tensor
        (B,) per sample, from its kind's layout (see :class:`BatchLayout`).
    region : BatchRegion or None
        The samples' regions, which every count is then of (see :meth:`on_region`).
    """

    COUNTING: ClassVar[str] = "kinds"

    boxes: torch.Tensor
    parts: tuple[BatchLayout, ...]
    members: tuple[torch.Tensor, ...]
    rows: tuple[BoxRows | None, ...]
    part_of: torch.Tensor
    local: torch.Tensor
    exponent: torch.Tensor
    nominal: torch.Tensor
    max_scale: torch.Tensor
    counts: torch.Tensor
    region: BatchRegion | None = None

    @classmethod
    def of(cls, parts: list[tuple[torch.Tensor, BatchLayout]], boxes: torch.Tensor) -> MixedLayout:
        """Join ``(members, layout)`` pairs that together hold every sample of ``boxes``."""
        b, device = boxes.shape[0], boxes.device
        fields = {
            name: torch.empty(b, dtype=torch.float64, device=device)
            for name in ("exponent", "nominal", "max_scale")
        }
        counts = torch.empty(b, dtype=torch.int64, device=device)
        part_of = torch.empty(b, dtype=torch.int64, device=device)
        local = torch.empty(b, dtype=torch.int64, device=device)
        for k, (index, layout) in enumerate(parts):
            fields["exponent"][index] = float(layout.exponent)
            fields["nominal"][index] = layout.nominal
            fields["max_scale"][index] = layout.max_scale
            counts[index] = layout.counts
            part_of[index] = k
            local[index] = torch.arange(index.numel(), device=device)
        rows = tuple(
            BoxRows.of(layout) if layout.COUNTING == "spans" else None for _, layout in parts
        )
        return cls(
            boxes=boxes,
            parts=tuple(layout for _, layout in parts),
            members=tuple(index for index, _ in parts),
            rows=rows,
            part_of=part_of,
            local=local,
            counts=counts,
            exponent=fields["exponent"],
            nominal=fields["nominal"],
            max_scale=fields["max_scale"],
        )

    def select(self, index: torch.Tensor) -> MixedLayout:
        """Return the layouts of the samples at ``index`` (a 1-D long tensor)."""
        part_of, picked = self.part_of[index], self.local[index]
        local = torch.empty_like(picked)
        parts, members, rows = [], [], []
        for k, layout in enumerate(self.parts):  # a part may end up with no samples
            here = (part_of == k).nonzero()[:, 0]
            mine = picked[here]
            local[here] = torch.arange(here.numel(), device=index.device)
            parts.append(layout.select(mine))
            members.append(here)
            part_rows = self.rows[k]
            rows.append(None if part_rows is None else part_rows.select(mine))
        return MixedLayout(
            boxes=self.boxes[index],
            parts=tuple(parts),
            members=tuple(members),
            rows=tuple(rows),
            part_of=part_of,
            local=local,
            exponent=self.exponent[index],
            nominal=self.nominal[index],
            max_scale=self.max_scale[index],
            counts=self.counts[index],
            region=None if self.region is None else self.region.select(index),
        )

    def on_region(self, region: BatchRegion) -> MixedLayout:
        """Return these layouts counted on ``region`` (of every sample): spans on its runs."""
        rows = tuple(
            None if layout.COUNTING != "spans" else BoxRows.of(layout, region.select(members))
            for layout, members in zip(self.parts, self.members, strict=True)
        )
        return dataclasses.replace(self, rows=rows, region=region)

    def cover_in_box(self, scale: torch.Tensor, region: BatchRegion | None = None) -> torch.Tensor:
        """Return (B,) float64: each sample's covered box (or ``region``) pixels, by its kind."""
        if region is not None:
            return self.on_region(region).cover_in_box(scale)
        b = scale.shape[0]
        every = torch.ones(b, dtype=torch.bool, device=scale.device)
        nothing = torch.full((b,), math.nan, dtype=torch.float64, device=scale.device)
        return self.cover_in_box_where(scale, every, nothing, nothing)[0]

    def count_and_level(
        self, scale: torch.Tensor, region: BatchRegion | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Return :meth:`cover_in_box` at ``scale``; the kinds' levels come from the search."""
        return self.cover_in_box(scale, region), None

    def cover_in_box_where(
        self,
        scale: torch.Tensor,
        searching: torch.Tensor,
        counted: torch.Tensor,
        levels: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``counted`` and ``levels`` (B,), each kind with a searching sample counted again.

        The controller's step, at ``scale``: a kind is counted whole or not at all, since
        selecting the searching samples of every kind costs more than counting the others
        again at their unchanged scale. A kind with a staircase level
        (:meth:`occluders.torch.batch_layouts.RectLayout.count_and_level`) gives its samples'
        levels; the others' stay as they were. On a region (:meth:`on_region`), each kind
        counts its samples' region pixels.
        """
        covered, levels = counted.clone(), levels.clone()
        busy = torch.zeros(len(self.parts), dtype=torch.int64, device=scale.device)
        busy.index_add_(0, self.part_of, searching.to(torch.int64))  # searching, per kind
        for layout, members, rows, n in zip(
            self.parts, self.members, self.rows, busy.tolist(), strict=True
        ):
            if not n:
                continue
            mine = None if self.region is None else self.region.select(members)
            count, level = count_and_level(layout, rows, scale[members], mine)
            covered[members] = count
            if level is not None:
                levels[members] = level
        return covered, levels

    def cover(self, scale: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Return the (B, H, W) bool masks, each drawn by its sample's kind."""
        masks = torch.empty((scale.shape[0], height, width), dtype=torch.bool, device=scale.device)
        for layout, members in zip(self.parts, self.members, strict=True):
            if members.numel():
                masks[members] = layout.cover(scale[members], height, width)
        return masks
