"""Aimed layouts are the same in both executions: the same aimed numbers give the same shapes.

An aim moves the centre columns of a kind's draws onto joints (:meth:`Targets.place
<occluders.core.aim.Targets.place>`); the kind then builds its layout with ``centred=True``.
The batched path does both on tensors: :class:`~occluders.torch.batch_aim.BatchTargets` is
the twin of :func:`~occluders.core.aim.targets` and ``Targets.place`` (fed the same random
numbers, it gives the same centres and joints), and each batched layout's ``build(...,
centred=True)`` gives the geometry of ``layout_of(box, draws, centred=True)``, rectangles
pushed back into the box included. A drift of the batched centring fails these checks (the
last tests inject one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core.aim import targets  # noqa: E402
from occluders.core.layout import Bar, Disk, Rect  # noqa: E402
from occluders.torch import batch_layouts  # noqa: E402
from occluders.torch.batch_aim import BatchTargets  # noqa: E402
from occluders.torch.batch_layouts import LAYOUTS  # noqa: E402

KINDS = [
    occ.Circles(),
    occ.Circles(count=(3, 5), size=(0.1, 0.9)),
    occ.Rectangle(),
    occ.Rectangle(aspect=(0.2, 0.5)),
    occ.Rectangles(),
    occ.Rectangles(count=(1, 3), size=(0.6, 0.7), aspect=(1.5, 4.0)),
    occ.Bars(),
    occ.Bars(count=(1, 8), thickness=(0.1, 0.4)),
]
AIMS = [
    occ.Aim("all"),
    occ.Aim(["left_leg", "nose"], prior={"left_knee": 5, 15: 1, 11: 0.5, "nose": 2}),
    occ.Aim("arms", jitter=0.1),
    occ.Aim("all", jitter=0.6),  # far off: many centres clipped to the box's edges
]


class Numbers:
    """A stand-in for a numpy Generator that hands out given numbers, as ``place`` asks."""

    def __init__(self, picks: np.ndarray, normals: np.ndarray) -> None:
        self.picks, self.normals = picks, normals

    def random(self, n: int) -> np.ndarray:
        assert n == len(self.picks)
        return self.picks

    def standard_normal(self, shape: tuple[int, int]) -> np.ndarray:
        assert tuple(shape) == self.normals.shape
        return self.normals


def people(seed: int, b: int = 16):
    """Boxes (some small, some past the image) and keypoints near them, some missing."""
    rng = np.random.default_rng(seed)
    boxes, points = [], []
    for _ in range(b):
        x0, y0 = (int(v) for v in rng.integers(0, 40, 2))
        w, h = (int(v) for v in rng.integers(3, 120, 2))
        boxes.append((x0, y0, x0 + w, y0 + h))
        xy = rng.uniform(-0.2, 1.2, (17, 2)) * (w, h) + (x0, y0)  # some outside the box
        vis = rng.choice([0.0, 1.0, 2.0], 17, p=[0.15, 0.35, 0.5])
        kp = np.column_stack([xy, vis])
        kp[rng.random(17) < 0.1, 0] = math.nan
        points.append(kp)
    points[0][:, 2] = 0  # a person with no joint labelled
    points[1][:, :2] = rng.uniform(0.0, 1.0, (17, 2)) * (2, 2) + boxes[1][:2]  # in a corner
    return boxes, np.stack(points)


def aimed_numbers(kind, aim, boxes, kp, seed):
    """Each box's draws after Targets.place (its own numpy numbers), and its joints."""
    rng = np.random.default_rng(seed)
    names = type(kind).DRAWS
    columns = (names.index("x"), names.index("y"))
    out, joints = [], []
    for box, points in zip(boxes, kp, strict=True):
        draws = kind.draws(rng)
        found = targets(aim, points, box)
        if found is None:
            out.append((draws, False))
            joints.append(None)
            continue
        placed, aimed = found.place(draws, columns, box, rng)
        out.append((placed, True))
        joints.append(aimed)
    return out, joints


def both(kind, aim, boxes, kp, seed, centred=None):
    """The numpy layouts of the aimed numbers, and the batched layout built of them."""
    numbers, _ = aimed_numbers(kind, aim, boxes, kp, seed)
    layouts = [
        kind.layout_of(box, d, centred=aimed)
        for box, (d, aimed) in zip(boxes, numbers, strict=True)
    ]
    top = 1 if isinstance(kind, occ.Rectangle) else kind.count[1]
    u = np.zeros((len(boxes), top, len(kind.DRAWS)))
    valid = np.zeros((len(boxes), top), bool)
    for i, (d, _) in enumerate(numbers):
        u[i, : len(d)] = d
        valid[i, : len(d)] = True
    mine = torch.tensor([aimed for _, aimed in numbers]) if centred is None else centred
    batched = LAYOUTS[type(kind)].build(
        kind, torch.tensor(boxes, dtype=torch.float64), torch.from_numpy(valid),
        torch.from_numpy(u), centred=mine,
    )  # fmt: skip
    return layouts, batched


SCALES = (0.5, 3.0, 11.5, 40.0, 400.0)


def assert_aimed_parity(kind, aim, seed, centred=None):
    boxes, kp = people(seed)
    layouts, batched = both(kind, aim, boxes, kp, seed, centred)
    assert_layouts_match(layouts, batched)


def assert_layouts_match(layouts, batched):
    """Check that row ``i`` of the batched layout has the geometry of numpy's ``layouts[i]``."""
    close = dict(rtol=1e-5, atol=1e-4)  # the batched geometry is float32 where it is drawn
    for i, layout in enumerate(layouts):
        n = len(layout.shapes)
        shapes = layout.shapes
        assert int(batched.valid[i].sum()) == n
        np.testing.assert_allclose(float(batched.nominal[i]), sum(s.area for s in shapes),
                                   rtol=1e-9)  # fmt: skip
        np.testing.assert_allclose(float(batched.max_scale[i]), layout.max_scale, rtol=1e-9)
        if isinstance(shapes[0], Disk):
            np.testing.assert_allclose(batched.cx[i, :n], [s.cx for s in shapes], **close)
            np.testing.assert_allclose(batched.cy[i, :n], [s.cy for s in shapes], **close)
            np.testing.assert_allclose(batched.radius[i, :n], [s.radius for s in shapes], **close)
        elif isinstance(shapes[0], Rect):
            for scale in SCALES:  # the pixel bounds, where the centring shows
                want = np.array([s.bounds(scale) for s in shapes], np.float64)
                got = torch.stack(batched.rects(torch.full((len(layouts),), scale)), -1)[i, :n]
                np.testing.assert_array_equal(got.numpy(), want, err_msg=f"scale {scale}")
        else:
            assert isinstance(shapes[0], Bar)
            ends = np.array([s.centre_line for s in shapes])
            cx, cy = batched.cx[i, :n].double(), batched.cy[i, :n].double()
            cos, sin = batched.cos[i, :n].double(), batched.sin[i, :n].double()
            half = batched.half_length[i, :n].double()
            got = torch.stack([cx - half * cos, cy - half * sin, cx + half * cos,
                               cy + half * sin], 1)  # fmt: skip
            np.testing.assert_allclose(got.numpy(), ends, rtol=1e-5, atol=1e-3)
            np.testing.assert_allclose(
                batched.thickness[i, :n], [s.thickness for s in shapes], **close
            )


# -- the aim's transformation of the draws ------------------------------------------------------


@pytest.mark.parametrize("aim", AIMS, ids=repr)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_targets_resolve_each_person_as_targets_does(aim, seed):
    boxes, kp = people(seed)
    batch = BatchTargets.of(aim, torch.from_numpy(kp), torch.tensor(boxes, dtype=torch.float64))
    for i, (box, points) in enumerate(zip(boxes, kp, strict=True)):
        found = targets(aim, points, box)
        assert bool(batch.aimed[i]) == (found is not None)
        if found is None:
            continue
        usable = batch.usable[i]
        assert tuple(batch.indices[usable].tolist()) == found.indices
        np.testing.assert_allclose(batch.cumulative[i, usable].numpy(), found.cumulative,
                                   rtol=0, atol=1e-15)  # fmt: skip
        assert math.isclose(float(batch.jitter[i]), found.jitter, rel_tol=1e-15)


@pytest.mark.parametrize("aim", AIMS, ids=repr)
@pytest.mark.parametrize("seed", [0, 1])
def test_batch_targets_place_the_centres_as_targets_place_does(aim, seed):
    """Fed the same random numbers, the twin gives Targets.place's draws and joints."""
    boxes, kp = people(seed)
    b, n, k = len(boxes), 6, 4
    gen = torch.Generator().manual_seed(seed)
    u = torch.rand((b, n, k), generator=gen, dtype=torch.float64)
    clipped = torch.tensor(boxes, dtype=torch.float64)
    batch = BatchTargets.of(aim, torch.from_numpy(kp), clipped)
    picks, normals = batch.numbers(b, n, gen)
    placed, joints = batch.apply(u, (1, 2), clipped, picks, normals)
    assert (normals is None) == (aim.jitter == 0)
    for i, (box, points) in enumerate(zip(boxes, kp, strict=True)):
        found = targets(aim, points, box)
        if found is None:
            assert torch.equal(placed[i], u[i])
            continue
        shift = np.zeros((n, 2)) if normals is None else normals[i].numpy()
        want, aimed = found.place(u[i].numpy(), (1, 2), box, Numbers(picks[i].numpy(), shift))
        np.testing.assert_array_equal(placed[i].numpy(), want)
        assert tuple(joints[i].tolist()) == aimed
    assert bool(((placed >= 0) & (placed < 1)).all())


# -- the aimed layouts --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS, ids=repr)
@pytest.mark.parametrize("aim", AIMS, ids=repr)
def test_the_same_aimed_numbers_give_the_same_layouts(kind, aim):
    for seed in (0, 1):
        assert_aimed_parity(kind, aim, seed)


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_every_sample_centred_is_the_same_as_centred_true(kind):
    boxes, kp = people(3)
    aim = occ.Aim("all")
    kp[:, :, 2] = 2.0
    kp[:, :, :2] = np.nan_to_num(kp[:, :, :2], nan=0.0)
    for i, box in enumerate(boxes):  # every person has a joint in its box
        kp[i, 0, :2] = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    _, batched_all = both(kind, aim, boxes, kp, 3, centred=True)
    _, batched_each = both(kind, aim, boxes, kp, 3)
    scale = torch.full((len(boxes),), 7.0)
    if isinstance(kind, occ.Rectangles | occ.Rectangle):
        for a, b in zip(batched_all.rects(scale), batched_each.rects(scale), strict=True):
            assert torch.equal(a, b)
    else:
        assert torch.equal(batched_all.cx, batched_each.cx)
        assert torch.equal(batched_all.cy, batched_each.cy)


def test_objects_read_the_centre_columns_of_their_draws():
    from occluders.torch.batch_objects import ObjectLayout

    assert occ.Objects.DRAWS[:2] == ("x", "y")
    # The batched objects draw their numbers as the other layouts do, in DRAWS' columns.
    assert ObjectLayout.draws.__func__ is batch_layouts.BatchLayout.draws.__func__


# -- the drifts these checks exist for ----------------------------------------------------------


def test_rectangles_built_uncentred_fail_the_check():
    with pytest.raises(AssertionError):
        assert_aimed_parity(occ.Rectangles(), occ.Aim("all"), 0, centred=False)


@pytest.mark.parametrize("kind", [occ.Rectangle(), occ.Rectangles()], ids=repr)
def test_a_drift_of_the_batched_centring_fails_the_check(kind, monkeypatch):
    def not_pushed_back(u, side, w):  # the rectangle left sticking out of the box
        return torch.floor(u * side - w / 2 + 0.5)

    monkeypatch.setattr(batch_layouts, "_centred_offset", not_pushed_back)
    with pytest.raises(AssertionError):
        assert_aimed_parity(kind, occ.Aim("all", jitter=0.6), 0)

    def rounded_down(u, side, w):  # the centre's rounding changed
        return torch.minimum(torch.floor(u * side - w / 2).clamp(min=0.0), side - w)

    monkeypatch.setattr(batch_layouts, "_centred_offset", rounded_down)
    with pytest.raises(AssertionError):
        assert_aimed_parity(kind, occ.Aim("all"), 0)


def test_the_centring_check_passes_without_the_drift():
    assert_aimed_parity(occ.Rectangles(), occ.Aim("all", jitter=0.6), 0)
    assert_aimed_parity(occ.Rectangle(), occ.Aim("all"), 0)
