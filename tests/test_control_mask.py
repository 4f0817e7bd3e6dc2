"""The mask the per-image controller leaves: its shapes drawn once, whole, at the solution's scales.

Shapes that may leave the box are searched in the image-sized mask itself, so the mask is one
drawing of them, inside the box and out (plus, inside the box only, the top-up's pixels), and
no shape is drawn again once the search ends. Shapes that stay in the box are searched in a
box-sized canvas.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import occluders as occ
from occluders.core import control
from occluders.core.layout import Layout, Rect, Shape


def _drawn_whole(layout, solution, shape):
    drawn = np.zeros(shape, np.uint8)
    for i, sh in enumerate(layout.shapes):
        sh.draw(drawn, solution.fine_scale if i == layout.fine else solution.scale)
    return drawn


@pytest.mark.parametrize("kind", [occ.Circles(), occ.Bars()], ids=lambda k: k.name)
def test_the_mask_is_one_drawing_of_the_shapes_inside_the_box_and_out(kind):
    box, shape = (20, 30, 140, 110), (128, 160)
    exact = 0
    for seed in range(60):
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros(shape, np.uint8)
        degree = 0.05 + 0.6 * seed / 60
        solution = control.solve(layout, box, degree, kind.tolerance, mask)
        drawn = _drawn_whole(layout, solution, shape)
        inside = np.zeros(shape, bool)
        inside[30:110, 20:140] = True
        np.testing.assert_array_equal(mask[~inside], drawn[~inside])
        assert (mask[inside] >= drawn[inside]).all()  # the top-up only adds pixels
        assert np.count_nonzero(mask[inside]) == solution.covered
        exact += int((mask == drawn).all())
    assert exact >= 50  # most calls need no top-up: their mask is exactly the drawing


class _Square(Shape):
    """A square around a fixed centre that counts its draws; it may leave the box."""

    __slots__ = ("cx", "cy", "draws", "half")

    def __init__(self, cx: float, cy: float, half: float) -> None:
        self.cx, self.cy, self.half, self.area, self.draws = cx, cy, half, 4 * half * half, 0

    def draw(self, canvas, scale, ox=0, oy=0):
        self.draws += 1
        h = self.half * scale
        x0, y0 = round(self.cx - h) - ox, round(self.cy - h) - oy
        x1, y1 = round(self.cx + h) - ox, round(self.cy + h) - oy
        canvas[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = 1

    def bounds(self, scale):
        h = self.half * scale + 1.0
        return (self.cx - h, self.cy - h, self.cx + h, self.cy + h)


def test_no_shape_is_drawn_again_after_the_search():
    box = (10, 10, 60, 60)
    squares = (_Square(12.0, 15.0, 5.0), _Square(50.0, 58.0, 4.0))
    layout = Layout(squares, exponent=2.0, max_scale=20.0)
    mask = np.zeros((70, 70), np.uint8)
    solution = control.solve(layout, box, 0.2, 0.01, mask)
    assert all(sq.draws == solution.evaluations for sq in squares)
    assert mask[:10].any() or mask[60:].any() or mask[:, :10].any()  # drawn outside too
    np.testing.assert_array_equal(mask, _drawn_whole(layout, solution, mask.shape))


def test_a_rectangle_stays_in_its_box_at_every_scale():
    box = (7, 4, 47, 34)
    assert Rect.stays_in_box and not Shape.stays_in_box
    for u, v, w, h, exact in ((0.0, 0.0, 3.0, 2.0, False), (1.0, 1.0, 2.0, 5.0, True)):
        rect = Rect(box, u, v, w, h, exact=exact)
        for scale in (0.0, 1.0, 4.0, 30.0, 1e3):
            canvas = np.zeros((40, 60), np.uint8)
            rect.draw(canvas, scale)
            assert not canvas[:4].any() and not canvas[34:].any()
            assert not canvas[:, :7].any() and not canvas[:, 47:].any()


def test_shapes_that_stay_in_the_box_give_the_same_mask_through_either_canvas():
    # A box-sized canvas and the whole mask draw rectangles alike: the mask is that drawing.
    box = (5, 8, 95, 70)
    kind = occ.Rectangles()
    for seed in range(20):
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros((80, 100), np.uint8)
        solution = control.solve(layout, box, 0.4, kind.tolerance, mask)
        assert not mask[:8].any() and not mask[70:].any()
        assert not mask[:, :5].any() and not mask[:, 95:].any()
        assert np.count_nonzero(mask) == solution.covered


@pytest.mark.parametrize(
    "kind", [occ.Circles(), occ.Rectangles(), occ.Bars()], ids=lambda k: k.name
)
def test_the_extent_holds_every_occluded_pixel_and_each_shape_its_bounds(kind):
    box, shape = (20, 30, 140, 110), (128, 160)
    for seed in range(30):
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros(shape, np.uint8)
        solution = control.solve(layout, box, 0.1 + 0.02 * seed, kind.tolerance, mask)
        x0, y0, x1, y1 = solution.extent
        assert np.count_nonzero(mask) == np.count_nonzero(mask[y0:y1, x0:x1])
        for scale in (0.5 * solution.scale, solution.scale, 3.0 * solution.scale):
            for sh in layout.shapes:
                drawn = np.zeros(shape, np.uint8)
                sh.draw(drawn, scale)
                ys, xs = np.nonzero(drawn)
                if len(xs):  # in whole pixels, as the controller reads the bounds
                    bx0, by0, bx1, by1 = sh.bounds(scale)
                    assert math.floor(bx0) <= xs.min() and math.floor(by0) <= ys.min()
                    assert xs.max() < math.ceil(bx1) and ys.max() < math.ceil(by1)
