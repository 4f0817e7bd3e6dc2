"""Batches of clips: :func:`~occluders.torch.occlude_batch` on ``(B, T, C, H, W)``.

What :class:`occluders.ClipOccluder` does for one numpy clip, done for a batch of clips where
they live (CPU or GPU): each clip's kind, shapes, fill and (for objects) segments are drawn
once, moved through its frames by the clip occluder's *motion* (:mod:`occluders.video`), and
every frame's common scale is solved so that the frame meets its own degree, all ``B * T``
frames in one run of the batched controller. The pieces that define a clip's occlusion are
the numpy clips' own: the motions' offsets (:func:`occluders.video.motion_offsets`), where the
shapes sit in each frame (:func:`~occluders.video.frame_centres`), the scale's units and its
bound between frames (:func:`~occluders.video.scale_units`,
:func:`~occluders.video.held_scales`); the layouts are the batched kinds' built ``centred``,
which ``tests/test_parity_aim.py`` pins to the numpy kinds' (``tests/test_parity_clips.py``
pins a clip's frames).

The fills follow :class:`~occluders.ClipOccluder`'s: a random colour (or each shape's) is drawn
once per clip, a noise pattern is drawn once and moves with the shapes, ``"mean"`` is the first
frame's, and ``"box_mean"`` and ``"blur"`` show each frame's own pixels.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torchvision import tv_tensors

from ..video import (
    ClipOccluder,
    ClipWarning,
    MotionDraws,
    Ramp,
    frame_centres,
    held_scales,
    motion_offsets,
    named_ramp,
    scale_units,
)
from .batch import (
    _LAYOUTS,
    BatchOcclusion,
    _aimed_joints,
    _as_kind,
    _boxes_and_regions,
    _check_generator,
    _check_out,
    _check_supported,
    _joint_layout,
    _leaves,
    _paint,
    _Part,
    _pick_kinds,
    _targets,
    _warn_misses,
    region_counting,
)
from .batch_aim import BatchTargets, check_aim, check_keypoints
from .batch_control import BatchSolution, rasterise, solve
from .batch_fills import clip_fill_values
from .batch_layouts import RectLayout
from .batch_memory import empty_like
from .batch_regions import counts_in_boxes
from .boxes import check_canvas, xyxy_boxes
from .ranks import rank_generator

_KP_MESSAGE = "keypoints must have shape (B, T, K, D) with D >= 2 (x, y first, in pixels)"


@dataclass(frozen=True, eq=False, kw_only=True)
class BatchClipOcclusion(BatchOcclusion):
    """The result of :func:`~occluders.torch.occlude_batch` on a batch of clips.

    A :class:`~occluders.torch.BatchOcclusion` whose every field has a frame axis ``T`` after
    the clip axis ``B``, with the clip's motion, scales and offsets besides.

    Attributes
    ----------
    images : torch.Tensor
        The occluded clips: a new ``(B, T, C, H, W)`` tensor of the input's dtype and device.
    masks : torch.Tensor
        ``(B, T, H, W)`` bool, True where a pixel is occluded.
    degrees : torch.Tensor
        ``(B, T)`` float32 achieved degree of each frame: the mean of its mask inside its box,
        or over its region when regions were given.
    boxes : torch.Tensor
        ``(B, T, 4)`` int64 clipped boxes ``x0, y0, x1, y1`` (exclusive ends) per frame.
    targets : torch.Tensor
        ``(B, T)`` float32 requested degrees (each clip's schedule).
    kinds : tuple of str
        Per clip, the kind that occluded it (the picked one, under a mixture), or ``"none"``
        where the clip occluder's ``p`` left it unoccluded.
    motion : str
        The motion the shapes moved with (:data:`occluders.video.MOTIONS`).
    scales : torch.Tensor
        ``(B, T)`` float64 common size of the shapes per frame, comparable between frames
        (:attr:`occluders.ClipOcclusion.scales`); NaN where nothing is occluded.
    offsets : torch.Tensor
        ``(B, T, 2)`` float64 displacement ``dx, dy`` of each clip's group of shapes, in
        pixels, from where one image's occlusion of its first box would place them
        (:attr:`occluders.ClipOcclusion.offsets`).
    box_degrees : torch.Tensor
        ``(B, T)`` float32 mean of each mask inside its box; equal to :attr:`degrees` without
        regions.
    regions : torch.Tensor or None
        The ``(B, T, H, W)`` bool regions the degrees were measured on, or None.
    aimed : tuple of (tuple of int or None)
        Per clip, with ``aim=``: the joint each shape started on (in the first frame), in the
        order the shapes were drawn (:attr:`occluders.ClipOcclusion.aimed`); None where the
        shapes were not aimed (no aim, no chosen joint labelled in the first frame's box, or
        the clip not occluded).
    """

    motion: str
    scales: torch.Tensor
    offsets: torch.Tensor

    def occluded(self, keypoints: torch.Tensor | np.ndarray) -> torch.Tensor:
        """Return, per clip, frame and keypoint, whether its frame's mask covers it.

        ``keypoints`` is ``(B, T, K, D)``, ``D >= 2``, ``x, y`` in pixels first, as
        :func:`occluders.keypoints_occluded` reads them: a keypoint lies in pixel
        ``(floor(x), floor(y))``; one outside the frame or with a non-finite coordinate is not
        covered. Returns a ``(B, T, K)`` bool tensor on the masks' device.
        """
        kp = torch.as_tensor(keypoints, dtype=torch.float64, device=self.masks.device)
        b, t, h, w = self.masks.shape
        if kp.ndim != 4 or tuple(kp.shape[:2]) != (b, t) or kp.shape[3] < 2:
            raise ValueError(f"{_KP_MESSAGE} for B, T = {b}, {t}; got {tuple(kp.shape)}")
        x, y = torch.floor(kp[..., 0]), torch.floor(kp[..., 1])
        inside = torch.isfinite(x) & torch.isfinite(y) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
        xi = torch.where(inside, x, 0.0).long()
        yi = torch.where(inside, y, 0.0).long()
        flat = self.masks.reshape(b * t, h * w)
        rows = (yi * w + xi).reshape(b * t, -1)
        return torch.gather(flat, 1, rows).reshape(xi.shape) & inside


def clip_occluder(kind: object, bank: str | os.PathLike[str] | None) -> ClipOccluder:
    """Return the clip occluder of ``kind``: itself, or a ``ClipOccluder`` of the kind it names."""
    if isinstance(kind, ClipOccluder):
        if bank is not None:
            raise ValueError(
                "kind is a ClipOccluder, whose occluder carries its own bank; bank= only builds "
                "kinds from names"
            )
        return kind
    return ClipOccluder(_as_kind(kind, bank))


def clip_targets(
    degree: object, b: int, t: int, device: torch.device, generator: torch.Generator | None
) -> torch.Tensor:
    """Return ``(B, T)`` float64 requested degrees of a clip batch's ``degree``.

    A number for every frame; a range ``(lo, hi)`` drawn once per clip; ``"ramp"`` or a
    :class:`~occluders.Ramp` (its peak drawn per clip); a ``(B,)`` tensor or array, one degree
    per clip; or ``(B, T)``, one per frame.
    """
    if isinstance(degree, str):
        degree = named_ramp(degree, "a (B,) or (B, T) tensor")
    if isinstance(degree, Ramp):
        lo, hi = degree.peak
        u = torch.rand(b, generator=generator, device=device, dtype=torch.float64)
        profile = torch.from_numpy(degree.profile(t)).to(device)
        return (lo + (hi - lo) * u)[:, None] * profile[None]
    if isinstance(degree, np.ndarray):
        if degree.dtype.kind not in "iuf":
            raise ValueError(f"degree as an array must hold real numbers; got dtype {degree.dtype}")
        degree = torch.from_numpy(degree)
    if isinstance(degree, torch.Tensor):
        if degree.dtype == torch.bool or degree.is_complex() or degree.ndim > 2 or (
            degree.ndim >= 1 and tuple(degree.shape) not in ((b,), (b, t))
        ):  # fmt: skip
            raise ValueError(
                f"degree as a tensor of a clip batch must be a scalar, (B,) = ({b},) one per "
                f"clip, or (B, T) = ({b}, {t}) one per frame, of real numbers; got shape "
                f"{tuple(degree.shape)} and dtype {degree.dtype}"
            )
        values = degree.detach().to(device=device, dtype=torch.float64)
        if not bool(((values >= 0) & (values <= 1)).all()):
            raise ValueError("degree values must be in [0, 1]")
        if values.ndim < 2:
            values = values.reshape(-1, 1) if values.ndim == 1 else values.reshape(1, 1)
        return values.expand(b, t).clone()
    per_clip = _targets(degree, b, device, generator)
    return per_clip[:, None].expand(b, t).clone()


def _flat(
    value: object, b: int, t: int, tail: tuple[int, ...], name: str, canvas: tuple[int, int]
) -> object:
    """Return ``value`` (B, T, *tail) as (B * T, *tail), or None; check the leading axes.

    Boxes may also be a list of ``BoundingBoxes``, one per clip (T rows, any format, on the
    images' ``canvas``).
    """
    if value is None:
        return None
    if (
        name == "boxes"
        and isinstance(value, list | tuple)
        and any(isinstance(v, tv_tensors.BoundingBoxes) for v in value)
    ):  # one BoundingBoxes per clip, each read in its own format
        if not all(isinstance(v, tv_tensors.BoundingBoxes) for v in value):
            raise TypeError(
                "boxes as a list of BoundingBoxes holds one BoundingBoxes (T rows) per clip; "
                "got a mix of BoundingBoxes and other values"
            )
        for v in value:
            check_canvas(v, canvas)
        value = torch.stack([xyxy_boxes(v) for v in value]) if len(value) else value
    if isinstance(value, tv_tensors.BoundingBoxes):
        raise ValueError(
            "boxes of a clip batch as torchvision BoundingBoxes: give a list of B of them, "
            "one per clip with T rows (a BoundingBoxes holds (N, 4) boxes, not (B, T, 4))"
        )
    if isinstance(value, torch.Tensor | np.ndarray):
        shape = tuple(value.shape)
    else:
        try:
            value = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a tensor or array of numbers; got {value!r}") from None
        shape = value.shape
    want = (b, t, *tail)
    if shape != want:
        what = "one box x0, y0, x1, y1 per frame" if name == "boxes" else "one region per frame"
        raise ValueError(
            f"{name} of a clip batch must have shape (B, T, "
            f"{', '.join(map(str, tail)) if name == 'boxes' else 'H, W'}) = {want}, {what}; "
            f"got {shape}"
        )
    return value.reshape(b * t, *tail)


def _frame_message(e: Exception, t: int) -> Exception:
    """``e`` with a frame index ``[i]`` of the flattened batch written as ``[clip, frame]``."""
    text = re.sub(r"\b(boxes|region)\[(\d+)\]", lambda m: f"{m[1]}[{int(m[2]) // t}, "
                  f"{int(m[2]) % t}]", str(e))  # fmt: skip
    return type(e)(text)


def occlude_clip_batch(
    images: torch.Tensor,
    boxes: object,
    degree: object,
    kind: object,
    bank: str | os.PathLike[str] | None,
    generator: torch.Generator | None,
    out: torch.Tensor | None,
    region: object,
    aim: object = None,
    keypoints: object = None,
) -> BatchClipOcclusion:
    """:func:`~occluders.torch.occlude_batch` on ``(B, T, C, H, W)`` clips, autocast off.

    The steps, each drawing from ``generator`` in this order: the targets, whether each clip is
    occluded (the clip occluder's ``p``), each clip's kind, each kind's numbers, the motions,
    the aimed joints; one run of the controller sizes every frame; then the fills.
    """
    b, t, c, h, w = images.shape
    owner = clip_occluder(kind, bank)
    leaves = _leaves(_check_supported(owner.occluder))
    out = _check_out(out, images)
    frames = images.reshape(b * t, c, h, w)
    try:
        flat_boxes = _flat(boxes, b, t, (4,), "boxes", (h, w))
        flat_region = _flat(region, b, t, (h, w), "region", (h, w))
        clipped, region_masks, regions = _boxes_and_regions(
            flat_boxes, flat_region, frames, region_counting(leaves)
        )
    except (TypeError, ValueError) as e:
        raise _frame_message(e, t) from None
    device = images.device
    check_aim(aim, keypoints, None, None)
    generator = _check_generator(generator, device)
    if generator is None:
        generator = rank_generator(device)
    aiming = None
    if aim is not None and b * t:  # resolved on each clip's first frame
        kp = _clip_keypoints(keypoints, b, t, device)
        aiming = BatchTargets.of(aim, kp, clipped.view(b, t, 4)[:, 0])  # type: ignore[arg-type]
    targets = clip_targets(degree, b, t, device, generator)
    result = empty_like(images) if out is None else out
    if b * t == 0:
        result.copy_(images)
        return _empty(result, clipped, targets, owner.motion, region_masks)
    occluded = torch.rand(b, generator=generator, device=device, dtype=torch.float64) < owner.p
    picks = _pick_kinds(leaves, b, generator, device)
    drawn = []
    for k, (leaf, _) in enumerate(leaves):
        index = (picks == k).nonzero()[:, 0]
        if index.numel():
            cls = _LAYOUTS[type(leaf)]
            drawn.append((index, leaf, cls, *cls.draws(leaf, index.numel(), generator, device)))
    u_motion = torch.rand((b, MotionDraws.width(t)), generator=generator, device=device,
                          dtype=torch.float64)  # fmt: skip
    boxes_bt = clipped.reshape(b, t, 4).cpu().numpy()
    draws = MotionDraws.of_uniforms(u_motion.cpu().numpy(), owner.speed, t)
    offsets = motion_offsets(owner.motion, boxes_bt, draws, owner.jitter)  # (B, T, 2)
    parts, joints = [], []
    for d in drawn:
        if aiming is not None:  # each shape starts on a joint of its clip's first frame
            index, leaf, cls, valid, u = d
            mine = aiming.select(index)
            names = type(leaf).DRAWS  # type: ignore[attr-defined]
            first = clipped.view(b, t, 4)[index, 0]
            u, picked = mine.place(u, (names.index("x"), names.index("y")), first, generator)
            joints.append((index, picked, mine.aimed, valid.sum(1)))
            d = (index, leaf, cls, valid, u)
        parts.append(_clip_part(d, clipped, boxes_bt, offsets, t))
    if len(parts) == 1:
        parts = [_Part(None, parts[0].leaf, parts[0].layout)]
    layout, tolerance = _joint_layout(parts, clipped)
    sought = torch.where(occluded[:, None], targets, 0.0).reshape(-1)
    area = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
    pixels = area if regions is None else regions.pixels
    units = torch.ones(b * t, dtype=torch.float64, device=device)
    for part in parts:
        u = torch.from_numpy(scale_units(part.leaf, boxes_bt.reshape(-1, 4))).to(device)
        units = u if part.index is None else units.index_copy(0, part.index, u[part.index])
    solution = _size(owner, layout, tolerance, sought, pixels, units, regions, b, t, h, w)
    drawn_at = solution.scale.to(torch.float64) * units
    on = sought > 0 if owner.size == "solve" else (sought.reshape(b, t)[:, :1] > 0).expand(b, t)
    scales = torch.where(on.reshape(-1), drawn_at, torch.nan)
    held = torch.zeros(b * t, dtype=torch.bool, device=device)
    if owner.size == "solve":
        solution, scales, held = _hold(owner, layout, solution, scales, units, regions, b, t)
    try:  # painted in place where the frames of the result are a view of it
        into: torch.Tensor | None = result.view(b * t, c, h, w)
    except RuntimeError:  # an ``out`` whose clip and frame axes do not merge
        into = None
    painted = _paint(frames, parts, solution, clipped, generator, into,
                     fill_of=_clip_fills(offsets, t))  # fmt: skip
    if into is None:
        result.copy_(painted.reshape(b, t, c, h, w))
    counts = solution.counts
    _warn_frame_misses(owner, solution, pixels, sought, tolerance, clipped, regions, held, b, t)
    degrees = (counts / pixels).float()
    box_degrees = degrees
    if regions is not None:
        box_degrees = (counts_in_boxes(solution.masks, clipped) / area).float()
    names = [leaf.name for leaf, _ in leaves]
    pairs = zip(picks.tolist(), occluded.tolist(), strict=True)
    kinds = tuple(names[i] if on else "none" for i, on in pairs)
    return BatchClipOcclusion(
        images=result,
        masks=solution.masks.view(b, t, h, w),
        degrees=degrees.view(b, t),
        boxes=clipped.to(torch.int64).view(b, t, 4),
        targets=targets.float(),
        kinds=kinds,
        motion=owner.motion,
        scales=scales.view(b, t),
        offsets=torch.from_numpy(offsets).to(device),
        box_degrees=box_degrees.view(b, t),
        regions=None if region_masks is None else region_masks.view(b, t, h, w),
        aimed=_aimed_joints(joints, torch.where(occluded, targets.amax(1), 0.0), b),  # type: ignore[arg-type]
    )


def _clip_keypoints(keypoints: object, b: int, t: int, device: torch.device) -> torch.Tensor:
    """Return the first frame's ``(B, K, D)`` of ``(B, T, K, D)`` clip keypoints, checked."""
    shape = tuple(getattr(keypoints, "shape", np.shape(np.asarray(keypoints, dtype=object))))
    if len(shape) != 4 or shape[:2] != (b, t) or shape[3] < 2:
        raise ValueError(
            f"keypoints of a clip batch must have shape (B, T, K, 2) or (B, T, K, 3) = ({b}, "
            f"{t}, K, D): x, y[, visibility] in pixels per frame; got {shape}"
        )
    first = keypoints[:, 0] if isinstance(keypoints, torch.Tensor | np.ndarray) else [
        clip[0] for clip in keypoints  # type: ignore[attr-defined]
    ]  # fmt: skip
    return check_keypoints(first, b, device)


def _clip_part(
    drawn: tuple[Any, ...], clipped: torch.Tensor, boxes_bt: np.ndarray, offsets: np.ndarray, t: int
) -> _Part:
    """One kind's frames: its clips' numbers repeated per frame, each frame's centres set."""
    index, leaf, cls, valid, u = drawn
    device = u.device
    names = type(leaf).DRAWS
    columns = [names.index("x"), names.index("y")]
    mine = index.cpu().numpy()
    first = boxes_bt[mine, 0]  # (S, 4)
    size = first[:, 2:] - first[:, :2]
    # Frame 0's centres in pixels, as one image's occlusion of the first box places them.
    starts = first[:, None, :2] + u[..., columns].cpu().numpy() * size[:, None, :]
    _, fractions = frame_centres(starts, offsets[mine], boxes_bt[mine])
    frames_of = (index[:, None] * t + torch.arange(t, device=device)[None]).reshape(-1)
    u_frames = u.repeat_interleave(t, 0)
    u_frames[..., columns] = torch.from_numpy(fractions.reshape(-1, *fractions.shape[2:])).to(
        device, u.dtype
    )
    layout = cls.build(leaf, clipped[frames_of], valid.repeat_interleave(t, 0), u_frames,
                       centred=True)  # fmt: skip
    if isinstance(layout, RectLayout) and layout.exact is not False:
        # Sides rounded, not chosen for their product: the aspect is kept from frame to
        # frame, as ClipOccluder keeps it (the top-up makes each count exact instead).
        layout = dataclasses.replace(layout, exact=False)
    return _Part(frames_of, leaf, layout)


def _size(
    owner: ClipOccluder,
    layout: object,
    tolerance: float | torch.Tensor,
    sought: torch.Tensor,
    pixels: torch.Tensor,
    units: torch.Tensor,
    regions: object,
    b: int,
    t: int,
    h: int,
    w: int,
) -> BatchSolution:
    """Solve every frame's scale (``size="solve"``) or the first frame's only (``"fixed"``)."""
    if owner.size == "solve":
        return solve(layout, sought * pixels, tolerance, h, w, region=regions)  # type: ignore[arg-type]
    first = torch.arange(b, device=sought.device) * t
    tol = tolerance[first] if isinstance(tolerance, torch.Tensor) else tolerance
    sub_region = None if regions is None else regions.select(first)  # type: ignore[attr-defined]
    start = solve(layout.select(first), sought[first] * pixels[first], tol, h, w,  # type: ignore[attr-defined]
                  region=sub_region)  # fmt: skip
    # The shapes keep their size in pixels: the first frame's, in every frame's own units.
    size = start.scale.to(torch.float64) * units[first]
    scale = (size.repeat_interleave(t) / units).float()
    masks = rasterise(layout, scale, h, w)  # type: ignore[arg-type]
    masks[first] = start.masks
    tuned = torch.zeros(b * t, dtype=torch.bool, device=sought.device)
    tuned[first] = start.tuned
    scale_hi = scale.clone()
    scale_hi[first] = start.scale_hi
    scale[first] = start.scale
    counts = _counts(masks, layout.boxes, regions)  # type: ignore[attr-defined]
    return BatchSolution(masks, counts, scale, scale_hi, tuned)


def _warn_frame_misses(
    owner: ClipOccluder,
    solution: BatchSolution,
    pixels: torch.Tensor,
    sought: torch.Tensor,
    tolerance: float | torch.Tensor,
    clipped: torch.Tensor,
    regions: object,
    held: torch.Tensor,
    b: int,
    t: int,
) -> None:
    """Warn of the solved frames that missed their degree (not those whose scale was held)."""
    if owner.size == "solve" and not bool(held.any()):  # every frame solved: no selection
        _warn_misses(solution.counts, pixels, sought, tolerance, clipped, regions is not None,
                     name=lambda i: f"clip {i // t}, frame {i % t}")  # fmt: skip
        return
    if owner.size == "fixed":
        solved = torch.arange(b, device=sought.device) * t
    else:  # a frame whose scale was held to the bound was drawn at that scale, not solved
        solved = (~held).nonzero()[:, 0]
    tol = tolerance[solved] if isinstance(tolerance, torch.Tensor) else tolerance
    frames = solved.tolist()
    _warn_misses(
        solution.counts[solved], pixels[solved], sought[solved], tol, clipped[solved],
        regions is not None, name=lambda i: f"clip {frames[i] // t}, frame {frames[i] % t}",
    )  # fmt: skip


def _counts(masks: torch.Tensor, boxes: torch.Tensor, regions: object) -> torch.Tensor:
    """(N,) float64 pixels of each mask the degree counts: in its box, or in its region."""
    if regions is None:
        return counts_in_boxes(masks, boxes).to(torch.float64)
    return counts_in_boxes(masks & regions.of_samples(), boxes).to(torch.float64)  # type: ignore[attr-defined]


def _hold(
    owner: ClipOccluder,
    layout: object,
    solution: BatchSolution,
    scales: torch.Tensor,
    units: torch.Tensor,
    regions: object,
    b: int,
    t: int,
) -> tuple[BatchSolution, torch.Tensor, torch.Tensor]:
    """Check each clip's scale steps against the bound: warn, or redraw the held frames.

    Returns the solution and scales, with the held frames redrawn, and (B * T,) bool where a
    frame's scale was held.
    """
    device = scales.device
    held_at = torch.zeros(b * t, dtype=torch.bool, device=device)
    bound = 1.0 + owner.max_scale_step
    clamp = owner.on_jump == "clamp"
    held, jumped = held_scales(scales.view(b, t).cpu().numpy(), bound, clamp)
    if not jumped.any():
        return solution, scales, held_at
    where = np.flatnonzero(jumped.reshape(-1))
    if owner.on_jump == "warn":
        shown = ", ".join(f"[{i // t}, {i % t}]" for i in where[:8].tolist())
        more = ", ..." if len(where) > 8 else ""
        warnings.warn(
            ClipWarning(
                f"the shapes' scale changed by more than a factor {bound:g} (max_scale_step="
                f"{owner.max_scale_step:g}) into the (clip, frame)s {shown}{more}: the degree "
                f"schedule or the person box jumps there; smooth it, raise max_scale_step, or "
                f"pass a ClipOccluder with on_jump='clamp' to hold the scale (the degree then "
                f"falls out)"
            ),
            stacklevel=5,
        )
    if not clamp:
        return solution, scales, held_at
    index = torch.from_numpy(where).to(device)
    new = torch.from_numpy(held.reshape(-1)).to(device)
    held_at[index] = True
    scale = (new[index] / units[index]).float()
    h, w = solution.masks.shape[1:]
    sub = layout.select(index)  # type: ignore[attr-defined]
    masks, counts = solution.masks.clone(), solution.counts.clone()
    masks[index] = rasterise(sub, scale, h, w)
    sub_region = None if regions is None else regions.select(index)  # type: ignore[attr-defined]
    counts[index] = _counts(masks[index], sub.boxes, sub_region)
    drawn, drawn_hi = solution.scale.clone(), solution.scale_hi.clone()
    tuned = solution.tuned.clone()
    drawn[index], drawn_hi[index], tuned[index] = scale, scale, False
    scales = scales.clone()
    scales[index] = new[index]
    return BatchSolution(masks, counts, drawn, drawn_hi, tuned), scales, held_at


def _clip_fills(offsets: np.ndarray, t: int) -> Callable[..., torch.Tensor]:
    """Return the painter of each part's frames, each clip's fill drawn once.

    (See :func:`~occluders.torch.batch_fills.clip_fill_values`.)
    """
    shifts = torch.from_numpy(np.rint(offsets).astype(np.int64))  # (B, T, 2)

    def fill_of(
        part: _Part,
        src: torch.Tensor,
        boxes: torch.Tensor,
        generator: torch.Generator | None,
        shapes: Callable[[], torch.Tensor],
    ) -> torch.Tensor:
        clips = slice(None) if part.index is None else part.index[::t].cpu() // t
        return clip_fill_values(
            part.leaf.parsed_fill, src, boxes, generator, shapes, t, shifts[clips]
        )

    return fill_of


def _empty(
    result: torch.Tensor,
    clipped: torch.Tensor,
    targets: torch.Tensor,
    motion: str,
    regions: torch.Tensor | None,
) -> BatchClipOcclusion:
    b, t, _, h, w = result.shape
    device = result.device
    return BatchClipOcclusion(
        images=result,
        masks=torch.zeros((b, t, h, w), dtype=torch.bool, device=device),
        degrees=torch.zeros((b, t), dtype=torch.float32, device=device),
        boxes=clipped.to(torch.int64).reshape(b, t, 4),
        targets=targets.float(),
        kinds=("none",) * b,
        motion=motion,
        scales=torch.full((b, t), torch.nan, dtype=torch.float64, device=device),
        offsets=torch.zeros((b, t, 2), dtype=torch.float64, device=device),
        box_degrees=torch.zeros((b, t), dtype=torch.float32, device=device),
        regions=None if regions is None else regions.reshape(b, t, h, w),
    )


__all__ = ["BatchClipOcclusion"]
