"""People on the device: :class:`occluders.People` for :func:`occlude_batch`, and who went where.

:class:`~occluders.People` is :class:`~occluders.Objects` on a people bank, and so is its
batched form: a batch's people are drawn, sized to the degree and pasted by the batched objects
(:class:`~occluders.torch.batch_objects.ObjectLayout`, the same numbers, controller and paste).
What this module adds is the result's :class:`BatchPeople`: each pasted person's keypoints,
carried through the paste by the very warp the per-image kind uses
(:func:`occluders.kinds.objects.warp_points`, here on tensors), their visibility by the
per-image rule (:func:`occluders.kinds.people.pasted_visibility`), its mask, box and depth.

Unlike the per-image kind, the batched paste never tilts a person (its top-up takes pixels of a
slightly larger scale instead), so the keypoints follow scale, position and flip.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from ..bank import Skeleton
from ..kinds.objects import warp_points
from ..kinds.people import PastedPerson, People, keypoints_inside, pasted_visibility
from .batch_control import BatchSolution
from .batch_objects import ObjectLayout


@dataclass(frozen=True, eq=False)
class BatchPeople:
    """The people :class:`~occluders.People` pasted over each sample of a batch.

    One row per sample and one slot per person the kind may paste (``P``, the largest
    ``count`` of the call's People kinds), padded where a sample has fewer: ``valid`` tells
    which slots hold a pasted person. A sample's people fill its first slots in depth order,
    back to front: slot 0 is just in front of the target, each later slot in front of the
    earlier ones, as in :attr:`occluders.PeopleOcclusion.pasted`. A sample another kind
    occluded (under a mixture), or whose target is 0, has no valid slot.

    Attributes
    ----------
    keypoints : torch.Tensor
        ``(B, P, K, 3)`` float32 ``x, y, v`` in the image's pixel coordinates (pixel
        ``(col, row)`` spans ``[col, col + 1) x [row, row + 1)``), in the skeleton's order: the
        stored keypoints carried by the paste's scale, position and flip (a mirrored person's
        left and right rows swapped by the skeleton's flip pairs). ``v`` is the per-image
        kind's: 0 where the source did not label the keypoint (``x, y`` NaN) or where it lands
        outside the image; 2 where the source saw it and its pixel shows this person (in its
        mask, under no later person); 1 for the other labelled keypoints. Padding slots hold
        NaN with ``v = 0``.
    valid : torch.Tensor
        ``(B, P)`` bool, True for the slots that hold a pasted person.
    boxes : torch.Tensor
        ``(B, P, 4)`` int64 tight boxes ``x0, y0, x1, y1`` (exclusive ends) of :attr:`masks`;
        ``0, 0, 0, 0`` where a person covers no pixel and for padding.
    masks : torch.Tensor
        ``(B, P, H, W)`` bool: each person's pixels of pasted opacity >= 0.5, whether or not a
        later person covers them (:meth:`visible_masks` leaves those out). Their union over
        the slots is the result's ``masks``.
    depths : torch.Tensor
        ``(B, P)`` int64: 1 for the first person, just in front of the target (depth 0), and
        so on; 0 for padding.
    flipped : torch.Tensor
        ``(B, P)`` bool: whether the person was mirrored left to right.
    scales : torch.Tensor
        ``(B, P)`` float32 image pixels per stored pixel of the person's segment (0 for
        padding).
    segments : torch.Tensor
        ``(B, P)`` int64: the person's index in the bank view of the People that pasted it
        (``kind.bank``; the result's ``kinds`` names the kind), -1 for padding.
    skeleton : Skeleton
        The skeleton of the keypoints (the people bank's).
    """

    keypoints: torch.Tensor
    valid: torch.Tensor
    boxes: torch.Tensor
    masks: torch.Tensor
    depths: torch.Tensor
    flipped: torch.Tensor
    scales: torch.Tensor
    segments: torch.Tensor
    skeleton: Skeleton

    @classmethod
    def empty(
        cls,
        b: int,
        slots: int,
        skeleton: Skeleton,
        height: int,
        width: int,
        device: torch.device,
    ) -> BatchPeople:
        """Return ``b`` samples of ``slots`` padding slots each: nobody pasted."""

        def full(shape: tuple[int, ...], value: float, dtype: torch.dtype) -> torch.Tensor:
            return torch.full(shape, value, dtype=dtype, device=device)

        keypoints = full((b, slots, len(skeleton), 3), float("nan"), torch.float32)
        keypoints[..., 2] = 0.0
        return cls(
            keypoints=keypoints,
            valid=full((b, slots), False, torch.bool),
            boxes=full((b, slots, 4), 0, torch.int64),
            masks=full((b, slots, height, width), False, torch.bool),
            depths=full((b, slots), 0, torch.int64),
            flipped=full((b, slots), False, torch.bool),
            scales=full((b, slots), 0.0, torch.float32),
            segments=full((b, slots), -1, torch.int64),
            skeleton=skeleton,
        )

    @property
    def counts(self) -> torch.Tensor:
        """``(B,)`` int64: the number of people pasted over each sample."""
        return self.valid.sum(1)

    def visible_masks(self) -> torch.Tensor:
        """Return ``(B, P, H, W)`` bool: each person's pixels that no later person covers (new).

        Each occluded pixel shows exactly one person, the frontmost over it.
        """
        n = self.masks.shape[1]
        depth = torch.arange(1, n + 1, device=self.masks.device)
        return self.masks & (_frontmost(self.masks)[:, None].long() == depth[:, None, None])

    def pasted(self, i: int) -> tuple[PastedPerson, ...]:
        """Return sample ``i``'s people as the per-image kind gives them, back to front.

        Each an :class:`occluders.PastedPerson` of read-only numpy arrays on the host
        (keypoints float64; ``angle`` 0: the batched paste does not tilt).
        """
        out = []
        for j in self.valid[i].nonzero()[:, 0].tolist():
            keypoints = self.keypoints[i, j].cpu().double().numpy()
            mask = self.masks[i, j].cpu().numpy()
            keypoints.flags.writeable = mask.flags.writeable = False
            box = tuple(int(v) for v in self.boxes[i, j].tolist())
            out.append(PastedPerson(
                keypoints, None if box == (0, 0, 0, 0) else box, mask,  # type: ignore[arg-type]
                int(self.depths[i, j]), bool(self.flipped[i, j]), float(self.scales[i, j]), 0.0,
                int(self.segments[i, j]),
            ))  # fmt: skip
        return tuple(out)

    def to(self, device: torch.device | str) -> BatchPeople:
        """Return the same people with every tensor on ``device``."""
        moved = {
            f.name: getattr(self, f.name).to(device) for f in fields(self) if f.name != "skeleton"
        }
        return BatchPeople(skeleton=self.skeleton, **moved)


_KEYPOINT_TABLES: dict[tuple[str, bytes, str], torch.Tensor] = {}


def keypoint_table(kind: People, device: torch.device) -> torch.Tensor:
    """Return the stored keypoints of ``kind``'s bank view on ``device``: ``(S, K, 3)`` float64.

    ``x, y, v`` in each stored segment's pixels, as ``kind.bank.keypoints(i)``; uploaded once
    per bank view and device, then reused.
    """
    bank = kind.bank
    key = (str(bank.path), np.asarray(bank.rows).tobytes(), str(device))
    table = _KEYPOINT_TABLES.get(key)
    if table is None:
        table = torch.from_numpy(bank.keypoints_at(np.arange(len(bank)))).to(device)
        _KEYPOINT_TABLES[key] = table
    return table


def place_keypoints(kind: People, layout: ObjectLayout, scale: torch.Tensor) -> torch.Tensor:
    """Return each slot's stored keypoints carried into the image at ``scale``.

    Parameters
    ----------
    kind : People
        The kind whose bank the layout's segments were picked from.
    layout : ObjectLayout
        The batch's layouts of ``kind`` (B samples, N slots).
    scale : torch.Tensor
        ``(B,)`` the common scale of each sample.

    Returns
    -------
    torch.Tensor
        ``(B, N, K, 3)`` float64 ``x, y, v`` in image pixels with the source's ``v``: the warp
        of :func:`occluders.kinds.objects.warp_points` (the per-image paste's), and a mirrored
        person's rows swapped by the skeleton's flip pairs. Padding slots hold their segment's
        keypoints collapsed onto their anchor (their factor is 0).
    """
    stored = keypoint_table(kind, scale.device)[layout.picks]  # (B, N, K, 3)
    k = layout.factor * scale.double()[:, None]

    def per_slot(t: torch.Tensor) -> torch.Tensor:
        return t[..., None]  # (B, N) -> (B, N, 1): the same for each keypoint

    x, y = warp_points(
        stored[..., 0], stored[..., 1], per_slot(layout.ax), per_slot(layout.ay),
        per_slot(layout.cx), per_slot(layout.cy), per_slot(k), per_slot(layout.flip),
    )  # fmt: skip
    out = torch.stack([x, y, stored[..., 2]], -1)
    # The mirrored left eye is where a right eye is seen.
    swap = torch.as_tensor(kind.skeleton.flip_index, device=out.device, dtype=torch.int64)
    return torch.where(layout.flip[..., None, None], out[:, :, swap], out)


def pasted_people(
    kind: People,
    layout: ObjectLayout,
    solution: BatchSolution,
    active: torch.Tensor,
    height: int,
    width: int,
) -> BatchPeople:
    """Return the people ``kind`` pasted over its samples, by the paste the solution made.

    Parameters
    ----------
    kind : People
        The kind.
    layout : ObjectLayout
        Its samples' layouts.
    solution : BatchSolution
        The controller's solution for those samples: each person's mask is its slot at the
        solved scale, plus the pixels the top-up took from the larger scale that the slot
        covers there (so the masks make up the solution's masks, as the paste shows them).
    active : torch.Tensor
        ``(S,)`` bool: the samples occluded at all (a target above 0).
    height, width : int
        The images' size.
    """
    masks = layout.cover_each(solution.scale, height, width)
    tuned = solution.tuned.nonzero()[:, 0]
    if tuned.numel():
        added = solution.masks[tuned] & ~masks[tuned].any(1)
        larger = layout.select(tuned).cover_each(solution.scale_hi[tuned], height, width)
        masks[tuned] |= larger & added[:, None]
    valid = layout.valid & active[:, None]
    masks &= valid[:, :, None, None]
    placed = place_keypoints(kind, layout, solution.scale)
    x, y, v = placed.unbind(-1)
    inside = keypoints_inside(x, y, v, height, width) & valid[..., None]
    # Whether each keypoint's pixel shows its own person: the frontmost over it.
    s, n = valid.shape
    rows = torch.where(inside, y, 0.0).floor().long()
    cols = torch.where(inside, x, 0.0).floor().long()
    front = _frontmost(masks)[torch.arange(s, device=masks.device)[:, None, None], rows, cols]
    depth = torch.arange(1, n + 1, device=masks.device)
    shown = front.long() == depth[None, :, None]
    visibility = pasted_visibility(v, inside, shown)
    nowhere = torch.full_like(x, float("nan"))
    keep = valid[..., None]
    keypoints = torch.stack(
        [torch.where(keep, x, nowhere), torch.where(keep, y, nowhere), visibility], -1
    )
    return BatchPeople(
        keypoints=keypoints.float(),
        valid=valid,
        boxes=_boxes_of(masks),
        masks=masks,
        depths=torch.where(valid, depth[None, :], 0),
        flipped=layout.flip & valid,
        scales=torch.where(valid, layout.factor * solution.scale.double()[:, None], 0.0).float(),
        segments=torch.where(valid, layout.picks, -1),
        skeleton=kind.skeleton,
    )


def _frontmost(masks: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)``: the depth (slot + 1) of the frontmost person over each pixel, 0 if none."""
    n = masks.shape[1]
    dtype = torch.uint8 if n < 256 else torch.int32
    depth = torch.arange(1, n + 1, device=masks.device, dtype=dtype)
    if n == 0:
        return torch.zeros((masks.shape[0], *masks.shape[2:]), dtype=dtype, device=masks.device)
    return (masks.to(dtype) * depth[None, :, None, None]).amax(1)


def _boxes_of(masks: torch.Tensor) -> torch.Tensor:
    """``(B, P, 4)`` int64 tight boxes of ``(B, P, H, W)`` masks; zeros where one is empty."""
    h, w = masks.shape[2:]
    rows, cols = masks.any(3), masks.any(2)  # (B, P, H), (B, P, W)
    some = rows.any(2)
    y0 = rows.to(torch.uint8).argmax(2)
    y1 = h - rows.flip(2).to(torch.uint8).argmax(2)
    x0 = cols.to(torch.uint8).argmax(2)
    x1 = w - cols.flip(2).to(torch.uint8).argmax(2)
    boxes = torch.stack([x0, y0, x1, y1], -1).to(torch.int64)
    return torch.where(some[..., None], boxes, 0)


__all__ = ["BatchPeople", "keypoint_table", "pasted_people", "place_keypoints"]
