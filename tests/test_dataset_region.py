"""OccludedDataset with DictItems(region_key=...) / TupleItems(region=...): a region's degree."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bankgen import write_bank  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.adapters import BOX_DEGREE_KEY, DEGREE_KEY, FLAGS_KEY, OCCLUSION_MASK_KEY  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded, region_box  # noqa: E402
from occluders.torch import DictItems, Occluded, OccludedDataset, TupleItems  # noqa: E402

H, W = 240, 200
YY, XX = np.mgrid[:H, :W]
PERSON = ((XX + 0.5 - 60) / 35) ** 2 + ((YY + 0.5 - 120) / 90) ** 2 <= 1  # about 9,900 pixels
BOX = (20, 25, 100, 215)
IMAGE = np.random.default_rng(0).integers(1, 256, (H, W, 3), dtype=np.uint8)
KINDS = ["circles", "rectangle", "rectangles", "bars", "objects"]
KEYPOINTS = np.array([[x + 0.5, y + 0.5] for y in range(0, H, 6) for x in range(0, W, 6)])


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = tmp_path_factory.mktemp("datasetregionbank") / "bank"
    write_bank(path)
    return path


def _policy(kind="circles", bank=None, degree=0.3):
    occluder = occ.Objects(bank) if kind == "objects" else occ.build_occluder(kind)
    return occ.RandomOcclusion(occluder, degree=degree, p=1.0)


def _items(region=PERSON, bbox=BOX, **extra):
    return [{"image": IMAGE, "bbox": bbox, "person_mask": region, **extra}]


REGION = DictItems(region_key="person_mask")


@pytest.mark.parametrize("kind", KINDS)
def test_the_degree_is_the_masks_mean_over_the_region_for_every_kind(kind, bank):
    item = OccludedDataset(_items(), _policy(kind, bank), seed=0, adapter=REGION)[0]
    mask = item[OCCLUSION_MASK_KEY]
    assert item[DEGREE_KEY] == mask[PERSON].mean()
    assert abs(item[DEGREE_KEY] - 0.3) <= 0.01
    assert item[BOX_DEGREE_KEY] == degree_of_occlusion(mask, BOX) != item[DEGREE_KEY]


@pytest.mark.parametrize(
    "region",
    [PERSON.astype(np.uint8), torch.from_numpy(PERSON), torch.from_numpy(PERSON.astype(np.uint8))],
    ids=["uint8", "bool-tensor", "uint8-tensor"],
)
def test_regions_as_01_integers_and_tensors_give_the_same_result(region):
    expected = OccludedDataset(_items(), _policy(), seed=3, adapter=REGION)[0]
    item = OccludedDataset(_items(region), _policy(), seed=3, adapter=REGION)[0]
    assert item[DEGREE_KEY] == expected[DEGREE_KEY]
    assert np.array_equal(item[OCCLUSION_MASK_KEY], expected[OCCLUSION_MASK_KEY])


def test_without_a_box_the_regions_bounding_box_places_the_shapes():
    item = OccludedDataset(_items(bbox=None), _policy(), seed=0, adapter=REGION)[0]
    mask = item[OCCLUSION_MASK_KEY]
    assert item[DEGREE_KEY] == mask[PERSON].mean()
    assert item[BOX_DEGREE_KEY] == degree_of_occlusion(mask, region_box(PERSON))


def test_a_missing_region_is_the_boxs_degree():
    items = [{"image": IMAGE, "bbox": BOX}, {"image": IMAGE, "bbox": BOX, "person_mask": None}]
    ds = OccludedDataset(items, _policy(), seed=0, adapter=REGION)
    for item in (ds[0], ds[1]):
        mask = item[OCCLUSION_MASK_KEY]
        assert item[DEGREE_KEY] == item[BOX_DEGREE_KEY] == degree_of_occlusion(mask, BOX)


def test_the_box_degree_key_is_written_only_with_a_region_key_and_can_be_renamed():
    plain = OccludedDataset(_items(), _policy(), seed=0)[0]
    assert BOX_DEGREE_KEY not in plain
    assert plain[DEGREE_KEY] == degree_of_occlusion(plain[OCCLUSION_MASK_KEY], BOX)
    adapter = DictItems(region_key="person_mask", box_degree_key="box_deg", degree_key="deg")
    item = OccludedDataset(_items(), _policy(), seed=0, adapter=adapter)[0]
    assert item["deg"] == item[OCCLUSION_MASK_KEY][PERSON].mean() and "box_deg" in item


def test_a_region_outside_the_box_is_refused_naming_the_argument():
    ds = OccludedDataset(_items(bbox=(100, 25, 180, 215)), _policy(), seed=0, adapter=REGION)
    with pytest.raises(ValueError, match=r"region has .* pixels outside the box"):
        ds[0]


@pytest.mark.parametrize(
    ("region", "error", "match"),
    [
        (PERSON[:, :-1], ValueError, r"region must have the image's shape"),
        (PERSON.astype(np.float32), TypeError, r"region must be of dtype bool"),
        (torch.from_numpy(PERSON).float(), TypeError, r"region must be of dtype bool"),
        (PERSON.astype(np.uint8) * 255, ValueError, r"region must hold only 0 and 1"),
        (PERSON.tolist(), TypeError, r"region must be a bool \(H, W\) numpy array or tensor"),
        (np.zeros((H, W - 1), bool), ValueError, r"region must have the image's shape"),
        (torch.zeros((H, W)), TypeError, r"region must be of dtype bool"),
    ],
    ids=["shape", "float", "float-tensor", "0-255", "list", "empty-shape", "empty-float"],
)
def test_wrong_regions_are_refused_naming_the_argument(region, error, match):
    ds = OccludedDataset(_items(region), _policy(), seed=0, adapter=REGION)
    with pytest.raises(error, match=match):
        ds[0]


EMPTY = np.zeros((H, W), bool)


def _keys_and_types(item):
    return {k: (type(v), getattr(v, "dtype", None), getattr(v, "shape", None))
            for k, v in item.items()}  # fmt: skip


@pytest.mark.parametrize("to_tensor", [False, True])
def test_an_empty_region_leaves_the_item_unoccluded_as_the_transforms_skip_it(to_tensor):
    # A person cropped away has no pixel to measure: the item comes back unoccluded, with the
    # keys and types of an occluded one, and the other items draw what they draw without it.
    items = _items(keypoints=KEYPOINTS) * 3
    items[1] = {**items[1], "person_mask": EMPTY}
    options = {"seed": 4, "adapter": REGION, "to_tensor": to_tensor}
    ds = OccludedDataset(items, _policy(degree=(0.2, 0.6)), **options)
    full = OccludedDataset(_items(keypoints=KEYPOINTS) * 3, _policy(degree=(0.2, 0.6)), **options)
    skipped, occluded = ds[1], ds[0]
    assert skipped[DEGREE_KEY] == 0.0 and skipped[BOX_DEGREE_KEY] == 0.0
    assert type(skipped[DEGREE_KEY]) is float and type(skipped[BOX_DEGREE_KEY]) is float
    assert not skipped[OCCLUSION_MASK_KEY].any() and not skipped[FLAGS_KEY].any()
    unchanged = torch.from_numpy(IMAGE).permute(2, 0, 1) if to_tensor else IMAGE
    assert np.array_equal(np.asarray(skipped["image"]), np.asarray(unchanged))
    assert _keys_and_types(skipped) == _keys_and_types(occluded)
    assert occluded[DEGREE_KEY] > 0
    for i in (0, 2):
        assert ds[i][DEGREE_KEY] == full[i][DEGREE_KEY]
        assert np.array_equal(np.asarray(ds[i]["image"]), np.asarray(full[i]["image"]))


def test_an_empty_region_without_a_box_and_in_tuple_items_is_skipped():
    item = OccludedDataset(_items(EMPTY, bbox=None), _policy(), seed=0, adapter=REGION)[0]
    assert item[DEGREE_KEY] == item[BOX_DEGREE_KEY] == 0.0
    assert not item[OCCLUSION_MASK_KEY].any() and np.array_equal(item["image"], IMAGE)
    ds = OccludedDataset([(IMAGE, BOX, EMPTY)], _policy(), seed=0, adapter=TupleItems(region=2))
    image, _, _, mask, degree, box_degree = ds[0]
    assert degree == box_degree == 0.0 and not mask.any() and np.array_equal(image, IMAGE)
    # The item's box is still checked.
    bad = OccludedDataset(_items(EMPTY, bbox=(300, 300, 400, 400)), _policy(), seed=0,
                          adapter=REGION)  # fmt: skip
    with pytest.raises(ValueError, match="bbox"):
        bad[0]


def test_direct_calls_still_refuse_an_empty_region():
    # The rule: adapters and datasets skip a person with nothing to measure; a direct call
    # refuses it.
    with pytest.raises(ValueError, match="region must have at least one pixel"):
        occ.Circles()(IMAGE, BOX, degree=0.3, region=EMPTY)
    with pytest.raises(ValueError, match="region must have at least one pixel"):
        _policy()(IMAGE, BOX, region=EMPTY, rng=0)


def test_bad_region_keys_are_refused():
    with pytest.raises(TypeError, match="region_key must be a str"):
        DictItems(region_key=3)
    with pytest.raises(ValueError, match="region_key='occlusion_mask' names a key"):
        DictItems(region_key=OCCLUSION_MASK_KEY)


def test_inputs_are_not_modified_and_keypoint_flags_follow_the_mask():
    region, image = PERSON.copy(), IMAGE.copy()
    items = [{"image": image, "bbox": BOX, "person_mask": region, "keypoints": KEYPOINTS}]
    item = OccludedDataset(items, _policy("bars", degree=0.5), seed=1, adapter=REGION)[0]
    assert np.array_equal(region, PERSON) and np.array_equal(image, IMAGE)
    assert items[0]["image"] is image and OCCLUSION_MASK_KEY not in items[0]
    flags = keypoints_occluded(item[OCCLUSION_MASK_KEY], KEYPOINTS)
    assert 0 < flags.sum() < len(KEYPOINTS)
    assert np.array_equal(item[FLAGS_KEY], flags)
    assert item["person_mask"] is region  # passed through


def test_to_tensor_and_the_same_seed_give_the_same_result():
    a = OccludedDataset(_items(), _policy(degree=(0.1, 0.6)), seed=5, adapter=REGION)
    b = OccludedDataset(_items(), _policy(degree=(0.1, 0.6)), seed=5, adapter=REGION)
    t = OccludedDataset(
        _items(), _policy(degree=(0.1, 0.6)), seed=5, adapter=REGION, to_tensor=True
    )
    assert a[0][DEGREE_KEY] == b[0][DEGREE_KEY] == t[0][DEGREE_KEY]
    assert torch.equal(t[0][OCCLUSION_MASK_KEY], torch.from_numpy(a[0][OCCLUSION_MASK_KEY]))
    a.set_epoch(1)
    assert a[0][DEGREE_KEY] != b[0][DEGREE_KEY]


def test_pickling_keeps_the_region_key():
    ds = OccludedDataset(_items(), _policy(), seed=0, adapter=REGION)
    copied = pickle.loads(pickle.dumps(ds))
    assert copied.adapter.region_key == "person_mask"
    assert copied[0][DEGREE_KEY] == ds[0][DEGREE_KEY] == ds[0][OCCLUSION_MASK_KEY][PERSON].mean()


def test_tuple_items_read_a_region_by_position_and_append_the_box_degree():
    items = [(IMAGE, BOX, PERSON)]
    ds = OccludedDataset(items, _policy(), seed=0, adapter=TupleItems(region=2))
    image, bbox, region, mask, degree, box_degree = ds[0]
    assert region is PERSON and bbox == BOX and image.shape == IMAGE.shape
    assert degree == mask[PERSON].mean() and box_degree == degree_of_occlusion(mask, BOX)
    keypointed = TupleItems(keypoints=3, region=2)
    out = OccludedDataset([(IMAGE, BOX, PERSON, KEYPOINTS)], _policy(), seed=0, adapter=keypointed)
    assert len(out[0]) == 8 and out[0][-1] == box_degree and out[0][-2].shape == (len(KEYPOINTS),)
    with pytest.raises(ValueError, match=r"TupleItems\(region=2\)"):
        OccludedDataset([(IMAGE, BOX)], _policy(), seed=0, adapter=TupleItems(region=2))[0]


def test_an_adapter_of_ones_own_without_read_region_keeps_the_box():
    class Adapter:
        def read(self, item):
            return item["image"], item["bbox"], None

        def write(self, item, result):
            assert isinstance(result, Occluded) and result.box_degree is None
            return result.degree

    degree = OccludedDataset(_items(), _policy(), seed=0, adapter=Adapter())[0]
    assert abs(degree - 0.3) <= 0.01
