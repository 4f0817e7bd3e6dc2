"""Occluding several people of one image: which person boxes, and each occluded to its degree.

The adapters (albumentations, torchvision) share these two steps: :func:`choose_people` picks the
boxes to occlude (the first, a random one, or all), and :func:`occlude_people` occludes them in
turn, each box to its own target degree with its own seed, so that a second image of the same
call (a video frame, another view) gets exactly the same layouts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .core.occluder import Occluding
from .core.occlusion import Box, Occlusion, degree_of_occlusion

PEOPLE = ("first", "random", "all")
"""Values of the ``people`` option: which of a sample's person boxes are occluded."""


def check_people(people: str) -> str:
    """Return ``people`` if it is one of :data:`PEOPLE`.

    Raises
    ------
    ValueError
        For any other value.
    """
    if not isinstance(people, str) or people not in PEOPLE:
        raise ValueError(f"people must be one of {', '.join(map(repr, PEOPLE))}; got {people!r}")
    return people


def choose_people(count: int, people: str, rng: np.random.Generator) -> list[int]:
    """Return the indices of the boxes to occlude among ``count`` person boxes.

    ``"first"``: ``[0]``; ``"random"``: one index drawn uniformly from ``rng`` (the only case
    that uses it); ``"all"``: every index. No boxes give an empty list.
    """
    people = check_people(people)
    if count <= 0:
        return []
    if people == "first":
        return [0]
    if people == "random":
        return [int(rng.integers(count))]
    return list(range(count))


@dataclass(frozen=True, slots=True)
class PersonStep:
    """One person's occlusion: the clipped box, the target degree and the occluder's seed."""

    box: Box
    target: float
    seed: int


def occlude_people(
    occluder: Occluding, image: np.ndarray, steps: Sequence[PersonStep]
) -> tuple[np.ndarray, np.ndarray, list[Occlusion]]:
    """Occlude each step's box in turn and return the image, the union mask and one result each.

    Parameters
    ----------
    occluder : Occluding
        What to apply (an :class:`~occluders.Occluder`, a :class:`~occluders.Mixture`, a kind
        of one's own).
    image : numpy.ndarray
        A validated (H, W[, C]) image (see :func:`occluders.core.occlusion.check_image`); never
        modified.
    steps : sequence of PersonStep
        Clipped boxes inside the image, targets in [0, 1] (0 skips the box), integer seeds.

    Returns
    -------
    image : numpy.ndarray
        The occluded image (a new array, also when nothing was occluded).
    mask : numpy.ndarray
        Bool (H, W), the union of every step's occlusion.
    occlusions : list of Occlusion
        One per step, in order. Each holds the returned image and union mask, its own box, target
        and kind (``"none"`` when the step occluded nothing), and the degree of the union mask in
        its box: where boxes overlap, another person's occlusion counts too, so a degree can
        exceed its target.
    """
    out = image
    mask = None
    kinds = []
    for step in steps:
        if step.target == 0.0:
            kinds.append("none")
            continue
        res = occluder._occlude(out, step.box, step.target, np.random.default_rng(step.seed))
        out = res.image
        if mask is None:
            mask = res.mask
        else:
            mask = mask | res.mask
        kinds.append(res.kind)
    if mask is None:
        out, mask = image.copy(), np.zeros(image.shape[:2], np.bool_)
    occlusions = [
        Occlusion(out, mask, degree_of_occlusion(mask, s.box), s.box, s.target, kind)
        for s, kind in zip(steps, kinds, strict=True)
    ]
    return out, mask, occlusions


__all__ = ["PEOPLE", "PersonStep", "check_people", "choose_people", "occlude_people"]
