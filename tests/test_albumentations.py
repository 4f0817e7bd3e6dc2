"""albumentations' generic per-transform checks, adapted to occluders.albumentations.Occlude.

Adapted from albumentations 2.0.8's tests/test_serialization.py, test_augmentations.py,
test_core.py, test_transforms.py and test_targets.py: a third-party transform is never picked up
by their discovery, so the checks are restated here for every kind (``objects`` needs a real
segment bank and is tested where the bank is).
"""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import io
import json
import multiprocessing
import pickle

import albumentations as A
import numpy as np
import pytest
from albumentations.core.serialization import SERIALIZABLE_REGISTRY
from albumentations.core.type_definitions import ALL_TARGETS

from occluders.albumentations import ALBUMENTATIONSX, Occlude

KINDS = ["circles", "rectangle", "rectangles", "bars", "mixture", ["circles", "bars"]]
KIND_IDS = ["circles", "rectangle", "rectangles", "bars", "mixture", "list"]

# Non-default values for every init argument (objects aside).
CUSTOM = {
    "kind": ["rectangles", "bars"],
    "degree": (0.2, 0.6),
    "p": 0.8,
    "fill": (10, 20, 30),
    "bbox_key": "bboxes",
    "visibility": "vis",
    "occluded_value": 0.0,
    "return_mask": True,
    "fill_mask": 7,
    "kind_params": {"rectangles": {"count": [2, 3]}, "bars": {"thickness": [0.4, 1.0]}},
}


def _image(shape, dtype=np.uint8, seed=0):
    rng = np.random.default_rng(seed)
    image = rng.integers(1, 256, shape, dtype=np.uint8)  # no zero pixel: black fill shows
    return image if dtype == np.uint8 else (image / 255.0).astype(dtype)


def _to_float(image):
    return (image / 255.0).astype(np.float32)


SQUARE_UINT8 = _image((100, 100, 3))
RECT_UINT8 = _image((101, 99, 3), seed=1)
MASK = (np.random.default_rng(2).integers(0, 4, (100, 100)) * 64).astype(np.uint8)


def _same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


def _make(kind, **kw):
    kw.setdefault("p", 1.0)
    t = Occlude(kind=kind, degree=(0.1, 0.6), **kw)
    t.set_random_seed(0)  # a new transform is seeded from the OS; tests must be deterministic
    return t


# -- serialization (test_serialization.py) ---------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("p", [0.5, 1.0])
@pytest.mark.parametrize("image", [SQUARE_UINT8, RECT_UINT8], ids=["square", "rect"])
def test_to_dict_from_dict_gives_identical_outputs(kind, p, image):
    t = _make(kind, p=p)
    t2 = A.from_dict(A.to_dict(t))
    assert isinstance(t2, Occlude)
    mask = np.zeros(image.shape[:2], np.uint8)
    for dtype in (np.uint8, np.float32):
        im = image if dtype == np.uint8 else (image / 255.0).astype(np.float32)
        t.set_random_seed(137)
        t2.set_random_seed(137)
        for _ in range(4):
            _same(t(image=im, mask=mask), t2(image=im, mask=mask))


def test_custom_parameters_survive_to_dict_and_from_dict():
    t = Occlude(**CUSTOM)
    t2 = A.from_dict(A.to_dict(t))
    for name, value in CUSTOM.items():
        expected = value
        if name == "kind":
            expected = tuple(value)
        if name == "fill":
            expected = tuple(float(v) for v in value)
        assert getattr(t2, name) == getattr(t, name) == expected or name == "kind_params", name
    assert t2.kind_params == {"rectangles": {"count": [2, 3]}, "bars": {"thickness": [0.4, 1.0]}}
    t.set_random_seed(137)
    t2.set_random_seed(137)
    for _ in range(5):
        _same(t(image=SQUARE_UINT8, mask=MASK), t2(image=SQUARE_UINT8, mask=MASK))


@pytest.mark.parametrize("data_format", ["json", "yaml"])
def test_save_and_load_to_file_with_custom_parameters(tmp_path, data_format):
    t = Occlude(**CUSTOM)
    path = tmp_path / f"pipeline.{data_format}"
    A.save(t, str(path), data_format=data_format)
    t2 = A.load(str(path), data_format=data_format)
    t.set_random_seed(137)
    t2.set_random_seed(137)
    for _ in range(5):
        _same(t(image=RECT_UINT8), t2(image=RECT_UINT8))


@pytest.mark.parametrize("data_format", ["json", "yaml"])
@pytest.mark.parametrize("p", [0.5, 1.0])
def test_pipeline_with_bboxes_round_trips_through_save_and_load(data_format, p):
    pipeline = A.Compose(
        [Occlude(degree=(0.2, 0.5), p=p)],
        bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"]),
        seed=137,
    )
    buf = io.StringIO()
    A.save(pipeline, buf, data_format=data_format)
    buf.seek(0)
    loaded = A.load(buf, data_format=data_format)
    loaded.set_random_seed(137)
    bboxes = [[20, 30, 60, 90], [5, 5, 30, 30]]
    for _ in range(6):
        a = pipeline(image=RECT_UINT8, bboxes=bboxes, labels=[1, 2])
        b = loaded(image=RECT_UINT8, bboxes=bboxes, labels=[1, 2])
        _same(a, b)
        np.testing.assert_allclose(a["bboxes"], bboxes, atol=1e-4)


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_bare_transform_with_keypoints_round_trips(kind):
    t = _make(kind)
    t2 = A.from_dict(A.to_dict(t))
    keypoints = [[20, 30], [50, 50], [70.5, 10.25]]
    t.set_random_seed(137)
    t2.set_random_seed(137)
    for _ in range(3):
        a = t(image=SQUARE_UINT8, keypoints=keypoints)
        b = t2(image=SQUARE_UINT8, keypoints=keypoints)
        _same(a, b)
        assert a["keypoints"] == keypoints


def test_registry_name_is_stable():
    name = "occluders.albumentations.Occlude"
    assert Occlude.get_class_fullname() == name
    assert SERIALIZABLE_REGISTRY[name] is Occlude
    assert A.to_dict(Occlude())["transform"]["__class_fullname__"] == name
    # A file written by this version must keep loading: a literal copy of one.
    saved = {
        "__version__": "2.0.8",
        "transform": {
            "__class_fullname__": name,
            "p": 1.0,
            "kind": "circles",
            "degree": [0.3, 0.3],
            "fill": "black",
            "bbox": "bboxes",
        },
    }
    with pytest.warns(DeprecationWarning, match="bbox_key"):  # its bbox is now bbox_key
        t = A.from_dict(json.loads(json.dumps(saved)))
    assert isinstance(t, Occlude) and t.p == 1.0 and t.degree == (0.3, 0.3)
    assert t.bbox_key == "bboxes"


def test_p_is_kept_by_the_init_schema():
    # The InitSchema trap: a schema that drops p silently resets it to 0.5.
    assert Occlude(p=1.0).p == 1.0
    assert Occlude(p=0.0).p == 0.0
    assert A.from_dict(A.to_dict(Occlude(p=0.25))).p == 0.25


def test_empty_kind_params_round_trip_to_the_same_behaviour():
    # albumentations drops empty containers from to_dict; {} and None must mean the same.
    t = Occlude(kind="circles", p=1.0, kind_params={})
    t2 = A.from_dict(A.to_dict(t))
    assert t2.kind_params is None
    t.set_random_seed(3)
    t2.set_random_seed(3)
    _same(t(image=SQUARE_UINT8), t2(image=SQUARE_UINT8))


# -- dtypes and shapes (test_augmentations.py) -----------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_dtype_is_kept_and_mask_untouched(kind, dtype):
    image = _image((100, 100, 3), dtype)
    pipeline = A.Compose([_make(kind)], strict=True, seed=137)
    out = pipeline(image=image, mask=MASK)
    assert out["image"].dtype == dtype and out["image"].shape == image.shape
    assert out["mask"].dtype == np.uint8
    np.testing.assert_array_equal(out["mask"], MASK)
    if dtype == np.float32:
        assert 0.0 <= out["image"].min() and out["image"].max() <= 1.0


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("fill", ["black", "white", "mean"])
def test_uint8_and_float32_results_match(kind, fill):
    t8 = A.Compose([_make(kind, fill=fill)], seed=137)
    t32 = A.Compose([_make(kind, fill=fill)], seed=137)
    for _ in range(3):
        a = t8(image=SQUARE_UINT8)["image"]
        b = t32(image=_to_float(SQUARE_UINT8))["image"]
        np.testing.assert_array_almost_equal(_to_float(a), b, decimal=2)


@pytest.mark.parametrize("fill", ["random", "noise"])
def test_random_fills_cover_the_same_pixels_in_both_dtypes(fill):
    # Random colours are drawn per dtype, but the draws that place the occluder are shared.
    t8 = A.Compose([_make("circles", fill=fill)], seed=5)
    t32 = A.Compose([_make("circles", fill=fill)], seed=5)
    t8(image=SQUARE_UINT8)
    t32(image=_to_float(SQUARE_UINT8))
    m8 = t8.transforms[0].get_applied_params()["occlusion"].mask
    m32 = t32.transforms[0].get_applied_params()["occlusion"].mask
    assert m8.any()
    np.testing.assert_array_equal(m8, m32)


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_inputs_are_not_modified(kind, dtype):
    image = _image((60, 70, 3), dtype)
    mask = MASK[:60, :70].copy()
    keypoints = np.array([[10.0, 10.0], [30.0, 40.0]])
    bboxes = np.array([[5.0, 5.0, 50.0, 55.0]])
    copies = [a.copy() for a in (image, mask, keypoints, bboxes)]
    pipeline = A.Compose(
        [_make(kind, fill_mask=9)],
        bbox_params=A.BboxParams("pascal_voc"),
        keypoint_params=A.KeypointParams("xy"),
        seed=0,
    )
    for _ in range(3):
        pipeline(image=image, mask=mask, keypoints=keypoints, bboxes=bboxes)
    for before, after in zip(copies, (image, mask, keypoints, bboxes), strict=True):
        np.testing.assert_array_equal(before, after)


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("shape", [(100, 100), (100, 100, 1)], ids=["HW", "HW1"])
def test_grayscale_shapes_are_kept(kind, shape):
    image = _image(shape)
    mask = np.zeros(shape, np.uint8)
    out = A.Compose([_make(kind)], seed=137)(image=image, mask=mask)
    assert out["image"].shape == shape and out["mask"].shape == shape
    assert not np.array_equal(out["image"], image)


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_rgb_image_and_three_channel_mask_keep_their_shape(kind):
    mask = np.zeros((100, 100, 3), np.uint8)
    out = A.Compose([_make(kind, fill_mask=1)], seed=137)(image=SQUARE_UINT8, mask=mask)
    assert out["image"].shape == (100, 100, 3) and out["mask"].shape == (100, 100, 3)
    # fill_mask paints every channel of a multi-channel mask under the occlusion.
    occluded = out["mask"][..., 0] == 1
    assert occluded.any()
    assert (out["mask"][occluded] == 1).all()


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_five_channel_images(kind, dtype):
    image = _image((64, 48, 5), dtype)
    out = A.Compose([_make(kind)], seed=137)(image=image)
    assert out["image"].dtype == dtype and out["image"].shape == (64, 48, 5)
    changed = (out["image"] != image).any(axis=2)
    assert changed.any()
    # Every channel of an occluded pixel is black.
    assert (out["image"][changed] == 0).all()


# -- core behaviour (test_core.py) -----------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_outputs_are_c_contiguous_for_non_contiguous_inputs(kind):
    image = np.asfortranarray(SQUARE_UINT8)[:, ::-1]
    mask = np.asfortranarray(MASK)[::-1]
    assert not image.flags.c_contiguous and not mask.flags.c_contiguous
    for fill_mask in (None, 3):
        out = A.Compose([_make(kind, fill_mask=fill_mask)], seed=137)(image=image, mask=mask)
        assert out["image"].flags.c_contiguous and out["mask"].flags.c_contiguous
        out = _make(kind, fill_mask=fill_mask)(image=image, mask=mask)
        assert out["image"].flags.c_contiguous and out["mask"].flags.c_contiguous


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("as_list", [False, True], ids=["array", "list"])
@pytest.mark.parametrize("shape", [(40, 50, 3), (40, 50)], ids=["rgb", "gray"])
def test_images_as_target(kind, as_list, shape):
    if as_list and ALBUMENTATIONSX:
        pytest.skip("AlbumentationsX accepts images only as an array (N, H, W[, C])")
    frame = _image(shape)
    images = [frame] * 3 if as_list else np.stack([frame] * 3)
    pipeline = A.Compose([_make(kind)], strict=True, seed=137)
    out = pipeline(images=images)["images"]
    assert isinstance(out, list) == as_list
    out = np.stack(out)
    assert out.shape == (3, *shape) and out.dtype == np.uint8
    assert not np.array_equal(out[0], frame)
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_array_equal(out[0], out[2])


def test_different_frames_get_the_same_layout_and_their_own_pixels():
    frames = np.stack([_image((40, 50, 3), seed=s) for s in range(3)])
    t = _make("circles", fill="mean")
    out = t(images=frames)["images"]
    mask = t.get_applied_params()["occlusion"].mask
    assert mask.any()
    for frame, result in zip(frames, out, strict=True):
        np.testing.assert_array_equal(result[~mask], frame[~mask])
        mean = np.floor(frame.reshape(-1, 3).mean(axis=0) + 0.5)
        np.testing.assert_array_equal(result[mask], np.broadcast_to(mean, result[mask].shape))


@pytest.mark.parametrize("as_list", [False, True], ids=["array", "list"])
def test_masks_as_target(as_list):
    masks = [MASK, 255 - MASK]
    arg = masks if as_list else np.stack(masks)
    out = A.Compose([_make("bars")], seed=137)(image=SQUARE_UINT8, masks=arg)["masks"]
    assert isinstance(out, list) == as_list
    for before, after in zip(masks, out, strict=True):
        assert after.dtype == np.uint8
        np.testing.assert_array_equal(before, after)
    t = _make("bars", fill_mask=5)
    out = t(image=SQUARE_UINT8, masks=np.stack(masks))["masks"]
    occluded = t.get_applied_params()["occlusion"].mask
    assert (out[:, occluded] == 5).all()
    np.testing.assert_array_equal(out[:, ~occluded], np.stack(masks)[:, ~occluded])


def test_strict_true_rejects_unknown_arguments():
    with pytest.raises(ValueError, match="not valid for transform Occlude"):
        Occlude(strict=True, max_holes=3)
    with pytest.warns(UserWarning, match="not valid for transform Occlude"):
        loose = Occlude(max_holes=3)
    with pytest.raises(ValueError, match="not valid for transform Occlude"):
        A.Compose([loose], strict=True)


def test_strict_compose_accepts_the_call_keys_the_transform_reads():
    pipeline = A.Compose([Occlude(degree=0.4, p=1.0, bbox_key="person_box")], strict=True, seed=0)
    out = pipeline(image=SQUARE_UINT8, person_box=(10, 10, 60, 80))
    assert out["person_box"] == (10, 10, 60, 80)
    with pytest.raises(ValueError, match="not in available keys"):
        pipeline(image=SQUARE_UINT8, other_box=(10, 10, 60, 80))


# -- transforms (test_transforms.py, test_targets.py) ----------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_every_target_method_runs(kind):
    aug = _make(kind)
    aug.set_random_seed(42)
    mask = np.zeros((100, 100), np.uint8)
    arg = {
        "images": np.stack([SQUARE_UINT8] * 4),
        "mask": mask,
        "masks": np.stack([mask] * 2),
        "mask3d": np.zeros((3, 100, 100), np.uint8),
        "masks3d": np.zeros((2, 3, 100, 100), np.uint8),
        "bboxes": np.array([[0, 0, 0.1, 0.1, 1]]),
        "keypoints": np.array([(0, 0, 1, 0, 0), (1, 1, 1, 0, 0)]),
    }
    for target in aug.targets:
        if target in arg:
            out = aug(image=SQUARE_UINT8.copy(), **{target: arg[target]})
            assert np.asarray(out[target]).shape == np.asarray(arg[target]).shape
    vol = np.stack([SQUARE_UINT8] * 3)
    assert aug(volume=vol)["volume"].shape == vol.shape
    assert aug(volumes=vol[None])["volumes"].shape == (1, *vol.shape)


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_image_changes_at_p_one_and_is_not_all_zero(kind):
    pipeline = A.Compose([_make(kind)], seed=137)
    for image in (SQUARE_UINT8, RECT_UINT8, _to_float(RECT_UINT8)):
        out = pipeline(image=image)["image"]
        assert not np.array_equal(out, image)
        assert out.any()


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_empty_bboxes_and_keypoints(kind):
    pipeline = A.Compose(
        [_make(kind)],
        bbox_params=A.BboxParams("pascal_voc"),
        keypoint_params=A.KeypointParams("xy"),
        seed=137,
    )
    out = pipeline(image=SQUARE_UINT8, bboxes=np.zeros((0, 4)), keypoints=np.zeros((0, 2)))
    assert np.asarray(out["bboxes"]).shape == (0, 4)
    assert np.asarray(out["keypoints"]).shape == (0, 2)
    assert not np.array_equal(out["image"], SQUARE_UINT8)  # no box: the whole image


@pytest.mark.parametrize("kind", KINDS, ids=KIND_IDS)
def test_keypoints_and_bboxes_stay_matched(kind):
    x_min, y_min, x_max, y_max = 40, 30, 50, 60
    pipeline = A.Compose(
        [_make(kind)],
        bbox_params=A.BboxParams(
            "pascal_voc", label_fields=["labels"], min_area=0, min_visibility=0
        ),
        keypoint_params=A.KeypointParams("xy", remove_invisible=False),
        seed=137,
    )
    for _ in range(5):
        out = pipeline(
            image=RECT_UINT8,
            bboxes=np.array([[x_min, y_min, x_max, y_max]]),
            keypoints=np.array([[x_min, y_min], [x_max, y_max]]),
            labels=[1],
        )
        bx0, by0, bx1, by1 = out["bboxes"][0]
        np.testing.assert_allclose(out["keypoints"][0], [bx0, by0], atol=1e-4)
        np.testing.assert_allclose(out["keypoints"][1], [bx1, by1], atol=1e-4)


def _run_in_worker(args):
    transform, image = args
    transform.set_random_seed(7)
    return transform(image=image)["image"]


def test_pickling_and_a_spawn_pool():
    t = _make("mixture", return_mask=True)
    t(image=SQUARE_UINT8)  # the last call's params are not pickled
    t2 = pickle.loads(pickle.dumps(t))
    assert t2.get_applied_params() == {}
    t.set_random_seed(7)
    expected = t(image=SQUARE_UINT8)["image"]
    np.testing.assert_array_equal(_run_in_worker((t2, SQUARE_UINT8)), expected)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        results = pool.map(_run_in_worker, [(t, SQUARE_UINT8)] * 2)
    for r in results:
        np.testing.assert_array_equal(r, expected)


def test_targets_and_docstring_agree():
    assert Occlude._targets == ALL_TARGETS
    assert "Targets: image, mask, bboxes, keypoints, volume, mask3d" in Occlude.__doc__
    assert "Image types: uint8, uint16, float32, float64" in Occlude.__doc__
    assert "Examples" in Occlude.__doc__
