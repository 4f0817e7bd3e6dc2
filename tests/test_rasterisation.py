"""One rasterisation convention: a pixel is covered when its centre is inside the shape.

Pixel ``(i, j)`` (column ``i``, row ``j``) covers ``[i, i + 1) x [j, j + 1)`` in image
coordinates, and its centre is ``(i + 1/2, j + 1/2)``. The batched layouts count and draw by
that rule exactly; the per-image kinds draw with OpenCV, whose pixel centres are integers and
whose fills take in the pixels along a shape's edge. The per-image shapes are drawn half a pixel
up and left, and a bar a pixel thinner and a sub-pixel disk half a pixel smaller, so both
executions cover the same pixels but for a thin seam at the edges: these tests bound it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core.layout import Bar, Disk  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_parity import both, boxes_for  # noqa: E402

H = W = 200


def disagreement(kind, scales, seeds=range(6)):
    """Pixels the two executions disagree on, and how many more the per-image one covers."""
    diff = area = extra = 0
    for seed in seeds:
        boxes = boxes_for(seed, 16)
        layouts, batched = both(kind, boxes, seed)
        for s in scales:
            cover = batched.cover(torch.full((len(boxes),), s), H, W).numpy()
            for i, layout in enumerate(layouts):
                canvas = np.zeros((H, W), np.uint8)
                layout.draw(canvas, s, 0, 0)
                mine = canvas.astype(bool)
                diff += int((mine ^ cover[i]).sum())
                area += int(cover[i].sum())
                extra += int(mine.sum()) - int(cover[i].sum())
    return diff / area, extra / area


@pytest.mark.parametrize("kind", [occ.Rectangle(), occ.Rectangles()], ids=repr)
def test_rectangles_cover_the_same_pixels_in_both(kind):
    assert disagreement(kind, (0.3, 0.7, 1.0)) == (0.0, 0.0)


def test_circles_cover_the_same_pixels_but_a_seam():
    # Before the half-pixel offset: 1.5 % of the pixels differed, 1.0 % more per image.
    diff, extra = disagreement(occ.Circles(), (0.5, 1.0, 1.5))
    assert diff < 0.008 and abs(extra) < 0.003


def test_bars_cover_the_same_pixels_but_a_seam():
    # Bars 4 to 30 pixels thick; before: 10 % of the pixels differed, 9 % more per image
    # (OpenCV's fill took in a pixel more across every bar).
    diff, extra = disagreement(occ.Bars(), (4.0, 8.0, 16.0, 30.0))
    assert diff < 0.025 and abs(extra) < 0.005


def disk_pixel_centres(cx, cy, r, h, w):
    """True on the pixels whose centres are in the disk."""
    ys, xs = np.mgrid[0:h, 0:w]
    return (xs + 0.5 - cx) ** 2 + (ys + 0.5 - cy) ** 2 <= r * r


def test_a_sub_pixel_disk_keeps_the_pixel_centres_inside_it():
    # Before: 5.3 % of the pixels differed, 4.2 % more drawn than inside.
    rng = np.random.default_rng(0)
    diff = area = extra = 0
    for _ in range(200):
        cx, cy, r = rng.uniform(30, 50), rng.uniform(30, 50), rng.uniform(5, 30)
        canvas = np.zeros((80, 80), np.uint8)
        Disk(cx, cy, r, subpixel=True).draw(canvas, 1.0)
        inside = disk_pixel_centres(cx, cy, r, 80, 80)
        diff += int((canvas.astype(bool) ^ inside).sum())
        area += int(inside.sum())
        extra += int(canvas.sum()) - int(inside.sum())
    assert diff / area < 0.02 and abs(extra / area) < 0.01


def test_a_disk_is_drawn_at_the_pixel_centre_nearest_its_centre():
    for cx in (20.2, 20.7):  # 0.1.0 drew the second at 21.5
        canvas = np.zeros((40, 40), np.uint8)
        Disk(cx, 20.2, 6.0).draw(canvas, 1.0)
        ys, xs = np.nonzero(canvas)
        assert abs(xs.mean() + 0.5 - cx) <= 0.5 and abs(ys.mean() + 0.5 - 20.2) <= 0.5


def test_a_bar_keeps_the_pixel_centres_inside_it():
    canvas = np.zeros((40, 80), np.uint8)
    Bar(40.0, 20.0, 0.0, 30.0, 6.0, 60.0).draw(canvas, 1.0)  # rows 17..22 have centres inside
    rows = np.flatnonzero(canvas.any(axis=1))
    assert rows.tolist() == [17, 18, 19, 20, 21, 22]
    assert canvas[20].sum() == 60 or abs(int(canvas[20].sum()) - 60) <= 1


def test_a_bar_thinner_than_half_a_pixel_is_not_drawn():
    canvas = np.zeros((40, 80), np.uint8)
    Bar(40.0, 20.0, 0.3, 30.0, 0.4, 60.0).draw(canvas, 1.0)
    assert not canvas.any()
