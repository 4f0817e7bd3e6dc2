"""Occlude's default for covered keypoints: COCO's "labelled, not visible", never "unlabelled"."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import albumentations as A
import numpy as np
import pytest

from occluders.albumentations import Occlude
from occluders.core.occlusion import keypoints_occluded

IMAGE = np.random.default_rng(0).integers(1, 256, (120, 100, 3), dtype=np.uint8)
GRID = np.array([[x + 0.5, y + 0.5] for y in range(0, 120, 4) for x in range(0, 100, 4)])
COCO_V = np.array([0, 1, 2] * (len(GRID) // 3) + [2] * (len(GRID) % 3), np.int64)


def _pipeline(**occlude):
    t = Occlude(kind="rectangle", degree=0.5, p=1.0, **occlude)
    pipeline = A.Compose(
        [t],
        keypoint_params=A.KeypointParams("xy", label_fields=["visibility"], remove_invisible=False),
        seed=0,
    )
    return t, pipeline


def _flags(t):
    flags = t.get_applied_params()["keypoints_occluded"]
    assert 0 < flags.sum() < len(GRID)
    np.testing.assert_array_equal(
        flags, keypoints_occluded(t.get_applied_params()["occlusion"].mask, GRID)
    )
    return flags


@pytest.mark.parametrize("as_array", [False, True], ids=["list", "ndarray"])
def test_covered_coco_keypoints_become_labelled_not_visible(as_array):
    t, pipeline = _pipeline()
    visibility = COCO_V if as_array else COCO_V.tolist()
    out = pipeline(image=IMAGE, keypoints=GRID, visibility=visibility)
    flags = _flags(t)
    expected = np.where(flags & (COCO_V == 2), 1, COCO_V)  # 2 -> 1; 1 stays 1; 0 stays 0
    np.testing.assert_array_equal(np.asarray(out["visibility"]), expected)
    assert (np.asarray(out["visibility"])[flags & (COCO_V > 0)] == 1).all()
    if as_array:
        assert out["visibility"].dtype == np.int64


@pytest.mark.parametrize("start", [True, "mixed"])
def test_covered_boolean_flags_become_false_inside_compose(start):
    t, pipeline = _pipeline()
    if start is True:
        visible = np.ones(len(GRID), bool)
    else:
        visible = np.arange(len(GRID)) % 2 == 0
    out = pipeline(image=IMAGE, keypoints=GRID, visibility=visible)
    flags = _flags(t)
    assert out["visibility"].dtype == np.bool_
    np.testing.assert_array_equal(out["visibility"], visible & ~flags)
    # The same pipeline, called again, keeps its label encoding consistent.
    out = pipeline(image=IMAGE, keypoints=GRID, visibility=np.ones(len(GRID), bool))
    np.testing.assert_array_equal(out["visibility"], ~t.get_applied_params()["keypoints_occluded"])


@pytest.mark.parametrize("as_array", [False, True], ids=["list", "ndarray"])
def test_standalone_boolean_flags_become_false(as_array):
    t = Occlude(kind="rectangle", degree=0.5, p=1.0)
    t.set_random_seed(0)
    visible = np.ones(len(GRID), bool)
    given = visible if as_array else visible.tolist()
    out = t(image=IMAGE, keypoints=GRID.tolist(), visibility=given)
    flags = t.get_applied_params()["keypoints_occluded"]
    assert 0 < flags.sum() < len(GRID)
    assert np.asarray(out["visibility"]).dtype == np.bool_
    assert np.asarray(out["visibility"]).tolist() == (~flags).tolist()


def test_standalone_coco_field_uses_the_same_default():
    t = Occlude(kind="rectangle", degree=0.5, p=1.0)
    t.set_random_seed(0)
    out = t(image=IMAGE, keypoints=GRID.tolist(), visibility=COCO_V.tolist())
    flags = t.get_applied_params()["keypoints_occluded"]
    assert out["visibility"] == np.where(flags, np.minimum(COCO_V, 1), COCO_V).tolist()


def test_an_explicit_occluded_value_is_honoured():
    t, pipeline = _pipeline(occluded_value=0)
    out = pipeline(image=IMAGE, keypoints=GRID, visibility=COCO_V)
    np.testing.assert_array_equal(out["visibility"], np.where(_flags(t), 0, COCO_V))


def _coco_loss_weights(visibility):
    """The keypoint weights of a COCO-style heatmap trainer: a joint counts if labelled."""
    return (np.asarray(visibility) > 0).astype(np.float32)


def test_a_coco_trainer_keeps_the_occluded_joints_in_its_loss():
    t, pipeline = _pipeline()
    out = pipeline(image=IMAGE, keypoints=GRID, visibility=COCO_V)
    flags = _flags(t)
    before, after = _coco_loss_weights(COCO_V), _coco_loss_weights(out["visibility"])
    # Every labelled joint, hidden or not, still contributes to the loss; unlabelled ones do not.
    np.testing.assert_array_equal(after, before)
    assert after[flags & (COCO_V > 0)].sum() == (flags & (COCO_V > 0)).sum() > 0
    # With occluded_value=0 the hidden joints would drop out of the loss, defeating the purpose.
    t0, pipeline0 = _pipeline(occluded_value=0)
    out0 = pipeline0(image=IMAGE, keypoints=GRID, visibility=COCO_V)
    dropped = _coco_loss_weights(COCO_V) - _coco_loss_weights(out0["visibility"])
    np.testing.assert_array_equal(dropped.astype(bool), _flags(t0) & (COCO_V > 0))


def test_the_default_serializes_and_loads_back():
    t = Occlude(kind="rectangle", degree=0.5, p=1.0)
    loaded = A.from_dict(A.to_dict(A.Compose([t])))
    assert loaded.transforms[0].occluded_value is None
    assert A.to_dict(A.Compose([t]))["transform"]["transforms"][0]["occluded_value"] is None


# -- a visibility field the pipeline does not declare --------------------------------------------


def _declaring(label_fields, **occlude):
    t = Occlude(kind="rectangle", degree=0.5, p=1.0, **occlude)
    pipeline = A.Compose(
        [t],
        keypoint_params=A.KeypointParams("xy", label_fields=label_fields, remove_invisible=False),
        seed=0,
    )
    return t, pipeline


def test_a_visibility_name_missing_from_label_fields_warns_once_naming_both():
    t, pipeline = _declaring(["vis"])
    expected = (
        "Occlude(visibility='visibility') flags no keypoint: the keypoint label fields are "
        "['vis'], without 'visibility'; name the visibility field with Occlude(visibility=...) "
        "(or set visibility=None if the keypoints carry none)"
    )
    with pytest.warns(UserWarning) as caught:
        for _ in range(3):
            out = pipeline(image=IMAGE, keypoints=GRID, vis=COCO_V)
    assert [str(w.message) for w in caught] == [expected]  # once per transform, not per call
    assert _flags(t).any()  # the occlusion happened; only the labels were not lowered
    np.testing.assert_array_equal(out["vis"], COCO_V)
    _, pipeline = _declaring(["vis"])  # each transform warns for itself
    with pytest.warns(UserWarning, match=r"\['vis'\], without 'visibility'"):
        pipeline(image=IMAGE, keypoints=GRID, vis=COCO_V)


@pytest.mark.parametrize(
    ("label_fields", "occlude", "call"),
    [
        (["visibility"], {}, {"visibility": COCO_V}),
        (["vis"], {"visibility": "vis"}, {"vis": COCO_V}),
        (["vis"], {"visibility": None}, {"vis": COCO_V}),
        ([], {}, {}),  # keypoints with no labels at all: nothing to flag, nothing mismatched
        (["vis"], {}, {"vis": COCO_V, "visibility": COCO_V}),  # given as its own keyword
    ],
)
def test_no_warning_when_the_visibility_field_is_found_or_off(label_fields, occlude, call):
    import warnings

    _, pipeline = _declaring(label_fields, **occlude)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pipeline(image=IMAGE, keypoints=GRID, **call)
