"""The preview grids of fixed seeds, pinned pixel for pixel.

The occluder here is a kind of this file whose mask depends only on its generator (no
controller, no fill code), so the digests pin what the preview itself draws: the layout of the
grid, captions, boxes, keypoints, the mask tint, and what the albumentations pipeline is given
and returns. Run this file as a script to print the digests of the installed versions.
"""

from __future__ import annotations

import hashlib
import os
from typing import Any

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders.core.occluder import _KINDS
from occluders.core.occlusion import Occlusion
from occluders.preview import default_image, pipeline_grid, preview_grid

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")


class Stripes(occ.Occluder):
    """Rows of the box drawn at random, about ``degree`` of them, painted black."""

    name = "pinned-stripes"

    def layout(self, rng: np.random.Generator, box: Any) -> occ.Layout:  # pragma: no cover
        raise NotImplementedError

    def _occlude(self, image, box, degree, rng):
        x0, y0, x1, y1 = box
        mask = np.zeros(image.shape[:2], bool)
        mask[y0:y1, x0:x1] = (rng.random(y1 - y0) < degree)[:, None]
        out = image.copy()
        out[mask] = 0
        achieved = float(mask[y0:y1, x0:x1].mean())
        return Occlusion(out, mask, achieved, box, degree, self.name)


KEYPOINTS = np.array(
    [[120.0, 100.0, 2], [200.0, 180.0, 2], [150.0, 330.0, 1], [300.0, 420.0, 0], [60.0, 40.0, 2]]
)

PINNED = {
    "kinds": "(276, 429, 3):96e09051a4a01a962b4736dc915394a2",
    "bboxes": "(136, 350, 3):29701c3a872a06770ba91f7381b02783",
    "bbox key": "(120, 216, 3):a410f1f7b716a5daf679291ba0e4c294",
    "no box": "(98, 318, 3):7731ae84118ed5e6fc5d3a18b2991f42",
    "uint16 grey": "(89, 118, 3):615610bcd91cfdd55639c07f8254177f",
}
"""Shape and the first 32 hex digits of the SHA-256 of each grid's pixels."""

RECORDED_WITH = {"cv2": "5.1", "albumentations": "2.0.8"}
"""The versions the digests were recorded with (text rendering and resizing are OpenCV's)."""


def digest(grid: np.ndarray) -> str:
    data = np.ascontiguousarray(grid).tobytes()
    return f"{grid.shape}:{hashlib.sha256(data).hexdigest()[:32]}"


def grids() -> dict[str, Any]:
    """Return a function per pinned grid."""
    import albumentations as A

    from occluders.albumentations import Occlude

    image, box = default_image()
    rows = [("stripes", Stripes()), ("a longer row label than 110 px", Stripes())]
    out = {
        "kinds": lambda: preview_grid(
            image, box, rows, [0.1, 0.5], seed=7, cell=96, show_mask=True, keypoints=KEYPOINTS
        )
    }
    boxes = A.Compose(
        [
            Occlude(kind=Stripes.name, degree=(0.2, 0.6), p=1.0),
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.7, 1.0), rotate=(-20, 20), p=1.0),
        ],
        bbox_params=A.BboxParams(format="coco", label_fields=["labels"]),
        keypoint_params=A.KeypointParams(format="xy", label_fields=["visibility"]),
    )
    out["bboxes"] = lambda: pipeline_grid(
        image, boxes, samples=3, seed=5, cell=80, bbox=box, keypoints=KEYPOINTS, show_mask=True
    )
    keyed = A.Compose(
        [
            Occlude(kind=Stripes.name, degree=0.4, bbox_key="person", visibility="v", p=1.0),
            A.VerticalFlip(p=0.5),
        ]
    )
    out["bbox key"] = lambda: pipeline_grid(
        image, keyed, samples=2, seed=2, cell=64, bbox=box, keypoints=KEYPOINTS
    )
    out["no box"] = lambda: pipeline_grid(
        image[:300], Occlude(kind=Stripes.name, p=0.5), samples=3, seed=1, cell=72
    )
    grey = np.arange(60 * 90, dtype=np.uint16).reshape(60, 90) * 11
    out["uint16 grey"] = lambda: pipeline_grid(
        grey,
        A.Compose([Occlude(kind=Stripes.name, p=1.0)]),
        samples=1,
        cell=50,
        bbox=(10, 5, 70, 55),
    )
    return out


@pytest.fixture
def stripes(monkeypatch):
    monkeypatch.setitem(_KINDS, Stripes.name, Stripes)


@pytest.mark.parametrize("name", sorted(PINNED))
def test_preview_grid_of_a_fixed_seed_is_unchanged(name, stripes):
    A = pytest.importorskip("albumentations")
    versions = {"cv2": ".".join(cv2.__version__.split(".")[:2]), "albumentations": A.__version__}
    if versions != RECORDED_WITH:
        pytest.skip(f"digests recorded with {RECORDED_WITH}, not {versions}")
    assert digest(grids()[name]()) == PINNED[name]


if __name__ == "__main__":
    _KINDS[Stripes.name] = Stripes
    for key, make in grids().items():
        print(f"{key!r}: {digest(make())!r},")
