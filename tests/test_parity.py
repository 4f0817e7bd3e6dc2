"""The batched layouts are the numpy kinds' layouts: the same random numbers give the same shapes.

Each numpy kind draws its random numbers (``draws``) apart from turning them into a layout
(``layout_of``), and so does each batched layout (``draws``, ``build``). Fed the numbers the numpy
kind drew, the batched layout must give every shape's geometry, the nominal coverage and the
scale bound of the numpy layout, for the default and for non-default values of every parameter.
Two drifts of the batched bars (angles limited to [0, pi/4); the thickness range ignored) must
fail these checks, and do (the last tests inject them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core.layout import Bar, Disk, Rect  # noqa: E402
from occluders.torch.batch_layouts import LAYOUTS  # noqa: E402

KINDS = [
    occ.Circles(),
    occ.Circles(count=(3, 5), size=(0.1, 0.9)),
    occ.Circles(count=7, size=0.5),
    occ.Rectangle(),
    occ.Rectangle(aspect=(0.5, 0.8)),
    occ.Rectangles(),
    occ.Rectangles(count=(1, 3), size=(0.6, 0.7), aspect=(1.5, 4.0)),
    occ.Bars(),
    occ.Bars(count=(1, 8), thickness=(0.1, 0.4)),
    occ.Bars(count=3, thickness=2.0),
]


def boxes_for(seed: int, b: int = 12) -> list[tuple[int, int, int, int]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(b):
        x0, y0 = (int(v) for v in rng.integers(0, 40, 2))
        w, h = (int(v) for v in rng.integers(1, 120, 2))
        out.append((x0, y0, x0 + w, y0 + h))
    return out


def both(kind, boxes, seed, change=None):
    """The numpy layouts and the batched layout of the same numbers for ``boxes``."""
    rng = np.random.default_rng(seed)
    draws = [kind.draws(rng) for _ in boxes]
    layouts = [kind.layout_of(box, d) for box, d in zip(boxes, draws, strict=True)]
    top = max(len(d) for d in draws) if isinstance(kind, occ.Rectangle) else kind.count[1]
    u = np.zeros((len(boxes), top, len(kind.DRAWS)))
    valid = np.zeros((len(boxes), top), bool)
    for i, d in enumerate(draws):
        u[i, : len(d)] = d
        valid[i, : len(d)] = True
    u_t = torch.from_numpy(u)
    if change is not None:
        u_t = change(u_t)
    batched = LAYOUTS[type(kind)].build(
        kind, torch.tensor(boxes, dtype=torch.float64), torch.from_numpy(valid), u_t
    )
    return layouts, batched


def assert_parity(kind, boxes, seed, change=None):
    layouts, batched = both(kind, boxes, seed, change)
    close = dict(rtol=1e-5, atol=1e-4)  # the batched geometry is float32 where it is drawn
    for i, layout in enumerate(layouts):
        n = len(layout.shapes)
        assert int(batched.valid[i].sum()) == n
        np.testing.assert_allclose(float(batched.nominal[i]), sum(s.area for s in layout.shapes),
                                   rtol=1e-9)  # fmt: skip
        np.testing.assert_allclose(float(batched.max_scale[i]), layout.max_scale, rtol=1e-9)
        assert batched.exponent == layout.exponent
        shapes = layout.shapes
        if isinstance(shapes[0], Disk):
            np.testing.assert_allclose(batched.cx[i, :n], [s.cx for s in shapes], **close)
            np.testing.assert_allclose(batched.cy[i, :n], [s.cy for s in shapes], **close)
            np.testing.assert_allclose(batched.radius[i, :n], [s.radius for s in shapes], **close)
        elif isinstance(shapes[0], Rect):
            np.testing.assert_allclose(batched.u[i, :n], [s.u for s in shapes], rtol=1e-12)
            np.testing.assert_allclose(batched.v[i, :n], [s.v for s in shapes], rtol=1e-12)
            np.testing.assert_allclose(batched.area[i, :n], [s.area for s in shapes], rtol=1e-12)
            np.testing.assert_allclose(
                batched.ratio[i, :n], [s.height / s.width for s in shapes], rtol=1e-12
            )
            assert batched.exact == all(s.exact for s in shapes)
        else:
            assert isinstance(shapes[0], Bar)
            np.testing.assert_allclose(
                batched.thickness[i, :n], [s.thickness for s in shapes], **close
            )
            ends = np.array([s.centre_line for s in shapes])
            cx, cy = batched.cx[i, :n].double(), batched.cy[i, :n].double()
            cos, sin = batched.cos[i, :n].double(), batched.sin[i, :n].double()
            half = batched.half_length[i, :n].double()
            mine = torch.stack([cx - half * cos, cy - half * sin, cx + half * cos,
                                cy + half * sin], 1)  # fmt: skip
            np.testing.assert_allclose(mine.numpy(), ends, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("kind", KINDS, ids=repr)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_numbers_give_the_same_layouts(kind, seed):
    assert_parity(kind, boxes_for(seed), seed)


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_both_paths_draw_their_numbers_alike(kind):
    """The batched draws have the numpy draws' shape and range (from torch's generator)."""
    rng = np.random.default_rng(0)
    draws = kind.draws(rng)
    assert draws.ndim == 2 and draws.shape[1] == len(kind.DRAWS)
    assert ((draws >= 0) & (draws < 1)).all()
    valid, u = LAYOUTS[type(kind)].draws(kind, 2000, torch.Generator().manual_seed(0),
                                         torch.device("cpu"))  # fmt: skip
    assert u.shape[2] == len(kind.DRAWS) and ((u >= 0) & (u < 1)).all()
    counts = valid.sum(1)
    lo, hi = (1, 1) if isinstance(kind, occ.Rectangle) else kind.count
    assert int(counts.min()) == lo and int(counts.max()) == hi
    if hi > lo:  # uniform over the inclusive range, as rng.integers(lo, hi + 1)
        freq = torch.bincount(counts - lo, minlength=hi - lo + 1).double() / len(counts)
        assert (freq - 1 / (hi - lo + 1)).abs().max() < 0.05


def test_every_numpy_draw_has_a_name():
    for kind in KINDS:
        assert len(kind.DRAWS) == kind.draws(np.random.default_rng(1)).shape[1]


# -- the drifts these checks exist for ----------------------------------------------------------


def test_an_angle_drift_of_the_batched_bars_fails_the_check():
    kind = occ.Bars()

    def quarter_turns(u):  # angles limited to [0, pi/4)
        u = u.clone()
        u[..., 2] *= 0.25
        return u

    with pytest.raises(AssertionError):
        assert_parity(kind, boxes_for(0), 0, change=quarter_turns)


def test_a_thickness_drift_of_the_batched_bars_fails_the_check():
    kind = occ.Bars(thickness=(0.2, 1.0))

    def one_thickness(u):  # the thickness range ignored
        u = u.clone()
        u[..., 3] = 1.0
        return u

    with pytest.raises(AssertionError):
        assert_parity(kind, boxes_for(0), 0, change=one_thickness)


def test_the_default_bars_check_passes_without_the_drift():
    assert_parity(occ.Bars(thickness=(0.2, 1.0)), boxes_for(0), 0)
    assert math.isfinite(float(both(occ.Bars(), boxes_for(1), 1)[1].max_scale.max()))


def test_the_batched_miss_rule_is_the_per_image_rule(monkeypatch):
    """occlude_batch warns for exactly the samples occluders.core.control.misses names."""
    from occluders.core.control import misses
    from occluders.torch import batch as batch_module

    rng = np.random.default_rng(0)
    area = rng.integers(1, 400, 500)
    covered = np.minimum(rng.integers(0, 400, 500), area)
    degree = rng.random(500)
    tolerance = rng.choice([0.002, 0.03, 0.1], 500)
    # Half of the cases near the closest count, where the rule is decided by a pixel.
    near = rng.random(500) < 0.5
    covered[near] = np.clip(np.floor(degree[near] * area[near] + 0.5)
                            + rng.integers(-1, 2, near.sum()), 0, area[near])  # fmt: skip
    expected = [misses(int(c), int(a), float(d), float(t))
                for c, a, d, t in zip(covered, area, degree, tolerance, strict=True)]  # fmt: skip
    named: list[int] = []

    def record(message):
        named.append(int(message.split(":")[1].split()[0]))  # "occlude_batch: K of B samples"

    monkeypatch.setattr(batch_module, "warn_miss", record)
    for i in range(500):  # one sample per call: the warning then names whether it missed
        named.clear()
        batch_module._warn_misses(
            torch.tensor([float(covered[i])], dtype=torch.float64),
            torch.tensor([float(area[i])], dtype=torch.float64),
            torch.tensor([degree[i]], dtype=torch.float64),
            torch.tensor([tolerance[i]], dtype=torch.float64),
            torch.tensor([[0, 0, 1, int(area[i])]]),
        )
        assert (named == [1]) == expected[i], (covered[i], area[i], degree[i], tolerance[i])
    assert 0 < sum(expected) < 500
