"""Occlude(aim=..., joint_radius=...): each person's shapes centred on its chosen joints."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import json
import pickle

import albumentations as A
import numpy as np
import pytest

import occluders as occ
from occluders.adapters import aim_config, aim_from_config
from occluders.albumentations import ALBUMENTATIONSX, Occlude
from occluders.core.occlusion import degree_of_occlusion

H, W = 256, 320
IMAGE = np.random.default_rng(0).integers(1, 256, (H, W, 3), dtype=np.uint8)
LEFT_BOX, RIGHT_BOX = (16, 16, 144, 240), (176, 16, 304, 240)
# A standing person in relative box coordinates, COCO-17 order.
PERSON = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),
    (0.63, 0.95), (0.37, 0.95),
])  # fmt: skip
KNEE, NOSE = 13, 0


def _points(box):
    x0, y0, x1, y1 = box
    return PERSON * (x1 - x0, y1 - y0) + (x0, y0)


POINTS = np.concatenate([_points(LEFT_BOX), _points(RIGHT_BOX)])  # 17 rows per person


def _compose(t, seed=0):
    return A.Compose(
        [t],
        bbox_params=A.BboxParams("pascal_voc"),
        keypoint_params=A.KeypointParams("xy", label_fields=["visibility"], remove_invisible=False),
        seed=seed,
    )


def _call(pipeline, points=POINTS, visibility=None, boxes=(LEFT_BOX, RIGHT_BOX), **extra):
    if visibility is None:
        visibility = np.full(len(points), 2)
    return pipeline(
        image=IMAGE, bboxes=list(boxes), keypoints=points, visibility=visibility, **extra
    )


def _occlusions(t):
    return t.get_applied_params()["occlusions"]


def test_each_persons_shapes_cover_its_chosen_joint_far_more_often_than_others():
    t = Occlude("circles", degree=0.1, p=1.0, people="all", aim=occ.Aim("left_knee"))
    pipeline = _compose(t)
    draws = 40
    knee, nose = np.zeros(2), np.zeros(2)
    for _ in range(draws):
        _call(pipeline)
        occlusions = _occlusions(t)
        assert [o.box for o in occlusions] == [LEFT_BOX, RIGHT_BOX]
        flags = t.get_applied_params()["keypoints_occluded"].reshape(2, 17)
        for o in occlusions:
            assert o.aimed is not None and set(o.aimed) == {KNEE}
        knee += flags[:, KNEE]
        nose += flags[:, NOSE]
    assert (knee == draws).all()  # centred on the knee without jitter: always covered
    assert (nose <= 0.3 * draws).all()


def test_each_person_is_aimed_at_its_own_keypoints():
    # Person 1's knees are missing: its shapes fall back to the box; person 0's stay aimed.
    vis = np.full(34, 2)
    vis[17 + 13], vis[17 + 14] = 0, 0
    t = Occlude("rectangles", degree=0.2, p=1.0, people="all", aim=occ.Aim(["left_knee", 14]))
    pipeline = _compose(t)
    for _ in range(10):
        _call(pipeline, visibility=vis)
        first, second = _occlusions(t)
        assert first.aimed is not None and set(first.aimed) <= {13, 14}
        assert second.aimed is None


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_the_degree_of_the_box_is_exact_as_without_an_aim(kind):
    t = Occlude(kind, degree=0.3, p=1.0, aim=occ.Aim("legs", jitter=0.02))
    pipeline = _compose(t)
    for _ in range(5):
        _call(pipeline, points=POINTS[:17], boxes=[LEFT_BOX])
        (o,) = _occlusions(t)
        assert abs(o.degree - 0.3) <= 0.005 and o.degree == degree_of_occlusion(o.mask, LEFT_BOX)
        assert o.aimed is not None and set(o.aimed) <= set(range(11, 17))


def test_joint_radius_measures_the_degree_on_the_joints_neighbourhood():
    aim = occ.Aim("left_knee")
    t = Occlude("rectangles", degree=0.8, p=1.0, people="all", aim=aim, joint_radius=0.2)
    pipeline = _compose(t)
    _call(pipeline)
    occlusions = _occlusions(t)
    people = zip(occlusions, (LEFT_BOX, RIGHT_BOX), (POINTS[:17], POINTS[17:]), strict=True)
    for o, box, rows in people:
        knee = aim.region(IMAGE.shape, rows, box, radius=0.2)
        assert np.array_equal(o.region, knee)
        assert o.degree == o.mask[knee].mean() and abs(o.degree - 0.8) <= 0.01
        assert o.box_degree == degree_of_occlusion(o.mask, box) and o.box_degree < 0.3
        assert o.aimed is not None and set(o.aimed) == {KNEE}


def test_a_person_whose_aimed_joints_are_all_missing_has_no_neighbourhood_to_occlude():
    vis = np.full(34, 2)
    vis[KNEE] = 0  # person 0's knee is not labelled
    t = Occlude("circles", degree=0.5, p=1.0, people="all", aim=occ.Aim(KNEE), joint_radius=0.1)
    _call(_compose(t), visibility=vis)
    occlusions = _occlusions(t)
    assert [o.box for o in occlusions] == [RIGHT_BOX]  # person 0 is skipped
    assert not occlusions[0].mask[LEFT_BOX[1] : LEFT_BOX[3], LEFT_BOX[0] : LEFT_BOX[2]].any()


def test_missing_joints_are_never_aimed_at():
    vis = np.full(34, 2)
    vis[[11, 13, 28, 30]] = 0  # each person's left hip and knee are not labelled
    points = POINTS.copy()
    points[15] = np.nan  # person 0's left ankle neither
    t = Occlude("circles", degree=0.2, p=1.0, people="all", aim=occ.Aim("left_leg"))
    pipeline = _compose(t)
    for _ in range(10):
        _call(pipeline, points=points, visibility=vis)
        first, second = _occlusions(t)
        assert first.aimed is None  # no left-leg joint left: placed over the box
        assert set(second.aimed) == {15}


def test_without_usable_joints_the_pixels_are_those_of_the_unaimed_transform():
    vis = np.zeros(34, int)
    aimed = Occlude("bars", degree=0.3, p=1.0, people="all", aim=occ.Aim("arms"))
    plain = Occlude("bars", degree=0.3, p=1.0, people="all")
    a = _call(_compose(aimed, seed=5), visibility=vis)
    b = _call(_compose(plain, seed=5), visibility=vis)
    assert np.array_equal(a["image"], b["image"])
    assert [o.aimed for o in _occlusions(aimed)] == [None, None]


def test_an_aim_leaves_the_transforms_own_draws_unchanged():
    aimed = Occlude("circles", degree=(0.1, 0.6), p=1.0, people="all", aim=occ.Aim("head"))
    plain = Occlude("circles", degree=(0.1, 0.6), p=1.0, people="all")
    for seed in range(3):
        _call(_compose(aimed, seed=seed))
        _call(_compose(plain, seed=seed))
        a, b = aimed.get_applied_params(), plain.get_applied_params()
        assert a["target_degree"] == b["target_degree"]
        assert [s.seed for s in a["occlusion_steps"]] == [s.seed for s in b["occlusion_steps"]]
        assert [o.requested for o in _occlusions(aimed)] == [
            o.requested for o in _occlusions(plain)
        ]


def test_standalone_calls_read_the_visibility_keyword():
    t = Occlude("circles", degree=0.1, p=1.0, bbox_key="person_box", aim=occ.Aim([0, KNEE]))
    vis = [2] * 17
    vis[0] = 0
    for _ in range(5):
        t(image=IMAGE, person_box=LEFT_BOX, keypoints=POINTS[:17].tolist(), visibility=vis)
        (o,) = _occlusions(t)
        assert set(o.aimed) == {KNEE}
    # Without a visibility keyword every row is labelled.
    t(image=IMAGE, person_box=LEFT_BOX, keypoints=POINTS[:17].tolist())
    assert set(_occlusions(t)[0].aimed) <= {0, KNEE}


def test_without_keypoints_an_aim_is_refused_as_the_occluders_refuse_it():
    t = Occlude("circles", degree=0.3, p=1.0, aim=occ.Aim("legs"))
    with pytest.raises(TypeError, match="keypoints"):
        A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=0)(
            image=IMAGE, bboxes=[LEFT_BOX]
        )


def test_keypoints_that_do_not_split_among_the_boxes_are_refused():
    t = Occlude("circles", degree=0.3, p=1.0, people="all", aim=occ.Aim("legs"))
    with pytest.raises(ValueError, match=r"keypoints.*33 rows.*2 boxes"):
        _call(_compose(t), points=POINTS[:33])
    too_few = Occlude("circles", degree=0.3, p=1.0, aim=occ.Aim("legs"))
    with pytest.raises(ValueError, match="16 rows"):
        _call(_compose(too_few), points=POINTS[:16], boxes=[LEFT_BOX])


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"aim": "legs"}, TypeError, "aim must be an occluders.Aim"),
        ({"aim": {"joint": "legs"}}, ValueError, "aim as a dict"),
        ({"aim": occ.Aim("legs"), "joint_radius": -0.1}, ValueError, "joint_radius"),
        ({"aim": occ.Aim("legs"), "joint_radius": True}, TypeError, "joint_radius"),
        ({"joint_radius": 0.1}, ValueError, r"joint_radius.*give aim"),
        ({"aim": occ.Aim("legs"), "joint_radius": 0.1, "region": "masks"}, ValueError,
         "joint_radius and region"),
    ],
)  # fmt: skip
def test_bad_arguments_are_refused_naming_the_argument(options, error, match):
    with pytest.raises(error, match=match):
        Occlude("circles", **options)


def test_a_kind_that_cannot_be_aimed_is_refused_when_built():
    class Fixed(occ.Occluder):
        name = "fixed_for_aim_test"

        def layout(self, rng, box):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(TypeError, match="cannot be aimed"):
        Occlude(Fixed(), aim=occ.Aim("legs"))


def test_inputs_are_not_modified():
    points = POINTS.copy()
    vis = np.full(34, 2)
    vis[3] = 0
    image = IMAGE.copy()
    t = Occlude("circles", degree=0.3, p=1.0, people="all", aim=occ.Aim("all"), joint_radius=0.1)
    out = _compose(t)(image=image, bboxes=[LEFT_BOX, RIGHT_BOX], keypoints=points, visibility=vis)
    assert np.array_equal(points, POINTS) and np.array_equal(image, IMAGE)
    assert vis[3] == 0 and (np.delete(vis, 3) == 2).all()
    assert np.allclose(np.asarray(out["keypoints"])[:, :2], POINTS)  # not moved


def test_the_same_seed_gives_the_same_result_and_another_seed_another():
    def run(seed):
        t = Occlude("rectangles", degree=0.3, p=1.0, people="all", aim=occ.Aim("arms", jitter=0.05))
        return _call(_compose(t, seed=seed))["image"]

    assert np.array_equal(run(1), run(1)) and not np.array_equal(run(1), run(2))


def test_to_dict_and_json_round_trip_the_aim(tmp_path):
    aim = occ.Aim(["left_wrist", 15], prior={"left_wrist": 3, 15: 1}, jitter=0.03)
    t = Occlude("circles", degree=0.2, p=1.0, people="all", aim=aim, joint_radius=0.15)
    saved = A.to_dict(t)["transform"]
    expected = {"joints": ["left_wrist", 15], "skeleton": "coco", "jitter": 0.03}
    assert {k: saved["aim"][k] for k in expected} == expected and saved["joint_radius"] == 0.15
    if not ALBUMENTATIONSX:  # which tags a mapping with integer keys in its own way
        assert saved["aim"]["prior"] == {"left_wrist": 3.0, 15: 1.0}
    pipeline = _compose(t, seed=4)
    A.save(pipeline, str(tmp_path / "aim.json"))
    loaded = A.load(str(tmp_path / "aim.json"))
    again = loaded.transforms[0]
    assert isinstance(again.aim, occ.Aim) and again.aim.indices == aim.indices
    assert again.aim.weights == aim.weights and again.aim.jitter == aim.jitter
    assert again.joint_radius == 0.15
    pipeline.set_random_seed(4)
    loaded.set_random_seed(4)
    assert np.array_equal(_call(pipeline)["image"], _call(loaded)["image"])
    assert [o.aimed for o in _occlusions(t)] == [o.aimed for o in _occlusions(again)]


def test_an_aim_with_a_skeleton_of_ones_own_round_trips():
    skeleton = occ.Skeleton("mine", ["a", "b", "c"], groups={"ab": [0, 1]})
    aim = occ.Aim("ab", skeleton=skeleton, names={"last": [2]}, prior=[1, 2, 5])
    config = json.loads(json.dumps(aim_config(aim)))
    back = aim_from_config(config)
    assert back.skeleton == skeleton and back.names == {"last": (2,)}
    assert back.indices == aim.indices and back.weights == aim.weights
    indexed = aim_from_config(
        json.loads(json.dumps(aim_config(occ.Aim([9, 15], prior={9: 3, 15: 1}))))
    )
    assert indexed.weights == (0.75, 0.25)


def test_pickling_keeps_the_aim():
    t = Occlude("bars", degree=0.3, p=1.0, people="all", aim=occ.Aim("legs"), joint_radius=0.2)
    again = pickle.loads(pickle.dumps(t))
    assert again.aim.indices == t.aim.indices and again.joint_radius == 0.2
    a = _call(_compose(t, seed=3))["image"]
    b = _call(_compose(again, seed=3))["image"]
    assert np.array_equal(a, b)


def test_every_frame_of_images_gets_the_same_aimed_layout():
    t = Occlude("circles", degree=0.2, p=1.0, aim=occ.Aim("head"))
    frames = np.stack([IMAGE, IMAGE])
    out = _compose(t)(
        images=frames, bboxes=[LEFT_BOX], keypoints=POINTS[:17], visibility=np.full(17, 2)
    )
    assert np.array_equal(out["images"][0], out["images"][1])
    assert not np.array_equal(out["images"][0], IMAGE)


def test_an_image_without_people_is_occluded_as_without_an_aim():
    empty = np.zeros((0, 2))
    aimed = Occlude("bars", degree=0.3, p=1.0, aim=occ.Aim("legs"))
    plain = Occlude("bars", degree=0.3, p=1.0)
    a = _call(_compose(aimed, seed=5), points=empty, boxes=())
    b = _call(_compose(plain, seed=5), points=empty, boxes=())
    assert np.array_equal(a["image"], b["image"])  # the whole image, unaimed
    (o,) = _occlusions(aimed)
    assert abs(o.degree - 0.3) <= 0.005 and o.aimed is None
    near = Occlude("bars", degree=0.3, p=1.0, aim=occ.Aim("legs"), joint_radius=0.1)
    c = _call(_compose(near), points=empty, boxes=())
    assert np.array_equal(c["image"], IMAGE)  # nothing to measure: not occluded
