"""occluders.adapters: reading per-person regions and occluding several people on them."""

from __future__ import annotations

import numpy as np
import pytest

import occluders as occ
from occluders.adapters import PersonStep, occlude_people, pair_regions, split_regions
from occluders.core.occlusion import degree_of_occlusion, region_box

H, W = 120, 160
YY, XX = np.mgrid[:H, :W]
LEFT = ((XX + 0.5 - 40) / 25) ** 2 + ((YY + 0.5 - 60) / 50) ** 2 <= 1
RIGHT = ((XX + 0.5 - 120) / 25) ** 2 + ((YY + 0.5 - 60) / 50) ** 2 <= 1
LEFT_BOX, RIGHT_BOX = (10, 5, 70, 115), (90, 5, 150, 115)
IMAGE = np.full((H, W, 3), 200, np.uint8)


@pytest.mark.parametrize(
    ("value", "count", "single"),
    [
        (LEFT, 1, True),
        (LEFT.astype(np.uint8)[..., None], 1, True),
        (np.stack([LEFT, RIGHT]), 2, False),
        (np.stack([LEFT, RIGHT]).astype(np.int32)[..., None], 2, False),
        ([LEFT, RIGHT.astype(np.uint8)], 2, False),
        ([], 0, False),
    ],
    ids=["hw", "hw1", "nhw", "nhw1", "list", "empty-list"],
)
def test_split_regions_reads_the_layouts_of_masks(value, count, single):
    regions, one = split_regions(value, IMAGE.shape, "region")
    assert len(regions) == count and one is single
    for r in regions:
        assert r.dtype == np.bool_ and r.shape == (H, W) and not r.flags.writeable
    if count:
        assert np.array_equal(regions[0], LEFT)


@pytest.mark.parametrize(
    ("value", "error", "match"),
    [
        (LEFT[:, 1:], ValueError, r"mine must be one region of the image's \(H, W\)"),
        (LEFT.astype(np.float64), TypeError, r"mine must be of dtype bool"),
        (LEFT.astype(np.uint8) * 2, ValueError, r"mine must hold only 0 and 1"),
        ([LEFT, LEFT[1:]], ValueError, r"mine\[1\] must have the image's shape"),
        (LEFT.tolist(), TypeError, r"mine\[0\] must be a numpy array"),
        ("mask", TypeError, r"mine must be a numpy array"),
    ],
)
def test_split_regions_names_the_argument(value, error, match):
    with pytest.raises(error, match=match):
        split_regions(value, IMAGE.shape, "mine")


def test_pair_regions_pairs_boxes_and_regions_and_skips_empty_ones():
    regions, single = split_regions([LEFT, np.zeros_like(RIGHT)], IMAGE.shape, "r")
    pairs = pair_regions([LEFT_BOX, RIGHT_BOX], regions, single, "all", "r")
    assert pairs[0][0] == LEFT_BOX and pairs[0][1] is regions[0]
    assert pairs[1][0] is None  # an empty region: nothing to occlude
    unboxed = pair_regions(None, regions, single, "all", "r")
    assert unboxed[0][0] == region_box(LEFT) and unboxed[1][0] is None
    pairs = pair_regions([None, RIGHT_BOX], split_regions([LEFT, RIGHT], IMAGE.shape, "r")[0],
                         False, "all", "r")  # fmt: skip
    assert pairs[0][0] is None and pairs[1][0] == RIGHT_BOX  # a box outside the image


def test_pair_regions_refuses_what_does_not_match():
    regions, _ = split_regions([LEFT, RIGHT], IMAGE.shape, "r")
    with pytest.raises(ValueError, match=r"r holds 2 regions but there are 3 person boxes"):
        pair_regions([LEFT_BOX, RIGHT_BOX, LEFT_BOX], regions, False, "all", "r")
    with pytest.raises(ValueError, match=r"r\[1\] \(the region of the person box .*outside"):
        pair_regions([LEFT_BOX, LEFT_BOX], regions, False, "all", "r")
    one, single = split_regions(LEFT, IMAGE.shape, "r")
    with pytest.raises(ValueError, match=r"r is one person's region.*people='random'"):
        pair_regions([LEFT_BOX, RIGHT_BOX], one, single, "random", "r")
    pairs = pair_regions([LEFT_BOX, RIGHT_BOX], one, single, "first", "r")
    assert pairs[0][1] is one[0] and pairs[1] == (RIGHT_BOX, None)


def test_occlude_people_measures_each_step_on_its_region():
    image = IMAGE.copy()
    steps = [
        PersonStep(LEFT_BOX, 0.3, 1, LEFT),
        PersonStep(RIGHT_BOX, 0.4, 2, RIGHT),
        PersonStep(RIGHT_BOX, 0.0, 3),
    ]
    out, mask, occlusions = occlude_people(occ.Rectangles(), image, steps)
    assert np.array_equal(image, IMAGE)
    for o, region, target in zip(occlusions[:2], (LEFT, RIGHT), (0.3, 0.4), strict=True):
        assert o.degree == mask[region].mean() and abs(o.degree - target) <= 0.01
        assert o.box_degree == degree_of_occlusion(mask, o.box) and o.region is region
    assert occlusions[2].kind == "none" and occlusions[2].region is None
    assert occlusions[2].degree == occlusions[2].box_degree == degree_of_occlusion(mask, RIGHT_BOX)
    again, _, _ = occlude_people(occ.Rectangles(), IMAGE, steps)
    assert np.array_equal(out, again)
