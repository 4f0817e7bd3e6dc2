"""Occlude(add_people=True): the people occ.People pastes as rows of bboxes, keypoints, masks."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import pickle
import sys
from pathlib import Path

import albumentations as A
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import peoplegen as pg

import occluders as occ
from occluders.albumentations import Occlude

H, W = 240, 320
IMAGE = np.full((H, W, 3), 30, np.uint8)
LEFT_BOX, RIGHT_BOX = (20, 20, 150, 230), (170, 20, 300, 230)
K = 17


def _points(box):
    x0, y0, x1, y1 = box
    return pg.LAYOUT * (x1 - x0, y1 - y0) + (x0, y0)


POINTS = np.concatenate([_points(LEFT_BOX), _points(RIGHT_BOX)])  # 17 rows per person


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    return pg.write_people_bank(tmp_path_factory.mktemp("people") / "bank")


def _occlude(bank, **options):
    options.setdefault("degree", 0.4)
    options.setdefault("p", 1.0)
    options.setdefault("add_people", True)
    return Occlude("people", kind_params={"people": {"bank": str(bank)}}, **options)


def _compose(t, *, more=(), seed=0, box_labels=True, keypoint_labels=("visibility",)):
    return A.Compose(
        [t, *more],
        bbox_params=A.BboxParams("pascal_voc", label_fields=["box_labels"] if box_labels else []),
        keypoint_params=A.KeypointParams(
            "xy", label_fields=list(keypoint_labels), remove_invisible=False
        ),
        seed=seed,
    )


def _call(pipeline, boxes=(LEFT_BOX,), labels=None, **extra):
    points = np.concatenate([_points(b) for b in boxes]) if boxes else POINTS[:K]
    kwargs = {"image": IMAGE, "bboxes": list(boxes), "keypoints": points}
    kwargs["visibility"] = extra.pop("visibility", np.full(len(points), 2))
    if labels is not None:
        kwargs["box_labels"] = labels
    kwargs.update(extra)
    return pipeline(**kwargs)


def _applied(pipeline):
    return pipeline.transforms[0].get_applied_params()


def _pasted(pipeline):
    """The people each step pasted, in the order of the rows."""
    return [p for o in _applied(pipeline)["occlusions"] for p in getattr(o, "pasted", ())]


def _rows(out, n_people):
    boxes = np.array(out["bboxes"], np.float64)[n_people:]
    keypoints = np.asarray(out["keypoints"], np.float64)[n_people * K :].reshape(-1, K, 2)
    visibility = np.asarray(out["visibility"])[n_people * K :].reshape(-1, K)
    return boxes, keypoints, visibility


def test_the_rows_are_the_pasted_people_of_the_same_call(bank):
    pipeline = _compose(_occlude(bank))
    checked = 0
    for _ in range(6):
        out = _call(pipeline, labels=["person"])
        (step,) = _applied(pipeline)["occlusion_steps"]
        # The same occluder, called on its own with the step's seed, pastes the same people.
        alone = occ.People(bank)(IMAGE, bbox=step.box, degree=step.requested, rng=step.seed)
        assert np.array_equal(out["image"], alone.image)
        boxes, keypoints, visibility = _rows(out, 1)
        assert len(boxes) == len(alone.pasted) >= 1
        for i, person in enumerate(alone.pasted):
            assert tuple(boxes[i]) == pytest.approx(person.box, abs=1e-3)
            expected = np.nan_to_num(person.keypoints)  # unlabelled: 0, 0, 0
            np.testing.assert_allclose(keypoints[i], expected[:, :2], atol=1e-3)
            assert visibility[i].tolist() == expected[:, 2].tolist()
        assert out["box_labels"] == ["person"] * (1 + len(boxes))  # the occluded person's label
        assert len(out["keypoints"]) == K * (1 + len(boxes))
        checked += len(boxes)
    assert checked >= 6


def test_visible_pasted_keypoints_lie_on_their_persons_pixels(bank):
    pipeline = _compose(_occlude(bank, people="all", people_masks=True))
    seen = 0
    for _ in range(8):
        masks = np.zeros((2, H, W), np.uint8)
        out = _call(pipeline, boxes=(LEFT_BOX, RIGHT_BOX), labels=["a", "b"], masks=masks)
        boxes, keypoints, visibility = _rows(out, 2)
        extra = np.asarray(out["masks"])[2:].astype(bool)
        assert len(extra) == len(boxes) and not np.asarray(out["masks"])[:2].any()
        for i in range(len(boxes)):
            ys, xs = np.nonzero(extra[i])
            assert tuple(boxes[i]) == pytest.approx((xs.min(), ys.min(), xs.max() + 1,
                                                     ys.max() + 1), abs=1e-3)  # fmt: skip
            later = extra[i + 1 :].any(axis=0)
            for (x, y), v in zip(keypoints[i], visibility[i], strict=True):
                if v != 2:
                    continue
                r, c = int(np.floor(y)), int(np.floor(x))
                assert extra[i][r, c] and not later[r, c]  # shown: its person, in front
                assert (out["image"][r, c] != 30).any()  # a pasted pixel, not the background
                seen += 1
    assert seen >= 40


def test_rows_and_counts_are_unchanged_without_the_option(bank):
    masks = np.zeros((1, H, W), np.uint8)
    for options in ({"add_people": False}, {}):
        t = _occlude(bank, **options) if options else Occlude("people", degree=0.4, p=1.0,
                     kind_params={"people": {"bank": str(bank)}})  # fmt: skip
        pipeline = _compose(t)
        out = _call(pipeline, labels=["person"], masks=masks)
        assert len(out["bboxes"]) == 1 and len(out["keypoints"]) == K
        assert len(out["visibility"]) == K and len(out["masks"]) == 1
        assert len(_pasted(pipeline)) >= 1  # people were pasted all the same


def test_several_people_rows_follow_the_steps_and_copy_each_owners_label(bank):
    pipeline = _compose(_occlude(bank, people="all"))
    for _ in range(5):
        out = _call(pipeline, boxes=(LEFT_BOX, RIGHT_BOX), labels=["left", "right"])
        occlusions = _applied(pipeline)["occlusions"]
        counts = [len(o.pasted) for o in occlusions]
        assert [o.box for o in occlusions] == [LEFT_BOX, RIGHT_BOX]
        boxes, _, visibility = _rows(out, 2)
        assert len(boxes) == sum(counts)
        assert out["box_labels"][2:] == ["left"] * counts[0] + ["right"] * counts[1]
        np.testing.assert_allclose(boxes, [p.box for o in occlusions for p in o.pasted], atol=1e-3)
        # The first person's people lie behind the second's: what the second step drew over
        # them lowers their visibility, as People does within one step.
        first = [np.nan_to_num(p.keypoints) for p in occlusions[0].pasted]
        union = np.zeros((H, W), bool)
        for p in occlusions[1].pasted:
            union |= p.mask
        for i, kp in enumerate(first):
            for j, (x, y, v) in enumerate(kp):
                covered = v == 2 and union[int(np.floor(y)), int(np.floor(x))]
                assert visibility[i, j] == (1 if covered else v)


def test_other_kinds_add_no_rows(bank):
    circles = _compose(Occlude("circles", degree=0.3, p=1.0, add_people=True))
    out = _call(circles, labels=["person"])
    assert len(out["bboxes"]) == 1 and len(out["keypoints"]) == K
    mixture = occ.Mixture([occ.Circles(), occ.People(bank)])
    pipeline = _compose(Occlude(mixture, degree=0.4, p=1.0, add_people=True))
    kinds = set()
    for _ in range(12):
        out = _call(pipeline, labels=["person"])
        (occlusion,) = _applied(pipeline)["occlusions"]
        kinds.add(occlusion.kind)
        pasted = getattr(occlusion, "pasted", ())
        assert len(out["bboxes"]) == 1 + len(pasted)
        assert (occlusion.kind == "people") == (len(pasted) > 0)
    assert kinds == {"circles", "people"}


def test_label_fill_values(bank):
    # A value of one's own, in a string field (albumentations encodes it as a new class).
    pipeline = _compose(_occlude(bank, people_label="crowd"))
    out = _call(pipeline, labels=["person"])
    assert out["box_labels"][0] == "person" and len(out["box_labels"]) >= 2
    assert set(out["box_labels"][1:]) == {"crowd"}
    # In a numeric field.
    out = _call(pipeline := _compose(_occlude(bank, people_label=7)), labels=np.array([1]))
    assert out["box_labels"].tolist() == [1] + [7] * (len(out["bboxes"]) - 1)
    # Keypoint label fields other than visibility: the owner's joint labels by default, or the
    # value given.
    names = [f"j{j}" for j in range(K)]
    for label, expect in ((None, names), ("pasted", ["pasted"] * K)):
        t = _occlude(bank, people_label=label)
        pipeline = _compose(t, keypoint_labels=("visibility", "joints"))
        out = _call(pipeline, labels=["person"], joints=names)
        n = len(out["bboxes"]) - 1
        assert out["joints"][:K] == names and out["joints"][K:] == expect * n
        if label is not None:
            assert out["box_labels"][1:] == [label] * n
    # A boolean visibility field: True where the pasted keypoint is seen (v = 2).
    pipeline = _compose(_occlude(bank))
    out = _call(pipeline, labels=["person"], visibility=np.ones(K, bool))
    pasted = _pasted(pipeline)
    expected = np.concatenate([np.nan_to_num(p.keypoints)[:, 2] == 2 for p in pasted])
    assert np.asarray(out["visibility"])[K:].tolist() == expected.tolist()


def test_a_later_horizontal_flip_moves_the_rows_with_the_image(bank):
    plain = _compose(_occlude(bank), seed=3)
    flipped = _compose(_occlude(bank), more=[A.HorizontalFlip(p=1.0)], seed=3)
    for _ in range(3):
        a = _call(plain, labels=["person"])
        b = _call(flipped, labels=["person"])
        assert np.array_equal(b["image"], a["image"][:, ::-1])
        boxes_a, boxes_b = np.array(a["bboxes"]), np.array(b["bboxes"])
        assert len(boxes_a) == len(boxes_b) >= 2
        np.testing.assert_allclose(boxes_b[:, [0, 2]], W - boxes_a[:, [2, 0]], atol=1e-3)
        np.testing.assert_allclose(boxes_b[:, [1, 3]], boxes_a[:, [1, 3]], atol=1e-3)
        ka, kb = np.asarray(a["keypoints"]), np.asarray(b["keypoints"])
        # The pasted rows move as the call's own rows do (albumentations' keypoint flip).
        mirror = kb[0, 0] + ka[0, 0]
        assert abs(mirror - W) <= 1
        np.testing.assert_allclose(kb[:, 0], mirror - ka[:, 0], atol=1e-3)
        np.testing.assert_allclose(kb[:, 1], ka[:, 1], atol=1e-3)
        assert np.array_equal(a["visibility"], b["visibility"])


def test_inputs_are_not_modified(bank):
    pipeline = _compose(_occlude(bank, people_masks=True))
    image, points = IMAGE.copy(), _points(LEFT_BOX)
    visibility, masks, boxes = np.full(K, 2), np.zeros((1, H, W), np.uint8), [LEFT_BOX]
    labels = ["person"]
    out = pipeline(image=image, bboxes=boxes, keypoints=points, visibility=visibility,
                   box_labels=labels, masks=masks)  # fmt: skip
    assert len(out["bboxes"]) >= 2
    assert np.array_equal(image, IMAGE) and np.array_equal(points, _points(LEFT_BOX))
    assert (visibility == 2).all() and not masks.any() and masks.shape == (1, H, W)
    assert boxes == [LEFT_BOX] and labels == ["person"]


def test_the_same_seed_gives_the_same_rows(bank):
    def rows(seed):
        pipeline = _compose(_occlude(bank, degree=(0.2, 0.6)), seed=seed)
        return [_call(pipeline, labels=["person"]) for _ in range(3)]

    first, again, other = rows(5), rows(5), rows(6)
    for a, b in zip(first, again, strict=True):
        assert np.array_equal(a["bboxes"], b["bboxes"])
        assert np.array_equal(a["keypoints"], b["keypoints"])
    assert any(
        len(a["bboxes"]) != len(c["bboxes"]) or not np.array_equal(a["bboxes"], c["bboxes"])
        for a, c in zip(first, other, strict=True)
    )


@pytest.mark.parametrize(
    ("options", "error", "name"),
    [
        ({"add_people": "yes"}, TypeError, "add_people"),
        ({"add_people": 1}, TypeError, "add_people"),
        ({"people_masks": True}, ValueError, "people_masks"),
        ({"add_people": True, "people_masks": "yes"}, TypeError, "people_masks"),
        ({"people_label": 3}, ValueError, "people_label"),
        ({"add_people": True, "people_label": [1, 2]}, TypeError, "people_label"),
        ({"add_people": True, "people_label": float("nan")}, ValueError, "people_label"),
    ],
)  # fmt: skip
def test_bad_option_values_are_refused_by_name(bank, options, error, name):
    with pytest.raises(error, match=name):
        Occlude("people", kind_params={"people": {"bank": str(bank)}}, **options)


def test_keypoints_that_do_not_split_into_people_are_refused(bank):
    pipeline = _compose(_occlude(bank))
    with pytest.raises(ValueError, match="add_people"):
        pipeline(image=IMAGE, bboxes=[LEFT_BOX], box_labels=["person"],
                 keypoints=_points(LEFT_BOX)[:5], visibility=np.full(5, 2))  # fmt: skip
    # Without the occluded person's row to copy from, a label field needs people_label.
    t = _occlude(bank, bbox_key="person_box")
    pipeline = _compose(t)
    with pytest.raises(ValueError, match="people_label"):
        pipeline(image=IMAGE, person_box=LEFT_BOX, bboxes=[RIGHT_BOX], box_labels=["x"],
                 keypoints=_points(LEFT_BOX), visibility=np.full(K, 2))  # fmt: skip


def test_a_box_under_another_key_gets_rows_with_the_label_given(bank):
    pipeline = _compose(_occlude(bank, bbox_key="person_box", people_label="pasted"))
    out = pipeline(image=IMAGE, person_box=LEFT_BOX, bboxes=[RIGHT_BOX], box_labels=["other"],
                   keypoints=_points(LEFT_BOX), visibility=np.full(K, 2))  # fmt: skip
    n = len(out["bboxes"]) - 1
    assert n >= 1 and out["box_labels"] == ["other"] + ["pasted"] * n
    assert len(out["keypoints"]) == K * (1 + n)


def test_saving_and_pickling_keep_the_options(bank):
    t = _occlude(bank, people_label="crowd", people_masks=True)
    pipeline = _compose(t, seed=2)
    saved = A.to_dict(pipeline)
    args = saved["transform"]["transforms"][0]
    assert args["add_people"] is True and args["people_label"] == "crowd"
    assert args["people_masks"] is True
    loaded = A.from_dict(saved)
    copied = pickle.loads(pickle.dumps(pipeline))
    for other in (loaded, copied):
        t2 = other.transforms[0]
        assert (t2.add_people, t2.people_label, t2.people_masks) == (True, "crowd", True)
    for p in (pipeline, loaded, copied):
        p.set_random_seed(4)
    outs = [_call(p, labels=["person"], masks=np.zeros((1, H, W), np.uint8))
            for p in (pipeline, loaded, copied)]  # fmt: skip
    for out in outs[1:]:
        assert np.array_equal(out["bboxes"], outs[0]["bboxes"])
        assert np.array_equal(out["keypoints"], outs[0]["keypoints"])
        assert out["box_labels"] == outs[0]["box_labels"]
        assert len(out["masks"]) == len(outs[0]["masks"]) == len(out["bboxes"])


def test_a_standalone_call_appends_to_the_visibility_keyword(bank):
    t = _occlude(bank)
    box = (LEFT_BOX[0] / W, LEFT_BOX[1] / H, LEFT_BOX[2] / W, LEFT_BOX[3] / H)
    out = t(image=IMAGE, bboxes=[box], keypoints=_points(LEFT_BOX), visibility=[2] * K)
    n = len(np.asarray(out["bboxes"])) - 1
    assert n >= 1 and len(out["keypoints"]) == len(out["visibility"]) == K * (1 + n)
    (step,) = t.get_applied_params()["occlusion_steps"]
    alone = occ.People(bank)(IMAGE, bbox=step.box, degree=step.requested, rng=step.seed)
    np.testing.assert_allclose(
        np.asarray(out["bboxes"])[1:, :4] * (W, H, W, H), [p.box for p in alone.pasted],
        atol=1e-3,
    )  # fmt: skip
    expected = np.concatenate([np.nan_to_num(p.keypoints)[:, 2] for p in alone.pasted])
    assert out["visibility"][K:] == expected.tolist()


def test_an_empty_bboxes_never_takes_rows_apart_from_its_labels(bank):
    # albumentations keeps the label fields of an empty bboxes apart, so rows appended there
    # would have no labels: refused, with or without people_label.
    for label in (None, "pasted"):
        pipeline = _compose(_occlude(bank, people_label=label), keypoint_labels=())
        with pytest.raises(ValueError, match="empty bboxes"):
            pipeline(image=IMAGE, bboxes=[], box_labels=[], keypoints=np.zeros((0, 2)))
    # Without label fields the rows are the pasted people, boxes and keypoints alike.
    pipeline = _compose(_occlude(bank), box_labels=False, keypoint_labels=())
    out = pipeline(image=IMAGE, bboxes=[], keypoints=np.zeros((0, 2)))
    n = len(out["bboxes"])
    assert n >= 1 and len(out["keypoints"]) == K * n
