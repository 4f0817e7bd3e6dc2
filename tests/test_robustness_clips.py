"""Robustness evaluation of clip models: errors per kind, motion and degree, and recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb

T, H, W = 6, 32, 32
MISS = 5.0  # how far the toy model is off on a keypoint it cannot see
KINDS = ("circles", "bars")
MOTIONS = ("static", "drift", "pass")
DEGREES = (0.0, 0.3)
SEED = 4
N = 3

# The person box moves one pixel right per frame; one keypoint at the centre of every pixel of
# each frame's box, so the fraction of a frame's keypoints that are occluded is its degree.
BOXES = np.array([(4 + t, 6, 24 + t, 26) for t in range(T)])
GRID = np.stack(
    [
        np.stack(np.meshgrid(np.arange(b[0], b[2]) + 0.5, np.arange(b[1], b[3]) + 0.5), -1).reshape(
            -1, 2
        )
        for b in BOXES
    ]
)  # (T, K, 2)
K = GRID.shape[1]


def make_samples(n=N, seed=7, frames=T):
    rng = np.random.default_rng(seed)
    return [
        rb.ClipSample(
            rng.integers(1, 256, (frames, H, W, 3), dtype=np.uint8),
            BOXES[:frames],
            GRID[:frames],
            GRID[:frames],
        )
        for _ in range(n)
    ]


def hidden_of(clip):
    """(T, K): whether each keypoint's pixel is black (under the black fill) in its frame."""
    frames = len(clip)
    rows = np.floor(GRID[:frames, :, 1]).astype(int)
    cols = np.floor(GRID[:frames, :, 0]).astype(int)
    return (clip[np.arange(frames)[:, None], rows, cols] == 0).all(-1)


def toy_predict(clips):
    """Right on a keypoint unless its pixel is black in that frame, then MISS pixels off."""
    out = []
    for clip in clips:
        hidden = hidden_of(clip)
        out.append(GRID[: len(clip)] + np.stack([MISS * hidden, 0 * hidden], -1))
    return out


def memory_predict(clips):
    """A model that, once it has lost a keypoint, never finds it again in that clip."""
    out = []
    for clip in clips:
        lost = np.logical_or.accumulate(hidden_of(clip), axis=0)
        out.append(GRID[: len(clip)] + np.stack([MISS * lost, 0 * lost], -1))
    return out


def toy_error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)  # (T, K)


def frame_error(prediction, sample):
    return toy_error(prediction, sample).mean(axis=1)  # (T,)


def run(predict=toy_predict, samples=None, error=toy_error, **kwargs):
    args = {
        "kinds": KINDS,
        "degrees": DEGREES,
        "motions": MOTIONS,
        "seed": SEED,
        "batch_size": 4,
        "progress": False,
        "clip_options": {"on_jump": "ignore"},
    }  # small boxes: scale steps of a pixel
    args.update(kwargs)
    return rb.evaluate_clips(predict, make_samples() if samples is None else samples, error,
                             **args)  # fmt: skip


def reproduce(sample, kind, motion, degree, i, repeat=0, schedule=None):
    """One case, drawn as the documentation says to reproduce it."""
    s = rb.case_seed(SEED, i, rb.clip_label(kind, motion), repeat)
    frames = len(sample.clip)
    factors = np.ones(frames) if schedule is None else schedule(frames)
    clipper = occ.ClipOccluder(occ.build_occluder(kind), motion, on_jump="ignore")
    return clipper(sample.clip, sample.boxes, degree=degree * factors,
                   rng=np.random.default_rng(s))  # fmt: skip


@pytest.fixture(scope="module")
def table():
    return run()


# --- errors per kind, motion and degree ------------------------------------------------------


def test_every_case_is_a_clip_per_kind_motion_degree(table):
    assert isinstance(table, rb.ClipTable)
    labels = [rb.clip_label(k, m) for k in KINDS for m in MOTIONS]
    assert table.kinds == tuple(labels) and labels[0] == "circles/static"
    assert table.motions == MOTIONS and table.clip_kinds == KINDS
    assert len(table.cases) == len(labels) * len(DEGREES) * N
    assert table.degrees == DEGREES


def test_error_is_miss_times_the_achieved_degree(table):
    for c in table.cases:
        assert c.error == pytest.approx(MISS * c.degree, abs=1e-12)
        assert c.degree == pytest.approx(c.requested, abs=0.02 if c.requested else 0)
        assert not c.failed
    for label in table.kinds:
        for d in DEGREES:
            deg = [c.degree for c in table.cases if c.kind == label and c.requested == d]
            row = table.get(label, d, "error")
            assert (row.count, row.samples) == (N, N)
            assert row.mean == pytest.approx(MISS * np.mean(deg), abs=1e-12)
            assert table.get(label, d, "degree").mean == pytest.approx(np.mean(deg), abs=1e-12)
            assert table.get(label, d, "failure").mean == 0.0


def test_a_case_is_reproduced_from_its_seed(table):
    samples = make_samples()
    for c in table.cases:
        if c.requested == 0 or c.sample != 1:
            continue
        kind, motion = rb.split_label(c.kind)
        res = reproduce(samples[1], kind, motion, c.requested, 1)
        assert c.seed == rb.case_seed(SEED, 1, c.kind)
        assert c.degree == pytest.approx(float(res.degrees.mean()), abs=1e-12)
        assert c.error == pytest.approx(MISS * hidden_of(res.images).mean(), abs=1e-12)


def test_occluded_and_visible_split_per_frame_and_joint(table):
    samples = make_samples()
    for kind in KINDS:
        for motion in MOTIONS:
            label = rb.clip_label(kind, motion)
            hidden = sum(
                int(reproduce(s, kind, motion, 0.3, i).occluded(s.keypoints).sum())
                for i, s in enumerate(samples)
            )
            occluded = table.get(label, 0.3, "error_occluded")
            visible = table.get(label, 0.3, "error_visible")
            assert occluded.count == hidden and visible.count == N * T * K - hidden
            assert occluded.mean == MISS and visible.mean == 0.0
            with pytest.raises(KeyError):  # nothing is occluded at degree 0
                table.get(label, 0.0, "error_occluded")
            assert table.get(label, 0.0, "error_visible").count == N * T * K


def test_a_per_frame_error_gives_the_same_errors_without_the_split(table):
    t = run(error=frame_error)
    for label in table.kinds:
        for d in DEGREES:
            assert t.get(label, d, "error").mean == pytest.approx(
                table.get(label, d, "error").mean, abs=1e-12
            )
    assert "error_occluded" not in t.metrics and "error_visible" not in t.metrics


def test_motions_differ_and_the_tables_of_one_motion_or_kind(table):
    drift = table.of_motion("drift")
    assert drift.kinds == KINDS
    assert drift.get("bars", 0.3).mean == table.get("bars/drift", 0.3).mean
    assert {c.kind for c in drift.cases} == set(KINDS)
    bars = table.of_kind("bars")
    assert bars.kinds == MOTIONS
    assert bars.get("pass", 0.3).mean == table.get("bars/pass", 0.3).mean
    seeds = {c.seed for c in table.cases if c.sample == 0 and c.kind.startswith("circles/")}
    assert len(seeds) == len(MOTIONS)  # one seed per motion, whatever the degree
    assert "circles/static" in str(table)


def test_per_joint_rows_pool_the_frames(table):
    t = run(kinds="bars", motions="drift", per_joint=True)
    for d in DEGREES:
        cases = [c for c in t.cases if c.requested == d]
        samples = make_samples()
        values = []
        for c in cases:
            res = samples[c.sample].clip if d == 0 else reproduce(
                samples[c.sample], "bars", "drift", d, c.sample).images  # fmt: skip
            values.append(MISS * hidden_of(res)[:, 0])
        row = t.get("bars/drift", d, "error[0]")
        assert row.count == N * T
        assert row.mean == pytest.approx(np.mean(values), abs=1e-12)


# --- recovery ---------------------------------------------------------------------------------


def test_a_window_occludes_only_its_frames():
    window = rb.Window(2, 4)
    np.testing.assert_array_equal(window(6), [0, 0, 1, 1, 0, 0])
    res = reproduce(make_samples()[0], "circles", "drift", 0.3, 0, schedule=window)
    assert (res.degrees[[0, 1, 4, 5]] == 0).all() and (res.degrees[2:4] > 0.25).all()


def test_a_model_without_memory_recovers():
    t = run(schedule=rb.Window(2, 4))
    samples = make_samples()
    for label in t.kinds:
        kind, motion = rb.split_label(label)
        for d in DEGREES:
            assert t.get(label, d, "error_before").mean == 0.0
            assert t.get(label, d, "error_after").mean == 0.0
            assert t.get(label, d, "error_before").count == N
        during = [
            MISS * hidden_of(reproduce(s, kind, motion, 0.3, i, schedule=rb.Window(2, 4)).images
                             )[2:4].mean()
            for i, s in enumerate(samples)
        ]  # fmt: skip
        assert t.get(label, 0.3, "error_during").mean == pytest.approx(np.mean(during), 1e-12)
        assert t.get(label, 0.3, "error_during").mean > 0
    for c in t.cases:  # the degree of a case is that of the frames its schedule occludes
        kind, motion = rb.split_label(c.kind)
        if c.requested and c.sample == 0:
            res = reproduce(samples[0], kind, motion, c.requested, 0, schedule=rb.Window(2, 4))
            assert c.degree == pytest.approx(res.degrees[2:4].mean(), abs=1e-12)


def test_a_model_with_memory_stays_wrong_after_the_occluder_has_gone():
    t = run(memory_predict, schedule=rb.Window(2, 4), kinds="bars")
    for m in MOTIONS:
        label = f"bars/{m}"
        assert t.get(label, 0.3, "error_before").mean == 0.0
        assert t.get(label, 0.3, "error_after").mean > 0.0
        assert t.get(label, 0.3, "error_after").mean >= t.get(label, 0.3, "error_during").mean
        assert t.get(label, 0.0, "error_after").mean == 0.0


def test_without_a_schedule_there_are_no_recovery_rows(table):
    assert not {"error_before", "error_during", "error_after"} & set(table.metrics)


def test_a_ramp_schedule_puts_its_peak_on_the_degree_axis():
    ramp = occ.Ramp(peak=1.0, floor=0.5, rise=0.4, fall=0.4)
    t = run(kinds="circles", motions="drift", schedule=ramp, degrees=(0.0, 0.4))
    samples = make_samples()
    res = reproduce(samples[0], "circles", "drift", 0.4, 0, schedule=lambda n: ramp(n, None))
    assert res.requested.max() == pytest.approx(0.4) and res.requested[0] == pytest.approx(0.2)
    c = next(c for c in t.cases if c.requested == 0.4 and c.sample == 0)
    assert c.degree == pytest.approx(res.degrees.mean(), abs=1e-12)
    assert "error_during" in t.metrics and "error_before" not in t.metrics  # never 0


def test_an_array_schedule():
    profile = np.array([0, 0, 0.5, 1, 0, 0])
    t = run(kinds="bars", motions="static", schedule=profile)
    assert t.get("bars/static", 0.3, "error_after").count == N


# --- seeds, repeats, determinism ------------------------------------------------------------


def test_adding_a_motion_or_kind_leaves_the_other_cases_identical(table):
    other = run(kinds=("rectangle", *KINDS), motions=("follow", "drift", "static", "pass"))
    mine = {(c.kind, c.requested, c.sample): c for c in other.cases}
    for c in table.cases:
        assert mine[(c.kind, c.requested, c.sample)] == c
    for r in table.rows:
        assert other.get(r.kind, r.degree, r.metric) == r


def test_repeats_add_layouts_and_keep_repeat_zero(table):
    t = run(kinds="bars", motions="drift", repeats=2)
    cases = [c for c in t.cases if c.requested == 0.3]
    assert len(cases) == 2 * N and sorted({c.repeat for c in cases}) == [0, 1]
    first = {c.sample: c for c in table.cases if c.kind == "bars/drift" and c.requested == 0.3}
    for c in cases:
        if c.repeat == 0:
            assert c == first[c.sample]
        else:
            assert c.seed == rb.case_seed(SEED, c.sample, "bars/drift", 1)
    row = t.get("bars/drift", 0.3)
    assert (row.count, row.samples) == (2 * N, N)  # the bootstrap resamples clips
    assert t.get("bars/drift", 0.0).count == N  # the clean clip is predicted once


def test_deterministic_and_inputs_untouched():
    samples = make_samples()
    before = [s.clip.copy() for s in samples]

    def scribbling(clips):
        out = toy_predict(clips)
        for c in clips:
            c[...] = 0  # a model may modify its input in place
        return out

    a = run(scribbling, samples, motions=("drift",))
    b = run(samples=samples, motions=("drift",))
    assert a.rows == b.rows and a.cases == b.cases
    for s, clip in zip(samples, before, strict=True):
        np.testing.assert_array_equal(s.clip, clip)
    assert np.isfinite(a.get("circles/drift", 0.3).ci_low)


def test_boxes_are_passed_with_the_clips():
    seen = []

    def predict(clips, boxes):
        seen.extend(np.asarray(b).shape for b in boxes)
        return toy_predict(clips)

    run(predict, kinds="bars", motions="static", with_boxes=True)
    assert seen and set(seen) == {(T, 4)}


# --- failures --------------------------------------------------------------------------------


def fussy_predict(clips):
    """Finds no person (None) when more than a quarter of the box is black, over the clip."""
    out = []
    for clip, pred in zip(clips, toy_predict(clips), strict=True):
        black = np.mean([(clip[t, 6:26, 4 + t : 24 + t] == 0).all(-1).mean() for t in range(T)])
        out.append(None if black > 0.25 else pred)
    return out


FAIL_DEGREES = (0.0, 0.2, 0.3)


def test_failures_are_counted_per_clip():
    t = run(fussy_predict, degrees=FAIL_DEGREES)
    for c in t.cases:
        assert c.failed == (c.degree > 0.25)
        assert math.isnan(c.error) == c.failed
    failed = sum(c.failed for c in t.cases if c.requested > 0)
    assert 0 < failed < len(t.cases)
    for label in t.kinds:
        for d in FAIL_DEGREES:
            cs = [c for c in t.cases if c.kind == label and c.requested == d]
            assert t.get(label, d, "failure").mean == pytest.approx(np.mean([c.failed for c in cs]))
            ok = [c.error for c in cs if not c.failed]
            if ok:
                assert t.get(label, d, "error").mean == pytest.approx(np.mean(ok), abs=1e-12)
            else:
                with pytest.raises(KeyError):
                    t.get(label, d, "error")
    total = N + N * len(KINDS) * len(MOTIONS) * 2
    assert f"{failed} of {total} predictions failed" in t.notes[0]


@pytest.mark.parametrize("style", ["raise", "nan", "instance"])
def test_every_way_to_report_a_failure_gives_the_same_table(style):
    def predict(clips):
        preds = fussy_predict(clips)
        if style == "raise" and any(p is None for p in preds):
            raise rb.PredictionFailed("no person")
        if style == "nan":
            return [np.full((T, K, 2), np.nan) if p is None else p for p in preds]
        return [rb.PredictionFailed("lost") if p is None else p for p in preds]

    expected = run(fussy_predict, degrees=FAIL_DEGREES, kinds="bars")
    t = run(predict, degrees=FAIL_DEGREES, kinds="bars")
    assert t.rows == expected.rows and t.cases == expected.cases


def test_penalty_and_raise():
    t = run(fussy_predict, degrees=FAIL_DEGREES, kinds="bars", on_failure="penalty",
            failure_error=100.0, schedule=np.ones(T))  # fmt: skip
    for c in t.cases:
        assert c.error == (100.0 if c.failed else pytest.approx(MISS * c.degree, abs=1e-12))
    failed = [c for c in t.cases if c.failed]
    assert failed
    c = failed[0]
    assert t.get(c.kind, c.requested, "error_during").count == N
    with pytest.raises(rb.PredictionFailed, match=r"sample \d+ \(kind 'bars', motion '\w+'"):
        run(fussy_predict, degrees=FAIL_DEGREES, kinds="bars", on_failure="raise")


def test_frames_without_a_finite_error_are_joint_failures():
    def predict(clips):
        out = toy_predict(clips)
        for p in out:
            p[1] = np.nan  # the model loses every joint in frame 1
        return out

    t = run(predict, kinds="bars", motions="drift")
    row = t.get("bars/drift", 0.3, "failure_joint")
    assert row.mean == pytest.approx(1 / T) and row.count == N
    assert t.get("bars/drift", 0.3, "failure").mean == 0.0
    assert any("not finite" in n for n in t.notes)
    frames = run(predict, kinds="bars", motions="drift", error=frame_error)
    assert frames.get("bars/drift", 0.3, "failure_frame").mean == pytest.approx(1 / T)


# --- bad arguments ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"motions": "walk"}, ["motions", "'walk'", "static", "follow"]),
        ({"motions": ()}, ["motions", "empty"]),
        ({"motions": ("drift", "drift")}, ["motions", "twice"]),
        ({"schedule": np.ones(4)}, ["schedule", "(6,)"]),
        ({"schedule": np.full(T, 0.5)}, ["schedule", "1"]),
        ({"schedule": "ramp"}, ["schedule"]),
        ({"schedule": rb.Window(2, 9)}, ["Window", "9", "6 frames"]),
        ({"degrees": 1.5}, ["degrees"]),
    ],
)
def test_bad_arguments_are_refused_by_name(kwargs, words):
    with pytest.raises((TypeError, ValueError)) as info:
        run(**kwargs)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda c: rb.ClipSample(c[0, ..., 0], BOXES), ["sample 0", "clip", "(T, H, W"]),
        (lambda c: rb.ClipSample(list(c), BOXES), ["sample 0", "clip", "numpy array"]),
        (lambda c: rb.ClipSample(c, BOXES[:4]), ["sample 0", "boxes", "6"]),
        (lambda c: rb.ClipSample(c, BOXES, GRID[:4]), ["sample 0", "keypoints", "(T, K, 2+)"]),
        (lambda c: rb.ClipSample(c, BOXES, GRID[..., :1]), ["keypoints"]),
        (lambda c: rb.ClipSample(c, BOXES, region=np.ones((T, H, 3), bool)), ["region"]),
        (lambda c: "clip", ["sample 0", "ClipSample"]),
    ],
)
def test_bad_samples_are_refused_by_name(make, words):
    clip = make_samples(1)[0].clip
    with pytest.raises((TypeError, ValueError)) as info:
        run(samples=[make(clip)])
    for w in words:
        assert w in str(info.value)


def test_predict_and_error_of_the_wrong_shape_are_refused():
    with pytest.raises(ValueError, match="predict returned 1 predictions for 3 clips"):
        run(lambda clips: toy_predict(clips)[:1])
    with pytest.raises(ValueError, match=r"error must return .*\(T,\) or \(T, K\).*\(6, 400, 1\)"):
        run(error=lambda p, s: toy_error(p, s)[:, :, None])
    with pytest.raises(ValueError, match=r"error .* 5 frames .* 6"):
        run(error=lambda p, s: frame_error(p, s)[:5])
    with pytest.raises(ValueError, match="per_joint"):
        run(error=frame_error, per_joint=True)


def test_samples_as_mappings_and_regions():
    s = make_samples(1)[0]
    region = np.zeros((T, H, W), bool)
    for t, (x0, y0, x1, y1) in enumerate(BOXES):
        region[t, y0 + 2 : y1 - 2, x0 + 2 : x1 - 2] = True
    t = rb.evaluate_clips(
        toy_predict, [{"clip": s.clip, "boxes": BOXES, "keypoints": GRID, "target": GRID,
                       "region": region}], toy_error, "bars", (0.0, 0.4), "drift", seed=SEED,
        progress=False, bootstrap=0, clip_options={"on_jump": "ignore"},
    )  # fmt: skip
    c = next(c for c in t.cases if c.requested == 0.4)
    seed = rb.case_seed(SEED, 0, "bars/drift")
    res = occ.ClipOccluder(occ.Bars(), "drift", on_jump="ignore")(
        s.clip, BOXES, degree=np.full(T, 0.4), rng=np.random.default_rng(seed), region=region
    )
    assert c.degree == pytest.approx(res.degrees.mean(), abs=1e-12)  # of the region
    assert c.degree == pytest.approx(0.4, abs=0.03)
    assert c.error == pytest.approx(MISS * res.box_degrees.mean(), abs=1e-12)  # keypoints: box


def test_scale_jumps_are_one_note_not_a_warning_per_clip(recwarn):
    t = run(kinds="bars", motions=("drift", "pass"), clip_options=None)
    assert not [w for w in recwarn if issubclass(w.category, occ.ClipWarning)]
    notes = [n for n in t.notes if "max_scale_step" in n]
    assert len(notes) == 1 and f"of {2 * N} occluded clips" in notes[0]
    assert not [n for n in run(kinds="bars", motions="drift").notes if "max_scale_step" in n]
