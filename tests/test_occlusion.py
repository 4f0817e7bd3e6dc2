"""Box handling, validation, the degree definition and keypoint flags."""

from __future__ import annotations

import math

import numpy as np
import pytest

import occluders as occ
from occluders.core.occlusion import (
    as_generator,
    check_fraction,
    check_image,
    clip_box,
    covered_pixels,
    degree_of_occlusion,
    keypoints_occluded,
)


class TestClipBox:
    def test_none_is_whole_image(self):
        assert clip_box(None, (40, 60, 3)) == (0, 0, 60, 40)

    def test_inside_box_kept(self):
        assert clip_box((1, 2, 30, 20), (40, 60)) == (1, 2, 30, 20)

    def test_rounds_half_up_and_nearest(self):
        assert clip_box((0.5, 1.49, 10.5, 20.51), (100, 100)) == (1, 1, 11, 21)
        assert clip_box(np.array([2.4, 2.6, 9.5, 9.4]), (100, 100)) == (2, 3, 10, 9)

    def test_clips_to_image(self):
        assert clip_box((-10, -5, 500, 30), (40, 60)) == (0, 0, 60, 30)

    def test_accepts_lists_arrays_numpy_scalars(self):
        assert clip_box([1, 2, 3, 4], (10, 10)) == (1, 2, 3, 4)
        assert clip_box(np.array([1, 2, 3, 4], np.int64), (10, 10)) == (1, 2, 3, 4)
        assert clip_box((np.float32(1), np.int16(2), 3, 4), (10, 10)) == (1, 2, 3, 4)

    @pytest.mark.parametrize(
        "bbox",
        [
            (1, 2, 30, 20),
            (-4, 2, 90, 20),
            (1.4, 2, 30, 20),
            [1, 2, 30, 20],
            np.array([1, 2, 30, 20]),
        ],
    )
    def test_returns_python_ints(self, bbox):
        box = clip_box(bbox, (40, 60))
        assert type(box) is tuple and [type(v) for v in box] == [int] * 4

    @pytest.mark.parametrize(
        "bbox",
        [(0, 0, math.nan, 5), (0, 0, math.inf, 5), (-math.inf, 0, 5, 5)],
    )
    def test_non_finite(self, bbox):
        with pytest.raises(ValueError, match=r"bbox.*finite"):
            clip_box(bbox, (10, 10))

    @pytest.mark.parametrize("bbox", [(5, 0, 5, 9), (3.2, 0, 3.4, 9)])
    def test_empty(self, bbox):
        with pytest.raises(ValueError, match="empty"):
            clip_box(bbox, (10, 10))

    @pytest.mark.parametrize(
        ("bbox", "axes"), [((0, 6, 9, 2), "y1 < y0"), ((7, 0, 2.5, 9), "x1 < x0")]
    )
    def test_reversed(self, bbox, axes):
        with pytest.raises(ValueError, match=rf"is reversed \({axes}\)"):
            clip_box(bbox, (10, 10))

    @pytest.mark.parametrize("bbox", [(10, 0, 20, 5), (-9, -9, 0, 0), (0, 10, 5, 20)])
    def test_misses_image(self, bbox):
        with pytest.raises(ValueError, match="does not overlap"):
            clip_box(bbox, (10, 10))

    @pytest.mark.parametrize(
        "bbox", ["0 0 1 1", (0, 0, 1), (0, 0, 1, 2, 3), (0, 0, "1", 2), (0, 0, True, 2), 5]
    )
    def test_bad_type(self, bbox):
        with pytest.raises(TypeError, match="bbox"):
            clip_box(bbox, (10, 10))

    def test_bad_array_shape(self):
        with pytest.raises(TypeError, match="bbox"):
            clip_box(np.zeros((2, 2)), (10, 10))


class TestCheckImage:
    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
    @pytest.mark.parametrize("shape", [(5, 7), (5, 7, 1), (5, 7, 3), (5, 7, 4), (5, 7, 6)])
    def test_accepts(self, dtype, shape):
        img = np.zeros(shape, dtype)
        assert check_image(img) is img

    @pytest.mark.parametrize("dtype", [np.int32, np.bool_, np.float16, np.int8, np.complex64])
    def test_rejects_dtype(self, dtype):
        with pytest.raises(TypeError, match="image dtype must be one of"):
            check_image(np.zeros((4, 4), dtype))

    @pytest.mark.parametrize("shape", [(4,), (4, 4, 3, 1), (0, 4), (4, 0, 3), (4, 4, 0)])
    def test_rejects_shape(self, shape):
        with pytest.raises(ValueError, match="image must have shape"):
            check_image(np.zeros(shape, np.uint8))

    def test_rejects_non_arrays(self):
        with pytest.raises(TypeError, match=r"numpy\.ndarray"):
            check_image([[0, 1], [2, 3]])


@pytest.mark.parametrize("value", [-0.01, 1.01, math.nan, math.inf])
def test_fraction_range(value):
    with pytest.raises(ValueError, match="degree must be in"):
        check_fraction(value, "degree")


@pytest.mark.parametrize("value", ["0.3", None, True, [0.3]])
def test_fraction_type(value):
    with pytest.raises(TypeError, match="degree must be a number"):
        check_fraction(value, "degree")


class TestGenerator:
    def test_generator_passthrough(self):
        g = np.random.default_rng(3)
        assert as_generator(g) is g

    def test_seed_is_deterministic(self):
        assert as_generator(7).random() == np.random.default_rng(7).random()
        assert as_generator(np.int64(7)).random() == np.random.default_rng(7).random()

    def test_seed_sequence(self):
        ss = np.random.SeedSequence(5)
        assert (
            as_generator(ss).random() == np.random.default_rng(np.random.SeedSequence(5)).random()
        )

    @pytest.mark.parametrize("bad", ["7", 1.5, True, np.random.RandomState(0)])
    def test_bad_types(self, bad):
        with pytest.raises(TypeError, match="rng must be"):
            as_generator(bad)

    def test_negative_seed(self):
        with pytest.raises(ValueError, match="non-negative"):
            as_generator(-1)


def test_degree_definition_counts_box_only():
    mask = np.zeros((10, 20), bool)
    mask[2:4, 5:10] = True  # 10 pixels, 6 of them inside the box below
    mask[0, 0] = True  # outside the box
    box = (5, 2, 8, 6)  # 3 x 4 = 12 pixels
    assert covered_pixels(mask, box) == 6
    assert degree_of_occlusion(mask, box) == 0.5
    assert degree_of_occlusion(mask.astype(np.uint8) * 7, box) == 0.5
    assert covered_pixels(mask) == 11


@pytest.mark.parametrize(
    ("mask", "box", "error", "match"),
    [
        (np.ones((10, 10), bool), (-5, -5, 5, 5), ValueError, r"box .*inside the 10x10 mask"),
        (np.ones((10, 10), bool), (0, 0, 20, 20), ValueError, "inside the 10x10 mask"),
        (np.ones((10, 10), bool), (8, 8, 2, 2), ValueError, "non-empty"),
        (np.ones((10, 10), bool), (0, 0, 0, 10), ValueError, "non-empty"),
        (np.ones((10, 10), bool), (0.0, 0, 5, 5), TypeError, "integers"),
        (np.ones((1, 10, 10), bool), (0, 0, 10, 10), ValueError, r"mask must have shape \(H, W\)"),
        ([[1, 0], [0, 1]], (0, 0, 2, 2), TypeError, "mask must be a numpy array"),
    ],
)
def test_degree_of_a_box_outside_its_mask_is_refused(mask, box, error, match):
    # Slicing would silently count another region (or divide by zero).
    with pytest.raises(error, match=match):
        degree_of_occlusion(mask, box)


class TestKeypoints:
    def setup_method(self):
        self.mask = np.zeros((10, 20), bool)
        self.mask[3, 4] = True  # pixel (col 4, row 3) spans x in [4, 5), y in [3, 4)

    def test_pixel_convention(self):
        kp = [[4.0, 3.0], [4.999, 3.999], [5.0, 3.5], [4.5, 4.0], [3.999, 3.5]]
        np.testing.assert_array_equal(
            keypoints_occluded(self.mask, kp), [True, True, False, False, False]
        )

    def test_outside_and_nan_not_occluded(self):
        self.mask[:] = True
        kp = np.array([[-0.1, 2], [20.0, 2], [3, 10.0], [np.nan, 2], [2, np.inf], [0, 0]])
        np.testing.assert_array_equal(keypoints_occluded(self.mask, kp), [False] * 5 + [True])

    def test_extra_columns_ignored_and_empty(self):
        kp = np.array([[4.2, 3.3, 0.0, 9.0]])
        assert keypoints_occluded(self.mask, kp).tolist() == [True]
        assert keypoints_occluded(self.mask, np.zeros((0, 2))).shape == (0,)
        assert keypoints_occluded(self.mask, []).shape == (0,)

    def test_bad_shapes(self):
        for bad in ([1.0, 2.0], [[1.0]], np.zeros((3, 0)), np.zeros((2, 3, 1))):
            with pytest.raises(ValueError, match="keypoints must have shape"):
                keypoints_occluded(self.mask, bad)

    def test_batched_keypoints(self):
        kp = np.zeros((2, 3, 3))  # (persons, joints, x/y/v) as in COCO
        kp[..., :2] = [[[4.5, 3.5], [0, 0], [19, 9]], [[4.0, 3.0], [np.nan, 0], [4.2, 3.9]]]
        flags = keypoints_occluded(self.mask, kp)
        assert flags.shape == (2, 3)
        np.testing.assert_array_equal(flags, [[True, False, False], [True, False, True]])
        assert keypoints_occluded(self.mask, np.zeros((0, 2))).shape == (0,)
        assert keypoints_occluded(self.mask, np.zeros((4, 0, 2))).shape == (4, 0)

    def test_result_method_matches_mask(self, photo):
        res = occ.Circles()(photo, (20, 20, 220, 220), degree=0.5, rng=0)
        rng = np.random.default_rng(0)
        kp = rng.uniform(-10, 266, (500, 2))
        flags = res.occluded(kp)
        inside = (kp >= 0).all(1) & (kp < 256).all(1)
        expect = np.zeros(500, bool)
        expect[inside] = res.mask[kp[inside, 1].astype(int), kp[inside, 0].astype(int)]
        np.testing.assert_array_equal(flags, expect)
        assert 0 < flags.sum() < 500
