"""occluders.torch.Occlude(aim=..., joint_radius=...): shapes centred on each person's joints."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from torchvision import tv_tensors as tv  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.torch import (  # noqa: E402
    AIMED_KEY,
    BOX_DEGREE_KEY,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    Occlude,
)

H, W = 256, 320
LEFT_BOX, RIGHT_BOX = (16, 16, 144, 240), (176, 16, 304, 240)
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


POINTS = torch.tensor(np.stack([_points(LEFT_BOX), _points(RIGHT_BOX)]), dtype=torch.float32)


def _image():
    g = torch.Generator().manual_seed(0)
    return tv.Image(torch.randint(1, 256, (3, H, W), generator=g, dtype=torch.uint8))


def _sample(boxes=(LEFT_BOX, RIGHT_BOX), points=POINTS, visibility=None, **extra):
    sample = {"image": _image()}
    if boxes is not None:
        sample["boxes"] = tv.BoundingBoxes(list(boxes), format="XYXY", canvas_size=(H, W))
    if points is not None:
        sample["keypoints"] = tv.KeyPoints(points, canvas_size=(H, W))
        sample["visibility"] = (
            torch.full(points.shape[:-1], 2) if visibility is None else visibility
        )
    sample.update(extra)
    return sample


def _occlude(kind="circles", **options):
    options.setdefault("return_mask", True)
    options.setdefault("people", "all")
    g = torch.Generator().manual_seed(options.pop("seed", 0))
    return Occlude(kind=kind, degree=options.pop("degree", 0.3), p=1.0, generator=g, **options)


def test_each_persons_shapes_cover_its_chosen_joint_far_more_often_than_others():
    t = _occlude(degree=0.1, aim=occ.Aim("left_knee"))
    draws = 40
    knee, nose = torch.zeros(2), torch.zeros(2)
    for _ in range(draws):
        out = t(_sample())
        aimed = out[AIMED_KEY]
        assert aimed.dtype == torch.bool and aimed.shape == (2, 17)
        assert aimed[:, KNEE].all() and aimed.sum() == 2  # every shape on each one's knee
        knee += out[FLAGS_KEY][:, KNEE]
        nose += out[FLAGS_KEY][:, NOSE]
    assert (knee == draws).all() and (nose <= 0.3 * draws).all()


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_the_degree_of_the_box_is_exact_as_without_an_aim(kind):
    t = _occlude(kind, people="first", aim=occ.Aim("legs", jitter=0.02))
    for _ in range(5):
        out = t(_sample(boxes=[LEFT_BOX], points=POINTS[:1]))
        assert abs(out[DEGREE_KEY][0].item() - 0.3) <= 0.005
        aimed = out[AIMED_KEY][0]
        assert aimed.any() and not aimed[:11].any()  # only leg joints


def test_one_persons_keypoints_k_by_2_are_the_first_boxs():
    t = _occlude(people="first", aim=occ.Aim("head"))
    out = t(_sample(points=POINTS[0]))
    assert out[AIMED_KEY].shape == (17,) and out[AIMED_KEY].any()
    assert not out[AIMED_KEY][5:].any()
    with pytest.raises(ValueError, match=r"one person's.*people='all'"):
        _occlude(aim=occ.Aim("head"))(_sample(points=POINTS[0]))


def test_joint_radius_measures_the_degree_on_the_joints_neighbourhood():
    aim = occ.Aim("left_knee")
    out = _occlude("rectangles", degree=0.8, aim=aim, joint_radius=0.2)(_sample())
    mask = out[OCCLUSION_MASK_KEY].numpy()
    for i, box in enumerate((LEFT_BOX, RIGHT_BOX)):
        knee = aim.region((H, W), POINTS[i].numpy(), box, radius=0.2)
        degree = out[DEGREE_KEY][i].item()
        assert degree == pytest.approx(mask[knee].mean(), abs=1e-6)
        assert abs(degree - 0.8) <= 0.01
        assert out[BOX_DEGREE_KEY][i].item() == pytest.approx(degree_of_occlusion(mask, box))
        assert out[BOX_DEGREE_KEY][i].item() < 0.3


def test_missing_joints_are_never_aimed_at_and_no_usable_joint_falls_back_to_the_box():
    vis = torch.full((2, 17), 2)
    vis[0, [11, 13, 15]] = 0  # person 0's left leg is not labelled
    vis[1, 11] = 0
    points = POINTS.clone()
    points[1, 13] = float("nan")  # person 1's left knee neither
    t = _occlude(degree=0.2, aim=occ.Aim("left_leg"))
    for _ in range(10):
        out = t(_sample(points=points, visibility=vis))
        aimed = out[AIMED_KEY]
        assert not aimed[0].any()  # placed over the box
        assert aimed[1].nonzero().flatten().tolist() == [15]
        assert out[DEGREE_KEY][0].item() > 0.15


def test_a_person_without_a_neighbourhood_is_not_occluded():
    vis = torch.full((2, 17), 2)
    vis[0, KNEE] = 0
    out = _occlude(degree=0.5, aim=occ.Aim(KNEE), joint_radius=0.1)(_sample(visibility=vis))
    assert out[DEGREE_KEY][0].item() == 0.0 and abs(out[DEGREE_KEY][1].item() - 0.5) <= 0.01
    x0, y0, x1, y1 = LEFT_BOX
    assert not out[OCCLUSION_MASK_KEY][y0:y1, x0:x1].any()


def test_without_usable_joints_the_pixels_are_those_of_the_unaimed_transform():
    vis = torch.zeros((2, 17), dtype=torch.bool)  # a bool visibility: False is never aimed at
    a = _occlude("bars", seed=3, aim=occ.Aim("arms"))(_sample(visibility=vis))
    b = _occlude("bars", seed=3)(_sample(visibility=vis))
    assert torch.equal(a["image"], b["image"]) and not a[AIMED_KEY].any()
    assert AIMED_KEY not in b


def test_without_keypoints_an_aim_is_refused_as_the_occluders_refuse_it():
    with pytest.raises(TypeError, match="KeyPoints"):
        _occlude(aim=occ.Aim("legs"))(_sample(points=None))


def test_keypoints_of_another_count_of_people_are_refused():
    with pytest.raises(ValueError, match=r"1 people's keypoints.*2 person boxes"):
        _occlude(aim=occ.Aim("legs"))(_sample(points=POINTS[:1]))
    with pytest.raises(ValueError, match="rows"):
        _occlude(aim=occ.Aim("legs"))(_sample(points=POINTS[:, :12]))


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"aim": "legs"}, TypeError, "aim must be an occluders.Aim"),
        ({"aim": occ.Aim("legs"), "joint_radius": 0.0}, ValueError, "joint_radius"),
        ({"aim": occ.Aim("legs"), "joint_radius": "big"}, TypeError, "joint_radius"),
        ({"joint_radius": 0.1}, ValueError, r"joint_radius.*give aim"),
        ({"aim": occ.Aim("legs"), "joint_radius": 0.1, "region": "masks"}, ValueError,
         "joint_radius and region"),
    ],
)  # fmt: skip
def test_bad_arguments_are_refused_naming_the_argument(options, error, match):
    with pytest.raises(error, match=match):
        Occlude("circles", **options)


def test_inputs_are_not_modified():
    sample = _sample()
    points, vis = sample["keypoints"].clone(), sample["visibility"].clone()
    image = sample["image"].clone()
    out = _occlude(aim=occ.Aim("all"), joint_radius=0.1)(sample)
    assert torch.equal(sample["keypoints"], points) and torch.equal(sample["visibility"], vis)
    assert torch.equal(sample["image"], image) and AIMED_KEY not in sample
    assert torch.equal(out["keypoints"], points)


def test_the_same_seed_gives_the_same_result_and_an_aim_keeps_the_draws():
    arms = occ.Aim("arms", jitter=0.05)

    def run(seed, aim=arms):
        t = _occlude("rectangles", seed=seed, degree=(0.1, 0.5), aim=aim)
        return t, t(_sample())

    _, a = run(1)
    _, b = run(1)
    _, c = run(2)
    assert torch.equal(a["image"], b["image"]) and not torch.equal(a["image"], c["image"])
    # The transform's own draws (people, degrees, seeds) are those without an aim.
    t, _ = run(1)
    plain, _ = run(1, aim=None)
    g = torch.Generator().manual_seed(1)
    t.generator, plain.generator = g, torch.Generator().manual_seed(1)
    steps = t.make_params([_sample()["image"], _sample()["boxes"], _sample()["keypoints"]])
    same = plain.make_params([_sample()["image"], _sample()["boxes"]])
    assert [(s.requested, s.seed) for s in steps["steps"]] == [
        (s.requested, s.seed) for s in same["steps"]
    ]


def test_a_later_occlude_adds_its_aimed_joints():
    first = _occlude(seed=1, people="first", aim=occ.Aim("head"))
    second = _occlude(seed=2, people="first", aim=occ.Aim("left_ankle"), return_mask=False)
    out = v2.Compose([first, second])(_sample())
    assert out[AIMED_KEY][0, 15] and out[AIMED_KEY][0, :5].any()


def test_pickling_keeps_the_aim():
    t = _occlude("bars", aim=occ.Aim("legs"), joint_radius=0.2)
    copied = pickle.loads(pickle.dumps(t))
    assert copied.aim.indices == t.aim.indices and copied.joint_radius == 0.2
    assert torch.equal(t(_sample())[DEGREE_KEY], copied(_sample())[DEGREE_KEY])


def _no_people():
    """An image without people: no boxes, no keypoints."""
    return {
        "image": _image(),
        "boxes": tv.BoundingBoxes(torch.zeros((0, 4)), format="XYXY", canvas_size=(H, W)),
        "keypoints": tv.KeyPoints(torch.zeros((0, 17, 2)), canvas_size=(H, W)),
    }


def test_an_image_without_people_is_occluded_as_without_an_aim():
    aimed = _occlude("bars", seed=3, aim=occ.Aim("legs"))(_no_people())
    plain = _occlude("bars", seed=3)(_no_people())
    assert torch.equal(aimed["image"], plain["image"])  # the whole image, unaimed
    assert abs(float(aimed[DEGREE_KEY]) - 0.3) <= 0.005
    # Measured on the joints' neighbourhood, there is nothing to measure: not occluded.
    near = _occlude(aim=occ.Aim("legs"), joint_radius=0.1)(_no_people())
    assert torch.equal(near["image"], _image()) and not bool(near[OCCLUSION_MASK_KEY].any())
