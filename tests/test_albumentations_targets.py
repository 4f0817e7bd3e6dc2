"""What Occlude does to each target: person box, keypoint visibility, occlusion mask, seeds."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import random

import albumentations as A
import cv2
import numpy as np
import pytest

import occluders as occ
import occluders.core.occluder
from occluders.albumentations import ALBUMENTATIONSX, OCCLUSION_MASK_KEY, Occlude, build_occluder
from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded

IMAGE = np.random.default_rng(0).integers(1, 256, (120, 100, 3), dtype=np.uint8)
GRID = np.array([[x + 0.5, y + 0.5] for y in range(0, 120, 4) for x in range(0, 100, 4)])


def _occlude(seed=0, **kwargs):
    """An Occlude with a fixed seed (albumentations seeds a new transform from the OS)."""
    t = Occlude(**kwargs)
    t.set_random_seed(seed)
    return t


def _pose_pipeline(transform, remove_invisible=False, **kw):
    return A.Compose(
        [transform],
        bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"]),
        keypoint_params=A.KeypointParams(
            "xy", label_fields=["visibility"], remove_invisible=remove_invisible
        ),
        **kw,
    )


# -- the person box ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "box"),
    [
        ("pascal_voc", [10, 20, 60, 100]),
        ("coco", [10, 20, 50, 80]),
        ("yolo", [35 / 100, 60 / 120, 50 / 100, 80 / 120]),
        ("albumentations", [0.1, 20 / 120, 0.6, 100 / 120]),
    ],
)
def test_person_box_comes_from_the_first_bbox_in_the_declared_format(fmt, box):
    t = _occlude(kind="circles", degree=0.4, p=1.0)
    pipeline = A.Compose([t], bbox_params=A.BboxParams(fmt), seed=0)
    other = [0, 0, 0.05, 0.05] if fmt in ("yolo", "albumentations") else [0, 0, 5, 5]
    if fmt == "yolo":
        other = [0.025, 0.025, 0.05, 0.05]
    out = pipeline(image=IMAGE, bboxes=[box, other])
    res = t.get_applied_params()["occlusion"]
    assert res.box == (10, 20, 60, 100)
    assert abs(res.degree - 0.4) <= occ.DEFAULT_TOLERANCE
    assert res.degree == degree_of_occlusion(res.mask, res.box)
    changed = (out["image"] != IMAGE).any(axis=2)
    np.testing.assert_array_equal(changed, res.mask)


def test_person_box_from_a_keyword_in_pixels():
    t = _occlude(kind="rectangle", degree=0.5, p=1.0, bbox_key="person_box")
    out = t(image=IMAGE, person_box=np.array([5.0, 6.0, 55.0, 106.0]))
    assert t.get_applied_params()["occlusion"].box == (5, 6, 55, 106)
    assert out["person_box"].tolist() == [5.0, 6.0, 55.0, 106.0]
    # Without the keyword: the whole image.
    t(image=IMAGE)
    assert t.get_applied_params()["occlusion"].box == (0, 0, 100, 120)


@pytest.mark.parametrize("bboxes", [None, np.zeros((0, 4))], ids=["absent", "empty"])
def test_no_box_means_the_whole_image(bboxes):
    t = _occlude(kind="bars", degree=0.3, p=1.0)
    pipeline = A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=0)
    pipeline(image=IMAGE, **({} if bboxes is None else {"bboxes": bboxes}))
    assert t.get_applied_params()["occlusion"].box == (0, 0, 100, 120)
    t2 = _occlude(kind="bars", degree=0.3, p=1.0, bbox_key=None)
    A.Compose([t2], bbox_params=A.BboxParams("pascal_voc"), seed=0)(
        image=IMAGE, bboxes=[[10, 10, 20, 20]]
    )
    assert t2.get_applied_params()["occlusion"].box == (0, 0, 100, 120)


def test_standalone_bboxes_are_albumentations_normalised_boxes():
    t = _occlude(kind="circles", degree=0.3, p=1.0)
    t(image=IMAGE, bboxes=[[0.1, 0.25, 0.5, 0.75]])
    assert t.get_applied_params()["occlusion"].box == (10, 30, 50, 90)
    with pytest.raises(ValueError, match="normalised format"):
        t(image=IMAGE, bboxes=[[10, 30, 50, 90]])


def test_a_box_thinner_than_a_pixel_is_left_alone():
    t = _occlude(kind="circles", degree=0.3, p=1.0)
    pipeline = A.Compose([t], bbox_params=A.BboxParams("pascal_voc", min_area=0), seed=0)
    out = pipeline(image=IMAGE, bboxes=[[10.1, 10, 10.3, 50]])
    assert t.get_applied_params()["occlusion"].kind == "none"
    np.testing.assert_array_equal(out["image"], IMAGE)


def test_bad_keyword_boxes_raise():
    t = _occlude(kind="circles", degree=0.3, p=1.0, bbox_key="person_box")
    with pytest.raises(ValueError, match="does not overlap"):
        t(image=IMAGE, person_box=(500, 500, 600, 600))
    with pytest.raises(TypeError, match="bbox must be"):
        t(image=IMAGE, person_box="10 10 50 50")


# -- degrees and kinds ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars", "mixture"])
@pytest.mark.parametrize("target", [0.1, 0.45, 0.7])
def test_achieved_degree_is_the_target(kind, target):
    t = _occlude(kind=kind, degree=target, p=1.0, bbox_key="person_box")
    t.set_random_seed(11)
    for _ in range(3):
        t(image=IMAGE, person_box=(10, 15, 90, 110))
        res = t.get_applied_params()["occlusion"]
        assert res.requested == target
        assert abs(res.degree - target) <= occ.DEFAULT_TOLERANCE


def test_degree_range_is_drawn_uniformly():
    t = _occlude(kind="rectangle", degree=(0.2, 0.4), p=1.0)
    t.set_random_seed(0)
    targets = []
    for _ in range(40):
        t(image=IMAGE)
        targets.append(t.get_applied_params()["target_degree"])
    assert 0.2 <= min(targets) < 0.25 and 0.35 < max(targets) <= 0.4


def test_zero_degree_and_p_zero_leave_everything_unchanged():
    for t in (_occlude(degree=0.0, p=1.0, return_mask=True), _occlude(p=0.0, return_mask=True)):
        out = t(image=IMAGE, keypoints=GRID.tolist(), visibility=[2] * len(GRID))
        np.testing.assert_array_equal(out["image"], IMAGE)
        assert out["visibility"] == [2] * len(GRID)
        assert out[OCCLUSION_MASK_KEY].dtype == np.uint8 and not out[OCCLUSION_MASK_KEY].any()


def test_fill_and_kind_params_reach_the_occluder():
    t = _occlude(
        kind="circles", degree=0.3, p=1.0, fill=(255, 0, 0), kind_params={"circles": {"count": 1}}
    )
    assert t._policy.occluder.count == (1, 1)
    for seed in range(5):
        t.set_random_seed(seed)
        out = t(image=IMAGE)
        res = t.get_applied_params()["occlusion"]
        assert (out["image"][res.mask] == (255, 0, 0)).all()
        # One circle: one connected blob.
        n_labels, _ = cv2.connectedComponents(res.mask.astype(np.uint8))
        assert n_labels == 2


def test_invalid_constructor_arguments_raise_value_errors():
    with pytest.raises(ValueError, match="unknown occluder kind 'disks'"):
        Occlude(kind="disks")
    with pytest.raises(ValueError, match="'mixture' cannot be listed"):
        Occlude(kind=["mixture", "bars"])
    with pytest.raises(ValueError, match="kind_params names kind"):
        Occlude(kind="bars", kind_params={"circles": {"count": 2}})
    with pytest.raises(ValueError, match="degree"):
        Occlude(degree=(0.5, 0.2))
    with pytest.raises(ValueError, match="degree"):
        Occlude(degree=1.5)
    with pytest.raises(ValueError):
        Occlude(p=2.0)
    with pytest.raises(ValueError, match="fill must be one of"):
        Occlude(fill="blue")
    with pytest.raises(ValueError, match="standard albumentations target"):
        Occlude(bbox_key="mask")
    with pytest.raises(ValueError, match="standard albumentations target"):
        Occlude(visibility="keypoints")
    with pytest.raises(ValueError, match="visibility='bboxes' is a standard albumentations"):
        Occlude(bbox_key=None, visibility="bboxes")
    with pytest.raises(ValueError, match="count"):
        Occlude(kind="circles", kind_params={"circles": {"count": 0}})


class _FakeObjects(occ.Occluder):
    """Stands in for the objects kind: records its bank and paints like Circles."""

    name = "objects"

    def __init__(self, bank, **kw):
        super().__init__(**kw)
        self.bank = bank
        self._circles = occ.Circles()

    def layout(self, rng, box):
        return self._circles.layout(rng, box)


def test_objects_kind_is_built_with_the_bank_path(monkeypatch, tmp_path):
    monkeypatch.setitem(occluders.core.occluder._KINDS, "objects", _FakeObjects)
    with pytest.raises(ValueError, match="needs a segment bank"):
        Occlude(kind="objects")
    t = _occlude(kind="objects", bank=tmp_path, degree=0.3, p=1.0)
    assert t.bank == str(tmp_path)  # a path string: the transform serializes
    assert isinstance(t._policy.occluder, _FakeObjects) and t._policy.occluder.bank == str(tmp_path)
    assert A.from_dict(A.to_dict(t)).bank == str(tmp_path)
    mixture = build_occluder("mixture", bank=str(tmp_path))
    assert [k.name for k in mixture.kinds] == [
        "circles",
        "rectangle",
        "rectangles",
        "bars",
        "objects",
    ]
    assert [k.name for k in build_occluder("mixture").kinds] == [
        "circles",
        "rectangle",
        "rectangles",
        "bars",
    ]
    t(image=IMAGE)
    assert t.get_applied_params()["occlusion"].kind == "objects"


# -- keypoint visibility ----------------------------------------------------------------------


@pytest.mark.parametrize("as_array", [False, True], ids=["list", "ndarray"])
@pytest.mark.parametrize("remove_invisible", [False, True])
def test_occluded_keypoints_are_labelled_not_visible_none_deleted(as_array, remove_invisible):
    t = _occlude(kind="bars", degree=0.5, p=1.0)
    pipeline = _pose_pipeline(t, remove_invisible=remove_invisible, seed=3)
    visibility = np.full(len(GRID), 2, np.int64) if as_array else [2] * len(GRID)
    out = pipeline(
        image=IMAGE, bboxes=[[0, 0, 100, 120]], labels=[1], keypoints=GRID, visibility=visibility
    )
    flags = keypoints_occluded(t.get_applied_params()["occlusion"].mask, GRID)
    assert 0 < flags.sum() < len(GRID)
    np.testing.assert_array_equal(out["keypoints"], GRID)
    result = np.asarray(out["visibility"])
    np.testing.assert_array_equal(result, np.where(flags, 1, 2))
    np.testing.assert_array_equal(t.get_applied_params()["keypoints_occluded"], flags)
    if as_array:
        assert result.dtype == np.int64


def test_visibility_only_decreases_with_a_coco_occluded_value():
    t = _occlude(kind="rectangle", degree=0.6, p=1.0, occluded_value=1)
    pipeline = _pose_pipeline(t, seed=0)
    visibility = np.array([0, 1, 2] * (len(GRID) // 3) + [2] * (len(GRID) % 3))
    out = pipeline(image=IMAGE, bboxes=[], labels=[], keypoints=GRID, visibility=visibility)
    flags = t.get_applied_params()["keypoints_occluded"]
    assert flags.any()
    expected = np.where(flags, np.minimum(visibility, 1), visibility)
    np.testing.assert_array_equal(out["visibility"], expected)


def test_visibility_field_is_found_among_several_label_fields_and_extra_columns():
    t = _occlude(kind="circles", degree=0.5, p=1.0, visibility="v")
    pipeline = A.Compose(
        [t],
        keypoint_params=A.KeypointParams(
            "xya", label_fields=["names", "v", "ids"], remove_invisible=False
        ),
        seed=1,
    )
    keypoints = np.column_stack([GRID, np.zeros(len(GRID)), np.arange(len(GRID))])  # extra col
    n = len(GRID)
    out = pipeline(
        image=IMAGE,
        keypoints=keypoints,
        names=[f"joint{i}" for i in range(n)],
        v=np.full(n, 2.0),
        ids=np.arange(n),
    )
    flags = t.get_applied_params()["keypoints_occluded"]
    assert flags.any()
    np.testing.assert_array_equal(out["v"], np.where(flags, 1.0, 2.0))
    np.testing.assert_array_equal(out["ids"], np.arange(n))
    assert list(out["names"]) == [f"joint{i}" for i in range(n)]
    np.testing.assert_allclose(out["keypoints"], keypoints)


def test_string_visibility_labels_are_rejected():
    pipeline = _pose_pipeline(Occlude(kind="circles", degree=0.5, p=1.0), seed=0)
    with pytest.raises(ValueError, match="non-numeric labels"):
        pipeline(
            image=IMAGE, bboxes=[], labels=[], keypoints=GRID, visibility=["visible"] * len(GRID)
        )


def test_visibility_none_and_an_undeclared_field_leave_labels_alone():
    t = _occlude(kind="circles", degree=0.5, p=1.0, visibility=None)
    out = _pose_pipeline(t, seed=0)(
        image=IMAGE, bboxes=[], labels=[], keypoints=GRID, visibility=[2] * len(GRID)
    )
    assert out["visibility"] == [2] * len(GRID)
    t = _occlude(kind="circles", degree=0.5, p=1.0, visibility="vis")
    with pytest.warns(UserWarning, match=r"label fields are \['visibility'\], without 'vis'"):
        out = _pose_pipeline(t, seed=0)(
            image=IMAGE, bboxes=[], labels=[], keypoints=GRID, visibility=[2] * len(GRID)
        )
    assert out["visibility"] == [2] * len(GRID)


def test_standalone_call_updates_the_visibility_keyword():
    t = _occlude(kind="bars", degree=0.5, p=1.0)
    keypoints = GRID.tolist()
    out = t(image=IMAGE, keypoints=keypoints, visibility=[2] * len(GRID))
    flags = keypoints_occluded(t.get_applied_params()["occlusion"].mask, GRID)
    assert flags.any()
    assert out["visibility"] == np.where(flags, 1, 2).tolist()
    assert out["keypoints"] == keypoints
    with pytest.raises(ValueError, match="one number per keypoint"):
        t(image=IMAGE, keypoints=keypoints, visibility=[2, 2])


def test_flags_follow_the_pixel_convention():
    # Pixel (col, row) spans [col, col + 1) x [row, row + 1): (3.99, 0) is in column 3.
    mask = np.zeros((4, 6), bool)
    mask[0, 3] = True
    kp = np.array(
        [
            [3.0, 0.0],
            [3.99, 0.99],
            [4.0, 0.0],
            [2.999, 0.5],
            [3.5, 1.0],
            [-0.0, 0.0],
            [6.0, 0.0],
            [np.nan, 0.0],
            [3.5, np.inf],
            [-1e-9, 0.0],
        ]
    )
    np.testing.assert_array_equal(keypoints_occluded(mask, kp), [1, 1, 0, 0, 0, 0, 0, 0, 0, 0])
    # Extra columns are ignored; an empty list is fine; a uint8 mask works like a bool one.
    np.testing.assert_array_equal(
        keypoints_occluded(mask.astype(np.uint8), [[3.2, 0.4, 9, 9]]), [True]
    )
    assert keypoints_occluded(mask, []).shape == (0,)
    assert keypoints_occluded(mask, np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ValueError, match="keypoints must have shape"):
        keypoints_occluded(mask, [1.0, 2.0])
    with pytest.raises(ValueError, match="mask must have shape"):
        keypoints_occluded(mask[None], [[1.0, 2.0]])


def test_result_flags_agree_with_the_mask_for_every_pixel_centre():
    res = occ.Circles()(IMAGE, bbox=(10, 10, 90, 110), degree=0.4, rng=0)
    ys, xs = np.mgrid[0:120, 0:100]
    centres = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5])
    corners = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    np.testing.assert_array_equal(res.occluded(centres), res.mask.ravel())
    np.testing.assert_array_equal(res.occluded(corners), res.mask.ravel())


# -- the occlusion mask -----------------------------------------------------------------------


def test_occlusion_mask_is_returned_when_asked():
    t = _occlude(kind="circles", degree=0.3, p=1.0, return_mask=True)
    out = t(image=IMAGE)
    m = out[OCCLUSION_MASK_KEY]
    assert m.dtype == np.uint8 and m.shape == (120, 100) and set(np.unique(m)) == {0, 1}
    np.testing.assert_array_equal(m.astype(bool), t.get_applied_params()["occlusion"].mask)
    assert OCCLUSION_MASK_KEY not in _occlude(kind="circles", degree=0.3, p=1.0)(image=IMAGE)


def test_occlusion_mask_follows_later_geometric_transforms():
    t = _occlude(kind="bars", degree=0.4, p=1.0, return_mask=True)
    pipeline = A.Compose(
        [t, A.HorizontalFlip(p=1.0), A.Resize(60, 50)],
        additional_targets={OCCLUSION_MASK_KEY: "mask"},
        seed=0,
    )
    out = pipeline(image=IMAGE)
    expected = A.Resize(60, 50, interpolation=0)(
        image=t.get_applied_params()["occlusion"].mask[:, ::-1].astype(np.uint8)
    )
    np.testing.assert_array_equal(out[OCCLUSION_MASK_KEY], expected["image"])


def test_two_occluders_give_the_union_of_their_masks():
    first = _occlude(kind="circles", degree=0.2, p=1.0, return_mask=True)
    second = _occlude(kind="bars", degree=0.2, p=1.0, return_mask=True, bbox_key="person_box")
    pipeline = A.Compose([first, second], seed=0)
    out = pipeline(image=IMAGE, person_box=(50, 60, 100, 120))
    union = (
        first.get_applied_params()["occlusion"].mask | second.get_applied_params()["occlusion"].mask
    )
    np.testing.assert_array_equal(out[OCCLUSION_MASK_KEY], union.astype(np.uint8))
    assert union.sum() > first.get_applied_params()["occlusion"].mask.sum()


def test_an_unmoved_mask_after_a_resize_is_a_clear_error():
    pipeline = A.Compose(
        [Occlude(p=1.0, return_mask=True), A.Resize(60, 50), Occlude(p=1.0)], seed=0
    )
    with pytest.raises(ValueError, match="additional_targets"):
        pipeline(image=IMAGE)


def test_fill_mask_paints_every_mask_target():
    t = _occlude(kind="rectangle", degree=0.3, p=1.0, fill_mask=255)
    zeros = np.zeros((120, 100), np.uint8)
    out = t(
        image=IMAGE,
        mask=zeros,
        masks=np.stack([zeros, zeros]),
        mask3d=np.stack([zeros] * 3),
        masks3d=np.stack([np.stack([zeros] * 3)] * 2),
    )
    occluded = t.get_applied_params()["occlusion"].mask
    for key in ("mask", "masks", "mask3d", "masks3d"):
        painted = out[key] == 255
        assert (painted == np.broadcast_to(occluded, painted.shape)).all(), key
    assert not zeros.any()


# -- randomness -------------------------------------------------------------------------------


def _outputs(pipeline, n=4):
    return [
        pipeline(image=IMAGE, bboxes=[[10, 10, 90, 110]], labels=[1])["image"] for _ in range(n)
    ]


def test_compose_seed_makes_runs_reproducible_and_seeds_differ():
    def make(seed):
        return A.Compose(
            [Occlude(p=0.7)],
            bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"]),
            seed=seed,
        )

    a, b, c = _outputs(make(5)), _outputs(make(5)), _outputs(make(6))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    # Successive calls of one pipeline differ.
    assert any(not np.array_equal(a[0], x) for x in a[1:])


def test_set_random_seed_restarts_the_stream():
    pipeline = A.Compose(
        [Occlude(p=0.7)], bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"])
    )
    pipeline.set_random_seed(9)
    first = _outputs(pipeline)
    pipeline.set_random_seed(9)
    for x, y in zip(first, _outputs(pipeline), strict=True):
        np.testing.assert_array_equal(x, y)
    t = _occlude(p=1.0)
    t.set_random_seed(4)
    one = t(image=IMAGE)["image"]
    t.set_random_seed(4)
    np.testing.assert_array_equal(one, t(image=IMAGE)["image"])


def test_global_random_states_are_neither_used_nor_changed():
    pipeline = A.Compose([Occlude(p=0.8)], seed=1)
    np.random.seed(0)  # noqa: NPY002 (the global state must be left alone)
    random.seed(0)
    np_state, py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    first = [pipeline(image=IMAGE)["image"] for _ in range(3)]
    assert random.getstate() == py_state
    after = np.random.get_state()  # noqa: NPY002
    assert np.array_equal(np_state[1], after[1]) and np_state[2:] == after[2:]
    np.random.seed(123)  # noqa: NPY002
    random.seed(123)
    pipeline.set_random_seed(1)
    for x in first:
        np.testing.assert_array_equal(x, pipeline(image=IMAGE)["image"])


def test_identical_transforms_in_one_seeded_compose_draw_the_same():
    # albumentations 2.0.8 seeds each child with the same seed; documented, not a bug of ours.
    # AlbumentationsX gives each child its own stream.
    pipeline = A.Compose([Occlude(p=1.0, return_mask=False), Occlude(p=1.0)], seed=3)
    pipeline(image=IMAGE)
    a, b = (t.get_applied_params()["occlusion"] for t in pipeline.transforms)
    if ALBUMENTATIONSX:
        assert a.requested != b.requested
        return
    assert a.requested == b.requested
    # Sharing one stream makes them differ.
    pipeline.set_random_state(np.random.default_rng(3), random.Random(3))
    pipeline(image=IMAGE)
    a, b = (t.get_applied_params()["occlusion"] for t in pipeline.transforms)
    assert a.requested != b.requested


def test_replay_compose_replays_the_same_occlusion():
    pipeline = A.ReplayCompose([Occlude(p=1.0, return_mask=True)])
    pipeline.set_random_seed(0)
    out = pipeline(image=IMAGE)
    assert out["replay"]["transforms"][0]["applied"]
    again = A.ReplayCompose.replay(out["replay"], image=IMAGE)
    np.testing.assert_array_equal(out["image"], again["image"])
    np.testing.assert_array_equal(out[OCCLUSION_MASK_KEY], again[OCCLUSION_MASK_KEY])


def test_replay_of_an_occlude_that_was_not_applied_gives_an_empty_mask():
    pipeline = A.ReplayCompose([Occlude(kind="bars", degree=0.4, p=0.0, return_mask=True)])
    out = pipeline(image=IMAGE)
    again = A.ReplayCompose.replay(out["replay"], image=IMAGE)
    np.testing.assert_array_equal(again["image"], IMAGE)
    assert again[OCCLUSION_MASK_KEY].shape == IMAGE.shape[:2]
    assert not again[OCCLUSION_MASK_KEY].any()


def test_half_pixel_boxes_are_rounded_as_everywhere():
    # albumentations keeps boxes normalised in float32: x.5 must still round up, as clip_box
    # rounds the same box given in pixels.
    rng = np.random.default_rng(4)
    image = np.zeros((97, 131, 3), np.uint8)
    for _ in range(40):
        x0, y0 = rng.integers(0, 60) + 0.5, rng.integers(0, 30) + 0.5
        w, h = rng.integers(20, 60, 2)
        box = [float(x0), float(y0), float(x0 + w), float(y0 + h)]  # inside the 131x97 image
        pipeline = A.Compose(
            [_occlude(kind="rectangle", degree=0.5, p=1.0, return_mask=True)],
            bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"]),
            seed=0,
        )
        out = pipeline(image=image, bboxes=[box], labels=[0])
        pixel = occ.clip_box(box, image.shape)
        assert degree_of_occlusion(out[OCCLUSION_MASK_KEY] > 0, pixel) == pytest.approx(
            0.5, abs=0.005
        ), box


@pytest.mark.parametrize(
    ("visibility", "value"), [([2, 1], 0.5), (np.array([2, 1]), 1.5), (np.array([2], np.uint8), -1)]
)
def test_an_occluded_value_an_integer_field_cannot_hold_is_refused(visibility, value):
    t = _occlude(kind="rectangle", degree=1.0, p=1.0, occluded_value=value)
    with pytest.raises(ValueError, match=rf"occluded_value={value!r} .*'visibility'"):
        t(image=IMAGE, keypoints=[[5.0, 5.0]] * len(visibility), visibility=visibility)


@pytest.mark.parametrize("fill_mask", [-1, 0.5, 300])
def test_a_fill_mask_the_mask_dtype_cannot_hold_is_refused(fill_mask):
    t = _occlude(kind="rectangle", degree=0.5, p=1.0, fill_mask=fill_mask)
    with pytest.raises(ValueError, match=rf"fill_mask={fill_mask!r} .*uint8"):
        t(image=IMAGE, mask=np.zeros(IMAGE.shape[:2], np.uint8))


def test_saved_applied_params_report_the_occlusion():
    pipeline = A.Compose(
        [Occlude(kind="bars", degree=0.25, p=1.0)], save_applied_params=True, seed=0
    )
    out = pipeline(image=IMAGE)
    ((name, params),) = out["applied_transforms"]
    if ALBUMENTATIONSX:
        # AlbumentationsX saves the configuration that replays the call, under the full name;
        # the occlusion itself is in get_applied_params().
        assert name == "occluders.albumentations.Occlude"
        assert params["kind"] == "bars" and params["degree"] == (0.25, 0.25)
        params = pipeline.transforms[0].get_applied_params()
    else:
        assert name == "Occlude"
    res = params["occlusion"]
    assert isinstance(res, occ.Occlusion) and res.kind == "bars"
    assert abs(res.degree - 0.25) <= occ.DEFAULT_TOLERANCE


@pytest.mark.parametrize("dtype", [np.uint16, np.float64])
def test_uint16_and_float64_images(dtype):
    scale = 65535 / 255 if dtype == np.uint16 else 1 / 255
    image = (IMAGE * scale).astype(dtype)
    t = _occlude(kind="circles", degree=0.3, p=1.0, fill="white")
    out = A.Compose([t], seed=0)(image=image)["image"]
    res = t.get_applied_params()["occlusion"]
    assert out.dtype == dtype and out.shape == image.shape
    top = 65535 if dtype == np.uint16 else 1.0
    assert (out[res.mask] == top).all()
    np.testing.assert_array_equal(out[~res.mask], image[~res.mask])
