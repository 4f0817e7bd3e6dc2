"""Clip robustness on a par with images: normalize, pck, change, shards and aim, per frame.

Every value is checked against a hand computation on tiny synthetic clips: a deterministic toy
model that is ``BASE[t]`` pixels off in frame ``t`` and ``MISS`` more on a keypoint whose pixel
is black (under the black fill), and each case's occlusion reproduced from its seed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb
from occluders.robustness.shards import read_shard, write_shard

T, H, W = 4, 32, 32
N = 3
SEED = 5
MISS = 5.0
BASE = np.array([1.0, 2.0, 3.0, 4.0])  # the toy's error in each frame, pixels
# A box that moves right and grows: heights 16, 18, 20, 22, width 20.
BOXES = np.array([(4 + t, 4, 24 + t, 20 + 2 * t) for t in range(T)])
HEIGHTS = (BOXES[:, 3] - BOXES[:, 1]).astype(float)
DIAGONALS = np.hypot(HEIGHTS, (BOXES[:, 2] - BOXES[:, 0]).astype(float))
_gx, _gy = np.meshgrid([3.5, 10.5, 17.5], [2.5, 8.5, 14.5])
GRID = np.stack([_gx.ravel(), _gy.ravel()], -1)  # (K, 2) relative to the box's corner
KP = GRID[None] + BOXES[:, None, :2]  # (T, K, 2), inside every frame's box
K = KP.shape[1]
DEGREES = (0.0, 0.4)
WINDOW = rb.Window(1, 3)


def make_samples(n=N, seed=3, **extra):
    rng = np.random.default_rng(seed)
    return [
        rb.ClipSample(rng.integers(1, 256, (T, H, W, 3), dtype=np.uint8), BOXES, KP, KP, **extra)
        for _ in range(n)
    ]


def hidden_of(clip):
    """(T, K): whether each keypoint's pixel is black in its frame."""
    rows, cols = np.floor(KP[..., 1]).astype(int), np.floor(KP[..., 0]).astype(int)
    return (clip[np.arange(T)[:, None], rows, cols] == 0).all(-1)


def predict(clips):
    out = []
    for clip in clips:
        off = BASE[:, None] + MISS * hidden_of(clip)
        out.append(KP + np.stack([off, np.zeros_like(off)], -1))
    return out


def error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)  # (T, K)


def run(samples=None, **kwargs):
    args = {
        "kinds": "bars", "degrees": DEGREES, "motions": "drift", "seed": SEED, "bootstrap": 0,
        "progress": False, "clip_options": {"on_jump": "ignore"},
    }  # fmt: skip
    args.update(kwargs)
    model = args.pop("predict", predict)
    err = args.pop("error", error)
    return rb.evaluate_clips(model, make_samples() if samples is None else samples, err, **args)


def reproduce(sample, i, degree, *, kind="bars", motion="drift", schedule=None, **call):
    s = rb.case_seed(SEED, i, rb.clip_label(kind, motion))
    factors = np.ones(T) if schedule is None else schedule(T)
    clipper = occ.ClipOccluder(occ.build_occluder(kind), motion, on_jump="ignore")
    return clipper(sample.clip, sample.boxes, degree=degree * factors,
                   rng=np.random.default_rng(s), **call)  # fmt: skip


def raw_errors(samples, degree, **call):
    """Per clip: the toy's (T, K) pixel errors and which entries are occluded."""
    out = []
    for i, s in enumerate(samples):
        if degree == 0:
            hidden = np.zeros((T, K), bool)
        else:
            hidden = reproduce(s, i, degree, **call).occluded(KP)
            np.testing.assert_array_equal(hidden, hidden_of(reproduce(s, i, degree, **call).images))
        out.append((BASE[:, None] + MISS * hidden, hidden))
    return out


def case(table, sample, degree, label="bars/drift"):
    return next(c for c in table.cases if c.kind == label and c.sample == sample
                and c.requested == degree)  # fmt: skip


# --- normalize --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "normalize, extra, lengths",
    [
        ("height", {}, HEIGHTS),
        ("diagonal", {}, DIAGONALS),
        ("scale", {"scale": 8.0}, np.full(T, 8.0)),
        ("scale", {"scale": [4.0, 5.0, 8.0, 10.0]}, np.array([4.0, 5.0, 8.0, 10.0])),
        (lambda s: 2.0, {}, np.full(T, 2.0)),
        (lambda s: s.boxes[:, 2] - s.boxes[:, 0], {}, np.full(T, 20.0)),
    ],
    ids=["height", "diagonal", "scale", "scale-per-frame", "callable", "callable-per-frame"],
)
def test_normalize_divides_each_frame_by_its_length(normalize, extra, lengths):
    samples = make_samples(**extra)
    t = run(samples, normalize=normalize)
    for d in DEGREES:
        means = []
        for i, (err, _) in enumerate(raw_errors(samples, d)):
            value = err / lengths[:, None]
            assert case(t, i, d).error == pytest.approx(value.mean(), rel=1e-12)
            means.append(value.mean())
        assert t.get("bars/drift", d, "error").mean == pytest.approx(np.mean(means), rel=1e-12)
    occluded = np.concatenate([(e / lengths[:, None])[h] for e, h in raw_errors(samples, 0.4)])
    assert occluded.size
    row = t.get("bars/drift", 0.4, "error_occluded")
    assert (row.count, row.mean) == (occluded.size, pytest.approx(occluded.mean(), rel=1e-12))


def test_without_normalize_the_errors_are_the_error_functions():
    t = run()
    for i, (err, _) in enumerate(raw_errors(make_samples(), 0.4)):
        assert case(t, i, 0.4).error == pytest.approx(err.mean(), rel=1e-12)


def test_a_frame_scale_is_that_of_evaluate_on_the_frame():
    sample = rb.as_clip_sample(make_samples(1, scale=[4, 5, 8, 10])[0])
    for name in rb.NORMALIZERS:
        lengths = rb.clip_scales(name, sample)
        for f in range(T):
            frame = rb.Sample(sample.clip[f], tuple(BOXES[f]), scale=float(sample.scale[f]))
            assert lengths[f] == rb.sample_scale(name, frame)


@pytest.mark.parametrize(
    "kwargs, extra, error, words",
    [
        ({"normalize": "scale"}, {}, ValueError, ["sample 0", "scale", "ClipSample(scale="]),
        ({"normalize": "width"}, {}, ValueError, ["normalize", "height", "diagonal"]),
        ({"normalize": 3}, {}, TypeError, ["normalize"]),
        ({"normalize": lambda s: np.ones(2)}, {}, ValueError, ["normalize", "(4,)", "(2,)"]),
        ({"normalize": lambda s: -1.0}, {}, ValueError, ["positive"]),
        ({"normalize": "scale"}, {"scale": [1.0, 0.0, 1.0, 1.0]}, ValueError, ["positive"]),
        ({}, {"scale": [1.0, 2.0]}, ValueError, ["sample 0", "scale", "(4,)"]),
        ({}, {"scale": "big"}, TypeError, ["scale"]),
    ],
)
def test_bad_normalize_and_scales_are_refused_by_name(kwargs, extra, error, words):
    with pytest.raises(error) as info:
        run(make_samples(**extra), **kwargs)
    for w in words:
        assert w in str(info.value)


# --- pck ----------------------------------------------------------------------------------------


def _pck(err, reference, threshold):
    return (err / reference[:, None] <= threshold).astype(float)


@pytest.mark.parametrize("normalize", [None, "scale"])
def test_pck_is_the_fraction_of_frame_keypoints_within_the_threshold(normalize):
    samples = make_samples(scale=[4.0, 5.0, 8.0, 10.0])
    thresholds = (0.3, 0.5) if normalize else (0.1, 0.3)
    reference = HEIGHTS if normalize is None else np.array([4.0, 5.0, 8.0, 10.0])
    t = run(samples, normalize=normalize, pck=thresholds, per_joint=True)
    for d in DEGREES:
        for th in thresholds:
            name = f"pck@{th:g}"
            hits = [_pck(err, reference, th) for err, _ in raw_errors(samples, d)]
            assert t.get("bars/drift", d, name).mean == pytest.approx(
                np.mean([h.mean() for h in hits]), rel=1e-12
            )
            assert t.get("bars/drift", d, f"{name}[4]").mean == pytest.approx(
                np.mean([h[:, 4] for h in hits]), rel=1e-12
            )
            assert t.get("bars/drift", d, f"{name}[4]").count == N * T
    hidden = [h for _, h in raw_errors(samples, 0.4)]
    hits = [_pck(err, reference, thresholds[0]) for err, _ in raw_errors(samples, 0.4)]
    row = t.get("bars/drift", 0.4, f"pck@{thresholds[0]:g}_visible")
    visible = np.concatenate([x[~h] for x, h in zip(hits, hidden, strict=True)])
    assert (row.count, row.mean) == (visible.size, pytest.approx(visible.mean(), rel=1e-12))
    assert 0 < t.get("bars/drift", 0.4, f"pck@{thresholds[0]:g}").mean < 1


def test_pck_and_the_error_are_split_before_during_and_after_a_schedule():
    samples = make_samples()
    t = run(samples, pck=0.1, schedule=WINDOW)
    errs = raw_errors(samples, 0.4, schedule=WINDOW)
    for name, frames in zip(rb.PHASES, (slice(0, 1), slice(1, 3), slice(3, 4)), strict=True):
        pck = [_pck(e, HEIGHTS, 0.1)[frames].mean() for e, _ in errs]
        assert t.get("bars/drift", 0.4, f"pck@0.1_{name}").mean == pytest.approx(np.mean(pck))
        err = [e[frames].mean() for e, _ in errs]
        assert t.get("bars/drift", 0.4, f"error_{name}").mean == pytest.approx(np.mean(err))
    metrics = [r.metric for r in t.select(kind="bars/drift", degree=0.4).rows]
    assert metrics.index("error_after") < metrics.index("pck@0.1") < metrics.index("pck@0.1_before")


def test_a_failed_clip_counts_as_no_correct_keypoint_with_a_penalty():
    def failing(clips):
        return [None if hidden_of(c).any() else p for c, p in zip(clips, predict(clips),
                                                                   strict=True)]  # fmt: skip

    t = run(predict=failing, pck=0.3, on_failure="penalty", failure_error=50.0)
    failed = [c for c in t.cases if c.failed]
    assert failed and all(c.error == 50.0 for c in failed)
    samples = make_samples()
    hits = [
        0.0 if case(t, i, 0.4).failed else _pck(err, HEIGHTS, 0.3).mean()
        for i, (err, _) in enumerate(raw_errors(samples, 0.4))
    ]
    assert t.get("bars/drift", 0.4, "pck@0.3").mean == pytest.approx(np.mean(hits))


def test_pck_needs_an_error_per_frame_and_keypoint():
    with pytest.raises(ValueError, match=r"pck needs .*\(T, K\)"):
        run(pck=0.1, error=lambda p, s: error(p, s).mean(axis=1))
    with pytest.raises(ValueError, match="pck thresholds"):
        run(pck=-1)
    with pytest.raises(ValueError, match="pck needs an error function"):
        run(pck=0.1, error=None, change=True)


# --- change -----------------------------------------------------------------------------------


def test_change_is_the_distance_to_the_clean_clips_prediction_per_frame():
    samples = make_samples()
    t = run(samples, change=True, normalize="height", schedule=WINDOW)
    errs = raw_errors(samples, 0.4, schedule=WINDOW)
    for i, (_, hidden) in enumerate(errs):
        value = MISS * hidden / HEIGHTS[:, None]  # the clean prediction is BASE off
        assert case(t, i, 0.4).change == pytest.approx(value.mean(), rel=1e-12)
        assert case(t, i, 0.0).change == 0.0
    changes = [MISS * h / HEIGHTS[:, None] for _, h in errs]
    assert t.get("bars/drift", 0.4, "change").mean == pytest.approx(
        np.mean([c.mean() for c in changes]), rel=1e-12
    )
    occluded = np.concatenate([c[h] for c, (_, h) in zip(changes, errs, strict=True)])
    assert t.get("bars/drift", 0.4, "change_occluded").mean == pytest.approx(occluded.mean())
    assert t.get("bars/drift", 0.4, "change_before").mean == 0.0
    assert t.get("bars/drift", 0.4, "change_during").mean == pytest.approx(
        np.mean([c[1:3].mean() for c in changes]), rel=1e-12
    )


def test_a_model_without_ground_truth_is_judged_by_its_change():
    samples = make_samples()
    t = run(samples, error=None, change=True)
    assert "error" not in t.metrics and "change" in t.metrics
    for i, (_, hidden) in enumerate(raw_errors(samples, 0.4)):
        assert case(t, i, 0.4).change == pytest.approx((MISS * hidden).mean(), rel=1e-12)
        assert math.isnan(case(t, i, 0.4).error)


def test_change_functions_of_two_or_three_arguments():
    def mine(prediction, clean, sample):
        assert isinstance(sample, rb.ClipSample)
        return np.abs(prediction - clean)[..., 0].sum(axis=1)  # (T,)

    samples = make_samples()
    t = run(samples, change=mine)
    two = run(samples, change=lambda p, c: np.abs(p - c)[..., 0].sum(axis=1))
    for i, (_, hidden) in enumerate(raw_errors(samples, 0.4)):
        expected = (MISS * hidden).sum(axis=1).mean()
        assert case(t, i, 0.4).change == pytest.approx(expected, rel=1e-12)
        assert case(two, i, 0.4).change == case(t, i, 0.4).change
    with pytest.raises(TypeError, match="change must be a callable or a bool"):
        run(change="yes")
    with pytest.raises(ValueError, match="give an error function, change=True, or both"):
        run(error=None)
    with pytest.raises(ValueError, match=r"change must return \(T,\) or \(T, K\)"):
        run(change=lambda p, c: np.zeros((T, K, 1)))
    with pytest.raises(ValueError, match="change returned values for 3 frames"):
        run(change=lambda p, c: np.zeros(3))


def test_no_change_where_the_clean_clip_failed():
    def clean_fails(clips):
        return [None if not hidden_of(c).any() else p for c, p in zip(clips, predict(clips),
                                                                     strict=True)]  # fmt: skip

    t = run(predict=clean_fails, change=True)
    assert all(math.isnan(c.change) for c in t.cases)
    assert "change" not in t.metrics


# --- shards -----------------------------------------------------------------------------------


def fussy(clips):
    """A failure where more than a tenth of the keypoints are covered, over the clip."""
    return [None if hidden_of(c).mean() > 0.1 else p for c, p in zip(clips, predict(clips),
                                                                     strict=True)]  # fmt: skip


SHARDED = dict(
    predict=fussy, kinds=("bars", "mixture"), motions=("drift", "static"),
    degrees=(0.0, 0.2, 0.5), change=True, pck=(0.1,), per_joint=True, repeats=2,
    schedule=WINDOW, normalize="height", bootstrap=50, clip_options=None, batch_size=3,
)  # fmt: skip


def assert_same(a, b):
    assert type(a) is type(b) is rb.ClipTable
    assert len(a.rows) == len(b.rows)
    for x, y in zip(a.rows, b.rows, strict=True):
        assert repr(x) == repr(y)  # repr: NaN compares equal there
    assert [repr(c) for c in a.cases] == [repr(c) for c in b.cases]
    assert a.notes == b.notes


@pytest.fixture(scope="module")
def whole():
    return run(make_samples(5), **SHARDED)


@pytest.mark.parametrize("count", [1, 2, 5])
def test_merged_clip_shards_equal_the_whole_run(whole, count):
    parts = [run(make_samples(5), shard=(i, count), **SHARDED) for i in range(count)]
    assert any(c.failed for c in whole.cases) and len(whole.notes) >= 2  # failures, jumps
    assert any("max_scale_step" in n for n in whole.notes)
    assert {c.sample for c in parts[0].cases} == set(range(0, 5, count))
    assert_same(whole, rb.Table.merge(parts))
    assert_same(whole, rb.Table.merge(reversed(parts)))
    merged = rb.Table.merge(parts)
    assert merged.of_motion("drift").rows == whole.of_motion("drift").rows


def test_clip_shard_files_merge_to_the_whole_run(whole, tmp_path):
    paths = []
    for i in range(2):
        part = run(make_samples(5), shard=(i, 2), **SHARDED)
        paths.append(write_shard(part, tmp_path / f"part{i}"))
        assert_same(part, read_shard(paths[-1]))
    assert_same(whole, rb.Table.merge(paths))


def test_clip_shards_from_the_environment(whole, monkeypatch):
    parts = []
    for i in range(2):
        monkeypatch.setenv("RANK", str(i))
        monkeypatch.setenv("WORLD_SIZE", "2")
        parts.append(run(make_samples(5), shard="auto", **SHARDED))
    assert_same(whole, rb.Table.merge(parts))


def test_clip_shards_of_different_runs_are_refused():
    settings = {**SHARDED, "bootstrap": 0}
    parts = [run(make_samples(5), shard=(i, 2), **settings) for i in range(2)]
    other = run(make_samples(5), shard=(1, 2), **{**settings, "schedule": rb.Window(0, 2)})
    with pytest.raises(ValueError, match="shards of different runs"):
        rb.Table.merge([parts[0], other])
    with pytest.raises(ValueError, match=r"missing shard\(s\) 1 of 2"):
        rb.Table.merge(parts[:1])
    with pytest.raises(ValueError, match="shard 3 of 4 has no samples"):
        run(shard=(3, 4))
    with pytest.raises(ValueError, match="shard"):
        run(shard=(2, 2))


BOX_REGION = np.zeros((T, H, W), bool)
for _f, (_x0, _y0, _x1, _y1) in enumerate(BOXES):
    BOX_REGION[_f, _y0:_y1, _x0:_x1] = True


# --- aim --------------------------------------------------------------------------------------


def test_aimed_clips_start_their_shapes_on_the_first_frames_joints():
    samples = make_samples()
    aim = occ.Aim([0, 1, 2], skeleton=None)  # the top row of the grid
    t = run(samples, aim=aim, motions="static", kinds="circles")
    plain = run(samples, motions="static", kinds="circles")
    assert [c.seed for c in t.cases] == [c.seed for c in plain.cases]
    for i, s in enumerate(samples):
        res = reproduce(s, i, 0.4, kind="circles", motion="static", aim=aim, keypoints=KP)
        assert res.aimed is not None and set(res.aimed) <= {0, 1, 2}
        c = case(t, i, 0.4, "circles/static")
        assert c.degree == pytest.approx(res.degrees.mean(), abs=1e-12)
        assert c.error == pytest.approx((BASE[:, None] + MISS * res.occluded(KP)).mean())


def test_joint_radius_measures_each_frames_degree_on_the_joints_neighbourhood():
    samples = make_samples()
    aim = occ.Aim([6, 7, 8], skeleton=None)  # the bottom row
    t = run(samples, aim=aim, joint_radius=0.2, degrees=(0.0, 0.6), per_joint=True)
    for i, s in enumerate(samples):
        region = np.stack([aim.region((H, W), KP[f], tuple(BOXES[f]), radius=0.2)
                           for f in range(T)])  # fmt: skip
        res = reproduce(s, i, 0.6, aim=aim, keypoints=KP, region=region)
        assert np.abs(res.degrees - 0.6).max() <= 0.03  # of the discs, frame by frame
        assert case(t, i, 0.6).degree == pytest.approx(res.degrees.mean(), abs=1e-12)
    bottom = np.mean([t.get("bars/drift", 0.6, f"error[{j}]").mean for j in (6, 7, 8)])
    top = np.mean([t.get("bars/drift", 0.6, f"error[{j}]").mean for j in (0, 1, 2)])
    assert bottom > top


@pytest.mark.parametrize(
    "kwargs, samples, error, words",
    [
        ({"aim": occ.Aim(0)}, lambda: [rb.ClipSample(make_samples(1)[0].clip, BOXES)],
         ValueError, ["sample 0", "aim", "keypoints"]),
        ({"aim": [0]}, make_samples, TypeError, ["aim must be"]),
        ({"joint_radius": 0.2}, make_samples, ValueError, ["joint_radius", "aim"]),
        ({"aim": occ.Aim(0), "joint_radius": -1}, make_samples, ValueError, ["joint_radius"]),
        ({"aim": occ.Aim(0), "joint_radius": 0.1},
         lambda: [rb.ClipSample(s.clip, BOXES, KP, KP, region=BOX_REGION)
                  for s in make_samples(1)], ValueError, ["region", "joint_radius"]),
    ],
)  # fmt: skip
def test_bad_aims_are_refused_by_name(kwargs, samples, error, words):
    with pytest.raises(error) as info:
        run(samples(), **kwargs)
    for w in words:
        assert w in str(info.value)
