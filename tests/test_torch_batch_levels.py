"""A lone rectangle on a region, sized by its levels; the regions' summed-area tables.

``occlude_batch(kind="rectangle", region=...)`` brackets each target between two consecutive
steps of the rectangle's staircase (occluders.torch.batch_levels) instead of searching for
it. These tests pin the closed-form step scales to the layout's own rounding, the two-pass
bracket to a count of every step, the strip top-up to the controller's raster-order top-up,
and the tables to the regions' runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.torch import batch_control, occlude_batch  # noqa: E402
from occluders.torch import batch_levels as levels  # noqa: E402
from occluders.torch.batch_layouts import RectLayout  # noqa: E402
from occluders.torch.batch_regions import BatchRegion, summed_area_tables  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _regions(b: int, h: int, w: int, seed: int) -> torch.Tensor:
    """Discs, rings with holes and speckled squares: one to several runs per row."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    out = []
    for i in range(b):
        cx, cy = rng.uniform(0.3, 0.7) * w, rng.uniform(0.3, 0.7) * h
        r = rng.uniform(0.1, 0.3) * min(h, w)
        d = np.hypot(xx + 0.5 - cx, yy + 0.5 - cy)
        m = d <= r
        if i % 3 == 1:
            m &= d >= r / 2  # a ring
        if i % 3 == 2:
            m |= (rng.random((h, w)) < 0.3) & (np.abs(xx - cx) < r) & (np.abs(yy - cy) < r)
        m[int(cy), int(cx)] = True
        out.append(m)
    return torch.from_numpy(np.stack(out))


def _layout(kind, regions: torch.Tensor, seed: int, centred: bool = False) -> RectLayout:
    region = BatchRegion.of(regions, "table")
    layout = RectLayout.draw(kind, region.bounding_boxes(), _gen(seed))
    return dataclasses.replace(layout, exact=False, centred=centred)


@pytest.mark.parametrize("centred", [False, True])
@pytest.mark.parametrize("kind", [occ.Rectangle(), occ.Rectangle(aspect=(0.2, 5.0))])
def test_each_step_scale_is_where_the_rounded_side_grows(kind, centred):
    regions = _regions(24, 61, 83, 0)
    layout = _layout(kind, regions, 1, centred)
    _, _, bw, bh = layout.frame.unbind(1)
    top = int(max(float(bw.max()), float(bh.max())))
    k = torch.arange(top, dtype=torch.float64)[None, :]
    steps = levels.step_scales(layout, k, k)
    assert steps.dtype == torch.float32
    finite = torch.isfinite(steps)
    width_steps, height_steps = finite[:, :top], finite[:, top:]
    assert torch.equal(width_steps, k < bw) and torch.equal(height_steps, k < bh)
    at = torch.where(finite, steps, 0.0)
    before = torch.where(finite, torch.nextafter(at, torch.zeros_like(at)), 0.0)
    w_at, h_at = layout.sides(at)
    w_before, h_before = layout.sides(before)
    # At the k-th width step the width is k + 1; at the float32 just below it, at most k.
    grown = torch.cat([w_at[:, :top], h_at[:, top:]], 1)
    was = torch.cat([w_before[:, :top], h_before[:, top:]], 1)
    index = torch.cat([k, k], 1).expand_as(grown)
    assert torch.equal(grown[finite], index[finite] + 1)
    assert bool((was[finite] <= index[finite]).all())


def _every_step(layout: RectLayout, region: BatchRegion, target: torch.Tensor):
    """The bracket from counting every step of both sides."""
    _, _, bw, bh = layout.frame.unbind(1)
    k = torch.arange(int(max(float(bw.max()), float(bh.max()))), dtype=torch.float64)[None]
    steps = levels.step_scales(layout, k, k)
    finite = torch.isfinite(steps)
    x0, y0, x1, y1 = layout.rects(torch.where(finite, steps, 0.0))
    counts = torch.where(finite, (region.in_table(x0, y0, x1, y1)), 0.0)
    want = torch.floor(target + 0.5)[:, None]
    below = finite & (counts < want)
    s_lo = torch.where(below, steps, 0.0).amax(1)
    n_lo = torch.where(below, counts, 0.0).amax(1)
    s_hi = torch.where(finite & ~below, steps, math.inf).amin(1)
    n_hi = torch.where(finite & ~below, counts, math.inf).amin(1)
    # Counting every step also shows the counts never fall as the scale grows.
    order = torch.where(finite, steps, math.inf).argsort(1)
    ranked = torch.where(finite, counts, math.inf).gather(1, order)
    real = torch.isfinite(ranked)
    assert bool(((ranked[:, 1:] >= ranked[:, :-1]) | ~real[:, 1:]).all())
    return s_lo, n_lo, s_hi, n_hi


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_two_passes_find_the_bracket_of_every_step(seed):
    regions = _regions(40, 97, 130, seed)
    layout = _layout(occ.Rectangle(aspect=(0.3, 3.0)), regions, seed, centred=seed == 2)
    region = BatchRegion.of(regions, "table")
    rng = np.random.default_rng(seed)
    degrees = rng.uniform(0.0, 1.0, 40)
    degrees[:4] = (0.0, 1.0, 1e-4, 0.9999)
    target = torch.from_numpy(degrees) * region.pixels
    s_lo, n_lo, s_hi, n_hi = _every_step(layout, region, target)
    # With no tolerance (half a pixel), every sample not on its target count is topped up
    # from the bracket's lower end.
    scale, scale_hi, counts, tuned = levels.solve_levels(layout, target, 0.0, region)
    want = torch.floor(target + 0.5)
    on_hi = ~tuned & (scale == s_hi)
    assert torch.equal(scale[tuned], s_lo[tuned]) and torch.equal(scale_hi[tuned], s_hi[tuned])
    assert torch.equal(counts[tuned], n_lo[tuned])
    assert torch.equal(counts[on_hi], n_hi[on_hi])
    assert bool(((counts - target).abs()[~tuned] <= 0.5).all())
    assert bool((n_lo < want).all() | (want == 0).any()) and bool((n_hi >= want).all())
    # A tolerance takes the closer of the two counts where it is close enough.
    scale, _, counts, tuned = levels.solve_levels(layout, target, 0.01, region)
    tol = (0.01 * region.pixels).clamp(min=0.5)
    closer = torch.where((n_hi - target).abs() < (target - n_lo).abs(), n_hi, n_lo)
    assert torch.equal(tuned, (closer - target).abs() > tol)
    assert torch.equal(counts[~tuned], closer[~tuned])


@pytest.mark.parametrize(("h", "w"), [(96, 96), (80, 123), (123, 80)])
def test_the_strip_top_up_is_the_controllers_top_up(monkeypatch, h, w):
    # One row or column apart, the strip's first region pixels are the first pixels in
    # raster order of those the next step adds: the masks match the generic top-up's.
    regions = _regions(90, h, w, 3)
    images = torch.zeros((90, 3, h, w), dtype=torch.uint8)
    degrees = torch.from_numpy(np.random.default_rng(4).uniform(0.02, 0.98, 90))
    for kind in (occ.Rectangle(), occ.Rectangle(aspect=(0.2, 5.0))):
        stripped = []

        def recorded(*args, stripped=stripped):
            left = levels.top_up_strips(*args)
            stripped.append(args[-1].numel() - left.numel())
            return left

        with monkeypatch.context() as m:
            m.setattr(batch_control, "top_up_strips", recorded)
            fast = occlude_batch(images, None, region=regions, degree=degrees, kind=kind,
                                 generator=_gen(5))  # fmt: skip
        assert stripped and stripped[0] >= 20  # many samples topped up by a strip
        with monkeypatch.context() as m:
            m.setattr(batch_control, "top_up_strips", lambda *args: args[-1])
            slow = occlude_batch(images, None, region=regions, degree=degrees, kind=kind,
                                 generator=_gen(5))  # fmt: skip
        assert torch.equal(fast.masks, slow.masks)
        assert torch.equal(fast.degrees, slow.degrees)
        covered = (fast.masks & regions).sum((1, 2)).double()
        pixels = regions.sum((1, 2)).double()
        tol = (kind.tolerance * pixels).clamp(min=0.5)
        assert bool(((covered - degrees * pixels).abs() <= tol).all())


def test_a_lone_rectangle_on_regions_keeps_the_degree_contract():
    h, w = 150, 170
    regions = _regions(200, h, w, 6)
    big = regions.sum((1, 2)) >= 4096
    images = torch.zeros((200, 3, h, w), dtype=torch.uint8)
    degrees = torch.from_numpy(np.random.default_rng(7).uniform(0.05, 0.7, 200))
    res = occlude_batch(images, None, region=regions, degree=degrees, kind="rectangle",
                        generator=_gen(8))  # fmt: skip
    covered = (res.masks & regions).sum((1, 2)).double()
    errors = (covered / regions.sum((1, 2)) - degrees).abs()
    assert float(errors[big].max()) <= 0.005
    assert torch.allclose(res.degrees.double(), covered / regions.sum((1, 2)), atol=1e-6)
    # Each mask is one rectangle, at most one row or column topped up in part: its pixels
    # outside the region lie in the mask's bounding rectangle, which is nearly full.
    for mask in res.masks[:40]:
        ys, xs = mask.nonzero(as_tuple=True)
        box = (int(ys.max() - ys.min()) + 1) * (int(xs.max() - xs.min()) + 1)
        side = max(int(ys.max() - ys.min()), int(xs.max() - xs.min())) + 1
        assert box - int(mask.sum()) < side


def test_regions_that_are_their_boxes_are_sized_as_on_the_box():
    # A region that fills its box is sized exactly (its count is the rectangle's area), as on
    # the box alone; the others by their levels, in the same call.
    h, w = 90, 110
    regions = _regions(12, h, w, 9)
    boxes = torch.tensor([[10, 8, 70, 60]] * 12, dtype=torch.float64)
    inside = torch.zeros((h, w), dtype=torch.bool)
    inside[8:60, 10:70] = True
    regions[::2] = inside
    regions[1::2] &= inside
    images = torch.zeros((12, 3, h, w), dtype=torch.uint8)
    res = occlude_batch(images, boxes, region=regions, degree=0.4, kind="rectangle",
                        generator=_gen(10))  # fmt: skip
    on_box = occlude_batch(images, boxes, degree=0.4, kind="rectangle", generator=_gen(10))
    assert torch.equal(res.masks[::2], on_box.masks[::2])
    covered = (res.masks & regions).sum((1, 2)).double()
    assert torch.equal(covered, torch.floor(0.4 * regions.sum((1, 2)).double() + 0.5))


@pytest.mark.parametrize("torch_ops", [False, True], ids=["cpu-ops", "torch-ops"])
def test_summed_area_tables_count_every_rectangle(torch_ops):
    regions = _regions(5, 23, 31, 11)
    table = torch.full((5, 24, 32), -1, dtype=torch.int32)
    summed_area_tables(regions, torch.tensor([0, 2, 4]), table, torch_ops)
    assert bool((table[[1, 3]] == -1).all())  # only the samples asked for
    cum = regions.to(torch.int32).cumsum(1).cumsum(2)
    assert torch.equal(table[[0, 2, 4], 1:, 1:], cum[[0, 2, 4]])
    assert bool((table[[0, 2, 4], 0] == 0).all() and (table[[0, 2, 4], :, 0] == 0).all())


def test_the_table_form_and_the_runs_form_agree():
    regions = _regions(30, 70, 90, 12)
    runs, table = BatchRegion.of(regions, "runs"), BatchRegion.of(regions, "table")
    assert torch.equal(runs.pixels, table.pixels)
    assert torch.equal(runs.bounding_boxes(), table.bounding_boxes())
    rng = np.random.default_rng(13)
    x = torch.from_numpy(np.sort(rng.integers(0, 91, (30, 2)), 1)).double()
    y = torch.from_numpy(np.sort(rng.integers(0, 71, (30, 2)), 1)).double()
    by_runs = runs.in_rects(x[:, 0], y[:, 0], x[:, 1], y[:, 1])
    by_table = table.in_rects(x[:, 0], y[:, 0], x[:, 1], y[:, 1])
    spans = zip(regions, x.long().tolist(), y.long().tolist(), strict=True)
    naive = [int(m[y0:y1, x0:x1].sum()) for m, (x0, x1), (y0, y1) in spans]
    assert by_runs.tolist() == by_table.tolist() == naive
    # A selection's tables are the call's: made once, for the samples that ask.
    sub = runs.select(torch.tensor([3, 7]))
    got = sub.in_table(x[[3, 7], 0], y[[3, 7], 0], x[[3, 7], 1], y[[3, 7], 1])
    assert got.tolist() == [naive[3], naive[7]]
    assert runs.forms.tabled.nonzero()[:, 0].tolist() == [3, 7]
    with pytest.raises(ValueError, match="counting must be one of"):
        BatchRegion.of(regions, "pixels")


def test_an_empty_region_is_refused_in_the_table_form():
    regions = _regions(3, 40, 40, 14)
    regions[1] = False
    images = torch.zeros((3, 3, 40, 40), dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"region\[1\] must have at least one pixel"):
        occlude_batch(images, None, region=regions, degree=0.3, kind="rectangle")
    boxes = torch.tensor([[0, 0, 40, 40], [0, 0, 20, 20], [0, 0, 40, 40]])
    regions[1, 30, 30] = True
    with pytest.raises(ValueError, match=r"region\[1\] has 1 of its 1 pixels outside the box"):
        occlude_batch(images, boxes, region=regions, degree=0.3, kind="rectangle")
