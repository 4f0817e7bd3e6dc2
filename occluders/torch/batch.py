"""Batched occlusion on the tensor's device: :func:`occlude_batch`.

The numpy kinds occlude one HWC image at a time on the CPU. :func:`occlude_batch` occludes a
whole ``(B, C, H, W)`` batch where it lives (CPU or GPU), each sample with its own random layout
and its own target degree, with the same degree contract and the same shape distributions as
the numpy kinds: it reads the kind's layout parameters (:mod:`occluders.torch.batch_layouts`)
and sizes all samples' layouts together with the batched degree controller
(:mod:`occluders.torch.batch_control`). No Python code runs per sample.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import numbers
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..bank import Skeleton
from ..core.aim import Aim
from ..core.control import MISS_WARNING, warn_miss
from ..core.occluder import Occluder, Occluding
from ..core.policy import DegreeSpec, Mixture, build_occluder, from_kind_names, parse_degree
from ..kinds.geometric import GEOMETRIC_KINDS, Rectangle
from ..kinds.objects import Objects
from ..kinds.people import People
from .batch_aim import BatchTargets, check_aim, check_keypoints, joint_regions
from .batch_control import BatchSolution, solve
from .batch_fills import check_fill, fill_values, reads_pixels, shape_labels_from_spans
from .batch_layouts import LAYOUTS, BatchLayout, RectLayout
from .batch_memory import empty, empty_like
from .batch_mixture import MixedLayout
from .batch_objects import ObjectLayout
from .batch_people import BatchPeople, pasted_people
from .batch_regions import BatchRegion, check_regions, counts_in_boxes
from .boxes import check_canvas, xyxy_boxes
from .ranks import rank_generator
from .tensors import (
    IMAGE_DTYPES,
    check_channels_first,
    check_no_grad,
    like_input,
    overlaps_itself,
)

# A People layout is an ObjectLayout whose segments are people.
_LAYOUTS: dict[type, type[BatchLayout]] = {**LAYOUTS, Objects: ObjectLayout, People: ObjectLayout}


@dataclass(frozen=True, eq=False)
class BatchOcclusion:
    """The result of :func:`occlude_batch`.

    Attributes
    ----------
    images : torch.Tensor
        The occluded batch: a new ``(B, C, H, W)`` tensor of the input's dtype and device.
    masks : torch.Tensor
        ``(B, H, W)`` bool, True where a pixel is occluded.
    degrees : torch.Tensor
        ``(B,)`` float32: each sample's achieved degree of occlusion, the mean of its mask
        inside its (clipped) box, or, when the call was given regions, over its region
        (``masks[i][regions[i]].mean()``), as :func:`occluders.degree_of_occlusion` defines it.
    boxes : torch.Tensor
        ``(B, 4)`` int64 clipped boxes ``x0, y0, x1, y1`` (exclusive ends) the shapes were
        placed in: the boxes given, else each region's bounding box.
    targets : torch.Tensor
        ``(B,)`` float32 requested degrees.
    kinds : tuple of str
        Name of the kind that occluded each sample (the picked one, under a mixture).
    box_degrees : torch.Tensor
        ``(B,)`` float32: the mean of each mask inside its box; equal to :attr:`degrees`
        without regions. A keyword constructor argument (default: ``degrees``).
    regions : torch.Tensor or None
        The ``(B, H, W)`` bool regions the degrees were measured on (on the images' device),
        or None for the boxes. A keyword constructor argument (default None).
    aimed : tuple of (tuple of int or None)
        Per sample, the joint each shape was centred on, in the order the shapes were drawn
        (:attr:`occluders.Occlusion.aimed`), or None where the shapes were placed over the
        box: no aim, a target of 0, or no chosen joint left. A keyword constructor argument
        (default: None for every sample).
    people : BatchPeople or None
        With :class:`~occluders.People` (alone or in a mixture): the people pasted over each
        sample, their keypoints, visibility, boxes, masks and depth order (see
        :class:`~occluders.torch.batch_people.BatchPeople`); None for the other kinds. A
        keyword constructor argument (default None).
    """

    images: torch.Tensor
    masks: torch.Tensor
    degrees: torch.Tensor
    boxes: torch.Tensor
    targets: torch.Tensor
    kinds: tuple[str, ...]
    box_degrees: torch.Tensor = None  # type: ignore[assignment]
    regions: torch.Tensor | None = None
    aimed: tuple[tuple[int, ...] | None, ...] = None  # type: ignore[assignment]
    people: BatchPeople | None = None

    def __post_init__(self) -> None:
        if self.box_degrees is None:
            object.__setattr__(self, "box_degrees", self.degrees)  # frozen: set once, here
        if self.aimed is None:
            object.__setattr__(self, "aimed", (None,) * int(self.degrees.shape[0]))


def _check_images(images: object) -> torch.Tensor:
    if not isinstance(images, torch.Tensor):
        raise TypeError(
            f"images must be a torch.Tensor (B, C, H, W), or (B, T, C, H, W) for clips; got "
            f"{type(images).__name__}"
        )
    if images.ndim not in (4, 5) or 0 in images.shape[-3:]:
        raise ValueError(
            "images must have shape (B, C, H, W), or (B, T, C, H, W) for clips, with C, H and W "
            f"at least 1 (B and T may be 0); got {tuple(images.shape)}"
        )
    if images.dtype not in IMAGE_DTYPES:
        raise TypeError(
            "images dtype must be torch.uint8 (0..255), torch.uint16 (0..65535) or a float "
            f"dtype (0..1: float16, bfloat16, float32, float64); got {images.dtype}"
        )
    check_channels_first(images, "images")
    check_no_grad(images)
    return images


def clip_boxes(boxes: object, images: torch.Tensor) -> torch.Tensor:
    """Validate person boxes, round them to integers and clip them to the images.

    The batched form of :func:`occluders.core.occlusion.clip_box`.

    Parameters
    ----------
    boxes : torch.Tensor or array_like
        ``(B, 4)`` boxes ``x0, y0, x1, y1`` in pixels, ``x1``, ``y1`` exclusive; floats are
        rounded to the nearest integer (halves up). A ``tv_tensors.BoundingBoxes`` is read in
        its own format (a rotated box as the axis-aligned box around it).
    images : torch.Tensor
        The ``(B, C, H, W)`` batch the boxes belong to.

    Returns
    -------
    torch.Tensor
        ``(B, 4)`` float64 integer-valued clipped boxes on the images' device.

    Raises
    ------
    TypeError
        If ``boxes`` is not numeric.
    ValueError
        If its shape is not ``(B, 4)``, a ``BoundingBoxes``' ``canvas_size`` is not the images'
        (H, W), a coordinate is not finite, or a box is reversed, empty or does not overlap its
        image (the message names the first such sample).
    """
    b, _, h, w = images.shape
    if isinstance(boxes, torch.Tensor):
        check_canvas(boxes, (h, w))
        boxes = xyxy_boxes(boxes)
    if not isinstance(boxes, torch.Tensor):
        try:
            boxes = torch.as_tensor(np.asarray(boxes, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise TypeError(f"boxes must be a (B, 4) tensor of numbers; got {boxes!r}") from e
    if boxes.dtype == torch.bool or boxes.is_complex():
        raise TypeError(f"boxes must be a real-valued (B, 4) tensor; got dtype {boxes.dtype}")
    if tuple(boxes.shape) != (b, 4):
        raise ValueError(
            f"boxes must have shape (B, 4) = ({b}, 4), one x0, y0, x1, y1 per image; "
            f"got {tuple(boxes.shape)}"
        )
    # Boxes are data: nothing downstream is differentiable (a tensor that requires grad is
    # read as its values).
    boxes = boxes.detach().to(device=images.device, dtype=torch.float64)
    finite = torch.isfinite(boxes).all(1)
    r = torch.floor(boxes + 0.5)
    clipped = torch.stack(
        [r[:, 0].clamp(min=0), r[:, 1].clamp(min=0), r[:, 2].clamp(max=w), r[:, 3].clamp(max=h)],
        1,
    )
    empty = (r[:, 2] <= r[:, 0]) | (r[:, 3] <= r[:, 1])
    outside = (clipped[:, 2] <= clipped[:, 0]) | (clipped[:, 3] <= clipped[:, 1])
    bad = ~finite | empty | outside
    if bool(bad.any()):
        i = int(bad.nonzero()[0, 0])
        box = tuple(boxes[i].tolist())
        if not bool(finite[i]):
            why = "has a coordinate that is not finite"
        elif box[2] < box[0] or box[3] < box[1]:
            why = "is reversed: it needs x1 > x0 and y1 > y0 (x0, y0, x1, y1; x1, y1 exclusive)"
        elif bool(empty[i]):
            why = "is empty after rounding: it needs x1 > x0 and y1 > y0 (x1, y1 exclusive)"
        else:
            why = f"does not overlap the {w}x{h} image"
        raise ValueError(f"boxes[{i}] = {box} {why}")
    return clipped


def _check_out(out: object, images: torch.Tensor) -> torch.Tensor | None:
    if out is None:
        return None
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"out must be a torch.Tensor or None; got {type(out).__name__}")
    if out.shape != images.shape or out.dtype != images.dtype or out.device != images.device:
        raise ValueError(
            f"out must match the images: shape {tuple(images.shape)}, dtype {images.dtype}, "
            f"device {images.device}; got shape {tuple(out.shape)}, dtype {out.dtype}, "
            f"device {out.device}"
        )
    a, b = out.untyped_storage(), images.untyped_storage()
    if a.data_ptr() < b.data_ptr() + b.nbytes() and b.data_ptr() < a.data_ptr() + a.nbytes():
        raise ValueError("out must not share storage with images (the input is never modified)")
    if overlaps_itself(out):
        raise ValueError(
            f"out must not have overlapping memory (an expanded tensor, strides {out.stride()}): "
            "each pixel needs its own element; pass e.g. torch.empty_like(images)"
        )
    if out.requires_grad:
        raise ValueError("out must not require grad: the occluded batch is written into it")
    return out


def _targets(
    degree: object, b: int, device: torch.device, generator: torch.Generator | None
) -> torch.Tensor:
    """Return (B,) float64 target degrees in [0, 1] from a degree specification.

    A list or tuple is a range ``(lo, hi)``, as for :class:`~occluders.RandomOcclusion`,
    whatever B is; values per sample come as a tensor or a numpy array.
    """
    if isinstance(degree, np.ndarray):
        if degree.dtype.kind not in "iuf":
            raise ValueError(f"degree as an array must hold real numbers; got dtype {degree.dtype}")
        degree = torch.from_numpy(degree)
    if isinstance(degree, torch.Tensor):
        if degree.ndim == 0:
            degree = degree.reshape(1).expand(b)
        if tuple(degree.shape) != (b,) or degree.dtype == torch.bool or degree.is_complex():
            raise ValueError(
                f"degree as a tensor must be a scalar or have shape (B,) = ({b},) of real "
                f"numbers; got shape {tuple(degree.shape)} and dtype {degree.dtype}"
            )
        t = degree.detach().to(device=device, dtype=torch.float64)
        if not bool(((t >= 0) & (t <= 1)).all()):
            raise ValueError("degree values must be in [0, 1]")
        return t
    if isinstance(degree, numbers.Real) and not isinstance(degree, bool):
        d, _ = parse_degree(degree, per_sample=True)  # type: ignore[misc]
        return torch.full((b,), d, dtype=torch.float64, device=device)
    lo, hi = parse_degree(degree, per_sample=True)  # type: ignore[misc]
    # Drawn for a fixed range too (lo == hi): the generator's stream does not depend on it.
    u = torch.rand(b, generator=generator, device=device, dtype=torch.float64)
    return lo + (hi - lo) * u


def _check_generator(generator: object, device: torch.device) -> torch.Generator | None:
    if generator is None:
        return None
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator or None; got {generator!r}")
    if torch.device(generator.device).type != device.type:
        raise ValueError(
            f"generator must be on the images' device type ({device.type}); it is on "
            f"{generator.device}: make it with torch.Generator(device=images.device)"
        )
    return generator


def _as_kind(kind: object, bank: str | os.PathLike[str] | None) -> Occluding:
    """Return the occluder ``kind`` names (built with ``bank``) or is.

    Kind names mean what they mean in every adapter: ``"mixture"`` is the geometric kinds, and
    objects too when a bank is given; ``"objects"`` needs the bank. ``"people"`` is refused:
    ``bank`` is the objects' segment bank, and a people bank comes with its own occluder.
    """
    if isinstance(kind, Occluding):
        if bank is not None:
            raise ValueError(
                f"kind={kind!r} is an occluder object, which carries its own bank; bank= only "
                f"builds kinds from names: pass occluders.Objects(bank) in the occluder, or give "
                f"kind by name"
            )
        return kind
    names: str | list[str] | tuple[str, ...] | None = kind if isinstance(kind, str) else None
    if isinstance(kind, list | tuple) and kind and all(isinstance(k, str) for k in kind):
        names = kind
    if names is None:
        raise TypeError(
            f"kind must be a kind name ({', '.join(GEOMETRIC_KINDS)}, objects, mixture), a list "
            f"of them, or an occluder object such as occluders.Circles() or "
            f"occluders.People(bank); got {type(kind).__name__}"
        )
    if bank is None:
        return from_kind_names(names, "kind")
    if "people" in ((names,) if isinstance(names, str) else names):
        raise ValueError(
            f"kind={kind!r}: bank= is the segment bank of the 'objects' kind, and people take "
            f"a people bank of their own: pass kind=occluders.People(people_bank) (or a "
            f"Mixture holding it)"
        )
    return build_occluder(names, bank)


def _check_supported(kind: Occluding) -> Occluder | Mixture:
    """Return ``kind`` if the batched execution has it: geometric kinds, objects, people, mixes.

    Raises
    ------
    TypeError
        For another kind (one's own, say), or a geometric kind with a fill of one's own.
    """
    if isinstance(kind, Mixture):
        for k in kind.kinds:
            _check_supported(k)
        return kind
    if not isinstance(kind, Occluder) or type(kind) not in _LAYOUTS:
        raise TypeError(
            f"occlude_batch supports the geometric kinds ({', '.join(GEOMETRIC_KINDS)}), "
            f"objects, people, and mixtures of them; got {type(kind).__name__}"
        )
    if not isinstance(kind, Objects):
        check_fill(kind.parsed_fill)
    return kind


def _leaves(kind: Occluding) -> list[tuple[Occluder, float]]:
    """Return the mixture's plain kinds with their overall probabilities (nesting flattened)."""
    if not isinstance(kind, Mixture):
        assert isinstance(kind, Occluder)  # _check_supported refused the others
        return [(kind, 1.0)]
    w = kind.weights or (1.0,) * len(kind.kinds)
    total = sum(w)
    return [
        (leaf, p * wi / total)
        for k, wi in zip(kind.kinds, w, strict=True)
        for leaf, p in _leaves(k)
    ]


def region_counting(leaves: Sequence[tuple[Occluder, float]]) -> str:
    """Return the form of a call's regions to make first: tables for lone rectangles.

    A lone rectangle (:class:`~occluders.Rectangle`) is sized on a region by its levels
    (:mod:`~occluders.torch.batch_levels`), counted on summed-area tables; the other kinds
    count a region's runs (:class:`~occluders.torch.batch_regions.BatchRegion`). The form made
    first also gives the regions' pixels and bounding boxes.
    """
    return "table" if all(type(k) is Rectangle for k, _ in leaves) else "runs"


def _warn_misses(
    covered: torch.Tensor,
    area: torch.Tensor,
    targets: torch.Tensor,
    tolerance: float | torch.Tensor,
    boxes: torch.Tensor,
    region: bool = False,
    name: Callable[[int], str] = "sample {}".format,
) -> None:
    """Issue one :class:`~occluders.DegreeWarning` for the samples that miss.

    A sample misses as :func:`occluders.core.control.misses` says; one warning per call names how
    many did and the farthest (``name(i)`` says which sample ``i`` is). ``area`` is each
    sample's pixels the degree is of: its box's, or with ``region``, its region's.
    """
    area = area.to(torch.float64)
    target = targets.to(torch.float64) * area
    miss = (covered / area.clamp(min=1.0) - targets.to(torch.float64)).abs()
    allowed = torch.as_tensor(tolerance, dtype=torch.float64, device=area.device)
    allowed = allowed.clamp(min=MISS_WARNING)
    best = torch.floor(target + 0.5)
    bad = (area > 0) & (miss > allowed) & ((covered - target).abs() > (best - target).abs() + 1e-9)
    count = int(bad.sum())
    if not count:
        return
    i = int(torch.where(bad, miss, -1.0).argmax())
    a, t = int(area[i]), float(targets[i])
    box = tuple(int(v) for v in boxes[i].tolist())
    where = (
        f"in the region of {a} pixels (box {box})" if region else f"in the box {box} of {a} pixels"
    )
    warn_miss(
        f"occlude_batch: {count} of {len(bad)} samples missed their target degree; the farthest, "
        f"{name(i)}, reached {float(covered[i]) / a:.4f} instead of {t:.4f} {where} "
        f"({int(best[i])} of its pixels would have been closest)"
    )


def _shape_labels(layout: BatchLayout, solution: BatchSolution, h: int, w: int) -> torch.Tensor:
    """(B, H, W) int64 index of the topmost shape over each pixel (0 where none is).

    Drawn at the solved scale; pixels that the top-up added from the larger scale take the
    shape over them there.
    """
    rows = torch.arange(h, device=solution.masks.device, dtype=torch.float32)[None, :]
    spans = layout.at_rows(rows, shapes_last=True)
    labels = shape_labels_from_spans(spans, solution.scale, w)
    if bool(solution.tuned.any()):
        larger = shape_labels_from_spans(spans, solution.scale_hi, w)
        labels = torch.where(labels < 0, larger, labels)
    return labels.clamp_(min=0)


def _paste_objects(
    layout: BatchLayout, solution: BatchSolution, images: torch.Tensor, bgr: bool
) -> torch.Tensor:
    """Blend the segments at the solved scale; pixels the top-up added show the larger scale."""
    out = layout.paste(images, solution.scale, bgr)  # type: ignore[attr-defined]
    tuned = solution.tuned.nonzero()[:, 0]
    if tuned.numel():
        sub = layout.select(tuned)
        h, w = images.shape[2:]
        added = solution.masks[tuned] & ~sub.cover(solution.scale[tuned], h, w)
        larger = sub.paste(_take(images, tuned), solution.scale_hi[tuned], bgr)  # type: ignore[attr-defined]
        bits = _signed(out)
        bits[tuned] = torch.where(added[:, None], _signed(larger), bits[tuned])
    return out


def _signed(t: torch.Tensor) -> torch.Tensor:
    """``t`` itself, or the int16 view of a uint16 ``t``: the same bits, with indexing kernels.

    torch has no uint16 index_put, and torch 2.8 no uint16 indexing or ``where`` either.
    """
    return t.view(torch.int16) if t.dtype == torch.uint16 else t


def _take(t: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``t[index]`` for every image dtype (see :func:`_signed`)."""
    return _signed(t)[index].view(t.dtype)


_BITS = {1: torch.uint8, 2: torch.int16, 4: torch.int32, 8: torch.int64}


def _composite(
    images: torch.Tensor, masks: torch.Tensor, fill: torch.Tensor, out: torch.Tensor
) -> torch.Tensor:
    """Write into ``out``: ``fill`` where ``masks`` is True, ``images`` elsewhere.

    Computed on the values' bit patterns (``a ^ ((a ^ fill) & cover)``, ``cover`` all ones on
    masked pixels): exact for every dtype (NaN and infinities are copied, not multiplied), and
    on the CPU many times faster than ``torch.where`` or arithmetic with a bool mask, which
    torch does not vectorise.
    """
    bits = _BITS[images.element_size()]
    src, dst = images.view(bits), out.view(bits)
    fill = fill.view(bits)
    painted = fill.shape[2:] != (1, 1) or bool((fill != 0).any())
    # The mask's bytes (0 or 1) turned in place into bit patterns, -1 (every bit set) on the
    # pixels to paint (negated) or on those to keep (less 1): no fresh image-sized buffer (on
    # the CPU each costs its page faults). Undone at the end.
    flags = masks.view(torch.int8)
    if painted:
        flags.neg_()
    else:
        flags.sub_(1)
    try:
        if bits == torch.uint8:
            bitmask = flags.view(bits)[:, None]
        else:
            bitmask = empty(tuple(flags.shape), bits, flags.device).copy_(flags)[:, None]
        if painted:  # a ^ ((a ^ fill) & cover)
            torch.bitwise_xor(src, fill, out=dst)
            dst &= bitmask
            dst ^= src
        else:  # a & keep
            torch.bitwise_and(src, bitmask, out=dst)
    finally:
        if painted:
            flags.neg_()
        else:
            flags.add_(1)
    return out


def _gather_fills(
    fills: list[tuple[torch.Tensor | None, torch.Tensor]], images: torch.Tensor
) -> torch.Tensor:
    """One fill tensor for the batch from each kind's fill of its samples (``index``)."""
    if len(fills) == 1 and fills[0][0] is None:
        return fills[0][1]
    b, c, h, w = images.shape
    full = any(f.shape[2:] != (1, 1) for _, f in fills)
    out = torch.empty((b, c, h, w) if full else (b, c, 1, 1), dtype=images.dtype,
                      device=images.device)  # fmt: skip
    for index, f in fills:
        if index is None:  # one kind for the whole batch
            out.copy_(f.expand_as(out))
        else:
            _signed(out)[index] = _signed(f.expand(index.numel(), *out.shape[1:]))
    return out


def occlude_batch(
    images: torch.Tensor,
    boxes: torch.Tensor | Sequence[Sequence[float]] | None = None,
    *,
    degree: DegreeSpec | torch.Tensor | np.ndarray,
    kind: str | Sequence[str] | Occluding,
    bank: str | os.PathLike[str] | None = None,
    generator: torch.Generator | None = None,
    out: torch.Tensor | None = None,
    region: torch.Tensor | np.ndarray | None = None,
    aim: Aim | None = None,
    keypoints: torch.Tensor | np.ndarray | Sequence[object] | None = None,
    joint_radius: float | None = None,
) -> BatchOcclusion:
    """Occlude each image of a batch to its own target degree, on the batch's device.

    Parameters
    ----------
    images : torch.Tensor
        ``(B, C, H, W)`` batch, uint8 (0..255), uint16 (0..65535) or float (0..1), on any
        device, in any memory format (the result has the same); not modified. A batch that
        looks ``(B, H, W, C)`` is refused, and so are images that require grad (occlusion is
        not differentiable: pass ``images.detach()`` or call under ``torch.no_grad()``).
        A ``(B, T, C, H, W)`` batch is of clips, each occluded as one by a
        :class:`~occluders.ClipOccluder` (:mod:`occluders.torch.batch_clips`): ``boxes`` is
        then ``(B, T, 4)`` (or a list of B ``BoundingBoxes`` of T rows) and ``region``
        ``(B, T, H, W)``, one per frame; ``kind`` may be a
        ``ClipOccluder`` (else the kind moves with its defaults); ``degree`` may also be
        ``"ramp"``, an :class:`~occluders.Ramp` or a ``(B, T)`` tensor; ``aim`` starts the
        shapes on the first frame's joints of ``(B, T, K, D)`` keypoints; the result is a
        :class:`~occluders.torch.BatchClipOcclusion`.
    boxes : torch.Tensor or array_like, optional
        ``(B, 4)`` person boxes ``x0, y0, x1, y1`` in pixels, ``x1``, ``y1`` exclusive; floats
        are rounded (halves up) and boxes are clipped to the image. A
        ``tv_tensors.BoundingBoxes`` is read in its own format and must have the images'
        ``canvas_size``. Needed unless ``region`` is given: the shapes are then placed over
        each region's bounding box.
    degree : float, torch.Tensor, numpy.ndarray or (float, float)
        Target degree of occlusion per sample, in [0, 1]: one number for all, a ``(B,)``
        tensor or array, or a range ``(lo, hi)`` from which each sample's is drawn uniformly.
        A list or tuple is a range whatever B is (as for :class:`~occluders.RandomOcclusion`);
        one of other than two values is a ``ValueError``.
    kind : str, list of str, Occluder or Mixture
        A kind name, as in every adapter: ``"circles"``, ``"rectangle"``, ``"rectangles"``,
        ``"bars"``, ``"objects"`` (needs ``bank``), ``"mixture"`` (the geometric kinds, and
        objects when ``bank`` is given, one picked uniformly per sample), or a list of names to
        mix uniformly; or an occluder object such as
        ``occluders.Circles(count=(2, 4), fill="noise")``, ``occluders.Objects(bank)``,
        ``occluders.People(people_bank)`` or an ``occluders.Mixture`` of them: its layout
        parameters, fill and tolerance are used (for ``Objects`` and ``People``, see
        :mod:`occluders.torch.batch_objects`; the pasted people are in ``.people``, see
        :mod:`occluders.torch.batch_people`). The name ``"people"`` is refused: pass
        ``occluders.People(people_bank)``.
    bank : str or path, optional
        Segment bank directory for the ``objects`` kind of a kind name (the segments are pasted
        as RGB); not with an occluder object, which carries its own.
    generator : torch.Generator, optional
        Source of all randomness, on the images' device type. Default: torch's default
        generator of that device, so ``torch.manual_seed`` makes a run reproducible; where
        ``torch.distributed`` is initialised each rank draws its own stream from it (see
        :mod:`occluders.torch.ranks`). A generator passed here is used as it is.
    out : torch.Tensor, optional
        A tensor of the images' shape, dtype and device to write the occluded batch into
        (returned as ``.images``); it must not share storage with ``images`` nor overlap
        itself (as an expanded tensor does). Reusing one
        across calls saves allocating the batch each time (on the CPU, the page faults of
        fresh memory; see :mod:`occluders.torch.batch_memory`).
    region : torch.Tensor or numpy.ndarray, optional
        ``(B, H, W)`` bool (or 0/1 integer) regions, one per sample, True on the person or
        object whose pixels the degree counts; moved to the images' device if elsewhere, never
        modified. Each must have a pixel and, with ``boxes``, lie inside its clipped box. The
        shapes are placed as without a region (over the box, or the region's bounding box)
        and may cover pixels outside the region, which the degree does not count; the top-up
        of the last pixels adds region pixels only.
    aim : Aim, optional
        Centre each sample's shapes on its joints in ``keypoints`` instead of placing them
        uniformly over its box (see :class:`~occluders.Aim`): each shape's joint is drawn from
        the prior, independently, after the kinds' own numbers, so their sizes, angles and
        counts are distributed as on the box; the degree contract is the box's. Joints with
        visibility 0, a non-finite coordinate or outside the (clipped) box are never aimed
        at; a sample none of whose chosen joints is left is occluded over its box as without
        an aim (with the same generator state, a batch where no sample has one gives the
        unaimed call's result). ``.aimed`` names each shape's joint.
    keypoints : torch.Tensor or array_like, optional
        ``(B, K, 2)`` or ``(B, K, 3)`` keypoints, ``x, y[, visibility]`` in pixels, one person
        per sample (COCO visibilities: 0 is not labelled); needed by ``aim`` and otherwise
        unused. Never modified.
    joint_radius : float, optional
        Measure each sample's degree on its aimed joints' neighbourhood instead of its box:
        the region :meth:`Aim.region <occluders.Aim.region>` of ``radius=joint_radius`` box
        heights, built per sample and used as ``region`` (``.regions`` holds them). Needs
        ``aim`` and ``boxes``; not with ``region``. A sample none of whose chosen joints is
        labelled inside its box has no neighbourhood and is not occluded (degree 0, an empty
        region), as the ``Occlude`` transforms leave such a person.

    Returns
    -------
    BatchOcclusion
        The occluded images, the masks, and the achieved degrees, each exactly the mean of
        its mask inside its clipped box (or its region: ``box_degrees`` then has the boxes').
        For boxes of at least 64x64 pixels (regions of at least 4,096) and targets in
        [0.05, 0.7], ``abs(degree - target) <= 0.005`` in at least 99% of samples and never
        more than 0.02 beyond what the pixel grid allows, as for the numpy kinds. With
        ``People``, ``people`` says where each pasted person went
        (:class:`~occluders.torch.BatchPeople`).

    Raises
    ------
    TypeError, ValueError
        For arguments that are not as described, naming the argument.

    Examples
    --------
    >>> import torch
    >>> from occluders.torch import occlude_batch
    >>> images = torch.full((4, 3, 128, 128), 200, dtype=torch.uint8)
    >>> boxes = torch.tensor([[16, 16, 112, 112]] * 4)
    >>> g = torch.Generator().manual_seed(0)
    >>> res = occlude_batch(images, boxes, degree=0.3, kind="circles", generator=g)
    >>> bool(((res.degrees - 0.3).abs() <= 0.005).all())
    True
    """
    images = _check_images(images)
    if images.ndim == 5:
        with _without_autocast(images.device.type):
            return _occlude_clips(images, boxes, degree, kind, bank, generator, out, region, aim,
                                  keypoints, joint_radius)  # fmt: skip
    # Counts and blends are products of exact values in float32 (a mask's 0/1 pixels times a
    # box's): under autocast, matrix products would run in bfloat16 or float16 and round them.
    with _without_autocast(images.device.type):
        return _occlude_batch(
            images, boxes, degree, kind, bank, generator, out, region, aim, keypoints,
            joint_radius,
        )  # fmt: skip


def _occlude_clips(
    images: torch.Tensor,
    boxes: object,
    degree: object,
    kind: object,
    bank: str | os.PathLike[str] | None,
    generator: torch.Generator | None,
    out: torch.Tensor | None,
    region: object,
    aim: object,
    keypoints: object,
    joint_radius: object,
) -> BatchOcclusion:
    from .batch_clips import occlude_clip_batch  # it builds on this module

    if joint_radius is not None:
        raise TypeError(
            "joint_radius= is for (B, C, H, W) images: for a clip batch, pass the joints' "
            "neighbourhoods as region=, a (B, T, H, W) mask per frame"
        )
    return occlude_clip_batch(
        images, boxes, degree, kind, bank, generator, out, region, aim, keypoints
    )


def _without_autocast(device_type: str) -> contextlib.AbstractContextManager[object]:
    try:
        return torch.autocast(device_type, enabled=False)
    except RuntimeError:  # a device type autocast does not know has no autocast to turn off
        return contextlib.nullcontext()


@dataclass(frozen=True, eq=False)
class _Part:
    """One kind's share of a batch: its samples (None: every sample), the kind, its layout."""

    index: torch.Tensor | None
    leaf: Occluder
    layout: BatchLayout


def _occlude_batch(
    images: torch.Tensor,
    boxes: torch.Tensor | Sequence[Sequence[float]] | None,
    degree: object,
    kind: object,
    bank: str | os.PathLike[str] | None,
    generator: torch.Generator | None,
    out: torch.Tensor | None,
    region: object = None,
    aim: object = None,
    keypoints: object = None,
    joint_radius: object = None,
) -> BatchOcclusion:
    """:func:`occlude_batch` with autocast off.

    The steps, each drawing from ``generator`` in this order: the targets, each sample's kind,
    each kind's layouts, the aimed joints; one run of the controller sizes them all; then the
    fills.
    """
    out = _check_out(out, images)
    b, _, h, w = images.shape
    check_aim(aim, keypoints, joint_radius, region)
    aiming, near = _aim_near_joints(aim, keypoints, joint_radius, boxes, images)
    if near is not None:  # the degree is of the joints' neighbourhood
        region = near
    occluder = _check_supported(_as_kind(kind, bank))
    leaves = _leaves(occluder)
    clipped, masks, regions = _boxes_and_regions(boxes, region, images, region_counting(leaves))
    device = images.device
    generator = _check_generator(generator, device)
    if generator is None:  # each torch.distributed rank draws its own stream
        generator = rank_generator(device)
    slots = _people_slots(leaves)  # None without People
    targets = _targets(degree, b, device, generator)
    if aim is not None and aiming is None:  # checked on the boxes: without joint_radius
        aiming = BatchTargets.of(aim, check_keypoints(keypoints, b, device), clipped)  # type: ignore[arg-type]
    if b == 0:  # an empty batch passes through, as torchvision's transforms let it
        nobody = None if slots is None else BatchPeople.empty(0, *slots, h, w, device)
        return _empty_batch(images, clipped, targets, out, masks, nobody)
    area = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
    pixels = area if regions is None else regions.pixels  # what the degrees are of
    picks = _pick_kinds(leaves, b, generator, device)
    fills = None if regions is None else regions.pixels == area  # regions that are their boxes
    parts, joints = _draw_layouts(leaves, picks, clipped, generator, fills, aiming)
    layout, tolerance = _joint_layout(parts, clipped)
    sought = targets  # a sample with no neighbourhood of its joints is not occluded
    if joint_radius is not None:
        assert aiming is not None
        sought = torch.where(aiming.usable.any(1), targets, 0.0)
    if regions is None:
        solution = solve(layout, sought * pixels, tolerance, h, w)
    else:
        solution = solve(layout, sought * pixels, tolerance, h, w, region=regions)
    result = _paint(images, parts, solution, clipped, generator, out)
    _warn_misses(solution.counts, pixels, sought, tolerance, clipped, regions is not None)
    names = [leaf.name for leaf, _ in leaves]
    degrees = (solution.counts / pixels).float()
    if regions is not None:
        box_degrees = (counts_in_boxes(solution.masks, clipped) / area).float()
    if joint_radius is not None and masks is not None:  # no neighbourhood: an empty region
        assert aiming is not None
        masks = masks & aiming.usable.any(1)[:, None, None]
    return BatchOcclusion(
        images=result,
        masks=solution.masks,
        degrees=degrees,
        boxes=clipped.to(torch.int64),
        targets=targets.float(),
        kinds=tuple(names[i] for i in picks.tolist()),
        box_degrees=degrees if regions is None else box_degrees,
        regions=masks,
        aimed=_aimed_joints(joints, sought, b),  # type: ignore[arg-type]
        people=None if slots is None else _pasted(slots, parts, solution, sought, h, w),
    )


def _people_slots(leaves: list[tuple[Occluder, float]]) -> tuple[int, Skeleton] | None:
    """Return the result's people slots per sample and their skeleton, None without People.

    One slot per person the largest ``count`` of the People kinds allows, so the shape of
    :attr:`BatchOcclusion.people` does not depend on the draws.

    Raises
    ------
    ValueError
        If the People kinds' banks have different skeletons: one batch's keypoints follow one.
    """
    people = [leaf for leaf, _ in leaves if isinstance(leaf, People)]
    if not people:
        return None
    if len({p.skeleton for p in people}) > 1:
        names = dict.fromkeys(p.skeleton.name for p in people)
        raise ValueError(
            f"kind mixes People of different skeletons ({', '.join(names)}): the pasted "
            f"people of one batch have keypoints of one skeleton; occlude with each People in "
            f"a call of its own"
        )
    return max(p.count[1] for p in people), people[0].skeleton


def _pasted(
    slots: tuple[int, Skeleton],
    parts: list[_Part],
    solution: BatchSolution,
    sought: torch.Tensor,
    h: int,
    w: int,
) -> BatchPeople:
    """Return the people each People part pasted, in the batch's rows and ``slots``' slots."""
    b, device = sought.shape[0], sought.device
    out = None
    for part in parts:
        if not isinstance(part.leaf, People):
            continue
        index = part.index
        mine = solution if index is None else solution.select(index)
        active = (sought if index is None else sought[index]) > 0
        got = pasted_people(part.leaf, part.layout, mine, active, h, w)  # type: ignore[arg-type]
        n = got.valid.shape[1]
        if index is None and n == slots[0]:
            return got  # one People kind for the whole batch
        if out is None:
            out = BatchPeople.empty(b, *slots, h, w, device)
        rows = slice(None) if index is None else index
        for f in dataclasses.fields(BatchPeople):
            if f.name != "skeleton":
                getattr(out, f.name)[rows, :n] = getattr(got, f.name)
    return BatchPeople.empty(b, *slots, h, w, device) if out is None else out


def _aim_near_joints(
    aim: object, keypoints: object, joint_radius: object, boxes: object, images: torch.Tensor
) -> tuple[BatchTargets | None, torch.Tensor | None]:
    """With ``joint_radius``: the aim resolved on the boxes, and the joints' neighbourhoods.

    Otherwise (or for an empty batch) None, None: the aim is resolved once the boxes are
    checked.
    """
    if joint_radius is None:
        return None, None
    assert isinstance(aim, Aim)
    if boxes is None:
        raise TypeError(
            "boxes must be a (B, 4) tensor of x0, y0, x1, y1 per image with joint_radius=: "
            "the joints' neighbourhood is measured in units of each box's height"
        )
    b, _, h, w = images.shape
    kp = check_keypoints(keypoints, b, images.device)
    if b == 0:
        return None, None
    clipped = clip_boxes(boxes, images)
    aiming = BatchTargets.of(aim, kp, clipped)
    regions = joint_regions(aim, kp, clipped, aiming.usable, (h, w), float(joint_radius))  # type: ignore[arg-type]
    return aiming, regions


def _aimed_joints(
    joints: list[tuple[torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor]],
    targets: torch.Tensor,
    b: int,
) -> tuple[tuple[int, ...] | None, ...] | None:
    """Return each sample's aimed joints: those of its real shapes, None where not aimed.

    ``joints`` holds, per kind with aimed samples, its samples (None: all), their (S, N)
    joints, (S,) whether each was aimed and (S,) its number of shapes. None without any.
    """
    if not joints:
        return None
    out: list[tuple[int, ...] | None] = [None] * b
    occluded = (targets > 0).tolist()
    for index, picked, aimed, counts in joints:
        samples = range(b) if index is None else index.tolist()
        rows, on, n = picked.tolist(), aimed.tolist(), counts.tolist()
        for k, i in enumerate(samples):
            if on[k] and occluded[i]:
                out[i] = tuple(rows[k][: n[k]])
    return tuple(out)


def _boxes_and_regions(
    boxes: object, region: object, images: torch.Tensor, counting: str = "runs"
) -> tuple[torch.Tensor, torch.Tensor | None, BatchRegion | None]:
    """Return the clipped boxes (float64), the checked regions and their sums (None without).

    Without boxes, each region's bounding box. A batch of no images has no sums.
    ``counting``: the regions' form made first (:meth:`BatchRegion.of`).
    """
    b = images.shape[0]
    if boxes is None and region is None:
        raise TypeError(
            "boxes must be a (B, 4) tensor of x0, y0, x1, y1 per image; it may be None only "
            "with region= (the regions' bounding boxes are then used)"
        )
    if boxes is not None and b == 0 and not isinstance(boxes, torch.Tensor):
        if len(boxes) == 0:  # type: ignore[arg-type]
            boxes = torch.zeros((0, 4))  # an empty list of boxes has no shape to read
    clipped = None if boxes is None else clip_boxes(boxes, images)
    if region is None:
        assert clipped is not None
        return clipped, None, None
    masks = check_regions(region, images)
    if b == 0:
        empty = torch.zeros((0, 4), dtype=torch.float64, device=images.device)
        return (empty if clipped is None else clipped), masks, None
    sums = BatchRegion.of(masks, counting)
    sums.check(clipped)
    return (sums.bounding_boxes() if clipped is None else clipped), masks, sums


def _empty_batch(
    images: torch.Tensor,
    clipped: torch.Tensor,
    targets: torch.Tensor,
    out: torch.Tensor | None,
    regions: torch.Tensor | None = None,
    people: BatchPeople | None = None,
) -> BatchOcclusion:
    """Return the result for a batch of no images: a copy of them, and empty masks and degrees."""
    _, _, h, w = images.shape
    device = images.device
    result = like_input(images.clone(), images) if out is None else out.copy_(images)
    return BatchOcclusion(
        images=result,
        masks=torch.zeros((0, h, w), dtype=torch.bool, device=device),
        degrees=torch.zeros(0, dtype=torch.float32, device=device),
        boxes=clipped.to(torch.int64),
        targets=targets.float(),
        kinds=(),
        regions=regions,
        people=people,
    )


def _pick_kinds(
    leaves: list[tuple[Occluder, float]],
    b: int,
    generator: torch.Generator | None,
    device: torch.device,
) -> torch.Tensor:
    """Return (B,) int64: the leaf each sample is occluded with (drawn only for several)."""
    if len(leaves) == 1:
        return torch.zeros(b, dtype=torch.int64, device=device)
    probs = torch.tensor([p for _, p in leaves], dtype=torch.float64, device=device)
    cumulative = torch.cumsum(probs, 0) / probs.sum()
    u = torch.rand(b, generator=generator, device=device, dtype=torch.float64)
    return torch.searchsorted(cumulative, u, right=True).clamp(max=len(leaves) - 1)


def _draw_layouts(
    leaves: list[tuple[Occluder, float]],
    picks: torch.Tensor,
    clipped: torch.Tensor,
    generator: torch.Generator | None,
    fills: torch.Tensor | None = None,
    aiming: BatchTargets | None = None,
) -> tuple[list[_Part], list[tuple[torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor]]]:
    """Draw one layout per kind present, for its samples: one pass per kind, never per sample.

    A single part holds every sample (its ``index`` is None). ``fills`` (with regions): (B,)
    bool, True where a sample's region is all of its box; elsewhere
    :class:`~occluders.Rectangle`'s sides are rounded, not picked for their product (see
    :class:`~occluders.torch.batch_layouts.RectLayout`). With ``aiming``, each kind's draws
    are moved onto the joints (:meth:`BatchTargets.place
    <occluders.torch.batch_aim.BatchTargets.place>`) and built centred; the second value
    holds, per kind with aimed samples, its samples, their joints, which were aimed and their
    numbers of shapes.
    """
    drawn = []
    for k, (leaf, _) in enumerate(leaves):
        index = (picks == k).nonzero()[:, 0] if len(leaves) > 1 else None
        if index is not None and index.numel() == 0:
            continue
        sub = clipped if index is None else clipped[index]
        cls = _LAYOUTS[type(leaf)]
        drawn.append((index, leaf, cls, sub, *cls.draws(leaf, sub.shape[0], generator, sub.device)))
    # The joints are drawn after every kind's own numbers, so that a sample with no joint left
    # is laid out as without an aim.
    parts, joints = [], []
    for index, leaf, cls, sub, valid, u in drawn:
        centred: bool | torch.Tensor = False
        mine = None if aiming is None else aiming.select(index)
        if mine is not None and bool(mine.aimed.any()):
            names = type(leaf).DRAWS  # type: ignore[attr-defined]
            u, picked = mine.place(u, (names.index("x"), names.index("y")), sub, generator)
            centred = True if bool(mine.aimed.all()) else mine.aimed
            joints.append((index, picked, mine.aimed, valid.sum(1)))
        layout = cls.build(leaf, sub, valid, u, centred=centred)
        if fills is not None and isinstance(layout, RectLayout) and layout.exact is True:
            exact = fills if index is None else fills[index]
            if not bool(exact.all()):
                layout = dataclasses.replace(layout, exact=exact if bool(exact.any()) else False)
        parts.append(_Part(index, leaf, layout))
    if len(parts) == 1:  # one kind: it has every sample
        parts = [_Part(None, parts[0].leaf, parts[0].layout)]
    return parts, joints


def _joint_layout(
    parts: list[_Part], clipped: torch.Tensor
) -> tuple[BatchLayout | MixedLayout, float | torch.Tensor]:
    """Return what the controller sizes (the parts joined, under a mixture) and the tolerances."""
    if len(parts) == 1:
        return parts[0].layout, parts[0].leaf.tolerance
    joined = [(p.index, p.layout) for p in parts if p.index is not None]
    tolerance = torch.empty(clipped.shape[0], dtype=torch.float64, device=clipped.device)
    for p in parts:
        tolerance[p.index] = p.leaf.tolerance
    return MixedLayout.of(joined, clipped), tolerance


def _paint(
    images: torch.Tensor,
    parts: list[_Part],
    solution: BatchSolution,
    clipped: torch.Tensor,
    generator: torch.Generator | None,
    out: torch.Tensor | None,
    fill_of: Callable[..., torch.Tensor] | None = None,
) -> torch.Tensor:
    """Return the occluded batch: each geometric kind's fill under its masks, objects pasted.

    ``fill_of(part, images, boxes, generator, shapes)``, if given, paints a part's samples
    instead of :func:`~occluders.torch.batch_fills.fill_values` (a clip batch's fills).
    """
    h, w = images.shape[2:]
    fills, pasted = [], []
    for part in parts:
        index, leaf = part.index, part.leaf
        if index is None:
            src = images
        elif isinstance(leaf, Objects) or reads_pixels(leaf.parsed_fill):
            src = _take(images, index)  # these read the pixels
        else:  # the others only need the shape: no copy of the samples
            src = images[:1].expand(index.numel(), -1, -1, -1)
        mine = solution if index is None else solution.select(index)
        if isinstance(leaf, Objects):
            fills.append((index, torch.zeros_like(src[:, :, :1, :1])))
            pasted.append((index, _paste_objects(part.layout, mine, src, leaf.bgr)))
        else:
            boxes_of = clipped if index is None else clipped[index]
            shapes = functools.partial(_shape_labels, part.layout, mine, h, w)
            if fill_of is None:
                values = fill_values(leaf.parsed_fill, src, boxes_of, generator, shapes)
            else:
                values = fill_of(part, src, boxes_of, generator, shapes)
            fills.append((index, values))
    if len(pasted) == 1 and pasted[0][0] is None:  # objects alone: the paste is the result
        return like_input(pasted[0][1], images) if out is None else out.copy_(pasted[0][1])
    result = empty_like(images) if out is None else out
    _composite(images, solution.masks, _gather_fills(fills, images), result)
    for index, painted in pasted:
        _signed(result)[index] = _signed(painted)
    return result


__all__ = ["BatchOcclusion", "DegreeSpec", "clip_boxes", "occlude_batch"]
