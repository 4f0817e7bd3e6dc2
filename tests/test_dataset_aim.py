"""OccludedDataset(aim=..., joint_radius=...): each item's shapes centred on its joints."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.adapters import (  # noqa: E402
    AIMED_KEY,
    BOX_DEGREE_KEY,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
)
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.torch import DictItems, OccludedDataset, TupleItems  # noqa: E402

H, W = 256, 256
BOX = (40, 16, 216, 240)
IMAGE = np.random.default_rng(0).integers(1, 256, (H, W, 3), dtype=np.uint8)
PERSON = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),
    (0.63, 0.95), (0.37, 0.95),
])  # fmt: skip
XY = PERSON * (BOX[2] - BOX[0], BOX[3] - BOX[1]) + BOX[:2]
KEYPOINTS = np.column_stack([XY, np.full(17, 2.0)])  # COCO's x, y, v
KNEE, NOSE = 13, 0


def _policy(kind="circles", degree=0.3, p=1.0):
    return occ.RandomOcclusion(kind, degree=degree, p=p)


def _items(n=1, keypoints=KEYPOINTS, **extra):
    return [{"image": IMAGE, "bbox": BOX, "keypoints": keypoints, **extra} for _ in range(n)]


def test_the_shapes_cover_the_chosen_joint_far_more_often_than_others():
    ds = OccludedDataset(_items(40), _policy(degree=0.1), seed=0, aim=occ.Aim("left_knee"))
    items = [ds[i] for i in range(40)]
    flags = np.stack([item[FLAGS_KEY] for item in items])
    assert flags[:, KNEE].all() and flags[:, NOSE].mean() <= 0.3
    for item in items:
        assert item[AIMED_KEY].dtype == np.bool_ and item[AIMED_KEY].shape == (17,)
        assert item[AIMED_KEY].nonzero()[0].tolist() == [KNEE]


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_the_degree_of_the_box_is_exact_as_without_an_aim(kind):
    ds = OccludedDataset(_items(5), _policy(kind), seed=1, aim=occ.Aim("arms", jitter=0.02))
    for i in range(5):
        item = ds[i]
        assert abs(item[DEGREE_KEY] - 0.3) <= 0.005
        assert item[DEGREE_KEY] == degree_of_occlusion(item[OCCLUSION_MASK_KEY], BOX)
        assert item[AIMED_KEY].any() and set(item[AIMED_KEY].nonzero()[0]) <= set(range(5, 11))
        assert BOX_DEGREE_KEY not in item  # the box's degree is the degree


def test_joint_radius_measures_the_degree_on_the_joints_neighbourhood():
    aim = occ.Aim("left_knee")
    ds = OccludedDataset(_items(), _policy("rectangles", 0.8), seed=2, aim=aim, joint_radius=0.2)
    item = ds[0]
    knee = aim.region(IMAGE.shape, KEYPOINTS, BOX, radius=0.2)
    mask = item[OCCLUSION_MASK_KEY]
    assert item[DEGREE_KEY] == mask[knee].mean() and abs(item[DEGREE_KEY] - 0.8) <= 0.01
    assert item[BOX_DEGREE_KEY] == degree_of_occlusion(mask, BOX) < 0.5


def test_missing_joints_are_never_aimed_at_and_none_left_falls_back_to_the_box():
    kp = KEYPOINTS.copy()
    kp[[11, 13], 2] = 0  # the left hip and knee are not labelled
    ds = OccludedDataset(_items(10, kp), _policy(), seed=3, aim=occ.Aim("left_leg"))
    for i in range(10):
        assert ds[i][AIMED_KEY].nonzero()[0].tolist() == [15]
    kp[15, :2] = np.nan  # nor the ankle: placed over the box, the pixels of no aim
    aimed = OccludedDataset(_items(3, kp), _policy(), seed=3, aim=occ.Aim("left_leg"))
    plain = OccludedDataset(_items(3, kp), _policy(), seed=3)
    for i in range(3):
        assert np.array_equal(aimed[i]["image"], plain[i]["image"])
        assert not aimed[i][AIMED_KEY].any()


def test_an_item_without_a_neighbourhood_is_not_occluded():
    kp = KEYPOINTS.copy()
    kp[KNEE, 2] = 0
    ds = OccludedDataset(_items(1, kp), _policy(), seed=0, aim=occ.Aim(KNEE), joint_radius=0.1)
    item = ds[0]
    assert item[DEGREE_KEY] == 0.0 and item[BOX_DEGREE_KEY] == 0.0
    assert not item[OCCLUSION_MASK_KEY].any() and np.array_equal(item["image"], IMAGE)
    assert not item[AIMED_KEY].any()


def _keys_and_types(item):
    return {k: (type(v), getattr(v, "dtype", None), getattr(v, "shape", None))
            for k, v in item.items()}  # fmt: skip


@pytest.mark.parametrize("to_tensor", [False, True])
def test_a_skipped_item_has_an_occluded_items_keys_and_leaves_the_others_draws(to_tensor):
    kp = KEYPOINTS.copy()
    kp[KNEE, 2] = 0
    items = _items(3)
    items[1] = {**items[1], "keypoints": kp}
    options = {"seed": 6, "to_tensor": to_tensor, "aim": occ.Aim(KNEE), "joint_radius": 0.1}
    ds = OccludedDataset(items, _policy(degree=(0.2, 0.6)), **options)
    full = OccludedDataset(_items(3), _policy(degree=(0.2, 0.6)), **options)
    skipped, occluded = ds[1], ds[0]
    assert skipped[DEGREE_KEY] == skipped[BOX_DEGREE_KEY] == 0.0 < occluded[DEGREE_KEY]
    assert not skipped[FLAGS_KEY].any() and not skipped[AIMED_KEY].any()
    assert _keys_and_types(skipped) == _keys_and_types(occluded)
    for i in (0, 2):
        assert ds[i][DEGREE_KEY] == full[i][DEGREE_KEY]
        assert np.array_equal(np.asarray(ds[i]["image"]), np.asarray(full[i]["image"]))


def test_an_aimed_item_with_an_empty_region_is_skipped_and_its_keypoints_still_checked():
    adapter = DictItems(region_key="person_mask")
    empty = np.zeros((H, W), bool)
    ds = OccludedDataset(_items(1, person_mask=empty), _policy(), seed=0, adapter=adapter,
                         aim=occ.Aim("legs"))  # fmt: skip
    item = ds[0]
    assert item[DEGREE_KEY] == item[BOX_DEGREE_KEY] == 0.0
    assert not item[OCCLUSION_MASK_KEY].any() and np.array_equal(item["image"], IMAGE)
    assert not item[FLAGS_KEY].any() and not item[AIMED_KEY].any()
    assert item[AIMED_KEY].shape == item[FLAGS_KEY].shape == (17,)
    short = OccludedDataset(_items(1, KEYPOINTS[:12], person_mask=empty), _policy(), seed=0,
                            adapter=adapter, aim=occ.Aim("legs"))  # fmt: skip
    with pytest.raises(ValueError, match="12 rows"):
        short[0]
    radius = OccludedDataset(_items(1, person_mask=empty), _policy(), seed=0, adapter=adapter,
                             aim=occ.Aim("legs"), joint_radius=0.1)  # fmt: skip
    with pytest.raises(ValueError, match=r"joint_radius.*region"):
        radius[0]


def test_one_persons_block_1_k_d_is_taken_and_other_layouts_are_refused():
    ds = OccludedDataset(_items(1, KEYPOINTS[None]), _policy(), seed=0, aim=occ.Aim("head"))
    assert ds[0][AIMED_KEY].shape == (1, 17) and ds[0][AIMED_KEY][0, :5].any()
    two = OccludedDataset(_items(1, np.stack([KEYPOINTS] * 2)), _policy(), seed=0,
                          aim=occ.Aim("head"))  # fmt: skip
    with pytest.raises(ValueError, match=r"keypoints.*one person's"):
        two[0]


def test_items_without_keypoints_are_refused_as_the_occluders_refuse_them():
    ds = OccludedDataset(_items(1, None), _policy(), seed=0, aim=occ.Aim("legs"))
    with pytest.raises(TypeError, match="keypoints"):
        ds[0]
    short = OccludedDataset(_items(1, KEYPOINTS[:12]), _policy(), seed=0, aim=occ.Aim("legs"))
    with pytest.raises(ValueError, match="12 rows"):
        short[0]


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"aim": ["legs"]}, TypeError, "aim must be an occluders.Aim"),
        ({"aim": occ.Aim("legs"), "joint_radius": float("inf")}, ValueError, "joint_radius"),
        ({"joint_radius": 0.1}, ValueError, r"joint_radius.*give aim"),
    ],
)
def test_bad_arguments_are_refused_naming_the_argument(options, error, match):
    with pytest.raises(error, match=match):
        OccludedDataset(_items(), _policy(), seed=0, **options)


def test_joint_radius_and_an_items_region_are_refused_together():
    region = np.zeros((H, W), bool)
    region[100:150, 100:150] = True
    adapter = DictItems(region_key="person_mask")
    ds = OccludedDataset(
        _items(1, person_mask=region), _policy(), seed=0, adapter=adapter, aim=occ.Aim("legs"),
        joint_radius=0.1,
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"joint_radius.*region"):
        ds[0]


def test_a_region_and_an_aim_work_together():
    region = np.zeros((H, W), bool)
    region[120:240, 60:200] = True
    adapter = DictItems(region_key="person_mask")
    ds = OccludedDataset(
        _items(1, person_mask=region), _policy(), seed=0, adapter=adapter, aim=occ.Aim("legs")
    )
    item = ds[0]
    assert abs(item[DEGREE_KEY] - 0.3) <= 0.01 and item[AIMED_KEY][11:].any()


def test_tuple_items_append_the_aimed_joints_and_the_box_degree():
    items = [(IMAGE, BOX, KEYPOINTS)]
    ds = OccludedDataset(items, _policy(degree=0.5), seed=0, adapter=TupleItems(keypoints=2),
                         aim=occ.Aim("right_arm"), joint_radius=0.15)  # fmt: skip
    _, box, kp, mask, degree, flags, box_degree, aimed = ds[0]
    assert box == BOX and kp is KEYPOINTS and abs(degree - 0.5) <= 0.01
    assert box_degree == degree_of_occlusion(mask, BOX)
    assert set(aimed.nonzero()[0]) <= {6, 8, 10} and aimed.any() and flags[aimed].all()
    plain = OccludedDataset(items, _policy(), seed=0, adapter=TupleItems(keypoints=2))
    assert len(plain[0]) == 6  # unchanged without an aim


def test_to_tensor_gives_the_aimed_joints_as_a_bool_tensor_and_tensor_keypoints_work():
    items = _items(1, torch.from_numpy(KEYPOINTS).float())
    ds = OccludedDataset(items, _policy(), seed=0, to_tensor=True, aim=occ.Aim("head"))
    aimed = ds[0][AIMED_KEY]
    assert isinstance(aimed, torch.Tensor) and aimed.dtype == torch.bool and aimed[:5].any()


def test_dict_items_write_the_aimed_joints_under_their_key():
    ds = OccludedDataset(_items(), _policy(), seed=0, adapter=DictItems(aimed_key="aimed"),
                         aim=occ.Aim("head"))  # fmt: skip
    item = ds[0]
    assert "aimed" in item and AIMED_KEY not in item and item["aimed"][:5].any()
    with pytest.raises(ValueError, match="region_key"):
        DictItems(region_key="aimed", aimed_key="aimed")


def test_inputs_are_not_modified_and_the_unoccluded_items_have_no_aimed_joint():
    kp = KEYPOINTS.copy()
    items = _items(4, kp)
    ds = OccludedDataset(items, _policy(p=0.5), seed=5, aim=occ.Aim("all"), joint_radius=0.1)
    out = [ds[i] for i in range(4)]
    assert np.array_equal(kp, KEYPOINTS) and all(i["keypoints"] is kp for i in items)
    assert all(AIMED_KEY not in i for i in items)
    for item in out:
        assert item[AIMED_KEY].any() == (item[DEGREE_KEY] > 0)


def test_the_same_seed_and_epoch_give_the_same_item_and_pickling_keeps_the_aim():
    def make(seed):
        return OccludedDataset(_items(2), _policy(degree=(0.1, 0.5)), seed=seed,
                               aim=occ.Aim("legs", jitter=0.05), joint_radius=0.2)  # fmt: skip

    a, b, c = make(7), make(7), make(8)
    assert np.array_equal(a[1]["image"], b[1]["image"])
    assert not np.array_equal(a[1]["image"], c[1]["image"])
    copied = pickle.loads(pickle.dumps(a))
    assert copied.aim.indices == a.aim.indices and copied.joint_radius == 0.2
    assert np.array_equal(copied[1]["image"], a[1]["image"])
