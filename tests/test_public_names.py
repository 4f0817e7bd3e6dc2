"""The public names: every one in ``occluders.__all__`` exists, and the fills are among them."""

import numpy as np

import occluders as occ
from occluders.core import fill


def test_every_public_name_exists():
    missing = [name for name in occ.__all__ if not hasattr(occ, name)]
    assert not missing


def test_fill_classes_are_public_at_the_top():
    for name in ("Fill", "Region", "Normalized", "Blur", "GaussianNoise"):
        assert getattr(occ, name) is getattr(fill, name)
    assert occ.IMAGENET_MEAN == fill.IMAGENET_MEAN and occ.FILL_NAMES == fill.FILL_NAMES


def test_a_top_level_fill_paints_what_its_definition_says():
    image = np.full((64, 64, 3), 200, np.uint8)
    out = occ.Circles(fill=occ.Normalized(0.0))(image, (8, 8, 56, 56), degree=0.3, rng=1)
    expected = np.floor(np.asarray(occ.IMAGENET_MEAN) * 255 + 0.5).astype(np.uint8)
    assert out.mask.any()
    assert (out.image[out.mask.astype(bool)] == expected).all()
