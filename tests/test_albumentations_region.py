"""Occlude(region=...): the degree of each person's mask (``mask``, ``masks`` or a key)."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import pickle

import albumentations as A
import numpy as np
import pytest
from bankgen import write_bank

from occluders.albumentations import Occlude
from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded, region_box

H, W = 240, 200
IMAGE = np.random.default_rng(0).integers(1, 256, (H, W, 3), dtype=np.uint8)
YY, XX = np.mgrid[:H, :W]
# Two people side by side: ellipses of about 8,500 pixels each, inside their boxes.
LEFT = (((XX + 0.5 - 50) / 30) ** 2 + ((YY + 0.5 - 120) / 90) ** 2 <= 1).astype(np.uint8)
RIGHT = ((XX + 0.5 - 150) / 30) ** 2 + ((YY + 0.5 - 120) / 90) ** 2 <= 1
LEFT_BOX, RIGHT_BOX = (15, 25, 85, 215), (115, 25, 185, 215)
KINDS = ["circles", "rectangle", "rectangles", "bars", "objects"]
GRID = np.array([[x + 0.5, y + 0.5] for y in range(0, H, 6) for x in range(0, W, 6)])


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = tmp_path_factory.mktemp("regionbank") / "bank"
    write_bank(path)
    return str(path)


def _occlude(kind, bank, **options):
    if kind == "objects":
        options.setdefault("bank", bank)
    return Occlude(kind=kind, degree=options.pop("degree", 0.3), p=1.0, **options)


def _compose(t, **params):
    return A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=7, **params)


def _applied(t):
    return t.get_applied_params()


@pytest.mark.parametrize("kind", KINDS)
def test_the_degree_is_the_masks_mean_over_the_region_for_every_kind(kind, bank):
    t = _occlude(kind, bank, region="mask")
    out = _compose(t)(image=IMAGE, mask=LEFT, bboxes=[LEFT_BOX])
    occlusion = _applied(t)["occlusion"]
    region = LEFT.astype(bool)
    assert occlusion.kind == kind and occlusion.box == LEFT_BOX
    assert occlusion.degree == occlusion.mask[region].mean()
    assert abs(occlusion.degree - 0.3) <= 0.01
    assert occlusion.box_degree == degree_of_occlusion(occlusion.mask, LEFT_BOX)
    assert np.array_equal(occlusion.region, region)
    assert np.array_equal(out["image"], occlusion.image)


def test_several_people_each_on_its_own_region(bank):
    t = _occlude("rectangles", bank, region="masks", people="all")
    out = _compose(t)(image=IMAGE, masks=[LEFT, RIGHT], bboxes=[LEFT_BOX, RIGHT_BOX])
    occlusions = _applied(t)["occlusions"]
    assert [o.box for o in occlusions] == [LEFT_BOX, RIGHT_BOX]
    mask = occlusions[0].mask
    assert mask is occlusions[1].mask  # one mask: the whole call's
    for o, region in zip(occlusions, (LEFT.astype(bool), RIGHT), strict=True):
        assert np.array_equal(o.region, region)
        assert o.degree == mask[region].mean() and abs(o.degree - 0.3) <= 0.01
        assert o.box_degree == degree_of_occlusion(mask, o.box)
    assert len(out["masks"]) == 2 and np.array_equal(out["masks"][0], LEFT)  # not painted


def test_masks_as_an_array_and_with_a_channel_axis_read_the_same(bank):
    results = []
    for masks in ([LEFT, RIGHT], np.stack([LEFT, RIGHT]), np.stack([LEFT, RIGHT])[..., None]):
        t = _occlude("circles", bank, region="masks", people="all")
        _compose(t)(image=IMAGE, masks=masks, bboxes=[LEFT_BOX, RIGHT_BOX])
        results.append([o.degree for o in _applied(t)["occlusions"]])
    assert results[0] == results[1] == results[2]


def test_random_people_occludes_one_person_on_its_own_region(bank):
    seen = set()
    for seed in range(12):
        t = _occlude("rectangle", bank, region="masks", people="random")
        pipeline = A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=seed)
        pipeline(image=IMAGE, masks=[LEFT, RIGHT], bboxes=[LEFT_BOX, RIGHT_BOX])
        (o,) = _applied(t)["occlusions"]
        region = LEFT.astype(bool) if o.box == LEFT_BOX else RIGHT
        assert np.array_equal(o.region, region) and o.degree == o.mask[region].mean()
        seen.add(o.box)
    assert seen == {LEFT_BOX, RIGHT_BOX}


def test_without_boxes_each_region_is_a_person_placed_over_its_bounding_box(bank):
    t = _occlude("circles", bank, region="masks", people="all")
    t(image=IMAGE, masks=[LEFT, RIGHT])  # standalone, no bboxes
    occlusions = _applied(t)["occlusions"]
    assert [o.box for o in occlusions] == [region_box(LEFT.astype(bool)), region_box(RIGHT)]
    for o, region in zip(occlusions, (LEFT.astype(bool), RIGHT), strict=True):
        assert o.degree == o.mask[region].mean()
    t = _occlude("bars", bank, region="mask", bbox_key=None)
    t(image=IMAGE, mask=RIGHT)
    occlusion = _applied(t)["occlusion"]
    assert occlusion.box == region_box(RIGHT) and occlusion.degree == occlusion.mask[RIGHT].mean()


def test_a_region_under_a_key_of_ones_own_moves_with_earlier_geometric_transforms(bank):
    t = _occlude("rectangles", bank, region="person_mask")
    pipeline = A.Compose(
        [A.HorizontalFlip(p=1.0), t],
        bbox_params=A.BboxParams("pascal_voc"),
        additional_targets={"person_mask": "mask"},
        strict=True,
        seed=3,
    )
    # AlbumentationsX wants an additional target's canonical target (mask) in the call too.
    out = pipeline(image=IMAGE, person_mask=LEFT, mask=np.zeros_like(LEFT), bboxes=[LEFT_BOX])
    flipped = LEFT[:, ::-1].astype(bool)
    occlusion = _applied(t)["occlusion"]
    assert occlusion.box == (W - LEFT_BOX[2], LEFT_BOX[1], W - LEFT_BOX[0], LEFT_BOX[3])
    assert np.array_equal(occlusion.region, flipped)
    assert occlusion.degree == occlusion.mask[flipped].mean()
    assert np.array_equal(out["person_mask"], LEFT[:, ::-1])


def test_a_pixel_box_and_a_region_under_keys_of_ones_own_standalone(bank):
    t = _occlude("circles", bank, region="person_mask", bbox_key="person_box")
    t(image=IMAGE, person_mask=RIGHT, person_box=RIGHT_BOX)
    occlusion = _applied(t)["occlusion"]
    assert occlusion.box == RIGHT_BOX and occlusion.degree == occlusion.mask[RIGHT].mean()


def test_a_region_outside_its_box_is_refused_naming_the_argument(bank):
    t = _occlude("circles", bank, region="mask")
    with pytest.raises(ValueError, match=r"region='mask'.*outside the box"):
        _compose(t)(image=IMAGE, mask=LEFT, bboxes=[RIGHT_BOX])
    t = _occlude("circles", bank, region="masks", people="all")
    with pytest.raises(ValueError, match=r"region='masks'.*\[1\].*outside the box"):
        _compose(t)(image=IMAGE, masks=[LEFT, LEFT], bboxes=[LEFT_BOX, RIGHT_BOX])


@pytest.mark.parametrize(
    ("region", "data", "error", "match"),
    [
        ("masks", {"masks": [LEFT]}, ValueError, r"region='masks'.*1 regions but there are 2"),
        ("mask", {"mask": LEFT.astype(np.float32)}, TypeError, r"region='mask'.*dtype"),
        ("mask", {"mask": LEFT * 255}, ValueError, r"region='mask'.*only 0 and 1"),
        ("mask", {"mask": np.stack([LEFT] * 3, -1)}, ValueError, r"region='mask'.*shape"),
        ("mask", {}, ValueError, r"region='mask'.*pass mask="),
        ("masks", {"masks": LEFT}, ValueError, r"region='masks'.*one \(H, W\) mask per person"),
    ],
    ids=["count", "float", "0-255", "channels", "missing", "one-mask-as-masks"],
)
def test_wrong_regions_are_refused_naming_the_argument(bank, region, data, error, match):
    t = _occlude("circles", bank, region=region, people="all")
    with pytest.raises(error, match=match):
        _standalone(t, data)


def _standalone(t, data):
    boxes = [(x0 / W, y0 / H, x1 / W, y1 / H) for x0, y0, x1, y1 in (LEFT_BOX, RIGHT_BOX)]
    return t(image=IMAGE, bboxes=np.array(boxes), **data)


def test_one_mask_with_several_boxes_needs_people_first(bank):
    t = _occlude("circles", bank, region="mask", people="all")
    with pytest.raises(ValueError, match=r"region='mask'.*one person's region.*people='first'"):
        _compose(t)(image=IMAGE, mask=LEFT, bboxes=[LEFT_BOX, RIGHT_BOX])
    t = _occlude("circles", bank, region="mask")  # people="first": the first box's region
    _compose(t)(image=IMAGE, mask=LEFT, bboxes=[LEFT_BOX, RIGHT_BOX])
    occlusion = _applied(t)["occlusion"]
    assert occlusion.box == LEFT_BOX and occlusion.degree == occlusion.mask[LEFT == 1].mean()


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"region": 3}, (TypeError, ValueError), "region"),  # albumentations' schema first
        ({"region": "bboxes"}, ValueError, "region='bboxes' is a standard albumentations"),
        ({"region": "box", "bbox_key": "box"}, ValueError, "region and bbox_key"),
        ({"region": "visibility"}, ValueError, "region and visibility"),
    ],
)
def test_bad_region_options_are_refused(options, error, match):
    with pytest.raises(error, match=match):
        Occlude(kind="circles", **options)


def test_an_empty_region_leaves_its_person_unoccluded(bank):
    t = _occlude("circles", bank, region="masks", people="all")
    empty = np.zeros_like(LEFT)
    out = _compose(t)(image=IMAGE, masks=[empty, RIGHT], bboxes=[LEFT_BOX, RIGHT_BOX])
    (o,) = _applied(t)["occlusions"]
    assert o.box == RIGHT_BOX and o.degree == o.mask[RIGHT].mean() > 0
    assert np.array_equal(out["masks"][0], empty)


def test_inputs_are_not_modified(bank):
    image, left, right = IMAGE.copy(), LEFT.copy(), RIGHT.copy()
    t = _occlude("rectangles", bank, region="masks", people="all", fill_mask=0)
    out = _compose(t)(image=image, masks=[left, right], bboxes=[LEFT_BOX, RIGHT_BOX])
    assert np.array_equal(image, IMAGE) and np.array_equal(left, LEFT)
    assert np.array_equal(right, RIGHT)
    occlusions = _applied(t)["occlusions"]
    # fill_mask paints the returned masks, after the degrees were measured on the inputs
    assert not out["masks"][0][occlusions[0].mask].any()
    assert occlusions[0].degree == occlusions[0].mask[LEFT == 1].mean() > 0


def test_keypoint_flags_and_visibility_follow_the_occlusion_mask(bank):
    t = _occlude("bars", bank, region="mask", degree=0.5)
    pipeline = A.Compose(
        [t],
        bbox_params=A.BboxParams("pascal_voc"),
        keypoint_params=A.KeypointParams("xy", label_fields=["visibility"], remove_invisible=False),
        seed=1,
    )
    visibility = np.full(len(GRID), 2, np.int64)
    out = pipeline(image=IMAGE, mask=LEFT, bboxes=[LEFT_BOX], keypoints=GRID, visibility=visibility)
    applied = _applied(t)
    flags = keypoints_occluded(applied["occlusion"].mask, GRID)
    assert 0 < flags.sum() < len(GRID)
    np.testing.assert_array_equal(applied["keypoints_occluded"], flags)
    np.testing.assert_array_equal(np.asarray(out["visibility"]), np.where(flags, 1, 2))


def test_the_same_seed_gives_the_same_result_and_the_region_does_not_change_the_draws(bank):
    def run(region):
        t = _occlude("circles", bank, region=region, degree=(0.1, 0.6))
        out = _compose(t)(image=IMAGE, mask=LEFT, bboxes=[LEFT_BOX])
        return out["image"], _applied(t)

    a, params_a = run("mask")
    b, params_b = run("mask")
    assert np.array_equal(a, b)
    assert params_a["occlusion"].degree == params_b["occlusion"].degree
    _, by_box = run(None)
    assert by_box["target_degree"] == params_a["target_degree"]
    assert by_box["occluder_seed"] == params_a["occluder_seed"]
    assert by_box["occlusion"].region is None


def test_to_dict_from_dict_and_pickling_keep_the_region(bank):
    t = _occlude("circles", bank, region="masks", people="all")
    saved = A.to_dict(_compose(t))
    assert saved["transform"]["transforms"][0]["region"] == "masks"
    loaded = A.from_dict(saved)
    assert loaded.transforms[0].region == "masks"
    copied = pickle.loads(pickle.dumps(_compose(t)))
    assert copied.transforms[0].region == "masks"
    outs = []
    for pipeline in (_compose(t), copied, loaded):
        pipeline.set_random_seed(11)
        outs.append(pipeline(image=IMAGE, masks=[LEFT, RIGHT], bboxes=[LEFT_BOX, RIGHT_BOX]))
        occlusions = pipeline.transforms[0].get_applied_params()["occlusions"]
        assert occlusions[1].degree == occlusions[1].mask[RIGHT].mean()
    assert np.array_equal(outs[0]["image"], outs[1]["image"])
    assert np.array_equal(outs[0]["image"], outs[2]["image"])
