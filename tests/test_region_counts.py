"""Counting a region's pixels inside rectangles without drawing, per image and batched."""

from __future__ import annotations

import math

import numpy as np
import pytest

import occluders as occ
from occluders.core import control
from occluders.core.layout import Rect, pixels_in_rect


def brute(region: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> int:
    """Region pixels whose column is in [x0, x1) and row in [y0, y1), pixel by pixel."""
    h, w = region.shape
    return sum(
        int(region[y, x]) for y in range(h) for x in range(w) if x0 <= x < x1 and y0 <= y < y1
    )


def random_regions(rng: np.random.Generator, n: int, h: int, w: int) -> list[np.ndarray]:
    """Blobs, noise, empty and one-pixel regions of (h, w)."""
    out = []
    yy, xx = np.mgrid[:h, :w]
    for k in range(n):
        kind = k % 4
        if kind == 0:
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            a, b = rng.uniform(2, w), rng.uniform(2, h)
            out.append(((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2 <= 1)
        elif kind == 1:
            out.append(rng.random((h, w)) < rng.uniform(0.1, 0.9))
        elif kind == 2:
            one = np.zeros((h, w), bool)
            one[rng.integers(h), rng.integers(w)] = True
            out.append(one)
        else:
            out.append(np.zeros((h, w), bool))
    return out


def random_rect(rng: np.random.Generator, h: int, w: int) -> tuple[int, int, int, int]:
    """A rectangle partly or wholly outside the (h, w) array at times, empty at times."""
    x0, x1 = sorted(rng.integers(-8, w + 8, 2).tolist())
    y0, y1 = sorted(rng.integers(-8, h + 8, 2).tolist())
    return x0, y0, x1, y1


def test_pixels_in_rect_is_the_brute_force_count():
    rng = np.random.default_rng(0)
    for region in random_regions(rng, 24, 17, 23):
        u8 = region.view(np.uint8)
        for _ in range(40):
            rect = random_rect(rng, 17, 23)
            assert pixels_in_rect(u8, rect) == brute(region, *rect), rect
        assert pixels_in_rect(u8, (0, 0, 23, 17)) == int(region.sum())
        assert pixels_in_rect(u8, (5, 5, 5, 9)) == 0  # empty
        assert pixels_in_rect(u8, (30, 20, 40, 30)) == 0  # beyond the array
        assert pixels_in_rect(u8, (-9, -9, -1, -1)) == 0  # before it


def test_a_rects_count_alone_is_its_drawing_anded_with_the_window():
    rng = np.random.default_rng(1)
    box = (12, 7, 60, 44)
    for region in random_regions(rng, 12, 50, 70):
        window = np.ascontiguousarray(region[7:44, 12:60]).view(np.uint8)
        for k in range(30):
            a, u, v = rng.random(3)
            q = 0.3 + 3 * a
            rect = Rect(box, u, v, 1 / math.sqrt(q), math.sqrt(q), centred=k % 2 == 1)
            for scale in (0.0, 0.7, 5.3, 21.0, 60.0):
                drawn = np.zeros_like(window)
                rect.draw(drawn, scale, 12, 7)
                assert rect.count_alone(window, scale, 12, 7) == int((drawn & window).sum())


class _DrawnRect(Rect):
    """A Rect the controller must count by drawing (it gives no count of its own)."""

    __slots__ = ()

    def count_alone(self, window, scale, ox=0, oy=0):
        return None


@pytest.mark.parametrize("tolerance", [0.002, 0.0])
def test_counting_a_rectangle_on_a_region_without_drawing_changes_nothing(tolerance):
    h, w = 120, 140
    yy, xx = np.mgrid[:h, :w]
    region = ((xx + 0.5 - 70) / 45) ** 2 + ((yy + 0.5 - 60) / 55) ** 2 <= 1
    box = occ.clip_box((20, 2, 121, 118), region.shape)
    kind = occ.Rectangle()
    for seed in range(60):
        degree = 0.05 + 0.9 * np.random.default_rng(seed).random()
        results = []
        for cls in (Rect, _DrawnRect):
            layout = kind.layout(np.random.default_rng(seed), box)
            r = layout.shapes[0]
            shape = cls(r.box, r.u, r.v, r.width, r.height, exact=r.exact)
            layout = occ.Layout((shape,), layout.exponent, layout.max_scale, layout.fine)
            mask = np.zeros((h, w), np.uint8)
            sol = control.solve(layout, box, degree, tolerance, mask, region=region)
            results.append((mask, sol))
        (m1, s1), (m2, s2) = results
        assert np.array_equal(m1, m2), seed
        assert (s1.scale, s1.fine_scale, s1.covered, s1.extent) == (
            s2.scale, s2.fine_scale, s2.covered, s2.extent,
        )  # fmt: skip
        assert s1.covered == int(np.count_nonzero(m1[region]))


def test_a_lone_rectangle_on_a_region_stops_searching_one_level_wide(monkeypatch):
    # Rounded sides grow one row or column at a time: once two counts bracket the target
    # one level apart, no count between them can differ from both, so the search stops
    # there (Shape.level), as the batched one does; the result is the same.
    h, w = 120, 140
    yy, xx = np.mgrid[:h, :w]
    region = ((xx + 0.5 - 70) / 45) ** 2 + ((yy + 0.5 - 60) / 55) ** 2 <= 1
    box = occ.clip_box((20, 2, 121, 118), region.shape)
    kind = occ.Rectangle()

    def solved(seed, degree):
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros((h, w), np.uint8)
        return mask, control.solve(layout, box, degree, kind.tolerance, mask, region=region)

    fewer = 0
    for seed in range(80):
        degree = 0.05 + 0.9 * np.random.default_rng(seed).random()
        m1, s1 = solved(seed, degree)
        with monkeypatch.context() as m:
            m.setattr(Rect, "level", lambda self, scale: None)
            m2, s2 = solved(seed, degree)
        assert np.array_equal(m1, m2), seed
        assert (s1.scale, s1.fine_scale, s1.covered, s1.extent) == (
            s2.scale, s2.fine_scale, s2.covered, s2.extent,
        )  # fmt: skip
        assert s1.evaluations <= s2.evaluations
        fewer += s1.evaluations < s2.evaluations
    assert fewer >= 5


def test_a_rects_level_is_the_sum_of_its_rounded_sides():
    r = Rect((10, 20, 110, 90), 0.3, 0.6, 40.0, 25.0)
    for scale in (0.0, 0.4, 1.0, 1.7, 9.0):
        x0, y0, x1, y1 = r._rect(scale)
        assert r.level(scale) == (x1 - x0) + (y1 - y0)
    assert Rect((10, 20, 110, 90), 0.3, 0.6, 40.0, 25.0, exact=True).level(1.0) is None
    assert r.level(0.0) == 0.0


@pytest.mark.parametrize("kind", [occ.Rectangle(), occ.Circles(), occ.Bars(), occ.Rectangles()])
def test_the_solution_carries_the_regions_pixels_and_the_boxs_count(kind):
    # The result's degrees come from them, without counting again; they are the counts.
    h, w = 120, 140
    yy, xx = np.mgrid[:h, :w]
    region = ((xx + 0.5 - 70) / 45) ** 2 + ((yy + 0.5 - 60) / 55) ** 2 <= 1
    box = occ.clip_box((20, 2, 121, 118), region.shape)
    for seed in range(10):
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros((h, w), np.uint8)
        sol = control.solve(layout, box, 0.35, kind.tolerance, mask, region=region)
        assert sol.pixels == int(region.sum())
        assert sol.box_covered == int(np.count_nonzero(mask[box[1] : box[3], box[0] : box[2]]))
        assert sol.covered == int(np.count_nonzero(mask[region]))
        res = kind(np.zeros((h, w, 3), np.uint8), box, degree=0.35, rng=seed, region=region)
        assert res.degree == np.count_nonzero(res.mask[region]) / region.sum()
        inside = res.mask[box[1] : box[3], box[0] : box[2]]
        assert res.box_degree == np.count_nonzero(inside) / inside.size
    mask = np.zeros((h, w), np.uint8)
    sol = control.solve(kind.layout(np.random.default_rng(0), box), box, 0.35, 0.002, mask)
    assert sol.pixels == (box[2] - box[0]) * (box[3] - box[1]) and sol.box_covered is None
