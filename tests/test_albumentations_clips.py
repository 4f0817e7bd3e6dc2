"""Occlude(clip=True): albumentations' ``images`` target occluded as one coherent clip."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import pickle

import albumentations as A
import numpy as np
import pytest

import occluders as occ
from occluders.albumentations import Occlude
from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded

T, H, W = 6, 96, 112
CLIP = np.random.default_rng(0).integers(1, 256, (T, H, W, 3), dtype=np.uint8)
BOXES = [(10 + 3 * t, 8, 74 + 3 * t, 88) for t in range(T)]
K = 17
POINTS = np.random.default_rng(1).uniform(0, 1, (T * K, 2)) * (W, H)


def _occlude(**options):
    options.setdefault("kind", "circles")
    options.setdefault("degree", 0.3)
    options.setdefault("p", 1.0)
    return Occlude(clip=True, **options)


def _compose(t, keypoints=False, seed=7):
    extra = {}
    if keypoints:
        extra["keypoint_params"] = A.KeypointParams(
            "xy", label_fields=["visibility"], remove_invisible=False
        )
    return A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=seed, **extra)


def _applied(t):
    return t.get_applied_params()


@pytest.mark.parametrize("kind", ["circles", "rectangles", "bars"])
@pytest.mark.parametrize("motion", ["static", "drift", "enter"])
def test_every_frame_meets_its_degree_in_its_own_box(kind, motion):
    t = _occlude(kind=kind, motion=motion)
    out = _compose(t)(images=CLIP, bboxes=BOXES)
    params = _applied(t)
    masks, degrees = params["occlusion_masks"], params["occlusion_degrees"]
    assert masks.shape == (T, H, W) and masks.dtype == np.bool_ and degrees.shape == (T,)
    for i in range(T):
        measured = degree_of_occlusion(masks[i], BOXES[i])
        assert abs(measured - 0.3) <= 0.005 and degrees[i] == pytest.approx(measured)
    assert out["images"].shape == CLIP.shape and out["images"].dtype == CLIP.dtype
    changed = (out["images"] != CLIP).any(axis=-1)
    assert not changed[~masks].any()
    np.testing.assert_allclose(np.asarray(out["bboxes"]), np.array(BOXES), atol=1e-4)


def test_the_masks_are_those_of_clip_occluder_with_the_same_seed():
    t = _occlude(kind="circles", motion="drift", speed=(2, 3))
    out = _compose(t)(images=CLIP, bboxes=BOXES)
    params = _applied(t)
    clipper = occ.ClipOccluder(occ.Circles(), motion="drift", speed=(2, 3))
    direct = clipper(CLIP, np.array(BOXES), degree=(0.3, 0.3), rng=params["occluder_seed"])
    np.testing.assert_array_equal(params["occlusion_masks"], direct.masks)
    np.testing.assert_array_equal(out["images"], direct.images)
    assert params["occlusion_clip"].motion == "drift"


def test_a_fixed_box_for_every_frame():
    t = _occlude(bbox_key="person_box")
    _compose(t)(images=CLIP, bboxes=[], person_box=BOXES[1])
    for mask in _applied(t)["occlusion_masks"]:
        assert abs(degree_of_occlusion(mask, BOXES[1]) - 0.3) <= 0.005
    t = _occlude()
    _compose(t)(images=CLIP, bboxes=[BOXES[3]])
    for mask in _applied(t)["occlusion_masks"]:
        assert abs(degree_of_occlusion(mask, BOXES[3]) - 0.3) <= 0.005


def test_return_mask_gives_the_masks_of_every_frame():
    t = _occlude(return_mask=True)
    out = _compose(t)(images=CLIP, bboxes=BOXES)
    assert out["occlusion_mask"].shape == (T, H, W) and out["occlusion_mask"].dtype == np.uint8
    np.testing.assert_array_equal(out["occlusion_mask"], _applied(t)["occlusion_masks"])


def test_keypoint_visibility_is_lowered_per_frame():
    t = _occlude(kind="rectangles", degree=0.6)
    out = _compose(t, keypoints=True)(
        images=CLIP, bboxes=BOXES, keypoints=POINTS, visibility=[2] * (T * K)
    )
    masks = _applied(t)["occlusion_masks"]
    rows = POINTS.reshape(T, K, 2)
    expected = np.stack([keypoints_occluded(masks[i], rows[i]) for i in range(T)]).reshape(-1)
    assert expected.any() and not expected.all()
    np.testing.assert_array_equal(_applied(t)["keypoints_occluded"], expected)
    np.testing.assert_array_equal(np.asarray(out["visibility"]), np.where(expected, 1, 2))


def test_p_zero_returns_the_clip_unchanged():
    t = _occlude(p=0.0, return_mask=True)
    out = _compose(t)(images=CLIP, bboxes=BOXES)
    np.testing.assert_array_equal(out["images"], CLIP)
    assert not out["occlusion_mask"].any()


def test_inputs_are_not_mutated():
    clip, boxes = CLIP.copy(), list(BOXES)
    _compose(_occlude(kind="rectangles", degree=0.6))(images=clip, bboxes=boxes)
    np.testing.assert_array_equal(clip, CLIP)
    assert boxes == BOXES


def test_same_seed_same_clip():
    a = _compose(_occlude(motion="follow"), seed=3)(images=CLIP, bboxes=BOXES)["images"]
    b = _compose(_occlude(motion="follow"), seed=3)(images=CLIP, bboxes=BOXES)["images"]
    c = _compose(_occlude(motion="follow"), seed=4)(images=CLIP, bboxes=BOXES)["images"]
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()


@pytest.mark.parametrize("rows", [2, T + 1])
def test_boxes_not_one_per_frame_are_refused(rows):
    with pytest.raises(ValueError, match="bboxes"):
        _compose(_occlude())(images=CLIP, bboxes=[BOXES[0]] * rows)


def test_keypoints_not_per_frame_are_refused():
    with pytest.raises(ValueError, match="keypoints"):
        _compose(_occlude(), keypoints=True)(
            images=CLIP, bboxes=BOXES, keypoints=POINTS[:-1], visibility=[2] * (T * K - 1)
        )


def test_a_single_image_is_refused():
    with pytest.raises(ValueError, match="clip"):
        _compose(_occlude())(image=CLIP[0], bboxes=[BOXES[0]])


class _Nothing(occ.Occluder):
    """A kind of one's own, which clips do not take."""

    name = "nothing"

    def layout(self, image, box, rng):
        raise NotImplementedError


@pytest.mark.parametrize(
    ("options", "error", "name"),
    [
        ({"motion": "wobble"}, ValueError, "motion"),
        ({"speed": (3, 1)}, ValueError, "speed"),
        ({"kind": _Nothing()}, TypeError, "kind"),
        ({"clip": "yes"}, TypeError, "clip"),
        ({"people": "all"}, ValueError, "people"),
        ({"fill_mask": 0}, ValueError, "fill_mask"),
        ({"region": "masks"}, ValueError, "region"),
    ],
)
def test_bad_options_are_refused_by_name(options, error, name):
    with pytest.raises(error, match=name):
        _occlude(**options)


def test_motion_without_clip_is_refused():
    with pytest.raises(ValueError, match="clip"):
        Occlude(motion="static")


def test_serialisation_keeps_the_options():
    t = _occlude(kind="bars", degree=(0.2, 0.4), motion="pass", speed=(2, 5))
    saved = A.to_dict(A.Compose([t]))
    args = saved["transform"]["transforms"][0]
    assert args["clip"] is True and args["motion"] == "pass" and tuple(args["speed"]) == (2, 5)
    back = A.from_dict(saved).transforms[0]
    assert back.clip and back.motion == "pass" and tuple(back.speed) == (2.0, 5.0)
    again = pickle.loads(pickle.dumps(t))
    assert again.clip and again.motion == "pass" and tuple(again.speed) == (2.0, 5.0)
    out = _compose(again)(images=CLIP, bboxes=BOXES)
    assert _applied(again)["occlusion_masks"].shape == (T, H, W)
    assert out["images"].shape == CLIP.shape


def test_default_options_leave_images_as_frames_of_one_layout():
    # clip=False: every frame gets the first frame's layout, as before.
    t = Occlude(kind="circles", degree=0.3, p=1.0)
    out = _compose(t)(images=CLIP, bboxes=[BOXES[0]])
    changed = (out["images"] != CLIP).any(axis=-1)
    assert all((changed[i] == changed[0]).all() for i in range(T))
    assert "occlusion_masks" not in _applied(t)
