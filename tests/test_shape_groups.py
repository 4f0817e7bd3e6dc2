"""The fast paths of the geometric kinds draw and paint exactly what the plain paths do.

Shapes of one class drawn together (``draw_group``) set the pixels that drawing them one by one
sets; a constant fill paints from a block it keeps between calls, which must never show in
the results (their values, their independence, pickling).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import occluders as occ
from occluders.core.fill import Constant, FillArea, Normalized, composite, parse_fill
from occluders.core.layout import Bar, Disk, Rect


def _one_by_one(shapes, shape, scale, ox, oy):
    canvas = np.zeros(shape, np.uint8)
    for s in shapes:
        s.draw(canvas, scale, ox, oy)
    return canvas


def _grouped(cls, shapes, shape, scale, ox, oy):
    canvas = np.zeros(shape, np.uint8)
    assert cls.draw_group(shapes, canvas, scale, ox, oy) is None
    return canvas


def _shapes(cls, rng):
    box = (10, 5, 90, 70)
    if cls is Disk:
        return [
            Disk(*rng.uniform(-10, 100, 2), rng.uniform(0.5, 30), subpixel=bool(i == 2))
            for i in range(6)
        ]
    if cls is Rect:
        return [
            Rect(box, *rng.random(2), *rng.uniform(0.5, 40, 2), exact=bool(i % 2)) for i in range(6)
        ]
    return [
        Bar(*rng.uniform(0, 100, 2), rng.uniform(0, np.pi), 150.0, rng.uniform(0.01, 4), 50.0)
        for _ in range(5)
    ]


@pytest.mark.parametrize("cls", [Disk, Rect, Bar], ids=lambda c: c.__name__)
@pytest.mark.parametrize("seed", range(5))
def test_a_group_draws_the_pixels_of_its_shapes_one_by_one(cls, seed):
    rng = np.random.default_rng(seed)
    shapes = _shapes(cls, rng)
    for scale in (0.0, 0.05, 0.7, 1.0, 3.3):
        for ox, oy in ((0, 0), (10, 5), (-7, 40)):
            want = _one_by_one(shapes, (80, 100), scale, ox, oy)
            got = _grouped(cls, shapes, (80, 100), scale, ox, oy)
            np.testing.assert_array_equal(got, want)
    if cls is Bar:  # a bar thinner than 1/16 pixel draws nothing, alone or in a group
        thin = [Bar(50.0, 40.0, 0.3, 150.0, 0.001, 50.0), Bar(50.0, 40.0, 1.3, 150.0, 0.001, 50.0)]
        assert not _grouped(Bar, thin, (80, 100), 1.0, 0, 0).any()


def test_a_fitted_rectangle_draws_its_fitted_sides_in_a_group():
    box = (0, 0, 60, 40)
    rects = [Rect(box, 0.2, 0.3, 10.0, 8.0), Rect(box, 0.7, 0.6, 6.0, 9.0)]
    canvas = np.zeros((40, 60), np.uint8)
    assert rects[1].fit(canvas, box, 200.0, 1.0)
    grouped = _grouped(Rect, rects, (40, 60), 1.0, 0, 0)
    np.testing.assert_array_equal(grouped, _one_by_one(rects, (40, 60), 1.0, 0, 0))
    x0, y0, x1, y1 = rects[1].fixed
    assert grouped[y0:y1, x0:x1].all()


class _SquareDisk(Disk):
    """A disk that draws itself as a square: a group of them must use its own draw."""

    __slots__ = ()

    def draw(self, canvas, scale, ox=0, oy=0):
        r = round(self.radius * scale)
        x, y = round(self.cx) - ox, round(self.cy) - oy
        canvas[max(y - r, 0) : max(y + r, 0), max(x - r, 0) : max(x + r, 0)] = 1


def test_a_subclass_that_draws_its_own_way_draws_its_own_way_in_a_group():
    disks = [_SquareDisk(20.0, 20.0, 5.0), _SquareDisk(50.0, 30.0, 8.0)]
    grouped = _grouped(_SquareDisk, disks, (60, 80), 1.0, 0, 0)
    np.testing.assert_array_equal(grouped, _one_by_one(disks, (60, 80), 1.0, 0, 0))
    assert grouped.sum() == 10 * 10 + 16 * 16


def _composited(fill, image, extent):
    """Composite ``fill`` over all of ``extent``; return the extent's pixels."""
    mask = np.zeros(image.shape[:2], np.uint8)
    x0, y0, x1, y1 = extent
    mask[y0:y1, x0:x1] = 1
    out = composite(image, mask, extent, fill, np.random.default_rng(0))
    assert out.flags.writeable
    np.testing.assert_array_equal(out[mask == 0], image[mask == 0])
    return out[y0:y1, x0:x1]


@pytest.mark.parametrize("spec", ["black", "white", 1, (1, 0, 1), Normalized(0.5)])
def test_a_constant_fill_paints_its_values_for_every_size_dtype_and_channels(spec):
    fill = parse_fill(spec)
    assert isinstance(fill, Constant)
    cases = [
        ((40, 50, 3), np.uint8, (0, 0, 50, 40)),
        ((40, 50, 3), np.uint8, (5, 2, 20, 30)),
        ((90, 120, 3), np.uint8, (0, 0, 120, 90)),  # larger than any block so far
        ((30, 20, 3), np.float32, (0, 0, 20, 30)),
        ((30, 20, 3), np.uint16, (1, 1, 20, 30)),
        ((40, 50, 3), np.uint8, (3, 4, 50, 40)),
    ]
    if not isinstance(spec, tuple) and not isinstance(spec, Normalized):
        cases += [((30, 20), np.uint8, (0, 0, 20, 30)), ((30, 20, 1), np.uint8, (0, 0, 7, 9))]
    for shape, dtype, extent in cases:
        image = np.full(shape, 0.25 if dtype == np.float32 else 3, dtype)
        x0, y0, x1, y1 = extent
        want = fill.pixels(image, (y1 - y0, x1 - x0, *shape[2:]), np.random.default_rng(0))
        got = _composited(fill, image, extent)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)


def test_a_constant_fill_still_paints_a_fresh_array_for_each_region():
    fill = parse_fill("white")
    image = np.zeros((20, 30, 3), np.uint8)
    region = FillArea((0, 0, 30, 20), (0, 0, 30, 20), np.ones((20, 30), np.uint8))
    first = fill.paint(image, region, np.random.default_rng(0))
    first[:] = 7  # the caller's to change
    second = fill.paint(image, region, np.random.default_rng(0))
    assert second.flags.writeable and (second == 255).all()
    assert _composited(fill, image, (0, 0, 30, 20)).min() == 255


def test_a_channel_mismatch_still_raises_after_a_kept_block():
    fill = parse_fill((1, 2, 3))
    _composited(fill, np.zeros((10, 10, 3), np.uint8), (0, 0, 10, 10))
    with pytest.raises(ValueError, match="3 values but the image has 4 channel"):
        _composited(fill, np.zeros((10, 10, 4), np.uint8), (0, 0, 10, 10))


def test_the_results_of_a_constant_fill_are_independent_of_each_other():
    kind = occ.Circles(fill=(10, 20, 30))
    image = np.full((64, 64, 3), 200, np.uint8)
    first = kind(image, degree=0.4, rng=0)
    kept = first.image.copy()
    first.image[:] = 99  # a caller writing into one result changes no other
    second = kind(image, degree=0.4, rng=0)
    np.testing.assert_array_equal(second.image, kept)
    assert (second.image[second.mask] == (10, 20, 30)).all()
    assert (image == 200).all()


def test_a_pickled_constant_fill_carries_no_pixels():
    fill = parse_fill("white")
    _composited(fill, np.zeros((400, 400, 3), np.uint8), (0, 0, 400, 400))  # 480 kB of pixels
    data = pickle.dumps(fill)
    assert len(data) < 2000
    again = pickle.loads(data)
    np.testing.assert_array_equal(
        _composited(again, np.zeros((8, 8, 3), np.uint8), (0, 0, 8, 8)), 255
    )


def test_a_constant_fill_too_large_to_keep_is_painted_all_the_same():
    fill = parse_fill("black")
    image = np.full((1200, 1300, 3), 5, np.uint8)  # 4.7 MB: above the block's limit
    assert not _composited(fill, image, (0, 0, 1300, 1200)).any()
    assert len(pickle.dumps(fill)) < 2000
