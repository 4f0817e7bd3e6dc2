"""The training-time occlusion augmentations of the study, one per kind the paper trains with.

Each is :class:`occluders.RandomOcclusion`: with probability ``p`` an image is occluded to a
degree drawn uniformly from ``degree`` (the paper: p = 0.5; degrees 0-70 %, the range it
studies). Because the *degree* is drawn, every kind occludes the same distribution of pixels,
the paper's rule for comparable augmentations.
"""

from __future__ import annotations

from pathlib import Path

import occluders as occ

TRAIN_KINDS = ("none", "circles", "rectangle", "rectangles", "bars", "objects", "mixture")
"""The augmentations of the paper's Table 1 (``none`` is the baseline; ``objects`` stands for
its VOC objects; ``mixture`` picks one of the other kinds per image)."""


def augmentation(
    kind: str,
    bank: str | Path | None = None,
    *,
    p: float = 0.5,
    degree: tuple[float, float] = (0.0, 0.7),
) -> occ.RandomOcclusion | None:
    """Return the training policy of ``kind`` (None for ``"none"``).

    ``objects`` and ``mixture`` use the **train** split of ``bank``; ``mixture`` mixes the
    geometric kinds and objects uniformly (geometric kinds only without a bank).

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`TRAIN_KINDS`, or ``objects`` has no bank.
    """
    if kind not in TRAIN_KINDS:
        raise ValueError(f"kind must be one of {', '.join(TRAIN_KINDS)}; got {kind!r}")
    if kind == "none":
        return None
    if kind == "objects" and bank is None:
        raise ValueError("kind 'objects' needs a bank (a segment bank directory)")
    uses_objects = kind == "objects" or (kind == "mixture" and bank is not None)
    occluder = occ.build_occluder(
        kind,
        bank=None if bank is None else str(bank),
        kind_params={"objects": {"split": "train"}} if uses_objects else None,
    )
    return occ.RandomOcclusion(occluder, degree=degree, p=p)


__all__ = ["TRAIN_KINDS", "augmentation"]
