"""A clip's frames are the same in both executions: the same numbers give the same shapes.

:class:`~occluders.ClipOccluder` (numpy, per clip) and ``occlude_batch`` on clips share the
motions' offsets (:func:`occluders.video.motion_offsets`) and the shapes' placement per frame
(:func:`occluders.video.frame_centres`); each builds its frames' layouts its own way (the
numpy kind's ``layout_of(..., centred=True)``, the batched kind's ``build(..., centred=True)``,
rectangles' sides rounded in both). Fed the same draws and offsets, every frame's shapes must
have the same geometry (compared as ``tests/test_parity_aim.py`` compares an aimed layout's);
a drift of the batched placement fails this (the last test injects one).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from test_parity_aim import assert_layouts_match  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.torch.batch_clips import _clip_part  # noqa: E402
from occluders.torch.batch_layouts import LAYOUTS  # noqa: E402
from occluders.video import MOTIONS, ClipOccluder, MotionDraws, _Run, motion_offsets  # noqa: E402

T, H, W = 6, 96, 112
KINDS = [occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars(count=(1, 4))]


def _boxes(seed: int) -> np.ndarray:
    """Two clips' (T, 4) boxes, moving and changing size, one partly at the image's edge."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(2):
        x0, y0 = rng.integers(0, 30, 2)
        w, h = rng.integers(40, 70, 2)
        step = rng.integers(-3, 4, 2)
        grow = rng.integers(0, 3)
        out.append([(x0 + step[0] * t, y0 + step[1] * t, min(x0 + step[0] * t + w + grow * t, W),
                     min(y0 + step[1] * t + h + grow * t, H)) for t in range(T)])  # fmt: skip
    return np.clip(np.array(out, np.float64), 0, None)


def _numpy_layouts(kind, motion, boxes, draws, offsets):
    """The numpy clip's frame layouts for the given draws and offsets."""
    owner = ClipOccluder(kind, motion=motion)
    clip = np.zeros((T, H, W, 3), np.uint8)
    box_list = [tuple(int(v) for v in b) for b in boxes]
    counts = np.array([(b[2] - b[0]) * (b[3] - b[1]) for b in box_list], np.float64)
    kind = copy.copy(kind)  # a copy to patch
    kind.draws = lambda rng: draws  # type: ignore[method-assign]
    run = _Run(owner, kind, clip, box_list, [None] * T, counts, np.full(T, 0.3), offsets,
               np.random.default_rng(0))  # fmt: skip
    _, numbers = run.placements()
    return [run.layout(t, numbers[t]) for t in range(T)]


def _batched_layout(kind, boxes, draws, offsets, drift=0.0):
    """The batched layout of both clips' frames, frame ``t`` of clip ``i`` at row ``i * T + t``."""
    top = 1 if isinstance(kind, occ.Rectangle) else kind.count[1]
    u = np.zeros((len(draws), top, len(kind.DRAWS)))
    valid = np.zeros((len(draws), top), bool)
    for i, d in enumerate(draws):
        u[i, : len(d)] = d
        valid[i, : len(d)] = True
    clipped = torch.from_numpy(boxes.reshape(-1, 4))
    index = torch.arange(len(draws))
    part = _clip_part((index, kind, LAYOUTS[type(kind)], torch.from_numpy(valid),
                       torch.from_numpy(u)), clipped, boxes, offsets + drift, T)  # fmt: skip
    return part.layout


def _numbers(kind, motion, seed):
    rng = np.random.default_rng(seed)
    boxes = _boxes(seed)
    draws = [kind.draws(rng) for _ in range(2)]
    if isinstance(kind, occ.Rectangle):
        draws = [d[:1] for d in draws]
    u = rng.random((2, MotionDraws.width(T)))
    offsets = motion_offsets(motion, boxes, MotionDraws.of_uniforms(u, (1.0, 6.0), T), 0.3)
    return boxes, draws, offsets


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("kind", KINDS, ids=lambda k: type(k).__name__)
def test_a_clip_s_frames_have_the_same_shapes_in_both_executions(kind, motion):
    for seed in range(3):
        boxes, draws, offsets = _numbers(kind, motion, seed)
        batched = _batched_layout(kind, boxes, draws, offsets)
        layouts = [
            layout
            for i in range(2)
            for layout in _numpy_layouts(kind, motion, boxes[i], draws[i], offsets[i])
        ]
        assert_layouts_match(layouts, batched)


def test_the_batched_rectangles_keep_their_aspect_as_numpy_s_do():
    # Sides rounded, not chosen for their product, in both (a single rectangle's included).
    boxes, draws, offsets = _numbers(occ.Rectangle(), "drift", 0)
    assert _batched_layout(occ.Rectangle(), boxes, draws, offsets).exact is False


def test_a_drift_of_the_batched_placement_fails_the_check():
    kind = occ.Circles()
    boxes, draws, offsets = _numbers(kind, "drift", 0)
    batched = _batched_layout(kind, boxes, draws, offsets, drift=1.5)
    layouts = [lay for i in range(2) for lay in _numpy_layouts(kind, "drift", boxes[i], draws[i],
                                                               offsets[i])]  # fmt: skip
    with pytest.raises(AssertionError):
        assert_layouts_match(layouts, batched)
