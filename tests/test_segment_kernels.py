"""The segment kernels against a numpy re-statement of their sampling rule.

Every kernel samples one function of the image pixel: bilinear interpolation of the RGBA
segment at the preimage of the pixel centre, in 16.16 fixed point with 8-bit weights, zero
outside the segment; covered means the rounded alpha is >= 128. ``reference`` below computes it
pixel by pixel in numpy from the same double-precision geometry, and the kernels (the separable
path for untilted segments, the general one for tilted ones) must agree exactly. Every test
runs on the compiled module and on its numpy version (what installs without a C compiler use).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from occluders.kinds import _segment_kernels, _segment_kernels_numpy

ONE = 1 << 16


@pytest.fixture(params=["compiled", "numpy"])
def K(request):
    """Each test runs on the compiled kernels and on their numpy version (no-compiler installs)."""
    return _segment_kernels if request.param == "compiled" else _segment_kernels_numpy


def _lround(v: float) -> int:
    """C's llround: halves away from zero."""
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def geometry(w, h, ax, ay, kx, ky, cx, cy, angle, flip):
    """The kernels' patch box and fixed-point map, restated (same double operations)."""
    sx = -kx if flip else kx
    c, s = (math.cos(angle), math.sin(angle)) if angle != 0.0 else (1.0, 0.0)
    l00, l01, l10, l11 = c * sx, -s * ky, s * sx, c * ky
    qx, qy = [], []
    for k in range(4):
        dx = (w if k & 1 else 0.0) - ax
        dy = (h if k & 2 else 0.0) - ay
        qx.append(cx + l00 * dx + l01 * dy)
        qy.append(cy + l10 * dx + l11 * dy)
    x0, x1 = math.floor(min(qx)), math.ceil(max(qx))
    y0, y1 = math.floor(min(qy)), math.ceil(max(qy))
    det = l00 * l11 - l01 * l10
    i00, i01, i10, i11 = l11 / det, -l01 / det, -l10 / det, l00 / det
    px0, py0 = x0 + 0.5 - cx, y0 + 0.5 - cy
    u = ax + i00 * px0 + i01 * py0 - 0.5
    v = ay + i10 * px0 + i11 * py0 - 0.5
    fixed = [_lround(t * ONE) for t in (u, v, i00, i01, i10, i11)]
    return (x0, y0, x1, y1), fixed


def reference(rgba, seg_args, window):
    """(alpha, rgb) of the image window (x0, y0, x1, y1), pixel by pixel."""
    h, w = rgba.shape[:2]
    box, (u0, v0, dux, duy, dvx, dvy) = geometry(w, h, *seg_args)
    wx0, wy0, wx1, wy1 = window
    ys, xs = np.mgrid[wy0:wy1, wx0:wx1].astype(np.int64)
    u = u0 + (xs - box[0]) * dux + (ys - box[1]) * duy
    v = v0 + (xs - box[0]) * dvx + (ys - box[1]) * dvy
    i, j = u >> 16, v >> 16
    fx, fy = (u >> 8) & 255, (v >> 8) & 255
    inside = (xs >= box[0]) & (xs < box[2]) & (ys >= box[1]) & (ys < box[3])
    padded = np.zeros((h + 2, w + 2, 4), np.int64)
    padded[1:-1, 1:-1] = rgba

    def px(ii, jj):
        ok = (ii >= 0) & (ii < w) & (jj >= 0) & (jj < h)
        out = padded[np.clip(jj + 1, 0, h + 1), np.clip(ii + 1, 0, w + 1)]
        return np.where(ok[..., None], out, 0)

    gx, gy = (256 - fx)[..., None], (256 - fy)[..., None]
    top = px(i, j) * gx + px(i + 1, j) * fx[..., None]
    bot = px(i, j + 1) * gx + px(i + 1, j + 1) * fx[..., None]
    val = np.where(inside[..., None], (top * gy + bot * fy[..., None] + (1 << 15)) >> 16, 0)
    return val[..., 3].astype(np.uint8), val[..., :3].astype(np.uint8)


def _segment(rng, h, w):
    """A soft-edged blob with random colours (alpha 0..255, a hole, a straight cut)."""
    ys, xs = np.mgrid[0:h, 0:w]
    r = np.hypot((xs - w / 2) / (w / 2), (ys - h / 2) / (h / 2))
    alpha = np.clip((1.0 - r) * 400, 0, 255)
    alpha[(r < 0.25)] = 0  # a hole
    alpha[:, : w // 5] = 255  # an opaque straight edge on the border
    rgba = rng.integers(0, 256, (h, w, 4)).astype(np.uint8)
    rgba[..., 3] = alpha.astype(np.uint8)
    return rgba


CASES = [
    # (h, w, kx, ky, angle, flip)
    (23, 31, 1.0, 1.0, 0.0, False),
    (23, 31, 1.37, 1.37, 0.0, False),
    (23, 31, 2.9, 2.9, 0.0, True),
    (40, 17, 0.61, 0.55, 0.0, False),
    (23, 31, 1.2, 1.2, 0.1, False),
    (23, 31, 0.8, 0.8, -0.17, True),
    (1, 1, 3.0, 3.0, 0.0, False),
    (5, 2, 7.5, 7.5, 0.05, False),
    (30, 90, 0.15, 0.3, 0.0, True),  # strong shrink, flipped
    (12, 60, 2.2, 0.7, 0.0, True),  # wide, flipped, shrunk vertically
    (50, 7, 0.45, 1.9, 0.0, False),  # narrow: fewer columns than a vector step
]


@pytest.mark.parametrize("case", CASES)
def test_sample_matches_the_sampling_rule(K, case):
    h, w, kx, ky, angle, flip = case
    rng = np.random.default_rng(hash(case) % 2**32)
    for _ in range(5):
        rgba = _segment(rng, h, w)
        args = (float(rng.uniform(0, w)), float(rng.uniform(0, h)), kx, ky,
                float(rng.uniform(10, 60)), float(rng.uniform(10, 60)), angle, flip)  # fmt: skip
        box = K.geometry(rgba, *args)
        assert box == geometry(w, h, *args)[0]
        # a window larger than the patch on every side
        win = (box[0] - 3, box[1] - 2, box[2] + 4, box[3] + 1)
        alpha = np.empty((win[3] - win[1], win[2] - win[0]), np.uint8)
        rgb = np.empty((*alpha.shape, 3), np.uint8)
        K.sample(alpha, rgb, win[0], win[1], False, rgba, *args)
        ref_a, ref_rgb = reference(rgba, args, win)
        assert np.array_equal(alpha, ref_a)
        assert np.array_equal(rgb, ref_rgb)
        K.sample(alpha, rgb, win[0], win[1], True, rgba, *args)
        assert np.array_equal(rgb, ref_rgb[..., ::-1])


@pytest.mark.parametrize("case", CASES)
def test_cover_counts_and_paste_blends_what_sample_gives(K, case):
    h, w, kx, ky, angle, flip = case
    rng = np.random.default_rng(7 + hash(case) % 2**32)
    rgba = _segment(rng, h, w)
    args = (w / 2, h / 2, kx, ky, 40.3, 37.8, angle, flip)
    alpha = np.empty((80, 90), np.uint8)
    rgb = np.empty((80, 90, 3), np.uint8)
    K.sample(alpha, rgb, 0, 0, False, rgba, *args)
    covered = alpha >= 128
    # cover into a window of the image (origin 10, 5), which clips the patch
    canvas = np.zeros((60, 50), np.uint8)
    canvas[::7, ::3] = 1  # already covered pixels
    before = canvas.copy()
    inside = covered[5:65, 10:60]
    free = K.cover(canvas, 10, 5, 1, rgba, *args)
    assert np.array_equal(canvas, before)  # mode 1 writes nothing
    assert free == int((inside & (before == 0)).sum())
    new = K.cover(canvas, 10, 5, 0, rgba, *args)
    assert new == free
    assert np.array_equal(canvas, before | inside)
    both = np.zeros((60, 50), np.uint8)
    total = K.cover_all(both, 10, 5, 0, [(rgba, *args), (rgba, *args[:5], 45.1, *args[6:])])
    one, two = np.zeros_like(both), np.zeros_like(both)
    K.cover(one, 10, 5, 0, rgba, *args)
    K.cover(two, 10, 5, 0, rgba, *args[:5], 45.1, *args[6:])
    assert total == int((one | two).sum()) and np.array_equal(both, one | two)
    # paste: round((c a + d (255 - a)) / 255) per channel, and the mask where covered
    image = rng.integers(0, 256, (80, 90, 3)).astype(np.uint8)
    mask = np.zeros((80, 90), np.uint8)
    out = image.copy()
    K.paste(out, mask, False, rgba, *args)
    a = alpha.astype(np.int64)[..., None]
    expected = (rgb * a + image.astype(np.int64) * (255 - a) + 127) // 255
    assert np.array_equal(out, expected.astype(np.uint8))
    assert np.array_equal(mask, covered.astype(np.uint8))
    bgr = image.copy()
    K.paste(bgr, None, True, rgba, *args)
    expected_bgr = (rgb[..., ::-1] * a + image.astype(np.int64) * (255 - a) + 127) // 255
    assert np.array_equal(bgr, expected_bgr.astype(np.uint8))


def test_scale_one_is_the_stored_segment(K):
    rng = np.random.default_rng(0)
    rgba = _segment(rng, 19, 27)
    ax, ay = 11.5, 7.5  # the anchor pixel (11, 7), continuous
    args = (ax, ay, 1.0, 1.0, 40.0 + ax, 30.0 + ay, 0.0, False)
    assert K.geometry(rgba, *args) == (40, 30, 67, 49)
    alpha = np.empty((19, 27), np.uint8)
    rgb = np.empty((19, 27, 3), np.uint8)
    K.sample(alpha, rgb, 40, 30, False, rgba, *args)
    assert np.array_equal(alpha, rgba[..., 3]) and np.array_equal(rgb, rgba[..., :3])


def test_empty_and_degenerate_geometry(K):
    rgba = np.full((4, 4, 4), 255, np.uint8)
    canvas = np.zeros((10, 10), np.uint8)
    for k in (0.0, -1.0, math.nan, math.inf):
        args = (2.0, 2.0, k, k, 5.0, 5.0, 0.0, False)
        assert K.geometry(rgba, *args) is None
        assert K.cover(canvas, 0, 0, 0, rgba, *args) == 0
    far = (2.0, 2.0, 1.0, 1.0, 500.0, 500.0, 0.0, False)  # outside the canvas
    assert K.cover(canvas, 0, 0, 0, rgba, *far) == 0 and not canvas.any()


def test_bad_arguments_raise(K):
    rgba = np.full((4, 4, 4), 255, np.uint8)
    seg = (2.0, 2.0, 1.0, 1.0, 5.0, 5.0, 0.0, False)
    canvas = np.zeros((10, 10), np.uint8)
    with pytest.raises(TypeError, match="rgba"):
        K.cover(canvas, 0, 0, 0, rgba[..., :3].copy(), *seg)
    with pytest.raises(TypeError, match="rgba"):
        K.cover(canvas, 0, 0, 0, rgba.astype(np.float32), *seg)
    with pytest.raises(TypeError, match="canvas"):
        K.cover(canvas.astype(np.int16), 0, 0, 0, rgba, *seg)
    with pytest.raises((TypeError, BufferError, ValueError)):
        K.cover(canvas[:, ::2], 0, 0, 0, rgba, *seg)  # not C-contiguous
    ro = canvas.copy()
    ro.flags.writeable = False
    with pytest.raises((TypeError, BufferError, ValueError)):
        K.cover(ro, 0, 0, 0, rgba, *seg)
    with pytest.raises(ValueError, match="mode"):
        K.cover(canvas, 0, 0, 2, rgba, *seg)
    with pytest.raises(TypeError, match="13 arguments"):
        K.cover(canvas, 0, 0, 0, rgba)
    with pytest.raises(TypeError, match="9-tuple"):
        K.cover_all(canvas, 0, 0, 0, [(rgba, 1.0)])
    with pytest.raises(ValueError, match="3 channels"):
        K.paste(np.zeros((10, 10, 4), np.uint8), None, False, rgba, *seg)
    with pytest.raises(ValueError, match="mask"):
        K.paste(np.zeros((10, 10, 3), np.uint8), np.zeros((9, 10), np.uint8), False, rgba, *seg)
    with pytest.raises(ValueError, match="rgb"):
        K.sample(np.zeros((3, 3), np.uint8), np.zeros((3, 4, 3), np.uint8), 0, 0, False, rgba, *seg)


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("k", [0.9, 1.3, 4.7])
def test_patches_clipped_on_all_sides(K, k, flip):
    """Patches larger than the image and the canvas, and masks that already hold values."""
    rng = np.random.default_rng(int(k * 10) + flip)
    rgba = _segment(rng, 37, 45)
    args = (22.5, 18.5, k, k * 1.1, 20.3, 16.6, 0.0, flip)
    alpha = np.empty((34, 41), np.uint8)
    rgb = np.empty((34, 41, 3), np.uint8)
    K.sample(alpha, rgb, 0, 0, False, rgba, *args)
    ref_a, ref_rgb = reference(rgba, args, (0, 0, 41, 34))
    assert np.array_equal(alpha, ref_a) and np.array_equal(rgb, ref_rgb)
    covered = alpha >= 128
    canvas = (rng.random((26, 33)) < 0.3).astype(np.uint8)
    before = canvas.copy()
    inside = covered[4:30, 3:36]
    assert K.cover(canvas, 3, 4, 1, rgba, *args) == int((inside & (before == 0)).sum())
    assert K.cover(canvas, 3, 4, 0, rgba, *args) == int((inside & (before == 0)).sum())
    assert np.array_equal(canvas, before | inside)
    image = rng.integers(0, 256, (34, 41, 3)).astype(np.uint8)
    mask = rng.integers(0, 4, (34, 41)).astype(np.uint8)
    out, m = image.copy(), mask.copy()
    K.paste(out, m, True, rgba, *args)
    a = alpha.astype(np.int64)[..., None]
    expected = (rgb[..., ::-1] * a + image.astype(np.int64) * (255 - a) + 127) // 255
    assert np.array_equal(out, expected.astype(np.uint8))
    assert np.array_equal(m, mask | covered)


def test_paste_all_is_paste_in_order(K):
    rng = np.random.default_rng(5)
    first, second = _segment(rng, 23, 31), _segment(rng, 17, 12)
    a = (first, 15.5, 11.5, 1.3, 1.3, 30.2, 28.7, 0.0, False)
    b = (second, 6.0, 8.0, 2.1, 2.1, 38.0, 33.0, 0.08, True)  # tilted: the general path
    image = rng.integers(0, 256, (64, 72, 3)).astype(np.uint8)
    one, mask_one = image.copy(), np.zeros((64, 72), np.uint8)
    K.paste(one, mask_one, True, *a)
    K.paste(one, mask_one, True, *b)
    both, mask_both = image.copy(), np.zeros((64, 72), np.uint8)
    K.paste_all(both, mask_both, True, [a, b])
    assert np.array_equal(both, one) and np.array_equal(mask_both, mask_one)
    K.paste_all(both, None, False, [])  # nothing to paste: nothing changes
    assert np.array_equal(both, one)
    with pytest.raises(TypeError, match="9-tuple"):
        K.paste_all(both, None, False, [a[:3]])
    with pytest.raises(TypeError, match="list"):
        K.paste_all(both, None, False, (a,))


def _margined(rng, h, w):
    """Alpha with transparent margins, empty rows and columns, a lone pixel and colour under
    zero alpha: paste works only where some tap touches nonzero alpha."""
    rgba = rng.integers(0, 256, (h, w, 4)).astype(np.uint8)
    a = np.zeros((h, w), np.uint8)
    rows, cols = slice(h // 5, h - h // 4), slice(w // 3, w - 2)
    a[rows, cols] = rng.integers(1, 256, (rows.stop - rows.start, cols.stop - cols.start))
    a[h // 2, :] = 0  # an empty row inside
    a[:, w // 2] = 0  # and an empty column
    a[1, 1] = 200  # a lone pixel in the margin
    rgba[..., 3] = a
    return rgba


@pytest.mark.parametrize(
    "k, ky, flip",
    [
        (1.0, 1.0, False),
        (1.3, 1.3, True),
        (3.7, 2.2, False),
        (0.55, 0.6, True),
        (0.2, 0.35, False),
        (6.0, 0.5, True),
    ],
)
def test_paste_of_transparent_margins_is_what_sample_gives(K, k, ky, flip):
    rng = np.random.default_rng(int(k * 100 + ky * 10 + flip))
    for h, w in ((21, 37), (9, 5), (40, 70)):
        rgba = _margined(rng, h, w)
        args = (float(rng.uniform(0, w)), float(rng.uniform(0, h)), k, ky,
                float(rng.uniform(20, 70)), float(rng.uniform(20, 70)), 0.0, flip)  # fmt: skip
        alpha = np.empty((96, 100), np.uint8)
        rgb = np.empty((96, 100, 3), np.uint8)
        K.sample(alpha, rgb, 0, 0, False, rgba, *args)
        image = rng.integers(0, 256, (96, 100, 3)).astype(np.uint8)
        mask = rng.integers(0, 3, (96, 100)).astype(np.uint8)
        out, m = image.copy(), mask.copy()
        K.paste(out, m, False, rgba, *args)
        a = alpha.astype(np.int64)[..., None]
        expected = (rgb * a + image.astype(np.int64) * (255 - a) + 127) // 255
        assert np.array_equal(out, expected.astype(np.uint8))
        assert np.array_equal(m, mask | (alpha >= 128))
        canvas = np.zeros((96, 100), np.uint8)
        assert K.cover(canvas, 0, 0, 0, rgba, *args) == int((alpha >= 128).sum())


@pytest.mark.parametrize("w", [1, 5, 7, 8, 9, 31, 32, 33, 40, 63, 64, 65, 71, 72, 96, 127, 129])
def test_row_widths_across_vector_steps(K, w):
    """Source widths around the row passes' vector steps (8 and 32 pixels for the alpha row,
    64-pixel words for the alpha extent), with alpha only near one end or the other."""
    rng = np.random.default_rng(w)
    h = 6
    rgba = rng.integers(0, 256, (h, w, 4)).astype(np.uint8)
    rgba[..., 3] = 0
    rgba[0, w - 1, 3] = 255  # only the last pixel
    rgba[1, 0, 3] = 255  # only the first
    rgba[2, :, 3] = rng.integers(0, 256, w)
    rgba[3, min(63, w - 1), 3] = 200  # the last of a 64-pixel word
    rgba[4, min(64, w - 1), 3] = 200  # the first of the next
    for k, flip in ((1.0, False), (1.3, True), (0.7, False)):
        args = (w / 2, h / 2, k, 2.0, 70.0, 20.0, 0.0, flip)
        ww = int(w * k) + 140
        alpha, rgb = reference(rgba, args, (0, 0, ww, 40))
        canvas = np.zeros((40, ww), np.uint8)
        assert K.cover(canvas, 0, 0, 0, rgba, *args) == int((alpha >= 128).sum())
        assert np.array_equal(canvas, (alpha >= 128).astype(np.uint8))
        image = rng.integers(0, 256, (40, ww, 3)).astype(np.uint8)
        out, m = image.copy(), np.zeros((40, ww), np.uint8)
        K.paste(out, m, False, rgba, *args)
        a = alpha.astype(np.int64)[..., None]
        expected = (rgb * a + image.astype(np.int64) * (255 - a) + 127) // 255
        assert np.array_equal(out, expected.astype(np.uint8))
        assert np.array_equal(m, (alpha >= 128).astype(np.uint8))


def test_cover_into_a_window_of_a_larger_plane(K):
    """A canvas may be a window of a larger plane (rows apart), as the box of a mask is."""
    rng = np.random.default_rng(11)
    rgba = _segment(rng, 23, 31)
    args = (11.5, 9.5, 1.7, 1.7, 40.3, 30.8, 0.0, True)
    tilted = (11.5, 9.5, 1.2, 1.2, 35.0, 33.0, 0.12, False)  # the general path
    plane = (rng.random((90, 100)) < 0.2).astype(np.uint8)
    window = plane[7:67, 12:82]
    contiguous = window.copy()
    outside = plane.copy()
    assert K.cover_all(window, 12, 7, 0, [(rgba, *args), (rgba, *tilted)]) == K.cover_all(
        contiguous, 12, 7, 0, [(rgba, *args), (rgba, *tilted)]
    )
    assert np.array_equal(window, contiguous)
    outside[7:67, 12:82] = plane[7:67, 12:82]
    assert np.array_equal(plane, outside)  # nothing written outside the window
    with pytest.raises(TypeError, match="canvas"):
        K.cover(plane[::-1], 0, 0, 0, rgba, *args)  # rows backwards


def test_halve_is_an_exact_area_reduction(K):
    """2x2 means rounded as OpenCV's INTER_AREA rounds them; odd sides pad with zeros."""
    import cv2

    rng = np.random.default_rng(3)
    for h, w in ((1, 1), (1, 6), (5, 1), (2, 2), (7, 9), (40, 33), (64, 64)):
        rgba = rng.integers(0, 256, (h, w, 4)).astype(np.uint8)
        padded = cv2.copyMakeBorder(rgba, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT, value=0)
        expected = cv2.resize(padded, (padded.shape[1] // 2, padded.shape[0] // 2),
                              interpolation=cv2.INTER_AREA)  # fmt: skip
        out = np.empty(((h + 1) // 2, (w + 1) // 2, 4), np.uint8)
        K.halve(rgba, out)
        assert np.array_equal(out, expected.reshape(out.shape)), (h, w)
        s = np.zeros((h + h % 2, w + w % 2, 4), np.int64)
        s[:h, :w] = rgba
        blocks = s[0::2, 0::2] + s[1::2, 0::2] + s[0::2, 1::2] + s[1::2, 1::2]
        assert np.array_equal(out, (blocks + 2) >> 2)
    with pytest.raises(ValueError, match="dst"):
        K.halve(np.zeros((5, 5, 4), np.uint8), np.zeros((2, 3, 4), np.uint8))
    with pytest.raises(TypeError, match="src"):
        K.halve(np.zeros((5, 5, 3), np.uint8), np.zeros((3, 3, 4), np.uint8))


def test_empty_patches_hold_no_reference_to_the_segment(K):
    """A segment that covers nothing (a scale of 0, or far too large) is let go at once."""
    import sys

    rgba = np.full((4, 4, 4), 255, np.uint8)
    canvas = np.zeros((10, 10), np.uint8)
    image = np.zeros((10, 10, 3), np.uint8)
    before = sys.getrefcount(rgba)
    for k in (0.0, math.nan, 1e300):
        args = (2.0, 2.0, k, k, 5.0, 5.0, 0.0, False)
        for _ in range(3):
            K.cover(canvas, 0, 0, 0, rgba, *args)
            K.paste(image, None, False, rgba, *args)
            K.sample(np.zeros((3, 3), np.uint8), np.zeros((3, 3, 3), np.uint8), 0, 0, False, rgba,
                     *args)  # fmt: skip
            assert K.geometry(rgba, *args) is None
    assert sys.getrefcount(rgba) == before


def _segments(rng):
    from occluders.kinds.objects import Segment

    out = []
    for h, w in ((23, 31), (61, 40), (9, 5), (128, 96)):
        rgba = _segment(rng, h, w)
        anchor = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        out.append(Segment(rgba, float(rng.uniform(10, 80)), float(rng.uniform(10, 70)),
                           float(rng.uniform(0.5, 2.0)), anchor, int((rgba[..., 3] >= 128).sum()),
                           bool(rng.random() < 0.5)))  # fmt: skip
    return out


def test_group_draws_and_pastes_what_the_segments_warps_give(K):
    """Group applies Segment._warp's rule itself: the stored segment down to a magnification
    of 0.5, then reduced levels, nothing below a quarter pixel; its renders and pastes are
    cover_all and paste_all of those arguments, bit for bit, at every scale."""
    from occluders.kinds.objects import _warps

    rng = np.random.default_rng(21)
    segments = _segments(rng)
    group = K.Group([(s.rgba, s._ax, s._ay, s.factor, s.cx, s.cy, s.flip) for s in segments])
    assert len(group) == len(segments)
    scales = [0.0, -1.0, math.nan, math.inf, 1e-4, 0.003, 0.02, 0.06, 0.13, 0.2, 0.26, 0.33,
              0.5, 0.7, 1.0, 1.9, 4.2]  # fmt: skip
    scales += [0.5 / s.factor for s in segments]  # at a level boundary
    scales += [math.nextafter(0.5 / s.factor, 0.0) for s in segments]
    base = (rng.random((70, 90)) < 0.1).astype(np.uint8)
    image = rng.integers(0, 256, (100, 110, 3)).astype(np.uint8)
    for scale in scales:
        args = _warps(segments, scale)
        for mode in (0, 1):
            a, b = base.copy(), base.copy()
            assert group.cover(a, 6, 4, mode, scale) == K.cover_all(b, 6, 4, mode, args), scale
            assert np.array_equal(a, b)
        for bgr in (False, True):
            a, b = image.copy(), image.copy()
            ma, mb = np.zeros((100, 110), np.uint8), np.zeros((100, 110), np.uint8)
            group.paste(a, ma, bgr, scale)
            K.paste_all(b, mb, bgr, args)
            assert np.array_equal(a, b) and np.array_equal(ma, mb), scale
    assert K.Group([]).cover(base.copy(), 0, 0, 0, 1.0) == 0


def test_group_bad_arguments_raise(K):
    rgba = np.full((4, 4, 4), 255, np.uint8)
    with pytest.raises(TypeError, match="7-tuple"):
        K.Group([(rgba, 1.0, 1.0)])
    with pytest.raises(TypeError, match="rgba"):
        K.Group([(rgba[..., :3].copy(), 1.0, 1.0, 1.0, 5.0, 5.0, False)])
    with pytest.raises(TypeError):
        K.Group((rgba,))  # not a list
    group = K.Group([(rgba, 2.0, 2.0, 1.0, 5.0, 5.0, False)])
    with pytest.raises(TypeError, match="canvas"):
        group.cover(np.zeros((10, 10), np.int16), 0, 0, 0, 1.0)
    with pytest.raises(ValueError, match="mode"):
        group.cover(np.zeros((10, 10), np.uint8), 0, 0, 3, 1.0)
    with pytest.raises(TypeError, match="scale"):
        group.cover(np.zeros((10, 10), np.uint8), 0, 0, 0)
    with pytest.raises(ValueError, match="3 channels"):
        group.paste(np.zeros((10, 10, 4), np.uint8), None, False, 1.0)
