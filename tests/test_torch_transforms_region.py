"""occluders.torch.Occlude(region=...): the degree of each person's tv_tensors.Mask."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

import torchvision  # noqa: E402
from bankgen import write_bank  # noqa: E402
from torchvision import tv_tensors as tv  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded, region_box  # noqa: E402
from occluders.torch import (  # noqa: E402
    BOX_DEGREE_KEY,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    Occlude,
    PerBoxLabels,
)

H, W = 240, 200
YY, XX = np.mgrid[:H, :W]
LEFT = ((XX + 0.5 - 50) / 30) ** 2 + ((YY + 0.5 - 120) / 90) ** 2 <= 1  # about 8,500 pixels
RIGHT = ((XX + 0.5 - 150) / 30) ** 2 + ((YY + 0.5 - 120) / 90) ** 2 <= 1
LEFT_BOX, RIGHT_BOX = (15, 25, 85, 215), (115, 25, 185, 215)
KINDS = ["circles", "rectangle", "rectangles", "bars", "objects"]
GRID = torch.tensor([[x + 0.5, y + 0.5] for y in range(0, H, 6) for x in range(0, W, 6)])


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = tmp_path_factory.mktemp("torchregionbank") / "bank"
    write_bank(path)
    return str(path)


def _image():
    g = torch.Generator().manual_seed(0)
    return tv.Image(torch.randint(1, 256, (3, H, W), generator=g, dtype=torch.uint8))


def _masks(*regions, dtype=torch.uint8):
    return tv.Mask(torch.from_numpy(np.stack(regions)).to(dtype))


def _sample(boxes=(LEFT_BOX, RIGHT_BOX), masks=None, **extra):
    sample = {"image": _image()}
    if boxes is not None:
        sample["boxes"] = tv.BoundingBoxes(list(boxes), format="XYXY", canvas_size=(H, W))
    sample["masks"] = _masks(LEFT, RIGHT) if masks is None else masks
    sample.update(extra)
    return sample


def _occlude(kind="circles", bank=None, **options):
    if kind == "objects":
        options["bank"] = bank
    options.setdefault("region", "masks")
    options.setdefault("return_mask", True)
    g = torch.Generator().manual_seed(options.pop("seed", 0))
    return Occlude(kind=kind, degree=options.pop("degree", 0.3), p=1.0, generator=g, **options)


@pytest.mark.parametrize("kind", KINDS)
def test_the_degree_is_the_masks_mean_over_each_region_for_every_kind(kind, bank):
    out = _occlude(kind, bank, people="all")(_sample())
    mask = out[OCCLUSION_MASK_KEY].numpy()
    degrees, box_degrees = out[DEGREE_KEY].tolist(), out[BOX_DEGREE_KEY].tolist()
    for i, (region, box) in enumerate(((LEFT, LEFT_BOX), (RIGHT, RIGHT_BOX))):
        assert degrees[i] == np.float32(mask[region].mean())
        assert box_degrees[i] == np.float32(degree_of_occlusion(mask, box))
        assert degrees[i] > 0.25
    assert out[DEGREE_KEY].dtype == out[BOX_DEGREE_KEY].dtype == torch.float32


def test_one_person_is_occluded_on_its_region_to_the_requested_degree():
    out = _occlude("rectangles")(_sample())  # people="first"
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert abs(out[DEGREE_KEY][0].item() - 0.3) <= 0.01
    assert not mask[:, 100:].any()  # the right person is not occluded
    assert out[DEGREE_KEY][1].item() == 0.0 and out[BOX_DEGREE_KEY][1].item() == 0.0


def test_a_single_hw_mask_is_the_first_boxs_region():
    out = _occlude("bars")(_sample(masks=tv.Mask(torch.from_numpy(LEFT))))
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert out[DEGREE_KEY][0].item() == np.float32(mask[LEFT].mean())
    # The second row has no region: its degree is its box's.
    assert out[DEGREE_KEY][1].item() == out[BOX_DEGREE_KEY][1].item()
    with pytest.raises(ValueError, match=r"region='masks'.*one person's region.*people='first'"):
        _occlude(people="all")(_sample(masks=tv.Mask(torch.from_numpy(LEFT))))


def test_without_boxes_each_region_is_a_person_placed_over_its_bounding_box():
    out = _occlude("circles", people="all")(_sample(boxes=None))
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert out[DEGREE_KEY].shape == (2,)
    for i, region in enumerate((LEFT, RIGHT)):
        assert out[DEGREE_KEY][i].item() == np.float32(mask[region].mean()) > 0.25
        box_degree = np.float32(degree_of_occlusion(mask, region_box(region)))
        assert out[BOX_DEGREE_KEY][i].item() == box_degree


def test_the_mask_under_the_key_is_used_among_several():
    semantic = tv.Mask(torch.zeros(H, W, dtype=torch.uint8))  # listed first, all background
    sample = {"semantic": semantic, **_sample()}
    out = _occlude(people="all")(sample)
    assert out[DEGREE_KEY][0].item() == np.float32(out[OCCLUSION_MASK_KEY].numpy()[LEFT].mean())
    # Only the Mask named is read: "masks" (left, right) would not lie inside these boxes.
    sample = _sample(boxes=(RIGHT_BOX, LEFT_BOX), person_masks=_masks(RIGHT, LEFT))
    out = _occlude(region="person_masks", people="all")(sample)
    mask = out[OCCLUSION_MASK_KEY].numpy()
    expected = [np.float32(mask[RIGHT].mean()), np.float32(mask[LEFT].mean())]
    assert out[DEGREE_KEY].tolist() == expected
    assert out[BOX_DEGREE_KEY][0].item() == np.float32(degree_of_occlusion(mask, RIGHT_BOX))


def test_the_region_may_be_in_the_target_of_an_image_target_pair():
    target = {"boxes": tv.BoundingBoxes([LEFT_BOX], format="XYXY", canvas_size=(H, W))}
    target["masks"] = _masks(LEFT)
    image, out = _occlude()(_image(), target)
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert out[DEGREE_KEY][0].item() == np.float32(mask[LEFT].mean())
    assert (image != _image()).any()


def test_a_region_outside_its_box_is_refused_naming_the_argument():
    with pytest.raises(ValueError, match=r"region='masks'.*\[1\].*outside the box"):
        _occlude(people="all")(_sample(masks=_masks(LEFT, LEFT)))


@pytest.mark.parametrize(
    ("masks", "error", "match"),
    [
        (_masks(LEFT), ValueError, r"region='masks'.*1 regions but there are 2 person boxes"),
        (_masks(LEFT, RIGHT, dtype=torch.float32), TypeError, r"region='masks'.*dtype"),
        (_masks(LEFT * 255, RIGHT), ValueError, r"region='masks'.*\[0\].*only 0 and 1"),
        (tv.Mask(torch.zeros(2, H, W - 1, dtype=torch.bool)), ValueError, r"region='masks'"),
        (tv.Mask(torch.zeros(1, 2, H, W, dtype=torch.bool)), ValueError, r"region='masks'"),
        (torch.from_numpy(np.stack([LEFT, RIGHT])), TypeError, r"must be a tv_tensors.Mask"),
    ],
    ids=["count", "float", "0-255", "width", "4d", "plain-tensor"],
)
def test_wrong_regions_are_refused_naming_the_argument(masks, error, match):
    with pytest.raises(error, match=match):
        _occlude(people="all")(_sample(masks=masks))


def test_a_missing_key_and_bad_options_are_refused():
    sample = _sample()
    del sample["masks"]
    with pytest.raises(ValueError, match=r"region='masks'.*does not have.*'boxes'"):
        _occlude()(sample)
    with pytest.raises(TypeError, match="region must be None or the sample key"):
        Occlude(region=1)
    with pytest.raises(ValueError, match="region='occlusion_mask' names a key Occlude writes"):
        Occlude(region=OCCLUSION_MASK_KEY)


def test_an_empty_region_leaves_its_person_unoccluded():
    empty = np.zeros_like(LEFT)
    out = _occlude(people="all")(_sample(masks=_masks(empty, RIGHT)))
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert out[DEGREE_KEY][0].item() == 0.0
    assert out[DEGREE_KEY][1].item() == np.float32(mask[RIGHT].mean()) > 0.25


def test_inputs_are_not_modified_and_fill_mask_paints_the_regions_after_measuring():
    sample = _sample()
    image, masks = sample["image"].clone(), sample["masks"].clone()
    out = _occlude("rectangles", people="all", fill_mask=0)(sample)
    assert torch.equal(sample["image"], image) and torch.equal(sample["masks"], masks)
    mask = out[OCCLUSION_MASK_KEY].numpy()
    assert out[DEGREE_KEY][0].item() == np.float32(mask[LEFT].mean()) > 0.25
    assert not out["masks"][0][torch.from_numpy(mask)].any()


def test_keypoint_flags_and_visibility_follow_the_occlusion_mask():
    visibility = torch.full((len(GRID),), 2, dtype=torch.int64)
    sample = _sample(keypoints=tv.KeyPoints(GRID, canvas_size=(H, W)), visibility=visibility)
    out = _occlude("bars", degree=0.5, people="all")(sample)
    flags = torch.from_numpy(keypoints_occluded(out[OCCLUSION_MASK_KEY].numpy(), GRID.numpy()))
    assert 0 < flags.sum() < len(GRID)
    assert torch.equal(out[FLAGS_KEY], flags)
    assert torch.equal(out["visibility"], torch.where(flags, 1, 2))


def test_the_same_seed_gives_the_same_result():
    a = _occlude(seed=4, degree=(0.1, 0.6))(_sample())
    b = _occlude(seed=4, degree=(0.1, 0.6))(_sample())
    assert torch.equal(a["image"], b["image"]) and torch.equal(a[DEGREE_KEY], b[DEGREE_KEY])
    c = _occlude(seed=5, degree=(0.1, 0.6))(_sample())
    assert not torch.equal(a["image"], c["image"])
    by_box = _occlude(seed=4, degree=(0.1, 0.6), region=None)(_sample())
    assert BOX_DEGREE_KEY not in by_box  # written only where regions are read


def test_pickling_keeps_the_region():
    t = _occlude(people="all")
    copied = pickle.loads(pickle.dumps(t))
    assert copied.region == "masks"
    assert torch.equal(t(_sample())[DEGREE_KEY], copied(_sample())[DEGREE_KEY])


@pytest.mark.skipif(
    tuple(int(v) for v in torchvision.__version__.split("+")[0].split(".")[:2]) < (0, 25),
    reason="torchvision < 0.25's SanitizeBoundingBoxes indexes the (H, W) occlusion mask by box",
)
def test_after_a_flip_the_region_moves_with_the_image_and_sanitize_keeps_the_degrees():
    pipeline = v2.Compose(
        [
            v2.RandomHorizontalFlip(p=1.0),
            _occlude(people="all"),
            v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels()),
        ]
    )
    sample = _sample(labels=torch.tensor([1, 2]))
    out = pipeline(sample)
    mask = out[OCCLUSION_MASK_KEY].numpy()
    flipped = [LEFT[:, ::-1], RIGHT[:, ::-1]]
    assert out[DEGREE_KEY].tolist() == [np.float32(mask[r].mean()) for r in flipped]
    assert out[BOX_DEGREE_KEY].shape == (2,)
