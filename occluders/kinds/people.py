"""People as occluders: other people pasted over the target person, to the exact degree.

:class:`People` is :class:`~occluders.Objects` on a people bank (``occluders bank from-coco
--people``, ``from-folder --keypoints``): the same layout, degree controller and pasting, and
besides the target's mask and degree, its result (:class:`PeopleOcclusion`) says where each
pasted person went: its keypoints carried through the paste, their visibility, its box, its
mask and its depth order (:class:`PastedPerson`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import FrozenInstanceError, dataclass
from typing import Any

import numpy as np

from ..bank import OPAQUE, SegmentBank, Skeleton
from ..core.aim import Aim, Targets
from ..core.control import DEFAULT_TOLERANCE
from ..core.occluder import finish, register
from ..core.occlusion import Box, Occlusion
from .objects import Objects, Segment


@dataclass(frozen=True, slots=True, eq=False)
class PastedPerson:
    """One person pasted over the target, in image pixels.

    Attributes
    ----------
    keypoints : numpy.ndarray
        float64 ``(K, 3)`` ``x, y, v`` in the image's pixel coordinates (pixel ``(col, row)``
        spans ``[col, col + 1) x [row, row + 1)``), in the bank's skeleton order: the stored
        keypoints carried by the paste's scale, position, flip (left and right rows swapped by
        the skeleton's flip pairs) and tilt. Read-only. ``v`` follows COCO:

        - 0 where the source did not label the keypoint (``x, y`` NaN) or where it lands
          outside the image (``x, y`` kept);
        - 2 where the source saw it (``v = 2``) and its pixel shows this person: inside its
          :attr:`mask` and not under a person pasted after it;
        - 1 for the other labelled keypoints: hidden in the source (``v = 1``), under a person
          pasted later, or off the person's own pixels (a joint outside its mask).
    box : tuple of int or None
        The tight box ``(x0, y0, x1, y1)`` (exclusive ends) of :attr:`mask`, or None if the
        person covers no pixel of the image.
    mask : numpy.ndarray
        Read-only bool ``(H, W)``: the pixels where this person's pasted opacity is at least 0.5,
        whether or not a later person covers them (see
        :meth:`PeopleOcclusion.visible_mask`).
    depth : int
        Its place in the depth order: 1 is the first pasted, just in front of the target (depth
        0), and each later person is in front of the earlier ones.
    flipped : bool
        Whether the person was mirrored left to right.
    scale : float
        Image pixels per stored pixel of the segment.
    angle : float
        The tilt of the paste in radians (0 unless the controller tilted this person by a few
        degrees to meet the degree exactly; see :class:`~occluders.Segment`).
    segment : int
        The person's index in the occluder's bank view (:attr:`People.bank`):
        ``people.bank.record(segment)`` is its manifest row.
    """

    keypoints: np.ndarray
    box: Box | None
    mask: np.ndarray
    depth: int
    flipped: bool
    scale: float
    angle: float
    segment: int

    def __repr__(self) -> str:
        visible = int(np.count_nonzero(self.keypoints[:, 2] == 2))
        return (
            f"PastedPerson(depth={self.depth}, box={self.box}, flipped={self.flipped}, "
            f"scale={self.scale:.3f}, segment={self.segment}, "
            f"keypoints=<{len(self.keypoints)}, {visible} visible>, "
            f"mask=<{int(np.count_nonzero(self.mask))} pixels>)"
        )


class PeopleOcclusion(Occlusion):
    """The result of :class:`People`: an :class:`~occluders.Occlusion` and the pasted people.

    Every attribute of :class:`~occluders.Occlusion` means what it means there (:attr:`mask`
    is the union of the people's masks, :attr:`degree` the target's), and:

    Attributes
    ----------
    pasted : tuple of PastedPerson
        The pasted people in depth order, back to front: ``pasted[0]`` is just in front of
        the target, ``pasted[-1]`` in front of everyone. Empty when nothing was pasted
        (degree 0).
    skeleton : Skeleton
        The skeleton of their keypoints (the bank's).
    """

    __slots__ = ("pasted", "skeleton")

    pasted: tuple[PastedPerson, ...]
    skeleton: Skeleton

    def __init__(
        self,
        *args: Any,
        pasted: Sequence[PastedPerson] = (),
        skeleton: Skeleton,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        object.__setattr__(self, "pasted", tuple(pasted))
        object.__setattr__(self, "skeleton", skeleton)

    @classmethod
    def of(
        cls, res: Occlusion, pasted: Sequence[PastedPerson], skeleton: Skeleton
    ) -> PeopleOcclusion:
        """Return ``res`` with the people ``pasted`` (the same arrays, not copies)."""
        return cls(
            res.image, res.mask, res.degree, res.box, res.requested, res.kind,
            box_degree=res.box_degree, region=res.region, aimed=res.aimed, pasted=pasted,
            skeleton=skeleton,
        )  # fmt: skip

    def __setattr__(self, name: str, value: Any) -> None:
        raise FrozenInstanceError(f"cannot assign to field {name!r}")

    def __delattr__(self, name: str) -> None:
        raise FrozenInstanceError(f"cannot delete field {name!r}")

    def visible_mask(self, i: int) -> np.ndarray:
        """Return the pixels of ``pasted[i]`` that no later person covers: bool (H, W), new."""
        person = self.pasted[i]
        out = person.mask.copy()
        for later in self.pasted[i + 1 :]:
            out &= ~later.mask
        return out

    @property
    def keypoints(self) -> np.ndarray:
        """All pasted people's keypoints, float64 ``(len(pasted), K, 3)`` (a new array)."""
        if not self.pasted:
            return np.zeros((0, len(self.skeleton), 3))
        return np.stack([p.keypoints for p in self.pasted])

    def __repr__(self) -> str:
        base = Occlusion.__repr__(self)
        inner = base[len("Occlusion(") : -1]
        return f"PeopleOcclusion({inner}, pasted=<{len(self.pasted)} people>)"

    def __getstate__(self) -> tuple[Any, ...]:
        base = tuple(getattr(self, f) for f in Occlusion.__dataclass_fields__)
        return (base, self.pasted, self.skeleton)

    def __setstate__(self, state: tuple[Any, ...]) -> None:
        base, pasted, skeleton = state
        for name, value in zip(Occlusion.__dataclass_fields__, base, strict=True):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "pasted", pasted)
        object.__setattr__(self, "skeleton", skeleton)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@register
class People(Objects):
    """Other people pasted over the target person, sized to the requested degree.

    The occlusion is made exactly as :class:`~occluders.Objects` makes it, from the person
    segments of a people bank: ``count`` people drawn uniformly (with replacement), each with
    a relative size from ``size``, its anchor (the opaque pixel deepest inside it) uniform in
    the box and, with ``flip``, a mirror with probability 1/2; one common scale, found by the
    shared controller, makes the union of their pixels of opacity >= 0.5 cover the degree of
    the box (or of ``region=``), fine-tuning the largest. People are pasted in draw order, each
    in front of the earlier ones, all in front of the target.

    The result is a :class:`PeopleOcclusion`: the target's mask and degree, and per pasted
    person (:attr:`PeopleOcclusion.pasted`, back to front) its keypoints carried through the
    paste with their visibility, its box, its mask and its depth.

    Parameters
    ----------
    bank : SegmentBank or path
        A people bank (``occluders bank from-coco --people``, ``from-folder --keypoints``):
        an object bank, which has no keypoints, is refused.
    count : int or (int, int)
        Number of people, uniform in this inclusive range, at most 100. Default (1, 2).
    size : float or (float, float)
        Range of relative linear sizes (square root of the opaque area) drawn per person, then
        scaled by the common factor; only ``hi / lo`` matters. Default (0.5, 1.0): people of a
        crowd differ less in size than objects do.
    flip : bool
        Mirror each person left-right with probability 1/2 (their keypoints' left and right
        rows swap, by the skeleton's flip pairs). Default True.
    split : {"train", "test"}, optional
        Use only people of this split of the bank (see ``occluders bank split``).
    bgr : bool
        The images are BGR (e.g. read with OpenCV); the RGB segments are swapped to match.
    tolerance : float
        See :class:`~occluders.Occluder`.

    Notes
    -----
    The guarantee on the degree is :class:`~occluders.Objects`'s: for boxes of at least 64x64
    and degrees in [0.05, 0.7], within 0.005 in at least 99 % of draws. Images may be of any
    dtype and channel count :class:`~occluders.Objects` takes.

    A :class:`~occluders.RandomOcclusion` that does not apply the occluder, and a
    :class:`~occluders.Mixture` that picks another kind, return a plain
    :class:`~occluders.Occlusion`: read ``getattr(res, "pasted", ())``.

    Examples
    --------
    >>> people = People("people_bank", split="train")  # doctest: +SKIP
    >>> res = people(image, bbox=(20, 10, 200, 250), degree=0.3, rng=0)  # doctest: +SKIP
    >>> res.pasted[0].keypoints  # (17, 3) x, y, v in image pixels  # doctest: +SKIP
    """

    name = "people"

    def __init__(
        self,
        bank: SegmentBank | str | os.PathLike[str],
        count: int | Sequence[int] = (1, 2),
        size: float | Sequence[float] = (0.5, 1.0),
        *,
        flip: bool = True,
        split: str | None = None,
        bgr: bool = False,
        tolerance: float = DEFAULT_TOLERANCE,
    ) -> None:
        super().__init__(bank, count, size, flip=flip, split=split, bgr=bgr, tolerance=tolerance)
        skeleton = self.bank.skeleton
        if skeleton is None:
            raise ValueError(
                f"bank {str(self.bank.path)!r} is an object bank (it has no keypoints); People "
                "needs a people bank: build one with `occluders bank from-coco --people` or "
                "`occluders bank from-folder DIR --keypoints FILE`"
            )
        self.skeleton: Skeleton = skeleton
        self._flip_index = skeleton.flip_index

    def __call__(  # noqa: D102 (Occluding.__call__'s)
        self,
        image: np.ndarray,
        bbox: Sequence[float] | np.ndarray | None = None,
        *,
        degree: float,
        rng: np.random.Generator | int | None = None,
        region: np.ndarray | None = None,
        aim: Aim | None = None,
        keypoints: np.ndarray | Sequence[Sequence[float]] | None = None,
    ) -> PeopleOcclusion:
        res = super().__call__(
            image, bbox, degree=degree, rng=rng, region=region, aim=aim, keypoints=keypoints
        )
        if isinstance(res, PeopleOcclusion):
            return res
        return PeopleOcclusion.of(res, (), self.skeleton)  # degree 0: nobody is pasted

    __call__.__doc__ = Objects.__call__.__doc__

    def _occlude(
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None = None,
        aim: Targets | None = None,
    ) -> Occlusion:
        out, mask, layout, solution, picks, aimed = self._paste(
            image, box, degree, rng, region, aim
        )
        res = finish(
            out, mask, box, degree, self.name, solution.covered, region, aimed,
            region_pixels=solution.pixels,  # the box is counted after the pastes marked the mask
        )  # fmt: skip
        shapes: tuple[Segment, ...] = layout.shapes  # type: ignore[assignment]
        masks = [self._mask_of(seg, solution.scale, mask.shape) for seg in shapes]
        pasted = []
        for i, (seg, pick) in enumerate(zip(shapes, picks.tolist(), strict=True)):
            keypoints = self._place(seg, solution.scale, int(pick), masks[i], masks[i + 1 :])
            scale, angle = seg._key(solution.scale)
            pasted.append(
                PastedPerson(_readonly(keypoints), _box_of(masks[i]), _readonly(masks[i]), i + 1,
                             seg.flip, seg.factor * scale, angle, int(pick))
            )  # fmt: skip
        return PeopleOcclusion.of(res, pasted, self.skeleton)

    @staticmethod
    def _mask_of(seg: Segment, scale: float, shape: tuple[int, ...]) -> np.ndarray:
        """Return the image pixels where ``seg``, pasted at ``scale``, has opacity >= 0.5."""
        out = np.zeros(shape[:2], np.bool_)
        patch = seg.patch(scale)  # the paste's sampling, so the masks make up the result's
        if patch is not None:
            x0, y0, alpha, _ = patch
            out[y0 : y0 + alpha.shape[0], x0 : x0 + alpha.shape[1]] = alpha >= OPAQUE
        return out

    def _place(
        self,
        seg: Segment,
        scale: float,
        pick: int,
        own: np.ndarray,
        later: Sequence[np.ndarray],
    ) -> np.ndarray:
        """Return a pasted person's keypoints in the image, with their visibility."""
        # Read from the bank's table per person: a pickled occluder carries no copy of it.
        stored = self.bank.keypoints_at([pick])[0]
        out = np.empty_like(stored)
        out[:, :2] = seg.to_image(stored[:, :2], scale)
        out[:, 2] = stored[:, 2]
        if seg.flip:  # the mirrored left eye is where a right eye is seen
            out = out[self._flip_index]
        h, w = own.shape
        x, y, v = out[:, 0], out[:, 1], out[:, 2]
        inside = keypoints_inside(x, y, v, h, w)
        rows = np.floor(y[inside]).astype(np.intp)
        cols = np.floor(x[inside]).astype(np.intp)
        shown = np.zeros(len(out), np.bool_)
        seen = own[rows, cols]
        for m in later:
            seen &= ~m[rows, cols]
        shown[inside] = seen
        out[:, 2] = pasted_visibility(v, inside, shown)
        return out

    def _params(self) -> dict[str, Any]:
        return {
            "bank": str(self.bank.path),
            "count": self.count,
            "size": self.size,
            "flip": self.flip,
            "split": self.split,
            "bgr": self.bgr,
            "tolerance": self.tolerance,
        }


def keypoints_inside(x: Any, y: Any, v: Any, height: int, width: int) -> Any:
    """Tell which pasted keypoints are labelled and inside the ``height x width`` image.

    ``x, y`` in image pixels, ``v`` the source's visibility (0: not labelled, ``x, y`` NaN,
    which compares False). Elementwise, for numpy arrays and torch tensors alike: both
    executions of :class:`People` call it.
    """
    return (v > 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)


def pasted_visibility(v: Any, inside: Any, shown: Any) -> Any:
    """Return the COCO visibility of pasted keypoints (the rule of :class:`PastedPerson`).

    0 where a keypoint is not ``inside`` (:func:`keypoints_inside`: unlabelled, or outside the
    image); 2 where the source saw it (``v == 2``) and its pixel ``shown`` this person (in its
    mask, under no person pasted after it); 1 for the other labelled keypoints. Elementwise,
    for numpy arrays and torch tensors alike: both executions call it. The result is of
    ``v``'s dtype.
    """
    # v - v: zeros of v's dtype, in either library (v is never NaN).
    return v - v + inside * (1 + ((v == 2) & shown))


def _box_of(mask: np.ndarray) -> Box | None:
    rows = np.flatnonzero(mask.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


__all__ = ["PastedPerson", "People", "PeopleOcclusion"]
