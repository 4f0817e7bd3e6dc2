"""A user's own kind: one small class with a layout method, sized by the shared controller."""

from __future__ import annotations

import math
from typing import ClassVar

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders.core import control


class Beads(occ.Occluder):
    """A row of equal disks across the box, built from the library's Disk shape."""

    name = "test-beads"

    def layout(self, rng, box):
        x0, y0, x1, y1 = box
        y = y0 + rng.random() * (y1 - y0)
        xs = np.linspace(x0, x1, 5)
        shapes = tuple(occ.Disk(float(x), y, 1.0, subpixel=(i == 2)) for i, x in enumerate(xs))
        return occ.Layout(shapes, exponent=2.0, max_scale=2 * (x1 - x0 + y1 - y0), fine=2)


class Triangle(occ.Shape):
    """A shape written from scratch: an upright triangle growing around its centroid."""

    __slots__ = ("cx", "cy", "side")

    def __init__(self, cx, cy, side):
        self.cx, self.cy, self.side = cx, cy, side
        self.area = math.sqrt(3) / 4 * side * side

    def _points(self, scale):
        s = self.side * scale
        h = s * math.sqrt(3) / 2
        return [(self.cx - s / 2, self.cy + h / 3), (self.cx + s / 2, self.cy + h / 3),
                (self.cx, self.cy - 2 * h / 3)]  # fmt: skip

    def draw(self, canvas, scale, ox=0, oy=0):
        pts = np.array([(x - ox, y - oy) for x, y in self._points(scale)]) * 16
        cv2.fillConvexPoly(canvas, np.rint(pts).astype(np.int32), 1, cv2.LINE_8, 4)

    def bounds(self, scale):
        xs, ys = zip(*self._points(scale), strict=True)
        return (min(xs) - 1, min(ys) - 1, max(xs) + 1, max(ys) + 1)


class Triangles(occ.Occluder):
    name = "test-triangles"

    def layout(self, rng, box):
        x0, y0, x1, y1 = box
        u = rng.random((3, 2))
        shapes = tuple(Triangle(x0 + a * (x1 - x0), y0 + b * (y1 - y0), 1.0) for a, b in u)
        return occ.Layout(shapes, exponent=2.0, max_scale=8 * (x1 - x0 + y1 - y0), fine=0)


@pytest.mark.parametrize("kind", [Beads, Triangles])
def test_custom_kinds_meet_the_contract(kind, photo):
    errors = [abs(kind()(photo, (10, 20, 230, 240), degree=d, rng=s).degree - d)
              for s, d in enumerate(np.linspace(0.05, 0.7, 60))]  # fmt: skip
    assert max(errors) <= 0.005


def test_register_a_custom_kind(photo):
    occ.register(Triangles)
    assert "test-triangles" in occ.kind_names()
    res = occ.make_occluder("test-triangles")(photo, degree=0.2, rng=1)
    assert res.kind == "test-triangles"
    with pytest.raises(ValueError, match="already registered"):
        occ.register(type("Other", (Triangles,), {"name": "test-triangles"}))


def test_layout_validation():
    disk = occ.Disk(5, 5, 1)
    with pytest.raises(ValueError, match="at least one shape"):
        occ.Layout((), exponent=2, max_scale=1)
    with pytest.raises(ValueError, match="exponent must be a positive"):
        occ.Layout((disk,), exponent=0, max_scale=1)
    with pytest.raises(ValueError, match="max_scale must be a positive"):
        occ.Layout((disk,), exponent=2, max_scale=float("inf"))
    with pytest.raises(ValueError, match="fine must be None or a shape index"):
        occ.Layout((disk,), exponent=2, max_scale=1, fine=1)


def test_unreachable_target_ends_at_max_scale():
    """A layout that cannot cover the box ends at its largest size, reporting what it covers."""
    mask = np.zeros((100, 100), np.uint8)
    layout = occ.Layout((occ.Disk(50, 50, 1.0),), exponent=2.0, max_scale=20.0)  # r <= 20
    with pytest.warns(occ.DegreeWarning, match=r"reached 0\.12\d+ instead of the target 0\.9"):
        sol = control.solve(layout, (0, 0, 100, 100), 0.9, 0.002, mask)
    assert sol.scale == pytest.approx(20.0)
    expect = np.zeros_like(mask)
    cv2.circle(expect, (50, 50), 20, 1, -1)
    np.testing.assert_array_equal(mask, expect)
    assert sol.covered == expect.sum()
    assert sol.evaluations <= control.MAX_COARSE_EVALS + control.MAX_FINE_EVALS + 1


class CountedDisk(occ.Disk):
    """A disk whose class draws groups itself, counting the group calls."""

    __slots__ = ()
    groups: ClassVar[list[int]] = []

    @classmethod
    def draw_group(cls, shapes, canvas, scale, ox=0, oy=0):
        cls.groups.append(len(shapes))
        super().draw_group(shapes, canvas, scale, ox, oy)


def test_layout_draw_groups_one_class_and_skips_one_shape():
    disks = tuple(CountedDisk(20.0 + 15 * i, 30.0, 6.0) for i in range(4))
    layout = occ.Layout(disks, exponent=2.0, max_scale=10.0, fine=1)
    each = np.zeros((60, 90), np.uint8)
    for d in disks[:1] + disks[2:]:
        d.draw(each, 1.5, 5, 2)
    CountedDisk.groups.clear()
    grouped = np.zeros((60, 90), np.uint8)
    layout.draw(grouped, 1.5, 5, 2, skip=1)
    assert np.array_equal(grouped, each) and CountedDisk.groups == [3]
    # Shapes of different classes are drawn one by one, in order.
    mixed = occ.Layout((disks[0], occ.Disk(50.0, 30.0, 6.0)), exponent=2.0, max_scale=10.0)
    CountedDisk.groups.clear()
    canvas = np.zeros((60, 90), np.uint8)
    mixed.draw(canvas, 1.0)
    assert CountedDisk.groups == [] and canvas[30, 20] == canvas[30, 50] == 1


class RecordingDrawer:
    """A layout drawer that draws its shapes one by one and records its calls."""

    def __init__(self, shapes):
        self.shapes, self.calls = shapes, []

    def draw(self, canvas, scale, ox=0, oy=0):
        self.calls.append(scale)
        for shape in self.shapes:
            shape.draw(canvas, scale, ox, oy)
        return None


def test_a_layout_drawer_draws_the_whole_layout():
    disks = tuple(occ.Disk(20.0 + 15 * i, 30.0, 6.0) for i in range(4))
    drawer = RecordingDrawer(disks)
    layout = occ.Layout(disks, exponent=2.0, max_scale=10.0, fine=1, drawer=drawer)
    canvas = np.zeros((60, 90), np.uint8)
    assert layout.draw(canvas, 1.5, 5, 2) is None and drawer.calls == [1.5]
    partial = np.zeros((60, 90), np.uint8)
    layout.draw(partial, 1.5, 5, 2, skip=1)  # not the whole layout: shape by shape
    assert drawer.calls == [1.5] and partial.sum() < canvas.sum()
    # The controller's renders go through it, and the result is the same as without it.
    box = (10, 10, 80, 50)
    plain = occ.Layout(disks, exponent=2.0, max_scale=10.0)
    with_drawer = occ.Layout(disks, exponent=2.0, max_scale=10.0, drawer=drawer)
    a, b = np.zeros((60, 90), np.uint8), np.zeros((60, 90), np.uint8)
    # Integer radii: the nearest coverage of the disks alone is 0.279; step 3 tops it up.
    sa = control.solve(plain, box, 0.3, 0.002, a)
    sb = control.solve(with_drawer, box, 0.3, 0.002, b)
    assert (sa.scale, sa.covered) == (sb.scale, sb.covered) and np.array_equal(a, b)
    assert sa.covered == round(0.3 * 70 * 40) == np.count_nonzero(a[10:50, 10:80])
    assert len(drawer.calls) == 1 + sb.evaluations
    assert occ.Layout(disks, 2.0, 10.0) == occ.Layout(disks, 2.0, 10.0, drawer=drawer)


def test_solve_without_outside_fills_only_the_box():
    layout = Beads().layout(np.random.default_rng(0), (20, 20, 60, 60))
    full, inner = np.zeros((80, 80), np.uint8), np.zeros((80, 80), np.uint8)
    a = control.solve(layout, (20, 20, 60, 60), 0.4, 0.002, full)
    b = control.solve(layout, (20, 20, 60, 60), 0.4, 0.002, inner, outside=False)
    assert (a.scale, a.covered) == (b.scale, b.covered)
    assert np.array_equal(inner[20:60, 20:60], full[20:60, 20:60])
    outside = np.ones((80, 80), bool)
    outside[20:60, 20:60] = False
    assert full[outside].any() and not inner[outside].any()


class Unsized(occ.Shape):
    """A shape of one's own that never sets its nominal ``area``."""

    __slots__ = ()

    def draw(self, canvas, scale, ox=0, oy=0):
        cv2.circle(canvas, (50 - ox, 50 - oy), max(round(10 * scale), 1), 1, -1)

    def bounds(self, scale):
        r = 10 * scale + 1
        return (50 - r, 50 - r, 50 + r, 50 + r)


def test_shape_without_area_is_refused_by_name():
    layout = occ.Layout((occ.Disk(20, 20, 5.0), Unsized()), exponent=2.0, max_scale=10.0)
    mask = np.zeros((100, 100), np.uint8)
    with pytest.raises(TypeError, match=r"Unsized does not set .*area"):
        control.solve(layout, (0, 0, 100, 100), 0.3, 0.002, mask)
    assert not mask.any()
