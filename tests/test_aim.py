"""Occluders aimed at joints, per image: shapes centred on chosen keypoints, the degree exact."""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import pytest
import vocgen

import occluders as occ
from occluders.bank import split_bank
from occluders.core import control
from occluders.core.occlusion import degree_of_occlusion
from occluders.voc import VocRules, extract_voc

H, W = 256, 256
DRAWS = 150

# A standing person, facing the camera, in relative box coordinates (COCO-17 order).
PERSON = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),   # head
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),   # arms
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),   # hips, knees
    (0.63, 0.95), (0.37, 0.95),                                             # ankles
])  # fmt: skip

COCO_GROUPS = {
    "head": (0, 1, 2, 3, 4),
    "torso": (5, 6, 11, 12),
    "arms": (5, 6, 7, 8, 9, 10),
    "left_arm": (5, 7, 9),
    "right_arm": (6, 8, 10),
    "legs": (11, 12, 13, 14, 15, 16),
    "left_leg": (11, 13, 15),
    "right_leg": (12, 14, 16),
    "all": tuple(range(17)),
}
H36M_GROUPS = {
    "head": (9, 10),
    "torso": (0, 1, 4, 7, 8, 11, 14),
    "arms": (11, 12, 13, 14, 15, 16),
    "left_arm": (11, 12, 13),
    "right_arm": (14, 15, 16),
    "legs": (1, 2, 3, 4, 5, 6),
    "left_leg": (4, 5, 6),
    "right_leg": (1, 2, 3),
    "all": tuple(range(17)),
}
COCO_JOINTS = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip
H36M_JOINTS = (
    "pelvis", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle",
    "spine", "thorax", "neck", "head_top", "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)  # fmt: skip
GROUP_CHOICES = ("head", "torso", "arms", "left_arm", "right_arm", "legs", "left_leg", "right_leg")


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A bank of ellipses, stars, rectangles and rings, some cut straight by the image border."""
    root = tmp_path_factory.mktemp("aimvoc")
    vocgen.make_devkit(root, 30, seed=5, size=(240, 180), special=False)
    out = root / "bank"
    rules = VocRules(
        include_truncated=True, include_difficult=True, exclude_classes=(), min_area=300
    )
    extract_voc(root, out, rules, workers=1)
    split_bank(out, 0.3, seed=0)
    return out


KIND_NAMES = ("circles", "rectangle", "rectangles", "bars", "objects", "mixture")


def _kind(name, bank_path):
    if name == "objects":
        return occ.Objects(bank_path)
    if name == "mixture":
        return occ.Mixture([*occ.GEOMETRIC_KINDS, occ.Objects(bank_path)])
    return occ.make_occluder(name)


def _image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def _person(box, rng=None, visibility=True) -> np.ndarray:
    """COCO-17 keypoints (17, 3) of a person filling ``box``, visibility 2."""
    x0, y0, x1, y1 = box
    xy = PERSON * (x1 - x0, y1 - y0) + (x0, y0)
    if rng is not None:  # a little pose noise, staying inside the box
        xy = xy + rng.normal(0, 0.02, xy.shape) * (x1 - x0, y1 - y0)
        xy = np.clip(xy, (x0, y0), (x1 - 1e-3, y1 - 1e-3))
    if not visibility:
        return xy
    return np.concatenate([xy, np.full((17, 1), 2.0)], axis=1)


def _random_box(rng) -> tuple[int, int, int, int]:
    bw, bh = int(rng.integers(64, 201)), int(rng.integers(64, 201))
    x0, y0 = int(rng.integers(0, W - bw + 1)), int(rng.integers(0, H - bh + 1))
    return (x0, y0, x0 + bw, y0 + bh)


def _covers(res, keypoints) -> np.ndarray:
    return res.occluded(np.asarray(keypoints)[:, :2])


# ---------------------------------------------------------------------------------------------
# Names


@pytest.mark.parametrize(("skeleton", "groups"), [("coco", COCO_GROUPS), ("h36m", H36M_GROUPS)])
def test_group_names_resolve_to_their_joints(skeleton, groups):
    for group, indices in groups.items():
        assert occ.Aim(group, skeleton=skeleton).indices == indices, group
    assert occ.SKELETONS[skeleton].groups == groups


@pytest.mark.parametrize(("skeleton", "joints"), [("coco", COCO_JOINTS), ("h36m", H36M_JOINTS)])
def test_each_joint_resolves_by_name(skeleton, joints):
    assert occ.SKELETONS[skeleton].joints == joints
    for i, name in enumerate(joints):
        assert occ.Aim(name, skeleton=skeleton).indices == (i,)


def test_lists_mix_names_groups_and_indices_into_sorted_unique_joints():
    aim = occ.Aim(["left_leg", "left_knee", 0, "head"])
    assert aim.indices == (0, 1, 2, 3, 4, 11, 13, 15)
    assert occ.Aim(13).indices == (13,)
    assert occ.Aim([16, 2], skeleton=None).indices == (2, 16)


def test_a_mapping_of_ones_own_names():
    names = {"feet": [15, 16], "chin": 0, "legs": (13, 14)}  # "legs" takes the user's meaning
    aim = occ.Aim(["feet", "chin", "legs"], names=names)
    assert aim.indices == (0, 13, 14, 15, 16)
    assert occ.Aim(["feet"], skeleton=None, names=names).indices == (15, 16)


@pytest.mark.parametrize(
    ("kwargs", "error", "words"),
    [
        ({"joints": "left_kne"}, ValueError, ["joints", "'left_kne'", "left_knee", "legs"]),
        ({"joints": "pelvis"}, ValueError, ["joints", "'pelvis'", "coco", "nose"]),
        ({"joints": "head_top", "skeleton": "h36m"}, None, []),
        ({"joints": "nose", "skeleton": None}, ValueError, ["joints", "'nose'", "indices"]),
        ({"joints": "nose", "skeleton": "smpl"}, ValueError, ["skeleton", "'smpl'", "h36m"]),
        ({"joints": []}, ValueError, ["joints", "at least one"]),
        ({"joints": -1}, ValueError, ["joints", "-1", "non-negative"]),
        ({"joints": 1.5}, TypeError, ["joints", "1.5"]),
        ({"joints": True}, TypeError, ["joints"]),
        ({"joints": "legs", "jitter": -0.1}, ValueError, ["jitter", "-0.1"]),
        ({"joints": "legs", "jitter": math.nan}, ValueError, ["jitter"]),
        ({"joints": "legs", "jitter": "big"}, TypeError, ["jitter"]),
        ({"joints": "legs", "names": {"x": "y"}}, TypeError, ["names", "'x'"]),
        ({"joints": "legs", "names": {3: 1}}, TypeError, ["names"]),
        ({"joints": ["left_knee", "nose"], "prior": [1.0]}, ValueError, ["prior", "17", "1"]),
        ({"joints": "legs", "prior": {"nose": 1.0}}, ValueError, ["prior", "'nose'", "legs"]),
        ({"joints": ["left_knee", 0], "prior": {13: 1.0}}, ValueError, ["prior", "no weight", "0"]),
        ({"joints": "legs", "prior": [0.0] * 17}, ValueError, ["prior", "positive"]),
        ({"joints": "legs", "prior": [-1.0] * 17}, ValueError, ["prior", "non-negative"]),
        ({"joints": "legs", "prior": [math.inf] * 17}, ValueError, ["prior", "finite"]),
        ({"joints": "legs", "prior": "uniform"}, TypeError, ["prior"]),
    ],
)
def test_bad_aims_are_refused_naming_the_argument(kwargs, error, words):
    if error is None:
        occ.Aim(**kwargs)
        return
    with pytest.raises(error) as info:
        occ.Aim(**kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_prior_forms_give_the_same_weights():
    per_joint = [0.0] * 17
    per_joint[9], per_joint[16] = 3.0, 1.0
    a = occ.Aim(["left_wrist", "right_ankle"], prior=per_joint)
    b = occ.Aim(["left_wrist", "right_ankle"], prior={"left_wrist": 3, 16: 1})
    c = occ.Aim(["left_wrist", "right_ankle"])
    assert a.weights == b.weights == (0.75, 0.25)
    assert c.weights == (0.5, 0.5)
    assert "Aim(" in repr(a) and "left_wrist" in repr(a)


# ---------------------------------------------------------------------------------------------
# The degree contract


def _check(res, box, requested, region=None):
    assert res.box == box
    assert res.degree == degree_of_occlusion(res.mask, res.box, region)
    assert res.requested == requested
    pixels = res.region_pixels
    covered = round(res.degree * pixels)
    assert not control.misses(covered, pixels, requested, 0.002)
    return abs(res.degree - requested)


@pytest.mark.parametrize("name", KIND_NAMES)
def test_degree_contract_when_aimed(bank_path, name):
    kind = _kind(name, bank_path)
    rng = np.random.default_rng(3)
    image = _image(0)
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for i in range(DRAWS):
            box = _random_box(rng)
            keypoints = _person(box, rng)
            aim = occ.Aim(GROUP_CHOICES[i % len(GROUP_CHOICES)], jitter=(i % 3) * 0.05)
            requested = float(rng.uniform(0.05, 0.7))
            res = kind(image, box, degree=requested, rng=i, aim=aim, keypoints=keypoints)
            assert res.aimed is not None and set(res.aimed) <= set(aim.indices)
            errors.append(_check(res, box, requested))
    errors = np.array(errors)
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-5:]
    assert errors.max() <= 0.02


@pytest.mark.parametrize("name", KIND_NAMES)
def test_degree_contract_on_a_region_when_aimed(bank_path, name):
    kind = _kind(name, bank_path)
    rng = np.random.default_rng(4)
    image = _image(1)
    yy, xx = np.mgrid[:H, :W]
    errors = []
    for i in range(DRAWS // 3):
        x0, y0 = int(rng.integers(0, 60)), int(rng.integers(0, 60))
        box = (x0, y0, x0 + int(rng.integers(120, 197)), y0 + int(rng.integers(120, 197)))
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        a, b = (box[2] - box[0]) / 2, (box[3] - box[1]) / 2
        region = ((xx + 0.5 - cx) / a) ** 2 + ((yy + 0.5 - cy) / b) ** 2 <= 1  # inscribed ellipse
        requested = float(rng.uniform(0.05, 0.7))
        res = kind(image, box, degree=requested, rng=i, region=region,
                   aim=occ.Aim("arms"), keypoints=_person(box, rng))  # fmt: skip
        assert res.aimed is not None
        errors.append(_check(res, box, requested, region))
    errors = np.array(errors)
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-5:]
    assert errors.max() <= 0.02


# ---------------------------------------------------------------------------------------------
# Where the shapes go


@pytest.mark.parametrize("name", KIND_NAMES)
def test_chosen_joints_are_covered_more_often(bank_path, name):
    kind = _kind(name, bank_path)
    image = _image(2)
    box = (40, 20, 200, 240)
    keypoints = _person(box)
    aim = occ.Aim("left_knee")
    aimed_hits = np.zeros(17)
    plain_hits = np.zeros(17)
    n = 80
    for seed in range(n):
        res = kind(image, box, degree=0.1, rng=seed, aim=aim, keypoints=keypoints)
        assert set(res.aimed) == {13}
        aimed_hits += _covers(res, keypoints)
        plain_hits += _covers(kind(image, box, degree=0.1, rng=seed), keypoints)
    others = [j for j in range(17) if j not in (11, 13, 14, 15)]  # far from the left knee
    assert aimed_hits[13] / n >= 0.95
    assert aimed_hits[13] / n >= 3 * aimed_hits[others].mean() / n
    assert aimed_hits[13] > 2 * plain_hits[13]  # about 10% of draws cover it on the box


def test_each_shape_is_centred_on_its_joint():
    image = np.zeros((H, W), np.uint8)
    box = (16, 16, 240, 240)
    keypoints = _person(box)
    for seed in range(20):
        res = occ.Circles(count=1)(image, box, degree=0.03, rng=seed,
                                   aim=occ.Aim("torso"), keypoints=keypoints)  # fmt: skip
        (joint,) = res.aimed
        ys, xs = np.nonzero(res.mask)
        assert abs(xs.mean() + 0.5 - keypoints[joint, 0]) <= 0.75
        assert abs(ys.mean() + 0.5 - keypoints[joint, 1]) <= 0.75
        rect = occ.Rectangle()(image, box, degree=0.02, rng=seed,
                               aim=occ.Aim("torso"), keypoints=keypoints)  # fmt: skip
        (joint,) = rect.aimed
        ys, xs = np.nonzero(rect.mask)
        assert xs.min() >= box[0] and xs.max() < box[2]  # still inside the box
        if xs.min() > box[0] and xs.max() < box[2] - 1:  # not pushed in by the box's edge
            assert abs((xs.min() + xs.max() + 1) / 2 - keypoints[joint, 0]) <= 1.0
        if ys.min() > box[1] and ys.max() < box[3] - 1:
            assert abs((ys.min() + ys.max() + 1) / 2 - keypoints[joint, 1]) <= 1.0
        assert rect.occluded(keypoints[[joint], :2])[0]


def test_a_rectangle_near_the_edge_is_pushed_into_the_box_and_still_covers_its_joint():
    image = np.zeros((H, W), np.uint8)
    box = (50, 50, 150, 200)
    keypoints = np.array([[50.2, 199.5, 2.0]])
    for seed in range(10):
        res = occ.Rectangle()(image, box, degree=0.2, rng=seed, aim=occ.Aim(0),
                              keypoints=keypoints)  # fmt: skip
        ys, xs = np.nonzero(res.mask)
        assert xs.min() == 50 and ys.max() == 199  # in the box's corner
        assert res.occluded(keypoints)[0]


def test_aimed_counts_follow_the_prior():
    """Prior 3:1 on two far-apart joints, one small shape: the picks are binomial(n, 3/4)."""
    image = np.zeros((H, W), np.uint8)
    box = (20, 20, 236, 236)
    keypoints = _person(box)
    aim = occ.Aim(["left_wrist", "right_ankle"], prior={"left_wrist": 3, "right_ankle": 1})
    n = 400
    picks = []
    for seed in range(n):
        res = occ.Rectangle()(image, box, degree=0.02, rng=seed, aim=aim, keypoints=keypoints)
        (joint,) = res.aimed
        picks.append(joint)
        covered = _covers(res, keypoints)
        assert covered[joint] and not covered[[9, 16][joint == 9]]  # the pick, not the other
    wrist = picks.count(9)
    # 4 standard deviations of binomial(400, 0.75): sqrt(400 * 0.75 * 0.25) = 8.7.
    assert abs(wrist - 0.75 * n) <= 35, wrist
    assert wrist + picks.count(16) == n
    # Several shapes: each picks its joint by the prior, independently.
    shapes = []
    for seed in range(60):
        res = occ.Circles(count=(4, 8))(image, box, degree=0.1, rng=seed, aim=aim,
                                        keypoints=keypoints)  # fmt: skip
        shapes.extend(res.aimed)
    share = shapes.count(9) / len(shapes)
    assert abs(share - 0.75) <= 4 * math.sqrt(0.75 * 0.25 / len(shapes)), share


def test_jitter_spreads_the_centres_by_its_fraction_of_the_box_height():
    image = np.zeros((400, 400), np.uint8)
    box = (0, 0, 400, 400)
    keypoints = np.array([[200.0, 200.0]])
    offsets = []
    for seed in range(200):
        res = occ.Circles(count=1)(image, box, degree=0.002, rng=seed,
                                   aim=occ.Aim(0, jitter=0.05), keypoints=keypoints)  # fmt: skip
        ys, xs = np.nonzero(res.mask)
        offsets.append((xs.mean() + 0.5 - 200, ys.mean() + 0.5 - 200))
    sd = np.std(np.array(offsets), axis=0)
    assert np.all(np.abs(sd - 0.05 * 400) <= 0.2 * 0.05 * 400), sd  # 20 px, within 20%


# ---------------------------------------------------------------------------------------------
# Missing joints


@pytest.mark.parametrize("name", KIND_NAMES)
def test_missing_joints_are_never_aimed_at(bank_path, name):
    kind = _kind(name, bank_path)
    image = _image(3)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    keypoints[13, 2] = 0  # not labelled
    keypoints[14, :2] = np.nan  # unlabelled, as NaN
    keypoints[15, :2] = (10.0, 10.0)  # outside the box
    for seed in range(30):
        res = kind(image, box, degree=0.3, rng=seed, aim=occ.Aim("legs"), keypoints=keypoints)
        assert res.aimed and set(res.aimed) <= {11, 12, 16}


@pytest.mark.parametrize("name", KIND_NAMES)
def test_with_no_joint_left_the_shapes_go_over_the_box_and_the_result_says_so(bank_path, name):
    kind = _kind(name, bank_path)
    image = _image(4)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    keypoints[[11, 13, 15], 2] = 0
    keypoints[12, :2] = np.nan
    keypoints[[14, 16], :2] = -5.0
    for seed in range(5):
        res = kind(image, box, degree=0.3, rng=seed, aim=occ.Aim("legs"), keypoints=keypoints)
        plain = kind(image, box, degree=0.3, rng=seed)
        assert res.aimed is None and plain.aimed is None
        np.testing.assert_array_equal(res.mask, plain.mask)
        np.testing.assert_array_equal(res.image, plain.image)
        assert res.degree == plain.degree


def test_two_column_keypoints_use_nan_for_missing():
    image = _image(5)
    box = (30, 30, 200, 230)
    keypoints = _person(box, visibility=False)
    keypoints[13] = np.nan
    for seed in range(20):
        res = occ.Circles()(image, box, degree=0.2, rng=seed, aim=occ.Aim(["left_knee", "nose"]),
                            keypoints=keypoints)  # fmt: skip
        assert set(res.aimed) == {0}


# ---------------------------------------------------------------------------------------------
# The degree of a joint's neighbourhood


def test_a_joint_neighbourhood_is_the_union_of_discs_clipped_to_the_box():
    box = (50, 40, 150, 240)  # 200 high: radius 0.1 is 20 pixels
    keypoints = np.array([[60.0, 100.0, 2], [140.0, 230.0, 2], [100.0, 100.0, 0]])
    region = occ.joint_region((H, W), keypoints, [0, 1, 2], box, radius=0.1)
    assert region.dtype == np.bool_ and region.shape == (H, W)
    yy, xx = np.mgrid[:H, :W]
    discs = np.zeros((H, W), bool)
    for x, y in keypoints[:2, :2]:  # the third is not labelled: no disc
        discs |= (xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 <= 20.0**2
    inbox = np.zeros((H, W), bool)
    inbox[40:240, 50:150] = True
    np.testing.assert_array_equal(region, discs & inbox)
    aim = occ.Aim([0, 1, 2])
    np.testing.assert_array_equal(aim.region((H, W), keypoints, box, radius=0.1), region)
    # A tiny radius still holds the joint's own pixel.
    tiny = occ.joint_region((H, W), keypoints, [0], box, radius=1e-6)
    assert tiny.sum() == 1 and tiny[100, 60]
    with pytest.raises(ValueError, match=r"keypoints.*none of the joints \(2\)"):
        occ.joint_region((H, W), keypoints, [2], box)
    with pytest.raises(ValueError, match=r"radius"):
        occ.joint_region((H, W), keypoints, [0], box, radius=0)


@pytest.mark.parametrize("name", KIND_NAMES)
def test_cover_the_left_knee_80_percent(bank_path, name):
    kind = _kind(name, bank_path)
    image = _image(6)
    rng = np.random.default_rng(7)
    aim = occ.Aim("left_knee")
    errors = []
    for seed in range(DRAWS):
        x0, y0 = int(rng.integers(0, 60)), int(rng.integers(0, 30))
        box = (x0, y0, x0 + int(rng.integers(120, 190)), y0 + int(rng.integers(190, 226)))
        keypoints = _person(box, rng)
        # Discs of 38 to 45 pixels: regions of 4,096 pixels or more, as the region contract.
        knee = aim.region(image.shape, keypoints, box, radius=0.2)
        assert knee.sum() >= 4096
        res = kind(image, box, degree=0.8, rng=seed, region=knee, aim=aim, keypoints=keypoints)
        assert res.degree == degree_of_occlusion(res.mask, box, knee)
        assert res.aimed is not None and set(res.aimed) == {13}
        errors.append(abs(res.degree - 0.8))
    errors = np.array(errors)
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-5:]
    assert errors.max() <= 0.02


# ---------------------------------------------------------------------------------------------
# Results, inputs, randomness, policies


def test_the_result_says_which_joints_were_aimed_at():
    image = _image(7)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    res = occ.Circles(count=5)(image, box, degree=0.3, rng=1, aim=occ.Aim("arms"),
                               keypoints=keypoints)  # fmt: skip
    assert isinstance(res.aimed, tuple) and len(res.aimed) == 5
    assert all(type(j) is int and j in (5, 6, 7, 8, 9, 10) for j in res.aimed)
    assert f"aimed={res.aimed!r}" in repr(res)
    plain = occ.Circles(count=5)(image, box, degree=0.3, rng=1)
    assert plain.aimed is None and "aimed" not in repr(plain)
    assert occ.Circles()(image, box, degree=0.0, rng=1, aim=occ.Aim("arms"),
                         keypoints=keypoints).aimed is None  # fmt: skip


@pytest.mark.parametrize("name", KIND_NAMES)
def test_inputs_are_not_mutated_and_results_are_deterministic(bank_path, name):
    kind = _kind(name, bank_path)
    image = _image(8)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    keypoints.flags.writeable = False
    region = occ.joint_region(image.shape, keypoints, [9, 10, 13], box, radius=0.2)
    copies = (image.copy(), keypoints.copy(), region.copy())
    aim = occ.Aim(["left_wrist", "right_wrist", "left_knee"], jitter=0.05)
    a = kind(image, box, degree=0.5, rng=np.random.default_rng(9), aim=aim, keypoints=keypoints,
             region=region)  # fmt: skip
    b = kind(image, box, degree=0.5, rng=np.random.default_rng(9), aim=aim, keypoints=keypoints,
             region=region)  # fmt: skip
    for before, now in zip(copies, (image, keypoints, region), strict=True):
        np.testing.assert_array_equal(before, now)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(a.image, b.image)
    assert a.aimed == b.aimed and a.degree == b.degree
    assert a.aimed == kind(image, box, degree=0.5, rng=9, aim=aim, keypoints=keypoints,
                           region=region).aimed  # fmt: skip


def test_policies_aim_too():
    image = _image(9)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    policy = occ.RandomOcclusion(["circles", "bars"], degree=(0.1, 0.5), p=1.0)
    for seed in range(10):
        res = policy(image, box, rng=seed, aim=occ.Aim("head"), keypoints=keypoints)
        assert res.kind in ("circles", "bars") and set(res.aimed) <= set(range(5))
    skipped = occ.RandomOcclusion("circles", p=0.0)(image, box, rng=0, aim=occ.Aim("head"),
                                                     keypoints=keypoints)  # fmt: skip
    assert skipped.kind == "none" and skipped.aimed is None


class Dots(occ.Occluder):
    """A kind of one's own without declared draws: it cannot be aimed."""

    name = "test-aim-dots"

    def layout(self, rng, box):
        x0, y0, x1, y1 = box
        x, y = x0 + rng.random() * (x1 - x0), y0 + rng.random() * (y1 - y0)
        return occ.Layout((occ.Disk(x, y, 1.0, subpixel=True),), 2.0, 4.0 * (x1 - x0 + y1 - y0), 0)


def test_bad_calls_are_refused_naming_the_argument():
    image = _image(10)
    box = (30, 30, 200, 230)
    keypoints = _person(box)
    aim = occ.Aim("legs")
    with pytest.raises(TypeError, match=r"aim=.*keypoints"):
        occ.Circles()(image, box, degree=0.3, aim=aim)
    with pytest.raises(TypeError, match=r"aim must be an occluders\.Aim"):
        occ.Circles()(image, box, degree=0.3, aim="legs", keypoints=keypoints)
    with pytest.raises(ValueError, match=r"keypoints must have shape \(K, 2\) or \(K, 3\)"):
        occ.Circles()(image, box, degree=0.3, aim=aim, keypoints=keypoints[:, 0])
    with pytest.raises(ValueError, match=r"joints.*16.*keypoints have 12"):
        occ.Circles()(image, box, degree=0.3, aim=aim, keypoints=keypoints[:12])
    with pytest.raises(TypeError, match=r"Dots cannot be aimed.*DRAWS"):
        Dots()(image, box, degree=0.3, aim=aim, keypoints=keypoints)
    # Unaimed, the same kind works, and keypoints alone change nothing.
    plain = Dots()(image, box, degree=0.3, rng=0)
    with_keypoints = Dots()(image, box, degree=0.3, rng=0, keypoints=keypoints)
    np.testing.assert_array_equal(plain.mask, with_keypoints.mask)


def test_an_aimed_occlusion_keeps_its_other_fields():
    image = _image(11)
    box = (30, 30, 200, 230)
    res = occ.Bars()(image, box, degree=0.3, rng=2, aim=occ.Aim("torso"), keypoints=_person(box))
    assert res.kind == "bars" and res.region is None and res.box_degree == res.degree
    assert repr(res).startswith("Occlusion(kind='bars', degree=")
