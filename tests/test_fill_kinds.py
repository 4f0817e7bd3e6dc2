"""The fills beyond constants: box mean, blur, Gaussian noise, a colour per shape, Normalized.

Each is checked against its definition (the pixels it paints under the mask), for every dtype
and channel count, and the pixels outside the mask are never changed.
"""

from __future__ import annotations

import math
import re

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders.core import fill as F
from occluders.core.occluder import shape_indices

DTYPES = [np.uint8, np.uint16, np.float32, np.float64]
TOP = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0, np.float64: 1.0}
BOX = (8, 6, 88, 70)


def random_image(dtype, channels, shape=(72, 96), seed=0):
    rng = np.random.default_rng(seed)
    full = shape if channels is None else (*shape, channels)
    values = rng.random(full)
    if np.dtype(dtype).kind == "u":
        return np.floor(values * TOP[dtype]).astype(dtype)
    return values.astype(dtype)


def painted(res):
    return res.image[res.mask].reshape(int(res.mask.sum()), -1).astype(np.float64)


KINDS = [occ.Circles, occ.Rectangle, occ.Rectangles, occ.Bars]
NEW_FILLS = ["box_mean", "random_per_shape", "gaussian", "blur"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("fill", [*NEW_FILLS, F.Normalized(0.3, 0.5, 0.2), F.Blur(2.5)])
def test_new_fills_paint_only_under_the_mask_and_keep_the_degree(kind, fill):
    image = random_image(np.uint8, 3)
    before = image.copy()
    res = kind(fill=fill)(image, BOX, degree=0.35, rng=2)
    np.testing.assert_array_equal(image, before)
    np.testing.assert_array_equal(res.image[~res.mask], image[~res.mask])
    assert abs(res.degree - 0.35) <= 0.005
    assert res.degree == occ.degree_of_occlusion(res.mask, BOX)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("channels", [None, 3, 5])
def test_box_mean_is_the_mean_of_the_box_pixels(dtype, channels):
    image = random_image(dtype, channels)
    image[BOX[1] : BOX[3], BOX[0] : BOX[2]] //= 2 if np.dtype(dtype).kind == "u" else 1
    res = occ.Rectangles(fill="box_mean")(image, BOX, degree=0.4, rng=0)
    inside = image[BOX[1] : BOX[3], BOX[0] : BOX[2]].reshape(
        -1, 1 if channels is None else channels
    )
    mean = inside.mean(axis=0, dtype=np.float64)
    got = painted(res)
    if np.dtype(dtype).kind == "u":
        np.testing.assert_array_equal(got, np.broadcast_to(np.floor(mean + 0.5), got.shape))
    else:
        np.testing.assert_allclose(got, np.broadcast_to(mean, got.shape), rtol=1e-6)
    # ... not the image's mean: the box differs from the rest of the image here
    whole = occ.Rectangles(fill="mean")(image, BOX, degree=0.4, rng=0)
    if np.dtype(dtype).kind == "u":
        assert not np.array_equal(painted(whole)[0], got[0])


def reference_blur(image, sigma):
    """Blur's definition, from OpenCV's primitives: in float, rounded once (halves up)."""
    work = np.float32 if image.dtype in (np.uint8, np.float32) else np.float64
    x = image.astype(work)
    border = cv2.BORDER_REFLECT_101
    if sigma < F.BOX_BLUR_MIN_SIGMA:
        r = max(1, math.ceil(3 * sigma))
        x = cv2.GaussianBlur(x, (2 * r + 1, 2 * r + 1), sigma, sigmaY=sigma, borderType=border)
    else:
        for w in F.box_blur_widths(sigma):
            x = cv2.blur(x, (w, w), borderType=border)
    x = x.reshape(image.shape)
    if image.dtype.kind == "u":
        return np.clip(np.floor(x + 0.5), 0, TOP[image.dtype.type]).astype(image.dtype)
    return np.clip(x, 0, 1).astype(image.dtype)


def assert_blurred(got, expected):
    # Integer images: exactly; float ones: to float32 rounding (a window of the image is
    # blurred, and OpenCV's vector code may sum in another order there).
    if got.dtype.kind == "u":
        np.testing.assert_array_equal(got, expected)
    else:
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("channels", [None, 1, 3])
def test_blur_shows_the_blurred_image_under_the_mask(dtype, channels):
    image = random_image(dtype, channels)
    for fill, sigma in (
        (F.Blur(1.5), 1.5),
        ("blur", 0.05 * math.hypot(80, 64)),
        (F.Blur(9), 9),
        (F.Blur(5), 5),
    ):
        res = occ.Circles(fill=fill)(image, BOX, degree=0.5, rng=1)
        assert_blurred(res.image[res.mask], reference_blur(image, sigma)[res.mask])


def test_blur_near_the_image_border_mirrors_the_image():
    # A box in a corner: the kernels reach past the image and read it mirrored (reflect 101),
    # exactly as blurring the whole image does.
    image = random_image(np.uint8, 3, (40, 50))
    for sigma in (2.0, 6.0):
        res = occ.Rectangle(fill=F.Blur(sigma))(image, (0, 0, 20, 20), degree=0.9, rng=0)
        assert_blurred(res.image[res.mask], reference_blur(image, sigma)[res.mask])


@pytest.mark.parametrize("sigma", [6.0, 6.66, 9.0, 14.5, 40.0])
def test_the_three_box_blur_has_the_gaussian_sigma(sigma):
    widths = F.box_blur_widths(sigma)
    assert all(w % 2 == 1 for w in widths)
    variance = sum((w * w - 1) / 12 for w in widths)
    assert math.sqrt(variance) == pytest.approx(sigma, rel=0.03)
    # The blur of an impulse: its spread is sigma, and it is close to the Gaussian kernel.
    n = 2 * F.blur_radius(sigma) + 41
    impulse = np.zeros((n, n), np.float64)
    impulse[n // 2, n // 2] = 1.0
    region = F.FillArea((0, 0, n, n), (0, 0, 1, 1), np.ones((n, n), np.uint8))
    response = F.Blur(sigma).paint(impulse, region, np.random.default_rng(0))
    xs = np.arange(n) - n // 2
    profile = response.sum(0)
    assert math.sqrt((profile * xs**2).sum() / profile.sum()) == pytest.approx(sigma, rel=0.03)
    gaussian = np.exp(-(xs**2) / (2 * sigma**2))
    gaussian /= gaussian.sum()
    # L1 distance from the Gaussian kernel: at most 0.072 for sigma in [6, 60] (0.0745 here,
    # where the tails are cut at the kernel's ends)
    assert np.abs(profile - gaussian).sum() < 0.08


def test_blur_is_close_to_opencv_gaussian_blur():
    image = cv2.resize(
        random_image(np.uint8, 3, (16, 16)), (200, 200), interpolation=cv2.INTER_CUBIC
    )
    region = F.FillArea((0, 0, 200, 200), (0, 0, 200, 200), np.ones((200, 200), np.uint8))
    for sigma in (2.0, 6.0, 14.5):
        ours = F.Blur(sigma).paint(image, region, np.random.default_rng(0)).astype(np.float64)
        r = math.ceil(3 * sigma)
        theirs = cv2.GaussianBlur(image, (2 * r + 1, 2 * r + 1), sigma,
                                  borderType=cv2.BORDER_REFLECT_101)  # fmt: skip
        assert np.abs(ours - theirs).mean() < 1.5


def test_blur_sigma_scales_with_the_box():
    assert F.Blur().sigma_for((0, 0, 300, 400)) == pytest.approx(25.0)
    assert F.Blur().sigma_for((0, 0, 3, 4)) == 1.0  # at least a pixel
    assert F.Blur(2).sigma_for((0, 0, 300, 400)) == 2.0


@pytest.mark.parametrize("dtype", DTYPES)
def test_gaussian_follows_the_image_statistics(dtype):
    rng = np.random.default_rng(0)
    # Channels with different statistics, well inside the range (little clipping).
    base = np.stack(
        [rng.normal(m, s, (120, 160)) for m, s in ((0.3, 0.05), (0.6, 0.1), (0.5, 0.02))], -1
    )
    image = (np.clip(base, 0, 1) * TOP[dtype]).astype(dtype)
    res = occ.Rectangle(fill="gaussian")(image, (0, 0, 160, 120), degree=0.8, rng=3)
    got = painted(res)
    flat = image.reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(got.mean(0), flat.mean(0), atol=0.01 * TOP[dtype])
    np.testing.assert_allclose(got.std(0), flat.std(0), rtol=0.05, atol=0.002 * TOP[dtype])
    assert got.min() >= 0 and got.max() <= TOP[dtype]


@pytest.mark.parametrize("dtype", DTYPES)
def test_gaussian_with_given_statistics_is_in_fractions_of_full_intensity(dtype):
    image = random_image(dtype, 3, (100, 120))
    fill = F.GaussianNoise(mean=(0.2, 0.5, 0.8), std=0.05)
    res = occ.Rectangle(fill=fill)(image, (0, 0, 120, 100), degree=0.8, rng=0)
    got = painted(res) / TOP[dtype]
    np.testing.assert_allclose(got.mean(0), [0.2, 0.5, 0.8], atol=0.01)
    np.testing.assert_allclose(got.std(0), 0.05, atol=0.005)
    # ImageNet's statistics: what timm's pixel-mode erasing paints after normalisation
    timm = F.GaussianNoise(F.IMAGENET_MEAN, F.IMAGENET_STD)
    res = occ.Rectangle(fill=timm)(image, (0, 0, 120, 100), degree=0.8, rng=0)
    assert painted(res).max() <= TOP[dtype]  # clipped to the range


@pytest.mark.parametrize("kind", [occ.Circles(count=6), occ.Rectangles(count=5), occ.Bars(count=5)])
@pytest.mark.parametrize("dtype", DTYPES)
def test_random_per_shape_paints_each_shape_one_colour(kind, dtype):
    image = random_image(dtype, 3, (120, 160))
    box = (10, 10, 150, 110)
    kind = type(kind)(count=kind.count, fill="random_per_shape")
    seen = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        layout = kind.layout(np.random.default_rng(seed), box)
        res = kind(image, box, degree=0.4, rng=rng)
        colours = {tuple(c) for c in res.image[res.mask].tolist()}
        seen.append(len(colours))
        assert 1 <= len(colours) <= len(layout.shapes)
    assert max(seen) >= 3  # several shapes, several colours


def test_shape_indices_follow_the_painting_order():
    # Two overlapping circles: the later one is on top, and every mask pixel is labelled.
    image = np.zeros((60, 80, 3), np.uint8)
    kind = occ.Circles(count=2, fill="random_per_shape")
    from occluders.core.control import solve

    box = (0, 0, 80, 60)
    layout = kind.layout(np.random.default_rng(5), box)
    mask = np.zeros((60, 80), np.uint8)
    solution = solve(layout, box, 0.5, kind.tolerance, mask)
    labels = shape_indices(layout, solution, solution.extent, mask)
    x0, y0, x1, y1 = solution.extent
    top = np.zeros((y1 - y0, x1 - x0), np.uint8)
    layout.shapes[1].draw(top, solution.scale if layout.fine != 1 else solution.fine_scale, x0, y0)
    assert (labels[top != 0] == 1).all()
    assert set(np.unique(labels[mask[y0:y1, x0:x1] != 0])) <= {0, 1}
    del image


def test_random_per_shape_on_one_shape_is_one_colour():
    image = random_image(np.uint8, 3)
    res = occ.Rectangle(fill="random_per_shape")(image, BOX, degree=0.3, rng=0)
    got = res.image[res.mask]
    assert (got == got[0]).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_normalized_paints_the_value_that_normalises_to_value(dtype):
    image = random_image(dtype, 3)
    res = occ.Rectangles(fill=F.Normalized(0))(image, BOX, degree=0.3, rng=0)
    expected = np.array(F.IMAGENET_MEAN) * TOP[dtype]
    if np.dtype(dtype).kind == "u":
        expected = np.floor(expected + 0.5)
    got = painted(res)
    np.testing.assert_allclose(got, np.broadcast_to(expected, got.shape), rtol=1e-6)
    # normalising what was painted gives back the value (to the dtype's precision)
    fill = F.Normalized((1.0, -1.0, 0.5))
    res = occ.Rectangles(fill=fill)(image, BOX, degree=0.3, rng=0)
    back = (painted(res)[0] / TOP[dtype] - np.array(F.IMAGENET_MEAN)) / np.array(F.IMAGENET_STD)
    np.testing.assert_allclose(back, (1.0, -1.0, 0.5), atol=0.01 if TOP[dtype] == 255 else 1e-4)


def test_normalized_errors():
    image = random_image(np.uint8, 3)
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        occ.Circles(fill=F.Normalized(5.0))(image, BOX, degree=0.3)
    with pytest.raises(ValueError, match="std must be positive"):
        F.Normalized(0, std=(0.2, 0.0, 0.2))
    with pytest.raises(ValueError, match="Normalized mean has 3 values but the image has 2"):
        occ.Circles(fill=F.Normalized(0))(random_image(np.uint8, 2), BOX, degree=0.3)
    with pytest.raises(TypeError, match="value must be a number or a sequence"):
        F.Normalized("zero")
    with pytest.raises(ValueError, match="mean must hold finite numbers"):
        F.Normalized(0, mean=math.nan)


def test_parametrised_fill_errors():
    with pytest.raises(ValueError, match="sigma must be a positive number of pixels"):
        F.Blur(0)
    with pytest.raises(TypeError, match="sigma must be a number or None"):
        F.Blur("3")
    with pytest.raises(ValueError, match="std must not be negative"):
        F.GaussianNoise(0.5, -0.1)
    with pytest.raises(ValueError, match="GaussianNoise mean has 2 values but the image has 3"):
        occ.Circles(fill=F.GaussianNoise((0.1, 0.2), 0.1))(random_image(np.uint8, 3), BOX,
                                                         degree=0.3)  # fmt: skip
    with pytest.raises(ValueError, match="a fill given as a dict needs 'name'"):
        F.parse_fill({"sigma": 2})
    with pytest.raises(ValueError, match="one of 'normalized', 'gaussian', 'blur'"):
        F.parse_fill({"name": "plasma"})
    with pytest.raises(TypeError, match=re.escape("fill {'name': 'blur', 'radius': 2}")):
        F.parse_fill({"name": "blur", "radius": 2})
    with pytest.raises(ValueError, match="'box_mean', 'random', 'random_per_shape'"):
        occ.Circles(fill="boxmean")


@pytest.mark.parametrize(
    "fill",
    [F.Normalized(0.5, 0.4, 0.2), F.GaussianNoise(0.5, 0.1), F.GaussianNoise(), F.Blur(3.0),
     F.Blur(), "box_mean", "random_per_shape"],
)  # fmt: skip
def test_a_fill_spec_parses_back_to_the_same_fill(fill):
    image = random_image(np.uint8, 3)
    parsed = F.parse_fill(fill)
    again = F.parse_fill(parsed.spec)
    assert type(again) is type(parsed)
    a = occ.Circles(fill=parsed)(image, BOX, degree=0.4, rng=7)
    b = occ.Circles(fill=again)(image, BOX, degree=0.4, rng=7)
    np.testing.assert_array_equal(a.image, b.image)
    assert "Circles(" in repr(occ.Circles(fill=parsed))


@pytest.mark.parametrize("fill", ["random_per_shape", "gaussian"])
def test_new_random_fills_are_seeded(fill):
    image = random_image(np.uint8, 3)
    a = occ.Bars(fill=fill)(image, BOX, degree=0.4, rng=4)
    b = occ.Bars(fill=fill)(image, BOX, degree=0.4, rng=4)
    c = occ.Bars(fill=fill)(image, BOX, degree=0.4, rng=5)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)


def test_a_custom_fill_may_implement_paint_and_read_the_region():
    class Checker(F.Fill):
        spec = "checker"

        def paint(self, image, region, rng):
            x0, y0, x1, y1 = region.extent
            yy, xx = np.mgrid[y0:y1, x0:x1]
            out = np.where(((xx + yy) % 2 == 0)[..., None], 255, 0).astype(image.dtype)
            return np.broadcast_to(out, (y1 - y0, x1 - x0, image.shape[2])).copy()

    image = random_image(np.uint8, 3)
    res = occ.Circles(fill=Checker())(image, BOX, degree=0.3, rng=0)
    ys, xs = np.nonzero(res.mask)
    np.testing.assert_array_equal(res.image[ys, xs, 0], np.where((xs + ys) % 2 == 0, 255, 0))

    class Neither(F.Fill):
        spec = "neither"

    with pytest.raises(NotImplementedError, match="Neither implements neither pixels nor paint"):
        occ.Circles(fill=Neither())(image, BOX, degree=0.3, rng=0)

    class Wrong(F.Fill):
        spec = "wrong"

        def pixels(self, image, shape, rng):
            return np.zeros((1, 1, 3), image.dtype)

    with pytest.raises(ValueError, match=r"Wrong painted an array of shape \(1, 1, 3\)"):
        occ.Circles(fill=Wrong())(image, BOX, degree=0.3, rng=0)


def test_check_raises_what_a_call_would():
    F.parse_fill("blur").check(np.dtype(np.uint8), 3)
    with pytest.raises(ValueError, match="fill has 3 values but the image has 1 channel"):
        F.parse_fill((1, 2, 3)).check(np.dtype(np.uint8), None)
