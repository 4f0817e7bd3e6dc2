"""Clips: occluders that move coherently through a clip, with an exact degree in every frame."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from bankgen import write_bank

import occluders as occ
from occluders.core.layout import Bar, Rect
from occluders.core.occlusion import degree_of_occlusion
from occluders.video import MOTIONS, ClipOccluder

T, H, W = 12, 128, 128
STEP = 2  # the moving person box's speed, pixels per frame


def _clip(seed: int = 0, frames: int = T) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (frames, H, W, 3), dtype=np.uint8)


def _boxes(frames: int = T, step: int = STEP) -> np.ndarray:
    return np.array([(20 + step * t, 16, 100 + step * t, 112) for t in range(frames)])


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "bank"
    write_bank(path)
    return path


def _kinds(bank_path):
    return {
        "circles": occ.Circles(),
        "rectangle": occ.Rectangle(),
        "rectangles": occ.Rectangles(),
        "bars": occ.Bars(),
        "objects": occ.Objects(bank_path),
        "mixture": occ.Mixture([occ.Circles(), occ.Bars(), occ.Objects(bank_path)]),
    }


KINDS = ("circles", "rectangle", "rectangles", "bars", "objects", "mixture")


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", occ.ClipWarning)
        return fn(*args, **kwargs)


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("name", KINDS)
def test_every_frame_meets_its_degree(bank_path, name, motion):
    kind = _kinds(bank_path)[name]
    errors = []
    clip, boxes = _clip(), _boxes()
    for seed in range(4):
        for degree in (0.05, 0.3, 0.7):
            res = _quiet(ClipOccluder(kind, motion), clip, boxes, degree=degree, rng=seed)
            errors.append(np.abs(res.degrees - degree))
            for t in range(T):  # the reported degree is the mask's
                assert res.degrees[t] == pytest.approx(
                    degree_of_occlusion(res.masks[t], tuple(res.boxes[t]))
                )
    errors = np.concatenate(errors)
    assert (errors <= 0.005).mean() >= 0.99
    assert errors.max() <= 0.02


def _bound(res, speed_hi):
    """Each frame's allowed move: the speed plus the largest move of the box's edges."""
    edges = np.abs(np.diff(res.boxes.astype(float), axis=0)).max(axis=1)
    return speed_hi + edges + 1e-9


@pytest.mark.parametrize("motion", ["drift", "enter", "pass", "follow"])
@pytest.mark.parametrize("step", [0, STEP])
@pytest.mark.parametrize("name", ["circles", "rectangles", "bars", "objects"])
def test_centres_move_at_most_their_bound(bank_path, name, motion, step):
    kind = _kinds(bank_path)[name]
    for seed in range(3):
        res = ClipOccluder(kind, motion, speed=(1, 3))(
            _clip(), _boxes(step=step), degree=0.3, rng=seed
        )
        moves = np.linalg.norm(np.diff(res.centres, axis=0), axis=2).max(axis=1)
        assert (moves <= _bound(res, 3.0)).all()
        group = np.linalg.norm(np.diff(res.offsets, axis=0), axis=1)
        carried = np.linalg.norm(np.diff((res.boxes[:, :2] + res.boxes[:, 2:]) / 2, axis=0), axis=1)
        assert (group <= 3.0 + carried + 1e-9).all()
        if motion == "drift" and step == 0:  # in a straight line, at one speed
            speeds = group[group > 0]
            assert speeds.min() >= 1 - 1e-9 and np.ptp(speeds) < 1e-9


def test_static_shapes_stay_fixed_in_the_scene():
    boxes = _boxes(step=1)
    res = ClipOccluder(occ.Circles(count=6), "static")(_clip(), boxes, degree=0.2, rng=3)
    inner = (boxes[:, 0].max(), boxes[:, 1].max(), boxes[:, 2].min(), boxes[:, 3].min())
    c0 = res.centres[0]
    kept = (c0[:, 0] >= inner[0]) & (c0[:, 0] < inner[2]) & (c0[:, 1] >= inner[1])
    kept &= c0[:, 1] < inner[3]
    assert kept.any()
    assert np.array_equal(
        res.centres[:, kept], np.broadcast_to(c0[kept], res.centres[:, kept].shape)
    )
    assert not res.offsets.any()


def test_static_and_fixed_on_a_still_box_repeat_the_first_frame():
    clip = np.repeat(_clip(frames=1), T, axis=0)
    boxes = _boxes(step=0)
    for fill in ("noise", "random", "random_per_shape", "black"):
        res = ClipOccluder(occ.Circles(fill=fill), "static", size="fixed")(
            clip, boxes, degree=0.3, rng=1
        )
        for t in range(1, T):
            np.testing.assert_array_equal(res.masks[t], res.masks[1])
            np.testing.assert_array_equal(res.images[t], res.images[1])


def test_shapes_keep_their_relative_sizes_aspects_and_angles(bank_path):
    kw = {"degree": 0.3, "rng": 5}
    clip, boxes = _clip(), _boxes()
    res = ClipOccluder(occ.Circles(count=5), "drift")(clip, boxes, **kw)
    radii = np.array([[d.radius for d in lay.shapes] for lay in res.layouts])
    np.testing.assert_allclose(
        radii / radii[:, :1], np.broadcast_to(radii[0] / radii[0, 0], radii.shape)
    )
    res = ClipOccluder(occ.Bars(count=3), "follow")(clip, boxes, **kw)
    angles = [
        [math.atan2(b.centre_line[3] - b.centre_line[1], b.centre_line[2] - b.centre_line[0])
         for b in lay.shapes] for lay in res.layouts
    ]  # fmt: skip
    np.testing.assert_allclose(angles, np.broadcast_to(angles[0], np.shape(angles)), atol=1e-2)
    assert all(isinstance(s, Bar) for s in res.layouts[0].shapes)
    thickness = np.array([[b.thickness for b in lay.shapes] for lay in res.layouts])
    np.testing.assert_allclose(thickness, np.broadcast_to(thickness[0], thickness.shape))
    res = ClipOccluder(occ.Rectangle(), "drift")(clip, boxes, degree=0.2, rng=2)
    aspects = []
    for lay, s in zip(res.layouts, res.scales, strict=True):
        (rect,) = lay.shapes
        assert isinstance(rect, Rect)
        x0, y0, x1, y1 = rect.bounds(s)
        aspects.append(((y1 - y0) / (x1 - x0), x1 - x0, y1 - y0))
    q = rect.height / rect.width
    for aspect, w, h in aspects:  # sides rounded to pixels
        assert abs(aspect - q) <= q * (1 / w + 1 / h) + 1e-9


def test_objects_keep_their_segments_and_flips(bank_path):
    kind = occ.Objects(bank_path, count=(3, 4))
    for seed in range(3):
        res = ClipOccluder(kind, "pass")(_clip(), _boxes(), degree=0.3, rng=seed)
        first = res.layouts[0].shapes
        for lay in res.layouts[1:]:
            assert len(lay.shapes) == len(first)
            for a, b in zip(first, lay.shapes, strict=True):
                np.testing.assert_array_equal(a.rgba, b.rgba)
                assert a.flip == b.flip and a.fixed is None and b.fixed is None


@pytest.mark.parametrize("fill", ["random", "noise", "gaussian", "mean"])
def test_the_fill_is_drawn_once_and_moves_with_the_shapes(fill):
    clip = np.repeat(_clip(frames=1), T, axis=0)
    res = ClipOccluder(occ.Circles(fill=fill), "drift", speed=3)(clip, _boxes(), degree=0.3, rng=4)
    shift = np.rint(res.offsets).astype(int)
    ys0, xs0 = np.nonzero(res.masks[0])
    for t in range(1, T):
        dx, dy = shift[t] - shift[0]
        ys, xs = np.nonzero(res.masks[t])
        # Pixels occluded in both frames at the same place relative to the moving group.
        seen = set(zip((ys0 + dy).tolist(), (xs0 + dx).tolist(), strict=True))
        both = [(y, x) for y, x in zip(ys.tolist(), xs.tolist(), strict=True) if (y, x) in seen]
        assert len(both) > 100
        yy, xx = np.array(both).T
        np.testing.assert_array_equal(res.images[t][yy, xx], res.images[0][yy - dy, xx - dx])


def test_random_per_shape_keeps_each_shape_colour():
    res = ClipOccluder(occ.Rectangles(count=3, fill="random_per_shape"), "follow")(
        _clip(), _boxes(), degree=0.3, rng=2
    )
    colours = [set(map(tuple, res.images[t][res.masks[t]].tolist())) for t in range(T)]
    assert all(c == colours[0] for c in colours[1:]) and len(colours[0]) <= 3


def test_ramp_rises_holds_and_falls():
    frames = 20
    res = ClipOccluder(occ.Circles(), "drift")(
        _clip(frames=frames), _boxes(frames), degree=occ.Ramp(peak=0.4, rise=0.25), rng=0
    )
    r = res.requested
    assert r[0] == pytest.approx(0.2) and r[-1] == pytest.approx(0.2)
    assert np.all(np.diff(r[:6]) > 0) and np.all(np.diff(r[-6:]) < 0)
    assert np.allclose(r[6:14], 0.4)
    assert np.all(np.abs(res.degrees - r) <= 0.005)
    ratios = np.diff(np.log(r[:5]))
    assert np.allclose(ratios, ratios[0])  # one factor per frame
    named = ClipOccluder(occ.Circles())(_clip(), _boxes(), degree="ramp", rng=1)
    assert 0.2 <= named.requested.max() <= 0.6


def test_explicit_schedule_and_ranges_per_clip():
    schedule = np.linspace(0.2, 0.35, T)
    res = ClipOccluder(occ.Bars())(_clip(), _boxes(), degree=schedule, rng=0)
    np.testing.assert_array_equal(res.requested, schedule)
    assert np.all(np.abs(res.degrees - schedule) <= 0.005)
    drawn = []
    for seed in range(6):
        res = ClipOccluder(occ.Circles(), degree=(0.1, 0.5))(_clip(), _boxes(), rng=seed)
        assert np.ptp(res.requested) == 0 and 0.1 <= res.requested[0] <= 0.5
        drawn.append(res.requested[0])
    assert len(set(drawn)) == 6


def test_degree_zero_frames_are_left_alone():
    schedule = np.array([0.0, 0.0] + [0.3] * (T - 2))
    clip = _clip()
    res = ClipOccluder(occ.Circles())(clip, _boxes(), degree=schedule, rng=0)
    np.testing.assert_array_equal(res.images[:2], clip[:2])
    assert not res.masks[:2].any() and np.isnan(res.scales[:2]).all()


def test_fixed_size_keeps_the_scale_and_reports_the_degree():
    res = ClipOccluder(occ.Rectangles(), "static", size="fixed")(
        _clip(), _boxes(), degree=0.3, rng=3
    )
    np.testing.assert_allclose(res.scales, res.scales[0])
    assert abs(res.degrees[0] - 0.3) <= 0.005
    for t in range(T):
        assert res.degrees[t] == pytest.approx(
            degree_of_occlusion(res.masks[t], tuple(res.boxes[t]))
        )
    assert np.ptp(res.degrees) > 0  # the person moves under fixed shapes: it falls out


def test_the_scale_changes_within_its_bound_or_warns():
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.ClipWarning)
        res = ClipOccluder(occ.Circles(), "drift")(_clip(), _boxes(), degree="ramp", rng=0)
    ratio = res.scales[1:] / res.scales[:-1]
    assert (ratio <= 1.25 + 1e-9).all() and (ratio >= 1 / 1.25 - 1e-9).all()
    jump = np.array([0.1] * 6 + [0.6] * 6)
    with pytest.warns(occ.ClipWarning, match="frame"):
        res = ClipOccluder(occ.Circles())(_clip(), _boxes(), degree=jump, rng=0)
    assert np.all(np.abs(res.degrees - jump) <= 0.005)
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.ClipWarning)
        res = ClipOccluder(occ.Circles(), on_jump="clamp", max_scale_step=0.1)(
            _clip(), _boxes(), degree=jump, rng=0
        )
    ratio = res.scales[1:] / res.scales[:-1]
    assert (ratio <= 1.1 + 1e-9).all() and (ratio >= 1 / 1.1 - 1e-9).all()
    assert res.degrees[6] < 0.5  # held: the degree falls out, and is reported
    assert res.degrees[6] == pytest.approx(degree_of_occlusion(res.masks[6], tuple(res.boxes[6])))


def test_regions_per_frame_are_met():
    boxes = _boxes()
    yy, xx = np.mgrid[:H, :W]
    regions = np.zeros((T, H, W), np.bool_)
    for t, (x0, y0, x1, y1) in enumerate(boxes):
        cx, cy, a, b = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
        regions[t] = ((xx + 0.5 - cx) / a) ** 2 + ((yy + 0.5 - cy) / b) ** 2 <= 1
    before = regions.copy()
    res = ClipOccluder(occ.Circles(), "follow")(_clip(), boxes, degree=0.3, rng=0, region=regions)
    np.testing.assert_array_equal(regions, before)
    for t in range(T):
        assert res.degrees[t] == pytest.approx(res.masks[t][regions[t]].mean())
        assert res.box_degrees[t] == pytest.approx(
            degree_of_occlusion(res.masks[t], tuple(boxes[t]))
        )
    assert np.all(np.abs(res.degrees - 0.3) <= 0.005)


def test_keypoint_flags_per_frame_and_lowered_visibility():
    res = ClipOccluder(occ.Rectangles())(_clip(), _boxes(), degree=0.5, rng=0)
    rng = np.random.default_rng(0)
    kp = np.concatenate(
        [rng.uniform(16, 112, (T, 17, 2)), rng.integers(0, 3, (T, 17, 1)).astype(float)], axis=2
    )
    kept = kp.copy()
    flags = res.occluded(kp)
    assert flags.shape == (T, 17) and flags.any() and not flags.all()
    for t in range(T):
        cols, rows = np.floor(kp[t, :, 0]).astype(int), np.floor(kp[t, :, 1]).astype(int)
        np.testing.assert_array_equal(flags[t], res.masks[t][rows, cols])
    lowered = res.lowered(kp)
    np.testing.assert_array_equal(kp, kept)
    v = kp[..., 2]
    np.testing.assert_array_equal(lowered[..., 2], np.where(flags, np.minimum(v, 1), v))
    np.testing.assert_array_equal(lowered[..., :2], kp[..., :2])
    with pytest.raises(ValueError, match="keypoints"):
        res.occluded(kp[:3])


def test_inputs_are_not_modified_and_results_are_deterministic(bank_path):
    clip, boxes = _clip(), _boxes()
    before, boxes_before = clip.copy(), boxes.copy()
    for name in ("circles", "objects", "mixture"):
        kind = _kinds(bank_path)[name]
        a = ClipOccluder(kind, "follow")(clip, boxes, degree=0.3, rng=np.random.default_rng(7))
        b = ClipOccluder(kind, "follow")(clip, boxes, degree=0.3, rng=np.random.default_rng(7))
        np.testing.assert_array_equal(a.images, b.images)
        np.testing.assert_array_equal(a.masks, b.masks)
        c = ClipOccluder(kind, "follow")(clip, boxes, degree=0.3, rng=8)
        assert not np.array_equal(a.masks, c.masks)
    np.testing.assert_array_equal(clip, before)
    np.testing.assert_array_equal(boxes, boxes_before)


def test_a_clip_is_one_kind_and_frames_are_occlusions(bank_path):
    mix = _kinds(bank_path)["mixture"]
    kinds = {ClipOccluder(mix)(_clip(), _boxes(), degree=0.3, rng=s).kind for s in range(8)}
    assert kinds <= {"circles", "bars", "objects"} and len(kinds) >= 2
    res = occ.occlude_clip(_clip(), _boxes(), "bars", degree=0.3, motion="pass", rng=0)
    assert res.kind == "bars" and len(res) == T and res.images.shape == (T, H, W, 3)
    frame = res.frame(3)
    assert isinstance(frame, occ.Occlusion) and frame.degree == res.degrees[3]
    assert frame.box == tuple(res.boxes[3])


def test_probability_and_grey_clips():
    clip = _clip()
    res = ClipOccluder(occ.Circles(), p=0.0)(clip, _boxes(), degree=0.3, rng=0)
    assert res.kind == "none" and not res.masks.any()
    np.testing.assert_array_equal(res.images, clip)
    grey = clip[..., 0]
    res = ClipOccluder(occ.Circles(fill="noise"))(grey, _boxes(), degree=0.3, rng=0)
    assert res.images.shape == grey.shape and np.all(np.abs(res.degrees - 0.3) <= 0.005)
    res = ClipOccluder(occ.Circles())(grey, None, degree=0.3, rng=0)
    assert (res.boxes == (0, 0, W, H)).all()


def _bad_calls():
    clip, boxes = _clip(), _boxes()
    return [
        ("clip list", lambda: ClipOccluder("circles")([1, 2], boxes, degree=0.3), TypeError,
         "clip"),
        ("clip 2-D", lambda: ClipOccluder("circles")(clip[0, ..., 0], boxes, degree=0.3),
         ValueError, "clip"),
        ("boxes (T, 3)", lambda: ClipOccluder("circles")(clip, boxes[:, :3], degree=0.3),
         ValueError, r"boxes must be a \(T, 4\)"),
        ("T mismatch", lambda: ClipOccluder("circles")(clip, boxes[:5], degree=0.3),
         ValueError, "one box per frame"),
        ("box outside", lambda: ClipOccluder("circles")(clip, boxes + 1000, degree=0.3),
         ValueError, r"boxes\[0\]"),
        ("motion", lambda: ClipOccluder("circles", motion="spin"), ValueError,
         "motion must be one of 'static', 'drift', 'enter', 'pass', 'follow'"),
        ("negative speed", lambda: ClipOccluder("circles", speed=(-1, 2)), ValueError, "speed"),
        ("reversed speed", lambda: ClipOccluder("circles", speed=(4, 1)), ValueError, "speed"),
        ("huge speed", lambda: ClipOccluder("circles", speed=1e6), ValueError, "speed"),
        ("nan speed", lambda: ClipOccluder("circles", speed=math.nan), ValueError, "speed"),
        ("speed text", lambda: ClipOccluder("circles", speed="fast"), TypeError, "speed"),
        ("size", lambda: ClipOccluder("circles", size="grow"), ValueError, "size must be one of"),
        ("on_jump", lambda: ClipOccluder("circles", on_jump="skip"), ValueError, "on_jump"),
        ("step", lambda: ClipOccluder("circles", max_scale_step=0), ValueError, "max_scale_step"),
        ("jitter", lambda: ClipOccluder("circles", jitter=2), ValueError, "jitter"),
        ("kind", lambda: ClipOccluder(object()), TypeError, "occluder"),
        ("no degree", lambda: ClipOccluder("circles")(clip, boxes), TypeError, "degree"),
        ("degree > 1", lambda: ClipOccluder("circles")(clip, boxes, degree=2), ValueError,
         "degree"),
        ("schedule length", lambda: ClipOccluder("circles")(clip, boxes, degree=np.zeros(3)),
         ValueError, r"shape \(12,\)"),
        ("3-list", lambda: ClipOccluder("circles")(clip, boxes, degree=[0.1, 0.2, 0.3]),
         ValueError, "numpy array"),
        ("name", lambda: ClipOccluder("circles")(clip, boxes, degree="up"), ValueError, "ramp"),
        ("region shape", lambda: ClipOccluder("circles")(
            clip, boxes, degree=0.3, region=np.ones((T, 4, 4), bool)), ValueError, "region"),
        ("region outside box", lambda: ClipOccluder("circles")(
            clip, boxes, degree=0.3, region=np.ones((T, H, W), bool)), ValueError,
         r"region\[0\]"),
        ("ramp", lambda: occ.Ramp(rise=0.8, fall=0.5), ValueError, "rise"),
    ]  # fmt: skip


@pytest.mark.parametrize("label,call,error,words", _bad_calls(), ids=[c[0] for c in _bad_calls()])
def test_bad_arguments_are_refused_by_name(label, call, error, words):
    with pytest.raises(error, match=words):
        call()


def test_people_are_refused_by_name(tmp_path):
    from occluders.kinds.people import People

    class FakePeople(People):
        def __init__(self):  # no bank needed to be refused
            pass

    with pytest.raises(TypeError, match="occluder: clips take"):
        ClipOccluder(FakePeople())


# --- aiming at joints -------------------------------------------------------------------------


def _joints(frames: int = T, step: int = STEP) -> np.ndarray:
    """(T, 4, 3) keypoints that move with the box: two legs, a head, one not labelled."""
    first = np.array([[40.5, 90.5, 2], [80.5, 100.5, 2], [60.5, 24.5, 2], [30.5, 30.5, 0]])
    moved = np.repeat(first[None], frames, axis=0)
    moved[:, :, 0] += step * np.arange(frames)[:, None]
    return moved


@pytest.mark.parametrize("name", ["circles", "rectangles", "bars", "objects"])
@pytest.mark.parametrize("motion", ["static", "follow"])
def test_aimed_shapes_start_on_the_first_frames_joints(bank_path, name, motion):
    kind = _kinds(bank_path)[name]
    kp = _joints()
    res = _quiet(ClipOccluder(kind, motion), _clip(), _boxes(), degree=0.3, rng=2,
                 aim=occ.Aim([0, 1]), keypoints=kp)  # fmt: skip
    assert res.aimed is not None and set(res.aimed) <= {0, 1}
    assert len(res.aimed) == res.centres.shape[1]
    # Each shape's start is its joint (shifted by the motion's frame-0 offset, zero here).
    np.testing.assert_allclose(res.centres[0], kp[0, list(res.aimed), :2] + res.offsets[0])
    assert np.abs(res.degrees - 0.3).max() <= 0.02  # every frame's degree, as without an aim


def test_aimed_static_shapes_stay_on_the_first_frames_joints_in_the_scene():
    kp = _joints()
    res = ClipOccluder(occ.Circles(count=4), "static")(
        _clip(), _boxes(), degree=0.2, rng=1, aim=occ.Aim(2), keypoints=kp
    )
    assert res.aimed == (2, 2, 2, 2)
    np.testing.assert_array_equal(res.centres, np.broadcast_to(kp[0, 2, :2], res.centres.shape))
    assert res.masks[:, 24, 60].all()  # the head's first position is covered in every frame


def test_aiming_keeps_the_motion_and_the_kinds_own_numbers():
    clip, boxes, kp = _clip(), _boxes(), _joints()
    kw = {"degree": 0.3, "rng": 4}
    plain = _quiet(ClipOccluder(occ.Bars(), "drift"), clip, boxes, **kw)
    aimed = _quiet(ClipOccluder(occ.Bars(), "drift"), clip, boxes, aim=occ.Aim([0, 1]),
                   keypoints=kp, **kw)  # fmt: skip
    np.testing.assert_array_equal(plain.offsets, aimed.offsets)  # the same drift
    assert plain.aimed is None
    for a, b in zip(plain.layouts[0].shapes, aimed.layouts[0].shapes, strict=True):
        assert (a.thickness, a._normal) == (b.thickness, b._normal)  # the same bars, moved


def test_an_aim_without_labelled_joints_places_the_shapes_as_without_one():
    clip, boxes = _clip(), _boxes()
    kp = _joints()
    kp[0, :3, 2] = 0  # no chosen joint is labelled in the first frame
    kw = {"degree": 0.3, "rng": 6}
    plain = _quiet(ClipOccluder(occ.Circles(), "drift"), clip, boxes, **kw)
    aimed = _quiet(ClipOccluder(occ.Circles(), "drift"), clip, boxes, aim=occ.Aim([0, 1, 2]),
                   keypoints=kp, **kw)  # fmt: skip
    assert aimed.aimed is None
    np.testing.assert_array_equal(plain.images, aimed.images)


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"aim": occ.Aim(0)}, TypeError, "keypoints"),
        ({"aim": occ.Aim(0), "keypoints": np.zeros((T, 4))}, ValueError, r"\(T, K, 2\+\)"),
        ({"aim": occ.Aim(0), "keypoints": np.zeros((3, 4, 2))}, ValueError, "T = 12"),
        ({"aim": [0], "keypoints": np.zeros((T, 4, 2))}, TypeError, "aim must be"),
        ({"aim": occ.Aim(9), "keypoints": np.zeros((T, 4, 2))}, ValueError, "9"),
    ],
)
def test_bad_aims_are_refused_by_name(kwargs, error, words):
    with pytest.raises(error, match=words):
        ClipOccluder("circles")(_clip(), _boxes(), degree=0.3, rng=0, **kwargs)


def test_held_scales_by_hand():
    from occluders.video import held_scales

    nan = math.nan
    scales = np.array([[10.0, 12.0, nan, 20.0, 19.0], [nan, 5.0, 5.0, 2.0, 2.5]])
    kept, jumps = held_scales(scales, 1.25, clamp=False)
    np.testing.assert_array_equal(kept, scales)  # only held with clamp
    # 20 / 12 jumps over the NaN frame; 2 / 5 jumps down; 2.5 / 2 is exactly the bound.
    assert jumps.tolist() == [
        [False, False, False, True, False],
        [False, False, False, True, False],
    ]
    held, jumps = held_scales(scales, 1.25, clamp=True)
    np.testing.assert_allclose(held[0], [10.0, 12.0, nan, 15.0, 18.75])  # 19 / 15 jumps too
    np.testing.assert_allclose(held[1], [nan, 5.0, 5.0, 4.0, 3.2])
    assert jumps.tolist() == [[False, False, False, True, True], [False, False, False, True, True]]
