"""Occluding video clips: occluders that move coherently through a clip, exact in every frame.

A clip's occlusion is drawn once, as one image's is (the kind's ``draws``: how many shapes,
their relative sizes, aspects, angles, segments and flips, and the fill), and then moved: each
frame places the same shapes at their positions for that frame (a *motion*, below) and the
shared controller (:func:`occluders.core.control.solve`) solves only their common scale, so
that the frame's degree is exact. Nothing else is drawn again, so nothing flickers.

**Motions.** Positions are of each shape's centre (a segment's anchor), in image pixels.

* ``"static"``: fixed in the scene: the shapes do not move, whatever the person does;
* ``"drift"``: the shapes are carried along with the person's box and drift over it in a
  straight line, at a speed drawn per clip in ``speed`` (pixels per frame) and a direction
  drawn uniformly, reflected at the box's edges;
* ``"enter"``: they come in from one edge of the box (drawn uniformly among the four), at a
  speed drawn in ``speed``, and stop where one image's occlusion would put them;
* ``"pass"``: they come in from one edge and cross the box to the opposite edge, where they
  stop;
* ``"follow"``: they follow the person's box, with a jitter: a random walk of steps drawn in
  ``speed``, at most ``jitter`` of the box's smaller side from where they started.

Whatever the motion, a shape's centre stays in the frame's box (it is clipped to it): the
degree is of the box, so the shapes stay where they can cover it.

**Guarantees** (``tests/test_video.py``), between consecutive frames:

* each shape's centre moves at most ``speed[1]`` pixels relative to the person's box (for
  ``"static"``: not at all relative to the image), hence at most ``speed[1]`` plus the largest
  move of the box's edges in the image; the whole group moves by one displacement
  (:attr:`ClipOcclusion.offsets`), each shape then clipped to the box;
* the shapes keep their relative sizes, aspects and angles exactly, and the kind's
  segments and flips; only the common scale changes (a rectangle's sides are rounded to
  pixels, and a side as long as the box's gives up the aspect to keep the area);
* the common scale changes by at most ``max_scale_step`` (a factor ``1 + max_scale_step``
  up or down) or the clip warns (:class:`ClipWarning`), or, with ``on_jump="clamp"``, is held to
  it;
* the fill is drawn once per clip: a random colour stays that colour, a noise pattern moves
  with the shapes (``"blur"`` shows each frame's own scene; ``"box_mean"`` each frame's box).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from .core.aim import CENTRE_COLUMNS, Aim, Targets, targets
from .core.control import Solution, solve
from .core.fill import Constant, Fill, FillArea, GaussianNoise, composite
from .core.layout import Layout
from .core.occluder import Occluder, Occluding, shape_indices
from .core.occlusion import (
    Box,
    Occlusion,
    as_generator,
    box_area,
    check_fraction,
    check_image,
    check_region,
    clip_box,
    covered_pixels,
    keypoints_occluded,
    region_box,
)
from .core.policy import Mixture, _as_occluder
from .kinds.geometric import Bars, Circles, Rectangle, Rectangles
from .kinds.objects import Objects

__all__ = [
    "MAX_SPEED", "MOTIONS", "SIZES", "ClipOccluder", "ClipOcclusion", "ClipWarning", "Ramp",
    "occlude_clip",
]  # fmt: skip

MOTIONS = ("static", "drift", "enter", "pass", "follow")
"""The motions of :class:`ClipOccluder`, described in :mod:`occluders.video`."""

SIZES = ("solve", "fixed")
"""How a clip's shapes are sized: their scale solved in every frame, or on the first only."""

MAX_SPEED = 1000.0
"""The largest speed accepted, in pixels per frame."""

_BELOW_ONE = math.nextafter(1.0, 0.0)
_SIDES = ((-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))  # left, right, top, bottom
_MAX_FILL_CANVAS = 4  # a moving fill canvas of more than this many images is painted per frame


class ClipWarning(UserWarning):
    """A clip's common scale changes between consecutive frames by more than its bound.

    Issued by :class:`ClipOccluder` (``on_jump="warn"``, the default) when the scale that meets
    a frame's degree is more than ``1 + max_scale_step`` times the previous frame's, or less
    than its ``1 / (1 + max_scale_step)``: the shapes would visibly jump in size. Typical
    causes: a degree schedule that jumps, or a person box whose size jumps. The degrees are
    still met; ``on_jump="clamp"`` holds the scale to the bound instead (the degree then falls
    where it falls and is reported).
    """


def _check_speed(speed: object) -> tuple[float, float]:
    values = (speed, speed) if isinstance(speed, numbers.Real) else speed
    if (
        isinstance(speed, bool)
        or not isinstance(values, Sequence | np.ndarray)
        or isinstance(values, str)
        or len(values) != 2
        or not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values)
    ):
        raise TypeError(
            f"speed must be a number or a range (lo, hi) of pixels per frame; got {speed!r}"
        )
    lo, hi = float(values[0]), float(values[1])
    if not (0.0 <= lo <= hi <= MAX_SPEED):
        raise ValueError(
            f"speed must be a range (lo, hi) of pixels per frame with 0 <= lo <= hi <= "
            f"{MAX_SPEED:g}; got {speed!r}"
        )
    return lo, hi


def _check_positive(value: object, name: str, top: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number; got {value!r}")
    v = float(value)
    if not (0.0 < v <= top):
        raise ValueError(f"{name} must be in (0, {top:g}]; got {value!r}")
    return v


def _choice(value: object, name: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


class Ramp:
    """A degree schedule that rises, holds and falls: an occluder coming and going.

    The degree rises from ``floor * peak`` to ``peak`` over the first ``rise`` of the clip,
    holds, and falls back over the last ``fall``. It rises and falls geometrically (by one
    factor per frame), so the shapes grow and shrink evenly.

    Parameters
    ----------
    peak : float or (float, float)
        The degree held in the middle, in (0, 1], or a range drawn uniformly per clip.
        Default (0.2, 0.6).
    floor : float
        The first and last frames' degree, as a fraction of ``peak``, in (0, 1]. Default 0.5.
    rise, fall : float
        Fractions of the clip's frames spent rising and falling, each in [0, 1], together at
        most 1. Default 0.25 each.
    """

    def __init__(
        self,
        peak: float | Sequence[float] = (0.2, 0.6),
        floor: float = 0.5,
        rise: float = 0.25,
        fall: float = 0.25,
    ) -> None:
        if isinstance(peak, numbers.Real) and not isinstance(peak, bool):
            lo = hi = check_fraction(float(peak), "peak")
        elif isinstance(peak, Sequence) and not isinstance(peak, str) and len(peak) == 2:
            lo, hi = check_fraction(peak[0], "peak[0]"), check_fraction(peak[1], "peak[1]")
        else:
            raise TypeError(f"peak must be a degree or a range (lo, hi); got {peak!r}")
        if not 0 < lo <= hi:
            raise ValueError(f"peak must be positive with lo <= hi; got {peak!r}")
        self.peak = (lo, hi)
        self.floor = _check_positive(floor, "floor", 1.0)
        self.rise, self.fall = check_fraction(rise, "rise"), check_fraction(fall, "fall")
        if self.rise + self.fall > 1.0:
            raise ValueError(f"rise + fall must be at most 1; got {rise!r} + {fall!r}")

    def __call__(self, frames: int, rng: np.random.Generator) -> np.ndarray:
        """Return the ``(frames,)`` degrees of one clip (its peak drawn from ``rng``)."""
        lo, hi = self.peak
        peak = lo if lo == hi else float(rng.uniform(lo, hi))
        return peak * self.profile(frames)

    def profile(self, frames: int) -> np.ndarray:
        """Return the ``(frames,)`` degrees of a clip of peak 1: ``floor`` at the ends, 1 held."""
        t = np.arange(frames, dtype=np.float64)
        last = max(frames - 1, 1)
        up = np.clip(t / max(self.rise * last, 1e-12), 0.0, 1.0) if self.rise else np.ones(frames)
        down = (
            np.clip((last - t) / max(self.fall * last, 1e-12), 0.0, 1.0)
            if self.fall
            else np.ones(frames)
        )
        level = np.minimum(up, down)  # 0 at the ends, 1 while holding
        return self.floor ** (1.0 - level)

    def __repr__(self) -> str:
        return f"Ramp(peak={self.peak}, floor={self.floor}, rise={self.rise}, fall={self.fall})"


ClipDegree = float | Sequence[float] | str | Ramp | np.ndarray
"""A clip's degree: a number, a range ``(lo, hi)`` drawn once per clip, ``"ramp"`` (a
:class:`Ramp` with its defaults), a :class:`Ramp`, or a ``(T,)`` array of one degree per frame."""


def named_ramp(degree: str, others: str = "a (T,) array") -> Ramp:
    """Return the :class:`Ramp` a degree's name means: ``"ramp"``, the default one.

    Raises
    ------
    ValueError
        For any other name (the message lists the degrees besides, ending in ``others``).
    """
    if degree != "ramp":
        raise ValueError(
            f"degree as a name must be 'ramp'; got {degree!r} (or pass a number, a range "
            f"(lo, hi), a Ramp or {others})"
        )
    return Ramp()


def _schedule(degree: object, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Return the ``(frames,)`` requested degrees of ``degree`` (see :data:`ClipDegree`)."""
    if isinstance(degree, str):
        degree = named_ramp(degree)
    if isinstance(degree, Ramp):
        return degree(frames, rng)
    if isinstance(degree, np.ndarray):
        if degree.shape != (frames,) or not np.issubdtype(degree.dtype, np.number):
            raise ValueError(
                f"degree as an array holds one degree per frame: shape ({frames},); got an "
                f"array of shape {degree.shape} and dtype {degree.dtype}"
            )
        values = degree.astype(np.float64)
        if not (np.isfinite(values).all() and (values >= 0).all() and (values <= 1).all()):
            raise ValueError("degree as an array must hold degrees in [0, 1]")
        return values
    if isinstance(degree, numbers.Real) and not isinstance(degree, bool):
        return np.full(frames, check_fraction(float(degree), "degree"))
    if isinstance(degree, Sequence) and not isinstance(degree, str):
        if len(degree) != 2:
            raise ValueError(
                f"degree as a list or tuple is a range (lo, hi) drawn once per clip; got "
                f"{len(degree)} values (for one degree per frame pass a numpy array)"
            )
        lo, hi = check_fraction(degree[0], "degree[0]"), check_fraction(degree[1], "degree[1]")
        if lo > hi:
            raise ValueError(f"degree range must have lo <= hi; got {tuple(degree)!r}")
        return np.full(frames, lo if lo == hi else float(rng.uniform(lo, hi)))
    raise TypeError(
        f"degree must be a number, a range (lo, hi), 'ramp', a Ramp or a (T,) array; got {degree!r}"
    )


def check_clip_degree(degree: object) -> ClipDegree:
    """Return ``degree`` if it is a :data:`ClipDegree` (an array's length is the clip's).

    Raises
    ------
    TypeError, ValueError
        Naming ``degree``, as :meth:`ClipOccluder.__call__` would.
    """
    frames = len(degree) if isinstance(degree, np.ndarray) and degree.ndim == 1 else 1
    _schedule(degree, frames, np.random.default_rng(0))
    return degree  # type: ignore[return-value]


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class ClipOcclusion:
    """The result of occluding one clip: per frame, what :class:`~occluders.Occlusion` holds.

    Attributes
    ----------
    images : numpy.ndarray
        The occluded clip, ``(T, H, W[, C])``, the input's shape and dtype (a new array).
    masks : numpy.ndarray
        Bool ``(T, H, W)``, True where a pixel is occluded.
    degrees : numpy.ndarray
        ``(T,)`` achieved degrees: of each frame's box, or of its region when regions were
        given.
    requested : numpy.ndarray
        ``(T,)`` requested degrees (the schedule).
    boxes : numpy.ndarray
        ``(T, 4)`` int clipped person boxes ``(x0, y0, x1, y1)``, exclusive ends.
    kind : str
        The kind that occluded the clip (one per clip, picked by a Mixture), or ``"none"``.
    motion : str
        The motion (:data:`MOTIONS`).
    scales : numpy.ndarray
        ``(T,)`` the shapes' common size factor per frame, comparable between frames (the
        controller's scale, times the kind's unit for the frame's box: a circle's or a
        segment's size is relative to the box's, a rectangle's or a bar's is in pixels); NaN
        where nothing is occluded.
    offsets : numpy.ndarray
        ``(T, 2)`` the group's displacement ``(dx, dy)`` in image pixels from where one
        image's occlusion of the first box would place the shapes (``"enter"`` and ``"pass"``
        start at an edge), before each shape is clipped to the frame's box.
    centres : numpy.ndarray
        ``(T, n, 2)`` each shape's centre (a segment's anchor) ``x, y`` in image pixels.
    layouts : tuple of Layout
        The shapes of each frame, drawn at the frame's scale (empty when nothing was occluded).
    box_degrees : numpy.ndarray
        ``(T,)`` the fraction of each frame's box that is occluded (equal to :attr:`degrees`
        without regions).
    aimed : tuple of int or None
        With ``aim=``: each shape's joint (a row of the keypoints), on whose position in the
        first frame the shape started. None without an aim, or where no chosen joint was
        labelled inside the first frame's box (the shapes were then placed as without one).
    """

    images: np.ndarray
    masks: np.ndarray
    degrees: np.ndarray
    requested: np.ndarray
    boxes: np.ndarray
    kind: str
    motion: str
    scales: np.ndarray
    offsets: np.ndarray
    centres: np.ndarray
    layouts: tuple[Layout, ...]
    box_degrees: np.ndarray
    aimed: tuple[int, ...] | None = None

    def __len__(self) -> int:
        return len(self.images)

    def frame(self, t: int) -> Occlusion:
        """Return frame ``t`` as an :class:`~occluders.Occlusion` (views of this result's data)."""
        box = tuple(int(v) for v in self.boxes[t])
        return Occlusion(
            self.images[t], self.masks[t], float(self.degrees[t]), box,  # type: ignore[arg-type]
            float(self.requested[t]), self.kind, box_degree=float(self.box_degrees[t]),
        )  # fmt: skip

    def occluded(self, keypoints: np.ndarray | Sequence[Any]) -> np.ndarray:
        """Return, per frame and keypoint, whether the frame's mask covers it: bool ``(T, K)``.

        ``keypoints`` is ``(T, K, D)``, ``D >= 2``: ``x, y`` in pixels first (see
        :func:`~occluders.keypoints_occluded` for the conventions).
        """
        kp = np.asarray(keypoints, dtype=np.float64)
        if kp.ndim != 3 or kp.shape[0] != len(self) or kp.shape[2] < 2:
            raise ValueError(
                f"keypoints must have shape (T, K, D) with T = {len(self)} frames and D >= 2; "
                f"got {kp.shape}"
            )
        return keypoints_occluded(self.masks, kp)

    def lowered(
        self, keypoints: np.ndarray | Sequence[Any], occluded_value: float | None = None
    ) -> np.ndarray:
        """Return a copy of ``(T, K, 3)`` keypoints whose covered visibilities are lowered.

        A covered keypoint's visibility ``v`` becomes ``min(v, occluded_value)``, COCO's 1
        ("labelled, not visible") by default, as the adapters lower it: a value only ever
        decreases and an unlabelled 0 stays 0. ``keypoints`` is not modified.
        """
        from .adapters import lower_visibility

        kp = np.asarray(keypoints)
        if kp.ndim != 3 or kp.shape[2] < 3:
            raise ValueError(
                f"keypoints must have shape (T, K, 3+) with a visibility column; got {kp.shape}"
            )
        out = np.array(kp, copy=True)
        out[..., 2] = lower_visibility(kp[..., 2], self.occluded(kp), occluded_value, "v")
        return out

    def __repr__(self) -> str:
        return (
            f"ClipOcclusion(kind={self.kind!r}, motion={self.motion!r}, frames={len(self)}, "
            f"degrees=[{self.degrees.min():.4f}, {self.degrees.max():.4f}], "
            f"images=<{self.images.dtype} {tuple(self.images.shape)}>)"
        )


def _check_clip(clip: object) -> np.ndarray:
    if not isinstance(clip, np.ndarray):
        raise TypeError(f"clip must be a numpy array (T, H, W[, C]); got {type(clip).__name__}")
    if clip.ndim not in (3, 4) or clip.shape[0] < 1:
        raise ValueError(
            f"clip must have shape (T, H, W) or (T, H, W, C) with T >= 1 frames; got {clip.shape}"
        )
    try:
        check_image(clip[0])
    except (TypeError, ValueError) as e:
        raise type(e)(f"clip: each frame must be an image: {e}") from None
    return clip


def _check_boxes(boxes: object, clip: np.ndarray, regions: np.ndarray | None) -> list[Box]:
    frames, shape = clip.shape[0], clip.shape[1:3]
    if boxes is None:
        if regions is not None:
            return [region_box(check_region(r, shape)[0]) for r in regions]
        return [(0, 0, shape[1], shape[0])] * frames
    arr = np.asarray(boxes)
    if arr.ndim != 2 or arr.shape[1] != 4 or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(
            f"boxes must be a (T, 4) array of (x0, y0, x1, y1) per frame; got shape {arr.shape}"
        )
    if arr.shape[0] != frames:
        raise ValueError(
            f"boxes must hold one box per frame of the clip: {frames}; got {arr.shape[0]}"
        )
    out = []
    for t, box in enumerate(arr.tolist()):
        try:
            out.append(clip_box(box, shape))
        except (TypeError, ValueError) as e:
            raise type(e)(f"boxes[{t}]: {e}") from None
    return out


def _check_regions(regions: object, clip: np.ndarray) -> np.ndarray | None:
    if regions is None:
        return None
    if not isinstance(regions, np.ndarray):
        raise TypeError(
            f"region must be a numpy array (T, H, W) of bool; got {type(regions).__name__}"
        )
    if regions.shape != clip.shape[:3]:
        raise ValueError(
            f"region must have the clip's (T, H, W) = {clip.shape[:3]}; got {regions.shape}"
        )
    return regions


class _ClipFill(Fill):
    """A fill painted once per clip over a canvas that moves with the shapes.

    Frame ``t`` shows the canvas displaced by the group's offset, so a noise pattern travels
    with the occluder instead of being drawn again.
    """

    def __init__(self, canvas: np.ndarray, margin: tuple[int, int]) -> None:
        self.spec = "clip"
        self.canvas, self.margin = canvas, margin
        self.offset = (0, 0)

    def paint(self, image: np.ndarray, area: FillArea, rng: np.random.Generator) -> np.ndarray:
        x0, y0, x1, y1 = area.extent
        mx, my = self.margin
        ox, oy = self.offset
        return self.canvas[y0 - oy + my : y1 - oy + my, x0 - ox + mx : x1 - ox + mx]


@dataclasses.dataclass(frozen=True)
class MotionDraws:
    """The random numbers of ``B`` clips' motions, as :func:`motion_offsets` reads them.

    Each field is a numpy array, one row per clip: ``speed`` (B,) pixels per frame
    (``"drift"``, ``"enter"``, ``"pass"``), ``angle`` (B,) radians (``"drift"``'s direction),
    ``side`` (B,) int index into the box's edges left, right, top, bottom (``"enter"``,
    ``"pass"``), ``across`` (B,) in [-1, 1], where along that edge the group starts, as a
    fraction of half the edge, and ``steps``, ``turns`` (B, T - 1) ``"follow"``'s step lengths
    (pixels) and directions (radians). A motion reads only its own fields.
    """

    speed: np.ndarray
    angle: np.ndarray
    side: np.ndarray
    across: np.ndarray
    steps: np.ndarray
    turns: np.ndarray

    @classmethod
    def of_uniforms(cls, u: np.ndarray, speed: tuple[float, float], frames: int) -> MotionDraws:
        """Map ``(B, 4 + 2 (T - 1))`` uniforms in [0, 1) onto each motion's distributions."""
        lo, hi = speed
        rest = u[:, 4:]
        return cls(
            speed=lo + (hi - lo) * u[:, 0],
            angle=2.0 * math.pi * u[:, 1],
            side=np.minimum((4.0 * u[:, 2]).astype(np.int64), 3),
            across=2.0 * u[:, 3] - 1.0,
            steps=lo + (hi - lo) * rest[:, : frames - 1],
            turns=2.0 * math.pi * rest[:, frames - 1 :],
        )

    @staticmethod
    def width(frames: int) -> int:
        """Return how many uniforms :meth:`of_uniforms` reads per clip of ``frames`` frames."""
        return 4 + 2 * max(frames - 1, 0)


def _draw_motion(
    motion: str, frames: int, speed: tuple[float, float], rng: np.random.Generator
) -> MotionDraws:
    """Draw one clip's motion numbers from ``rng`` (only those ``motion`` reads)."""
    lo, hi = speed
    zero, steps, turns = np.zeros(1), np.zeros((1, max(frames - 1, 0))), None
    v = a = across = zero
    side = np.zeros(1, np.int64)

    def one_speed() -> np.ndarray:
        return np.array([lo if lo == hi else float(rng.uniform(lo, hi))])

    if motion == "drift":
        v = one_speed()
        a = np.array([float(rng.uniform(0.0, 2.0 * math.pi))])
    elif motion in ("enter", "pass"):
        side = np.array([int(rng.integers(4))])
        v = one_speed()
        across = np.array([float(rng.uniform(-1.0, 1.0))])
    elif motion == "follow":
        turns = np.zeros_like(steps)
        for i in range(frames - 1):
            steps[0, i] = one_speed()[0]
            turns[0, i] = float(rng.uniform(0.0, 2.0 * math.pi))
    return MotionDraws(v, a, side, across, steps, steps * 0.0 if turns is None else turns)


def motion_offsets(motion: str, boxes: np.ndarray, draws: MotionDraws, jitter: float) -> np.ndarray:
    """Return the groups' ``(B, T, 2)`` displacements in image pixels, per clip and frame.

    From where one image's occlusion of each clip's first box would place its shapes: the
    box's own motion (none for ``"static"``) plus the motion relative to the box, of the
    clips' ``(B, T, 4)`` boxes and their motion numbers ``draws``. Both executions (numpy per
    clip, batched) compute the offsets here.
    """
    arr = np.asarray(boxes, dtype=np.float64)
    b, frames = arr.shape[:2]
    if motion == "static":
        return np.zeros((b, frames, 2))
    centres = (arr[..., :2] + arr[..., 2:]) / 2
    carried = centres - centres[:, :1]  # the box's own motion
    half = np.stack([(arr[..., 2] - arr[..., 0]).min(1), (arr[..., 3] - arr[..., 1]).min(1)], 1)
    half = half[:, None, :] / 2  # (B, 1, 2)
    t = np.arange(frames, dtype=np.float64)[None, :, None]
    rel = np.zeros((b, frames, 2))  # the group's offset from where one image would put it
    if motion == "drift":
        direction = np.stack([np.cos(draws.angle), np.sin(draws.angle)], 1)[:, None, :]
        rel = _reflect(t * draws.speed[:, None, None] * direction, half)
    elif motion in ("enter", "pass"):
        side = np.asarray(_SIDES)[draws.side][:, None, :]  # (B, 1, 2)
        across = draws.across[:, None, None] * half * (1.0 - np.abs(side))
        start = side * half + across  # on an edge: half the group outside the box
        end = -side * half + across if motion == "pass" else np.zeros_like(start)
        length = np.hypot(*np.moveaxis(end - start, -1, 0))[..., None]  # (B, 1, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(length == 0, 0.0, draws.speed[:, None, None] / length)
        progress = np.minimum(t * step, 1.0)
        rel = start + progress * (end - start)  # frame 0 at the edge
    elif motion == "follow":
        reach = (jitter * 2.0 * half.min(-1))[:, :, None].repeat(2, -1)[:, 0]  # (B, 2)
        for i in range(1, frames):
            a = draws.turns[:, i - 1]
            step = draws.steps[:, i - 1, None] * np.stack([np.cos(a), np.sin(a)], 1)
            rel[:, i] = _reflect(rel[:, i - 1] + step, reach)
    return carried + rel


def _reflect(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Fold offsets ``(..., 2)`` into ``[-half, half]`` per axis (``half`` broadcast to them).

    A reflection at the edges: a triangle wave of period ``4 half`` through 0.
    """
    half = np.broadcast_to(half, points.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.mod(points + half, 4.0 * half)
        folded = np.where(p <= 2.0 * half, p, 4.0 * half - p) - half
    return np.where(half > 0, folded, 0.0)


def frame_centres(
    starts: np.ndarray, offsets: np.ndarray, boxes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return each frame's shape centres ``(B, T, n, 2)`` and their fractions of its box.

    ``starts`` ``(B, n, 2)`` are the centres one image's occlusion of each clip's first box
    would give, in pixels; each frame moves them by its group's offset ``(B, T, 2)`` and clips
    them to its box ``(B, T, 4)``. The fractions (in [0, 1)) are the draws' centre columns of
    a layout built ``centred``. Both executions place a clip's shapes here.
    """
    boxes = np.asarray(boxes, np.float64)[:, :, None, :]  # (B, T, 1, 4)
    p = starts[:, None] + offsets[:, :, None, :]
    lo, hi = boxes[..., :2], boxes[..., 2:] - 1e-9
    centres = np.minimum(np.maximum(p, lo), hi)
    fractions = (centres - boxes[..., :2]) / (boxes[..., 2:] - boxes[..., :2])
    return centres, np.clip(fractions, 0.0, _BELOW_ONE)


def scale_units(kind: Occluder, boxes: np.ndarray) -> np.ndarray:
    """Return the size in pixels of one unit of ``kind``'s scale for each of ``boxes`` (..., 4).

    A circle's or a segment's size is relative to its box (the square root of its area); a
    rectangle's or a bar's scale is in pixels already. :attr:`ClipOcclusion.scales` are the
    controller's scales times these.
    """
    arr = np.asarray(boxes, np.float64)
    if isinstance(kind, Circles | Objects):
        return np.sqrt((arr[..., 2] - arr[..., 0]) * (arr[..., 3] - arr[..., 1]))
    return np.ones(arr.shape[:-1])


def held_scales(scales: np.ndarray, bound: float, clamp: bool) -> tuple[np.ndarray, np.ndarray]:
    """Return the ``(B, T)`` scales with each step held to ``bound``, and where it jumped.

    ``scales`` are comparable sizes per frame (:func:`scale_units`), NaN where nothing is
    drawn. A frame *jumps* where its scale is more than ``bound`` times the previous drawn
    frame's, or less than its ``1 / bound``. With ``clamp``, a jumping frame's scale is held
    to the bound from the previous drawn frame's (as held), otherwise kept.
    """
    out = np.array(scales, np.float64, copy=True)
    b, t = out.shape
    # Each frame's previous drawn frame: the last non-NaN scale before it (-1: none).
    drawn = np.where(np.isnan(out), -1, np.arange(t))
    before = np.maximum.accumulate(np.concatenate([np.full((b, 1), -1), drawn[:, :-1]], 1), 1)
    previous = np.take_along_axis(out, np.maximum(before, 0), 1)
    with np.errstate(invalid="ignore"):
        ratio = np.where(before >= 0, out / previous, np.nan)
        jumps = (ratio > bound) | (ratio < 1.0 / bound)
    if not clamp or not jumps.any():
        return out, jumps
    # Held: each step from the previous drawn frame as held, so frame by frame.
    jumps[:] = False
    last = np.full(b, np.nan)
    for i in range(t):
        s = out[:, i]
        with np.errstate(invalid="ignore"):
            step = s / last
            jumped = (step > bound) | (step < 1.0 / bound)
        jumps[:, i] = jumped
        s[jumped] = np.clip(step[jumped], 1.0 / bound, bound) * last[jumped]
        last = np.where(np.isnan(s), last, s)
    return out, jumps


class ClipOccluder:
    """Occlude every frame of a clip with one occlusion that moves coherently through it.

    The kind's shapes, fill and (for objects) segments are drawn once per clip; each frame
    moves them by the motion (see :mod:`occluders.video`) and solves their common scale so
    that the frame's degree is met exactly, as for one image.

    Parameters
    ----------
    occluder : Occluder, Mixture, str or sequence of str
        :class:`~occluders.Circles`, :class:`~occluders.Rectangle`,
        :class:`~occluders.Rectangles`, :class:`~occluders.Bars`, :class:`~occluders.Objects`,
        or a :class:`~occluders.Mixture` of them (one kind is picked per clip); kind names are
        built as :class:`~occluders.RandomOcclusion` builds them.
    motion : str
        One of :data:`MOTIONS`. Default ``"drift"``.
    speed : float or (float, float)
        Speed bounds in pixels per frame, ``0 <= lo <= hi <= 1000`` (:data:`MAX_SPEED`): a
        clip's speed (or each ``"follow"`` step) is drawn uniformly in them. Unused by
        ``"static"``. Default (1, 4).
    degree : ClipDegree, optional
        The default degree of the calls (see :meth:`__call__`).
    p : float
        Probability of occluding a clip; otherwise it is returned unchanged. Default 1.
    size : str
        ``"solve"`` (default): the scale is solved in every frame, so every frame's degree is
        exact; ``"fixed"``: it is solved on the first frame and kept (the shapes keep their
        size, in pixels, through the clip), and each frame's degree is what it is, reported.
    max_scale_step : float
        The bound on the common scale's change between consecutive occluded frames: a factor
        ``1 + max_scale_step`` up or down, in (0, 10]. Default 0.25.
    on_jump : str
        ``"warn"`` (default): a clip whose scale changes more issues a :class:`ClipWarning`
        naming the frames (the degrees are still met); ``"clamp"``: the scale is held to the
        bound and the degree falls out; ``"ignore"``.
    jitter : float
        ``"follow"``'s reach: how far the shapes may wander from where they started, as a
        fraction of the box's smaller side, in (0, 1]. Default 0.1.

    Examples
    --------
    >>> import numpy as np, occluders as occ
    >>> clip = np.full((8, 128, 128, 3), 200, np.uint8)
    >>> boxes = [(16 + 2 * t, 16, 96 + 2 * t, 112) for t in range(8)]
    >>> res = occ.ClipOccluder(occ.Circles(), motion="drift")(clip, boxes, degree=0.3, rng=0)
    >>> bool(np.all(np.abs(res.degrees - 0.3) <= 0.005))
    True
    """

    def __init__(
        self,
        occluder: Occluding | str | Sequence[str],
        motion: str = "drift",
        speed: float | Sequence[float] = (1.0, 4.0),
        *,
        degree: ClipDegree | None = None,
        p: float = 1.0,
        size: str = "solve",
        max_scale_step: float = 0.25,
        on_jump: str = "warn",
        jitter: float = 0.1,
    ) -> None:
        self.occluder = _as_occluder(occluder, "occluder")
        for kind in _leaves(self.occluder):
            _check_kind(kind)
        self.motion = _choice(motion, "motion", MOTIONS)
        self.speed = _check_speed(speed)
        self.degree = degree
        self.p = check_fraction(p, "p")
        self.size = _choice(size, "size", SIZES)
        self.max_scale_step = _check_positive(max_scale_step, "max_scale_step", 10.0)
        self.on_jump = _choice(on_jump, "on_jump", ("warn", "clamp", "ignore"))
        self.jitter = _check_positive(jitter, "jitter", 1.0)

    def __call__(
        self,
        clip: np.ndarray,
        boxes: np.ndarray | Sequence[Sequence[float]] | None = None,
        *,
        degree: ClipDegree | None = None,
        rng: np.random.Generator | int | None = None,
        region: np.ndarray | None = None,
        aim: Aim | None = None,
        keypoints: np.ndarray | Sequence[Any] | None = None,
    ) -> ClipOcclusion:
        """Occlude ``clip``: ``degree`` of each frame's box (or region) per frame.

        Parameters
        ----------
        clip : numpy.ndarray
            ``(T, H, W)`` or ``(T, H, W, C)`` frames, of a dtype the occluders accept; never
            modified.
        boxes : array_like, optional
            ``(T, 4)`` person box per frame ``(x0, y0, x1, y1)`` in pixels, exclusive ends,
            clipped to the frame. Default: each region's bounding box, else the whole frame.
        degree : ClipDegree, optional
            A number, a range ``(lo, hi)`` drawn once per clip, ``"ramp"`` or a
            :class:`Ramp`, or a ``(T,)`` numpy array of one degree per frame, each in [0, 1].
            Default: the constructor's ``degree``.
        rng : numpy.random.Generator or int, optional
            Source of all randomness (an int is a seed).
        region : numpy.ndarray, optional
            ``(T, H, W)`` bool (or 0/1): the degree of frame ``t`` is then of ``region[t]``'s
            pixels, which must lie inside ``boxes[t]`` (as for one image).
        aim : Aim, optional
            Start the shapes on joints of ``keypoints``: each shape's position in the first
            frame is one of the chosen joints of ``keypoints[0]`` (drawn by the
            :class:`~occluders.Aim`'s prior, plus its jitter), as one image's occlusion of the
            first frame aims them; the motion then moves the group from there, and every
            frame's degree is met as without an aim. The kind's own random numbers and the
            motion's are drawn as without an aim. :attr:`ClipOcclusion.aimed` names each
            shape's joint.
        keypoints : array_like, optional
            ``(T, K, 2)`` or ``(T, K, 3)`` per-frame keypoints, x, y[, visibility] in pixels;
            needed by ``aim`` and otherwise unused. Never modified.

        Returns
        -------
        ClipOcclusion

        Raises
        ------
        TypeError, ValueError
            For a bad argument, named in the message.
        """
        clip = _check_clip(clip)
        regions = _check_regions(region, clip)
        box_list = _check_boxes(boxes, clip, regions)
        frames = clip.shape[0]
        checked: list[np.ndarray | None] = [None] * frames
        counts = np.array([box_area(b) for b in box_list], np.float64)
        if regions is not None:
            for t in range(frames):
                try:
                    checked[t], pixels = check_region(regions[t], clip.shape[1:3], box_list[t])
                except (TypeError, ValueError) as e:
                    raise type(e)(f"region[{t}]: {e}") from None
                counts[t] = pixels
        spec = self.degree if degree is None else degree
        if spec is None:
            raise TypeError("degree is required (here or in ClipOccluder(degree=...))")
        found = None if aim is None else _clip_targets(aim, keypoints, frames, box_list[0])
        rng = as_generator(rng)
        requested = _schedule(spec, frames, rng)
        if not rng.random() < self.p or not requested.any():
            return _unoccluded(clip, box_list, requested, self.motion, regions)
        kind = _pick(self.occluder, rng)
        if aim is not None:
            kind._check_aim()
        draws = _draw_motion(self.motion, frames, self.speed, rng)
        offsets = motion_offsets(self.motion, np.asarray(box_list)[None], draws, self.jitter)[0]
        return _Run(
            self, kind, clip, box_list, checked, counts, requested, offsets, rng, found
        ).run()

    def __repr__(self) -> str:
        return (
            f"ClipOccluder({self.occluder!r}, motion={self.motion!r}, speed={self.speed}, "
            f"degree={self.degree!r}, p={self.p}, size={self.size!r}, "
            f"max_scale_step={self.max_scale_step}, on_jump={self.on_jump!r}, "
            f"jitter={self.jitter})"
        )


def occlude_clip(
    clip: np.ndarray,
    boxes: np.ndarray | Sequence[Sequence[float]] | None = None,
    occluder: Occluding | str | Sequence[str] = "circles",
    *,
    degree: ClipDegree,
    motion: str = "drift",
    speed: float | Sequence[float] = (1.0, 4.0),
    rng: np.random.Generator | int | None = None,
    region: np.ndarray | None = None,
    aim: Aim | None = None,
    keypoints: np.ndarray | Sequence[Any] | None = None,
    **options: Any,
) -> ClipOcclusion:
    """Occlude a clip in one call: ``ClipOccluder(occluder, motion, speed, **options)(...)``.

    See :class:`ClipOccluder` for the arguments and the result.
    """
    return ClipOccluder(occluder, motion, speed, **options)(
        clip, boxes, degree=degree, rng=rng, region=region, aim=aim, keypoints=keypoints
    )


def _clip_targets(aim: object, keypoints: object, frames: int, box: Box) -> Targets | None:
    """Resolve ``aim`` on the first frame's ``keypoints`` (checked to be ``(T, K, 2+)``)."""
    if keypoints is None:
        raise TypeError(
            "aim= needs the person's keypoints: pass keypoints=, a (T, K, 2) or (T, K, 3) "
            "array x, y[, visibility] in pixels per frame"
        )
    try:
        kp = np.asarray(keypoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"keypoints must be numbers, (T, K, 2) or (T, K, 3); got {type(keypoints).__name__}"
        ) from None
    if kp.ndim != 3 or kp.shape[0] != frames or kp.shape[2] < 2:
        raise ValueError(
            f"keypoints must have shape (T, K, 2+) with T = {frames} frames; got {kp.shape}"
        )
    return targets(aim, kp[0], box)


def _leaves(occluder: Occluding) -> list[Occluding]:
    if isinstance(occluder, Mixture):
        return [leaf for k in occluder.kinds for leaf in _leaves(k)]
    return [occluder]


_SUPPORTED = (Circles, Rectangle, Rectangles, Bars, Objects)


def _check_kind(kind: Occluding) -> None:
    from .kinds.people import People

    if not isinstance(kind, _SUPPORTED) or isinstance(kind, People):
        raise TypeError(
            f"occluder: clips take the kinds circles, rectangle, rectangles, bars and objects "
            f"(or a Mixture of them); got {type(kind).__name__}"
        )


def _pick(occluder: Occluding, rng: np.random.Generator) -> Occluder:
    while isinstance(occluder, Mixture):
        occluder = occluder.pick(rng)
    assert isinstance(occluder, Occluder)
    return occluder


def _unoccluded(
    clip: np.ndarray,
    boxes: list[Box],
    requested: np.ndarray,
    motion: str,
    regions: np.ndarray | None,
) -> ClipOcclusion:
    frames = clip.shape[0]
    zeros = np.zeros(frames)
    return ClipOcclusion(
        clip.copy(), np.zeros(clip.shape[:3], np.bool_), zeros, requested,
        np.asarray(boxes, np.int64), "none", motion, np.full(frames, np.nan),
        np.zeros((frames, 2)), np.zeros((frames, 0, 2)), (), zeros.copy(),
    )  # fmt: skip


class _Run:
    """One clip's occlusion, frame by frame."""

    def __init__(
        self,
        owner: ClipOccluder,
        kind: Occluder,
        clip: np.ndarray,
        boxes: list[Box],
        regions: list[np.ndarray | None],
        counts: np.ndarray,
        requested: np.ndarray,
        offsets: np.ndarray,
        rng: np.random.Generator,
        aim: Targets | None = None,
    ) -> None:
        self.owner, self.kind, self.clip, self.boxes = owner, kind, clip, boxes
        self.regions, self.counts, self.requested = regions, counts, requested
        self.offsets, self.rng = offsets, rng
        self.objects = isinstance(kind, Objects)
        self.rects = isinstance(kind, Rectangle | Rectangles)
        self.names = type(kind).DRAWS  # type: ignore[attr-defined]
        self.columns = [self.names.index(c) for c in CENTRE_COLUMNS]
        self.draws = kind.draws(rng)  # type: ignore[attr-defined]
        self.aimed: tuple[int, ...] | None = None
        if aim is not None:
            # Frame 0's centres on its joints, as one image's aimed occlusion places them.
            columns = (self.columns[0], self.columns[1])
            self.draws, self.aimed = aim.place(self.draws, columns, boxes[0], rng)
        x0, y0, x1, y1 = boxes[0]
        size0 = np.array([x1 - x0, y1 - y0], np.float64)
        # Frame 0's centres in pixels, as one image's occlusion of its box would place them.
        self.start = np.array([x0, y0]) + self.draws[:, self.columns] * size0
        self.fill_seed = int(rng.integers(2**63))
        self.fill = None if self.objects else self._clip_fill()

    def _clip_fill(self) -> Fill:
        fill = self.kind.parsed_fill
        kind = type(fill)
        if isinstance(fill, Constant) and kind.paint is Fill.paint:
            return fill  # the same everywhere: nothing to move
        if kind.paint is not Fill.paint and not isinstance(fill, GaussianNoise):
            return fill  # reads the frame or the shapes: painted per frame, same random numbers
        shift = np.ceil(np.abs(np.rint(self.offsets)).max(axis=0)).astype(int) + 1
        h, w = self.clip.shape[1:3]
        shape = (h + 2 * int(shift[1]), w + 2 * int(shift[0]), *self.clip.shape[3:])
        if shape[0] * shape[1] > _MAX_FILL_CANVAS * h * w:
            return fill
        canvas = fill.pixels(self.clip[0], shape, np.random.default_rng(self.fill_seed))
        return _ClipFill(canvas, (int(shift[0]), int(shift[1])))

    def placements(self) -> tuple[np.ndarray, np.ndarray]:
        """Return every frame's shape centres ``(T, n, 2)`` and kind's numbers ``(T, n, k)``.

        The centres are the group's, moved by the frame's offset and clipped to its box
        (:func:`frame_centres`); the numbers are the clip's draws with the centre columns
        replaced by those centres, as fractions of the frame's box (as aiming replaces them).
        """
        boxes = np.asarray(self.boxes, np.float64)[None]
        centres, fractions = frame_centres(self.start[None], self.offsets[None], boxes)
        u = np.repeat(self.draws[None], len(self.boxes), axis=0)
        u[..., self.columns] = fractions[0]
        return centres[0], u

    def layout(self, t: int, u: np.ndarray) -> Layout:
        """Build frame ``t``'s layout of its numbers ``u``: the clip's shapes, placed."""
        box = self.boxes[t]
        if self.objects:
            h, w = self.clip.shape[1:3]
            counted = int(self.counts[t]) if self.regions[t] is not None else None
            layout = self.kind.layout_of(  # type: ignore[attr-defined]
                box, u, centred=True, clip=(0, 0, w, h), counted=counted
            )
        else:
            layout = self.kind.layout_of(box, u, centred=True)  # type: ignore[attr-defined]
        if self.rects:
            for shape in layout.shapes:
                # Sides rounded, not chosen for their product: the aspect is kept from frame
                # to frame (the top-up makes the count exact instead).
                shape.count_on_region()
        # No shape resized alone: the shapes keep their relative sizes (and segments their
        # angle) in every frame. (The layout is this frame's own, just built.)
        object.__setattr__(layout, "fine", None)
        return layout

    def run(self) -> ClipOcclusion:
        owner, clip, frames = self.owner, self.clip, self.clip.shape[0]
        images = clip.copy()  # each frame painted in place
        masks = np.zeros(clip.shape[:3], np.bool_)
        scales = np.full(frames, np.nan)
        units = scale_units(self.kind, np.asarray(self.boxes, np.float64))
        centres, numbers_ = self.placements()
        layouts = [self.layout(t, numbers_[t]) for t in range(frames)]
        for t in range(frames):
            mask = masks[t].view(np.uint8)  # drawn in place: all zeros
            if owner.size == "fixed" and t > 0:
                # The shapes keep their size in pixels (sizes relative to the box follow it).
                scales[t] = self.render(t, layouts[t], scales[0] / units[t], mask, images[t])
                scales[t] *= units[t]
            elif self.requested[t] > 0.0:
                solved = self.solve(t, layouts[t], float(self.requested[t]), mask, images[t])
                scales[t] = solved * units[t]
        jumps: list[int] = []
        if owner.size == "solve":
            held, jumped = held_scales(
                scales[None], 1.0 + owner.max_scale_step, owner.on_jump == "clamp"
            )
            jumps = np.flatnonzero(jumped[0]).tolist()
            for t in jumps if owner.on_jump == "clamp" else ():
                masks[t] = False
                images[t] = clip[t]
                scales[t] = held[0, t]
                self.render(t, layouts[t], scales[t] / units[t], masks[t].view(np.uint8), images[t])
        box_degrees = np.array(
            [covered_pixels(masks[t], b) / box_area(b) for t, b in enumerate(self.boxes)]
        )
        degrees = box_degrees.copy()
        for t, region in enumerate(self.regions):
            if region is not None:
                covered = cv2.bitwise_and(masks[t].view(np.uint8), region.view(np.uint8))
                degrees[t] = cv2.countNonZero(covered) / self.counts[t]
        bound = 1.0 + owner.max_scale_step
        if jumps and owner.on_jump == "warn":
            shown = ", ".join(map(str, jumps[:8])) + (", ..." if len(jumps) > 8 else "")
            warnings.warn(
                ClipWarning(
                    f"the shapes' scale changed by more than a factor {bound:g} (max_scale_step="
                    f"{owner.max_scale_step:g}) into frame(s) {shown}: the degree schedule or "
                    f"the person box jumps there; smooth it, raise max_scale_step, or pass "
                    f"on_jump='clamp' to hold the scale (the degree then falls out)"
                ),
                stacklevel=3,
            )
        return ClipOcclusion(
            images, masks, degrees, self.requested.copy(), np.asarray(self.boxes, np.int64),
            self.kind.name, owner.motion, scales, self.offsets.copy(), centres,
            tuple(layouts), box_degrees, self.aimed,
        )  # fmt: skip

    def _paint(
        self, t: int, layout: Layout, mask: np.ndarray, solution: Solution, out: np.ndarray
    ) -> None:
        """Paint frame ``t``'s copy ``out`` under ``mask`` (at ``solution``'s scale)."""
        extent = solution.extent
        if extent is None:
            return
        fill = self.fill
        assert fill is not None
        rng = self.rng  # unused by a constant or a moving canvas
        if isinstance(fill, _ClipFill):
            dx, dy = np.rint(self.offsets[t]).tolist()
            fill.offset = (int(dx), int(dy))
        elif not isinstance(fill, Constant):
            rng = np.random.default_rng(self.fill_seed)  # the same random numbers every frame
        shapes = lambda: shape_indices(layout, solution, extent, mask)  # noqa: E731
        composite(self.clip[t], mask, extent, fill, rng, box=self.boxes[t], shapes=shapes, out=out)

    def solve(
        self, t: int, layout: Layout, degree: float, mask: np.ndarray, out: np.ndarray
    ) -> float:
        """Occlude ``out`` (frame ``t``'s copy) at its degree, into the zero ``mask``.

        Returns the scale.
        """
        box, region = self.boxes[t], self.regions[t]
        counted = int(self.counts[t]) if region is not None else None
        if self.objects:
            solution = solve(layout, box, degree, self.kind.tolerance, mask, outside=False,
                             region=region, region_pixels=counted)  # fmt: skip
            layout.drawer.paste(out, mask, self.kind.bgr, solution.scale)  # type: ignore[union-attr,attr-defined]
            return solution.scale
        solution = solve(layout, box, degree, self.kind.tolerance, mask, region=region,
                         region_pixels=counted)  # fmt: skip
        self._paint(t, layout, mask, solution, out)
        return solution.scale

    def render(
        self, t: int, layout: Layout, scale: float, mask: np.ndarray, out: np.ndarray
    ) -> float:
        """Occlude ``out`` (frame ``t``'s copy) with the shapes at ``scale``, no degree solved.

        Draws into the zero ``mask``; returns the scale.
        """
        if math.isnan(scale):
            return scale
        if self.objects:
            layout.drawer.paste(out, mask, self.kind.bgr, scale)  # type: ignore[union-attr,attr-defined]
            return scale
        layout.draw(mask, scale)
        x, y, bw, bh = cv2.boundingRect(mask)
        extent = (x, y, x + bw, y + bh) if bw and bh else None
        solution = Solution(scale, scale, covered_pixels(mask), extent, 0)
        self._paint(t, layout, mask, solution, out)
        return scale
