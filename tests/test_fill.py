"""Fills: black, white, constants, mean, random colour and noise, for every dtype and channels."""

from __future__ import annotations

import numpy as np
import pytest

import occluders as occ

DTYPES = [np.uint8, np.uint16, np.float32, np.float64]
TOP = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0, np.float64: 1.0}


def image_for(dtype, channels):
    shape = (64, 80) if channels is None else (64, 80, channels)
    value = TOP[dtype] // 3 if np.dtype(dtype).kind == "u" else 0.33
    return np.full(shape, value, dtype)


def occlude(fill, image, seed=0):
    return occ.Rectangles(fill=fill)(image, (8, 8, 72, 56), degree=0.4, rng=seed)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("channels", [None, 1, 3, 5])
def test_black_and_white(dtype, channels):
    image = image_for(dtype, channels)
    for fill, value in (("black", 0), ("white", TOP[dtype])):
        res = occlude(fill, image)
        assert (res.image[res.mask] == value).all()
        np.testing.assert_array_equal(res.image[~res.mask], image[~res.mask])


@pytest.mark.parametrize("dtype", DTYPES)
def test_constants_in_image_units(dtype):
    image = image_for(dtype, 3)
    top = TOP[dtype]
    per_channel = (top, 0, top / 2 if np.dtype(dtype).kind == "f" else top // 2)
    res = occlude(per_channel, image)
    np.testing.assert_array_equal(
        res.image[res.mask], np.broadcast_to(per_channel, (res.mask.sum(), 3))
    )
    res = occlude(top / 4 if np.dtype(dtype).kind == "f" else 7, image)
    assert (res.image[res.mask] == (top / 4 if np.dtype(dtype).kind == "f" else 7)).all()


def test_constant_rounds_for_integer_images():
    res = occlude(10.6, image_for(np.uint8, 3))
    assert (res.image[res.mask] == 11).all()


def test_constant_errors():
    with pytest.raises(ValueError, match="fill has 3 values but the image has 1 channel"):
        occlude((1, 2, 3), image_for(np.uint8, None))
    with pytest.raises(ValueError, match=r"fill values must lie in \[0, 255\]"):
        occlude(300, image_for(np.uint8, 3))
    with pytest.raises(ValueError, match=r"fill values must lie in \[0, 255\]"):
        occlude(-1, image_for(np.uint8, 3))
    # float images are 0..1: a 0..255 fill is a mistake, not a bright colour
    with pytest.raises(ValueError, match=r"fill values must lie in \[0, 1\] for a float32"):
        occlude(128, image_for(np.float32, 3))
    with pytest.raises(ValueError, match=r"\[0, 65535\] for a uint16"):
        occlude((0, 0, 70000), image_for(np.uint16, 3))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("channels", [None, 3, 5])
def test_mean(dtype, channels):
    rng = np.random.default_rng(0)
    shape = (64, 80) if channels is None else (64, 80, channels)
    image = (rng.random(shape) * (TOP[dtype] if np.dtype(dtype).kind == "u" else 1)).astype(dtype)
    res = occlude("mean", image)
    mean = image.reshape(64 * 80, -1).mean(axis=0)
    got = res.image[res.mask].reshape(res.mask.sum(), -1)
    if np.dtype(dtype).kind == "u":
        np.testing.assert_array_equal(got, np.broadcast_to(np.floor(mean + 0.5), got.shape))
    else:
        np.testing.assert_allclose(got, np.broadcast_to(mean, got.shape), rtol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES)
def test_random_colour_is_one_colour_per_occlusion(dtype):
    image = image_for(dtype, 3)
    colours = set()
    for seed in range(8):
        res = occlude("random", image, seed)
        got = res.image[res.mask]
        assert (got == got[0]).all()
        assert 0 <= got.min() and got.max() <= TOP[dtype]
        colours.add(tuple(got[0].tolist()))
    assert len(colours) == 8


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("channels", [None, 3, 5])
def test_noise(dtype, channels):
    image = image_for(dtype, channels)
    res = occlude("noise", image)
    got = res.image[res.mask].astype(np.float64) / TOP[dtype]
    assert got.min() >= 0 and got.max() <= 1
    assert 0.4 < got.mean() < 0.6 and got.std() > 0.25  # uniform: mean 1/2, sd 0.29
    np.testing.assert_array_equal(res.image[~res.mask], image[~res.mask])


def test_random_fills_are_seeded():
    image = image_for(np.uint8, 3)
    for fill in ("random", "noise"):
        np.testing.assert_array_equal(occlude(fill, image, 4).image, occlude(fill, image, 4).image)
