"""Row spans of the batched layouts: the union count, the drawing, and the shapes they stand for."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.torch.batch_control import BoxRows, count_in_box  # noqa: E402
from occluders.torch.batch_layouts import LAYOUTS, BarLayout, CircleLayout  # noqa: E402
from occluders.torch.batch_regions import counts_in_boxes  # noqa: E402
from occluders.torch.batch_spans import (  # noqa: E402
    NETWORK_MAX,
    network_sort,
    row_unions,
    sort_shapes,
    sorting_network,
    union_length,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# -- the sorting network -------------------------------------------------------------------------


@pytest.mark.parametrize("n", range(1, 13))
def test_the_network_sorts_every_zero_one_input(n):
    # The 0-1 principle: a comparator network that sorts every 0/1 input sorts every input.
    inputs = torch.tensor(list(itertools.product((0.0, 1.0), repeat=n))).t()  # (n, 2**n)
    assert torch.equal(network_sort(inputs), inputs.sort(0).values)
    assert all(i < j < n for i, j in sorting_network(n))


@pytest.mark.parametrize("n", [2, 8, 13, 16, NETWORK_MAX + 1, 40])
@pytest.mark.parametrize("size", [(3, 50), (64, 200)])  # by torch.sort, and by the network
def test_longer_rows_are_sorted_too(n, size):
    g = torch.Generator().manual_seed(n)
    values = torch.randint(-5, 6, (n, *size), generator=g).float()  # many ties
    assert torch.equal(sort_shapes(values), values.sort(0).values)
    if n <= NETWORK_MAX:
        assert torch.equal(network_sort(values), values.sort(0).values)


# -- the union of spans --------------------------------------------------------------------------


def _brute_unions(lo: np.ndarray, hi: np.ndarray, width: int) -> np.ndarray:
    n, b, r = lo.shape
    out = np.zeros((b, r))
    for i, j in itertools.product(range(b), range(r)):
        covered = np.zeros(width, bool)
        for k in range(n):
            covered[int(lo[k, i, j]) : int(hi[k, i, j])] = True
        out[i, j] = covered.sum()
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 16, 20])
def test_row_unions_equal_the_covered_columns(n):
    g = torch.Generator().manual_seed(n)
    lo = torch.randint(0, 30, (n, 4, 40), generator=g).float()
    length = torch.randint(0, 12, (n, 4, 40), generator=g).float()
    length[torch.rand(length.shape, generator=g) < 0.3] = 0  # empty spans
    hi = (lo + length).clamp(max=32)
    lo[:, 0, 0], hi[:, 0, 0] = 5, 9  # identical spans
    if n > 1:
        lo[:2, 1, 0], hi[:2, 1, 0] = torch.tensor([3.0, 7.0]), torch.tensor([7.0, 12.0])  # touch
        lo[:2, 1, 1], hi[:2, 1, 1] = torch.tensor([0.0, 4.0]), torch.tensor([20.0, 6.0])  # nest
    expected = _brute_unions(lo.numpy(), hi.numpy(), 32)
    np.testing.assert_array_equal(row_unions(lo, hi).numpy(), expected)
    np.testing.assert_array_equal(union_length(lo, hi).numpy(), expected.sum(1))


# -- layouts: counts, drawings and shapes ----------------------------------------------------------

KINDS = {
    "circles": occ.Circles(),
    "many circles": occ.Circles(count=(17, 20)),  # sorted by torch.sort, not the network
    "rectangle": occ.Rectangle(),
    "rectangles": occ.Rectangles(),
    "many rectangles": occ.Rectangles(count=(17, 20)),  # drawn with a running sum
    "bars": occ.Bars(),
}


def _layout(kind, b=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    w = torch.randint(5, 60, (b,), generator=g)
    h = torch.randint(5, 50, (b,), generator=g)  # boxes of many heights: padded rows
    x0 = torch.randint(0, 80 - 60, (b,), generator=g)
    y0 = torch.randint(0, 64 - 50, (b,), generator=g)
    boxes = torch.stack([x0, y0, x0 + w, y0 + h], 1).double()
    return LAYOUTS[type(kind)].draw(kind, boxes, g)


def _scales(layout):
    b = layout.boxes.shape[0]
    g = torch.Generator().manual_seed(1)
    s = layout.max_scale.float() * torch.rand(b, generator=g) ** 2
    s[:3] = torch.tensor([0.0, -1.0, float(layout.max_scale[2]) * 1.5])  # none, none, all
    return s


@pytest.mark.parametrize("name", list(KINDS))
def test_the_count_in_the_box_is_the_drawn_mask_s(name):
    layout = _layout(KINDS[name])
    scale = _scales(layout)
    rows = None if layout.COUNTING != "spans" else BoxRows.of(layout)
    counted = count_in_box(layout, rows, scale)
    masks = layout.cover(scale, 64, 80)
    assert masks.dtype == torch.bool and masks.shape == (24, 64, 80)
    np.testing.assert_array_equal(counted.numpy(), counts_in_boxes(masks, layout.boxes).numpy())
    area = (layout.boxes[:, 2] - layout.boxes[:, 0]) * (layout.boxes[:, 3] - layout.boxes[:, 1])
    assert counted[0] == 0 and counted[1] == 0 and counted[2] == area[2]
    if rows is not None:  # a subset of the samples counts as the whole batch does
        index = torch.tensor([3, 7, 11])
        np.testing.assert_array_equal(
            count_in_box(layout, rows.select(index), scale[index]).numpy(), counted[index].numpy()
        )


def _centres(height, width):
    ys, xs = np.mgrid[0:height, 0:width]
    return xs + 0.5, ys + 0.5


def test_circle_masks_are_the_pixel_centres_in_each_disk():
    layout = _layout(KINDS["circles"])
    scale = _scales(layout)
    masks = layout.cover(scale, 64, 80).numpy()
    px, py = _centres(64, 80)
    for i in range(24):
        inside = np.zeros((64, 80), bool)
        near = np.zeros((64, 80), bool)  # within float32 rounding of the circle
        s = max(float(scale[i]), 0.0)
        for k in np.flatnonzero(layout.valid[i].numpy()):
            cx, cy, r = (float(t[i, k]) for t in (layout.cx, layout.cy, layout.radius))
            d2 = (px - cx) ** 2 + (py - cy) ** 2 - (r * s) ** 2
            inside |= (d2 <= 0) & (s > 0)
            near |= np.abs(d2) <= 1e-3 * max(r * s, 1.0)
        assert not np.any((masks[i] != inside) & ~near), i


def test_bar_masks_are_the_pixel_centres_in_each_bar_also_level_and_upright():
    layout = _layout(KINDS["bars"])
    b = layout.boxes.shape[0]
    angle = torch.acos(layout.cos.double())
    angle[:, 0] = torch.where(torch.arange(b) % 2 == 0, 0.0, math.pi / 2)  # level, upright
    layout = dataclasses.replace(layout, cos=torch.cos(angle).float(), sin=torch.sin(angle).float())
    assert isinstance(layout, BarLayout)
    scale = _scales(layout)
    masks = layout.cover(scale, 64, 80).numpy()
    px, py = _centres(64, 80)
    for i in range(b):
        inside = np.zeros((64, 80), bool)
        near = np.zeros((64, 80), bool)
        s = max(float(scale[i]), 0.0)
        for k in np.flatnonzero(layout.valid[i].numpy()):
            cx, cy, c, n, half, t = (
                float(v[i, k])
                for v in (
                    layout.cx,
                    layout.cy,
                    layout.cos,
                    layout.sin,
                    layout.half_length,
                    layout.thickness,
                )
            )
            across = np.abs(c * (py - cy) - n * (px - cx)) - t * s / 2
            along = np.abs(c * (px - cx) + n * (py - cy)) - half
            inside |= (across <= 0) & (along <= 0) & (s > 0)
            near |= (np.abs(across) <= 1e-3) | (np.abs(along) <= 1e-3)
        assert not np.any((masks[i] != inside) & ~near), i


@pytest.mark.parametrize("name", ["rectangle", "rectangles", "many rectangles"])
def test_rectangle_masks_are_exactly_their_rectangles(name):
    layout = _layout(KINDS[name])
    scale = _scales(layout)
    masks = layout.cover(scale, 64, 80).numpy()
    x0, y0, x1, y1 = (t.numpy().astype(int) for t in layout.rects(scale))
    for i in range(24):
        expected = np.zeros((64, 80), bool)
        for k in range(x0.shape[1]):
            expected[y0[i, k] : y1[i, k], x0[i, k] : x1[i, k]] = True
        np.testing.assert_array_equal(masks[i], expected)


def test_padding_shapes_cover_nothing():
    # A batch whose counts differ: samples with fewer circles carry padding that must not draw.
    layout = _layout(occ.Circles(count=(1, 8)))
    assert not bool(layout.valid.all())
    bare = dataclasses.replace(layout, radius=torch.where(layout.valid, layout.radius, 0.0))
    scale = _scales(layout)
    big = dataclasses.replace(bare, radius=torch.where(layout.valid, bare.radius, 1e6))
    assert isinstance(big, CircleLayout)
    # Padding with a huge radius still draws nothing: validity, not the radius, decides.
    assert torch.equal(layout.cover(scale, 64, 80), big.cover(scale, 64, 80))


def test_nothing_is_drawn_at_scale_zero_or_by_padding_even_through_pixel_centres():
    # A disk of radius 0, or a bar of thickness 0, centred on a pixel centre would still hold
    # that centre: a scale of 0 and padding shapes must draw nothing all the same.
    boxes = torch.tensor([[0.0, 0.0, 20.0, 20.0]] * 2)
    on_centre = torch.full((2, 2), 10.5)
    valid = torch.tensor([[True, True], [True, False]])  # sample 1: one real shape, one padding
    scale = torch.tensor([0.0, 1.0])
    circles = dataclasses.replace(
        _layout(occ.Circles(count=2), b=2), boxes=boxes, valid=valid, cx=on_centre, cy=on_centre,
        radius=torch.tensor([[3.0, 3.0], [3.0, 0.0]]),
    )  # fmt: skip
    bars = dataclasses.replace(
        _layout(occ.Bars(count=2), b=2), boxes=boxes, valid=valid, cx=on_centre, cy=on_centre,
        cos=torch.zeros((2, 2)), sin=torch.ones((2, 2)), half_length=torch.full((2, 2), 30.0),
        thickness=torch.tensor([[3.0, 3.0], [3.0, 0.0]]),
    )  # fmt: skip
    for layout, real in ((circles, 29), (bars, 60)):  # pixels of the one real shape at s = 1
        masks = layout.cover(scale, 20, 20)
        assert not bool(masks[0].any()), type(layout).__name__
        assert int(masks[1].sum()) == real, type(layout).__name__
        rows = BoxRows.of(layout)
        assert count_in_box(layout, rows, scale).tolist() == [0.0, float(real)]


@pytest.mark.parametrize("n", [255, 256, 300])
def test_pixels_under_hundreds_of_shapes_are_drawn_once(n):
    # The drawing counts shapes per pixel modulo 256 below 256 shapes, in int32 from 256 on:
    # n copies of one disk (and of one with its right half off the image) draw just that disk.
    boxes = torch.tensor([[0.0, 0.0, 20.0, 20.0]] * 2)
    single = dataclasses.replace(
        _layout(occ.Circles(count=1), b=2), boxes=boxes, valid=torch.ones((2, 1), dtype=bool),
        cx=torch.tensor([[8.3], [19.0]]), cy=torch.tensor([[9.6], [10.0]]),
        radius=torch.tensor([[5.2], [4.0]]),
    )  # fmt: skip
    stacked = dataclasses.replace(
        single, valid=torch.ones((2, n), dtype=bool),
        cx=single.cx.expand(2, n), cy=single.cy.expand(2, n), radius=single.radius.expand(2, n),
    )  # fmt: skip
    scale = torch.ones(2)
    expected = single.cover(scale, 20, 20)
    assert int(expected[0].sum()) > 50 and int(expected[1].sum()) > 20
    assert torch.equal(stacked.cover(scale, 20, 20), expected)


def _areas(boxes):
    return (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])


def test_a_rectangle_level_one_apart_is_one_row_or_column_of_one_rectangle():
    # count_and_level: the level is the sum of the sides, never falls as the scale grows, and
    # two scales one level apart differ by one row or one column of one rectangle.
    layout = _layout(KINDS["rectangles"], b=24, seed=3)
    scales = torch.linspace(0.0, 1.0, 400)
    side = torch.sqrt(_areas(layout.boxes)).float()  # relative sizes: the box's side is scale 1
    previous_level, previous_masks = None, None
    pairs = 0
    for s in scales:
        scale = float(s) * side
        count, level = layout.count_and_level(scale)
        x0, y0, x1, y1 = layout.rects(scale)
        assert torch.equal(level, ((x1 - x0) + (y1 - y0)).sum(1))
        masks = layout.cover(scale, 64, 80)
        np.testing.assert_array_equal(count.numpy(), counts_in_boxes(masks, layout.boxes).numpy())
        if previous_level is not None:
            assert bool((level >= previous_level).all())
            for i in torch.nonzero(level - previous_level == 1)[:, 0].tolist():
                added = (masks[i] & ~previous_masks[i]).numpy()
                assert not (previous_masks[i] & ~masks[i]).any()  # nothing is taken away
                ys, xs = np.nonzero(added)
                if len(ys):  # within one row or one column (other rectangles may cover part)
                    assert len(set(ys)) == 1 or len(set(xs)) == 1, (float(s), i)
                    pairs += 1
        previous_level, previous_masks = level, masks
    assert pairs > 50
    single = _layout(KINDS["rectangle"])  # sized exactly: its sides are not monotone
    assert single.count_and_level(torch.ones(24))[1] is None
