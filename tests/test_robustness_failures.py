"""Failures, normalised errors, PCK, repeats, uncertainty and mixtures, with known answers.

The toy model finds a keypoint at the centre of every pixel of the box unless the pixel is black
(then it is MISS pixels off); it detects no person at all when the pixel HEAD is black. The test
re-renders every case itself (the occluder, the case seed) and computes from the pixels which
cases fail and what each error is.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb

H = W = 32
BOX = (4, 6, 28, 26)  # 24 x 20 pixels
HEAD = (15, 10)  # x, y of the pixel whose occlusion makes the toy model miss the person
MISS = 5.0
DEGREES = (0.0, 0.2, 0.5)
KINDS = ("circles", "rectangle", "bars")
SEED = 3
N = 6

_xs, _ys = np.meshgrid(np.arange(BOX[0], BOX[2]) + 0.5, np.arange(BOX[1], BOX[3]) + 0.5)
GRID = np.stack([_xs.ravel(), _ys.ravel()], axis=1)


def make_samples(n=N, seed=7):
    rng = np.random.default_rng(seed)
    return [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, GRID, GRID)
        for _ in range(n)
    ]


def black(image):
    return (image == 0).all(-1)


def toy_predict(images):
    out = []
    for im in images:
        if black(im)[HEAD[1], HEAD[0]]:
            out.append(None)  # no detection
            continue
        hidden = black(im)[np.floor(GRID[:, 1]).astype(int), np.floor(GRID[:, 0]).astype(int)]
        out.append(GRID + np.stack([MISS * hidden, np.zeros(len(GRID))], axis=1))
    return out


def toy_error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)


def expected_cases(samples, kinds=KINDS, degrees=DEGREES, repeats=1, seed=SEED):
    """(kind, target) -> list of (sample, failed, black fraction of the box), from the pixels."""
    out = {}
    for kind in kinds:
        for target in degrees:
            rows = []
            for i, s in enumerate(samples):
                for r in range(repeats if target else 1):
                    if target == 0:
                        image = s.image
                    else:
                        rng = np.random.default_rng(rb.case_seed(seed, i, kind, r))
                        image = occ.make_occluder(kind)(s.image, BOX, degree=target, rng=rng).image
                    b = black(image)
                    box = b[BOX[1] : BOX[3], BOX[0] : BOX[2]]
                    rows.append((i, bool(b[HEAD[1], HEAD[0]]), float(box.mean())))
            out[(kind, target)] = rows
    return out


@pytest.fixture(scope="module")
def samples():
    return make_samples()


@pytest.fixture(scope="module")
def expected(samples):
    return expected_cases(samples)


def run(samples, **kwargs):
    args = {"kinds": KINDS, "degrees": DEGREES, "seed": SEED, "batch_size": 4, "progress": False}
    args.update(kwargs)
    return rb.evaluate(toy_predict, samples, toy_error, **args)


@pytest.fixture(scope="module")
def counted(samples):
    return run(samples, change=True)


def test_the_toy_model_fails_on_some_cases_only(expected):
    failed = [f for rows in expected.values() for _, f, _ in rows]
    assert 0 < sum(failed) < len(failed)  # the test is about something
    assert not any(f for _, f, _ in expected[(KINDS[0], 0.0)])


def test_failure_rate_and_counted_error(counted, expected):
    for (kind, target), rows in expected.items():
        fail = counted.get(kind, target, "failure")
        assert fail.mean == pytest.approx(np.mean([f for _, f, _ in rows]), abs=1e-12)
        assert fail.count == len(rows) == N
        ok = [MISS * frac for _, f, frac in rows if not f]
        if not ok:  # every case of the cell failed: no error row, and no change row
            with pytest.raises(KeyError):
                counted.get(kind, target, "error")
            with pytest.raises(KeyError):
                counted.get(kind, target, "change")
            continue
        err = counted.get(kind, target, "error")
        assert err.count == len(ok)
        assert err.mean == pytest.approx(np.mean(ok), abs=1e-12)
        assert err.std == pytest.approx(np.std(ok), abs=1e-12)
        chg = counted.get(kind, target, "change")  # change=True does not crash on failures
        assert (chg.count, chg.mean) == (err.count, pytest.approx(err.mean, abs=1e-12))
    for c in counted.cases:
        assert c.failed == any(f for i, f, _ in expected[(c.kind, c.requested)] if i == c.sample)
        assert math.isnan(c.error) == c.failed


def test_a_warning_line_when_predictions_fail(counted, expected):
    failed = sum(f for (k, t), rows in expected.items() if t > 0 for _, f, _ in rows)
    total = N + N * len(KINDS) * (len(DEGREES) - 1)
    assert len(counted.notes) == 1
    note = counted.notes[0]
    assert note.startswith("warning: ") and "\n" not in note
    assert f"{failed} of {total} predictions failed" in note and "on_failure='count'" in note
    text = str(counted)
    assert text.splitlines()[0] == note
    lines = text.split("\n\n")
    assert lines[1].startswith("error") and lines[2].startswith("failure")  # side by side


def test_no_warning_and_zero_failure_rows_without_failures():
    t = rb.evaluate(
        lambda ims: [np.zeros(2)] * len(ims), make_samples(2), lambda p, s: 1.0, "bars",
        (0.0, 0.3), progress=False,
    )  # fmt: skip
    assert t.notes == ()
    assert t.get("bars", 0.3, "failure").mean == 0.0
    assert t.get("bars", 0.0, "failure").count == 2


def test_penalty(samples, expected):
    t = run(samples, on_failure="penalty", failure_error=100.0)
    for (kind, target), rows in expected.items():
        values = [100.0 if f else MISS * frac for _, f, frac in rows]
        err = t.get(kind, target, "error")
        assert (err.count, err.mean) == (N, pytest.approx(np.mean(values), abs=1e-12))
        if any(f for _, f, _ in rows) and target:
            # every labelled keypoint of a failure gets the penalty
            assert t.get(kind, target, "error_visible").count + t.get(
                kind, target, "error_occluded"
            ).count == N * len(GRID)
    assert "each is given the error 100" in t.notes[0]


def test_raise_names_the_case(samples, expected):
    first = next(
        (kind, target, i)
        for kind in KINDS
        for target in DEGREES
        for i, f, _ in expected[(kind, target)]
        if f
    )
    with pytest.raises(rb.PredictionFailed, match="on_failure") as info:
        run(samples, on_failure="raise", batch_size=1)
    kind, target, i = first
    assert f"sample {i} (kind {kind!r}, requested degree {target:g}" in str(info.value)


@pytest.mark.parametrize("style", ["raise", "nan", "instance"])
def test_every_way_to_report_a_failure_gives_the_same_table(samples, counted, style):
    def predict(images):
        preds = toy_predict(images)
        if style == "raise" and any(p is None for p in preds):
            raise rb.PredictionFailed("no person")
        if style == "nan":
            return [np.full((len(GRID), 2), np.nan) if p is None else p for p in preds]
        if style == "instance":
            return [rb.PredictionFailed("no person") if p is None else p for p in preds]
        return preds

    t = rb.evaluate(
        predict, samples, toy_error, KINDS, DEGREES, change=True, seed=SEED, batch_size=4,
        progress=False,
    )  # fmt: skip
    assert t.rows == counted.rows
    assert t.cases == counted.cases


def test_every_prediction_failed():
    t = rb.evaluate(
        lambda ims: [None] * len(ims), make_samples(2), toy_error, "bars", (0.0, 0.3),
        change=True, progress=False,
    )  # fmt: skip
    assert "every prediction failed" in t.notes[0]
    assert t.get("bars", 0.3, "failure").mean == 1.0
    assert "error" not in t.metrics and "change" not in t.metrics
    assert all(c.failed for c in t.cases)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"on_failure": "skip"}, ValueError, "on_failure must be one of count, penalty, raise"),
        ({"on_failure": "penalty"}, TypeError, "failure_error"),
        ({"failure_error": 3.0}, ValueError, "failure_error applies only"),
        ({"on_failure": "penalty", "failure_error": math.inf}, ValueError, "finite"),
        ({"repeats": 0}, ValueError, "repeats"),
        ({"repeats": 1.5}, TypeError, "repeats"),
        ({"normalize": "width"}, ValueError, "normalize must be one of height, diagonal, scale"),
        ({"normalize": "scale"}, ValueError, "scale"),
        ({"pck": [0.1, -1]}, ValueError, "pck"),
        ({"bootstrap": -1}, ValueError, "bootstrap"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        run(make_samples(1), **kwargs)


# --- normalised errors, the sample in change(), PCK, per-joint ------------------------------


@pytest.mark.parametrize(
    ("normalize", "length"),
    [
        ("height", BOX[3] - BOX[1]),
        ("diagonal", math.hypot(BOX[3] - BOX[1], BOX[2] - BOX[0])),
        (lambda s: 8.0, 8.0),
    ],
)
def test_normalised_errors(samples, counted, normalize, length):
    t = run(samples, change=True, normalize=normalize)
    for r in counted:
        if r.metric.startswith(("error", "change")):
            other = t.get(r.kind, r.degree, r.metric)
            assert other.mean == pytest.approx(r.mean / length, abs=1e-12)
            assert other.count == r.count


def test_per_sample_scale(samples, counted):
    scaled = [rb.Sample(s.image, s.bbox, s.keypoints, s.target, scale=2.0 + i) for i, s in
              enumerate(samples)]  # fmt: skip
    t = run(scaled, normalize="scale")
    for c, d in zip(t.cases, counted.cases, strict=True):
        assert (c.error * (2.0 + c.sample) if not c.failed else 0) == pytest.approx(
            d.error if not d.failed else 0, abs=1e-12
        )


def test_change_gets_the_sample(samples):
    seen = []

    def change(prediction, clean, sample):
        seen.append(sample)
        return 1.0

    t = run(samples[:2], change=change, degrees=(0.0, 0.2))
    assert all(isinstance(s, rb.Sample) for s in seen) and seen
    assert t.get("bars", 0.0, "change").mean == 1.0


def test_pck(samples, expected):
    height = BOX[3] - BOX[1]
    t = run(samples, pck=(MISS / height - 0.01, MISS / height + 0.01))
    low, high = (f"pck@{MISS / height - 0.01:g}", f"pck@{MISS / height + 0.01:g}")
    for (kind, target), rows in expected.items():
        ok = [frac for _, f, frac in rows if not f]
        if not ok:
            continue
        # below the miss distance, an occluded keypoint is wrong: PCK = 1 - black fraction
        assert t.get(kind, target, low).mean == pytest.approx(1 - np.mean(ok), abs=1e-12)
        assert t.get(kind, target, high).mean == 1.0
        if target:
            assert t.get(kind, target, low + "_occluded").mean == 0.0
            assert t.get(kind, target, low + "_visible").mean == 1.0
    assert t.metrics[:8] == (
        "degree", "failure", *rb.FAILURE_METRICS[1:], "error", "error_occluded", "error_visible"
    )  # fmt: skip
    assert t.metrics[8:11] == (low, low + "_occluded", low + "_visible")
    assert rb.metric_bounds(low) == (0.0, 1.0)
    assert "%" in t.format(low).splitlines()[1]


def test_per_joint():
    joints = np.array([[5.5, 7.5], [15.5, 15.5], [26.5, 24.5]])
    samples = [rb.Sample(s.image, BOX, joints, joints) for s in make_samples()]

    def predict(images):
        return [joints + [MISS, 0] * black(im)[[7, 15, 24], [5, 15, 26]][:, None] for im in images]

    t = rb.evaluate(
        predict, samples, toy_error, "circles", (0.0, 0.5), seed=SEED, pck=0.1,
        per_joint=["ankle", "hip", "wrist"], progress=False,
    )  # fmt: skip
    hits = np.zeros(3)
    for i, s in enumerate(samples):
        rng = np.random.default_rng(rb.case_seed(SEED, i, "circles"))
        im = occ.Circles()(s.image, BOX, degree=0.5, rng=rng).image
        hits += black(im)[[7, 15, 24], [5, 15, 26]]
    for j, name in enumerate(["ankle", "hip", "wrist"]):
        assert t.get("circles", 0.5, f"error[{name}]").mean == pytest.approx(MISS * hits[j] / N)
        assert t.get("circles", 0.5, f"pck@0.1[{name}]").mean == pytest.approx(1 - hits[j] / N)
        assert t.get("circles", 0.5, f"error[{name}]").count == N


def test_mpjpe_root_aligned():
    true = np.array([[0.0, 0, 1000], [100, 0, 1000], [0, 200, 1000]])
    sample = rb.Sample(np.zeros((4, 4), np.uint8), target=true)
    pred = true + np.array([10.0, 0, 0])
    assert rb.mpjpe(pred, sample) == pytest.approx([10, 10, 10])
    assert rb.mpjpe(pred, sample, root=0) == pytest.approx([0, 0, 0])


# --- repeats and uncertainty ----------------------------------------------------------------


def test_repeats(samples):
    calls = []

    def predict(images):
        calls.append(len(images))
        return toy_predict(images)

    t = rb.evaluate(predict, samples, toy_error, KINDS, DEGREES, seed=SEED, repeats=3,
                    batch_size=8, progress=False)  # fmt: skip
    assert sum(calls) == N + N * len(KINDS) * (len(DEGREES) - 1) * 3  # clean images once
    expected = expected_cases(samples, repeats=3)
    for (kind, target), rows in expected.items():
        fail = t.get(kind, target, "failure")
        assert fail.count == len(rows) == N * (3 if target else 1)
        assert fail.samples == N
        assert fail.mean == pytest.approx(np.mean([f for _, f, _ in rows]), abs=1e-12)
    one = run(samples)
    first = [c for c in t.cases if c.repeat == 0]
    assert [(c.sample, c.kind, c.requested, c.degree, c.error) for c in first] == [
        (c.sample, c.kind, c.requested, c.degree, c.error) for c in one.cases
    ]


def test_standard_error_and_interval(samples, counted, expected):
    for (kind, target), rows in expected.items():
        ok = np.array([MISS * frac for _, f, frac in rows if not f])
        if len(ok) > 1:
            err = counted.get(kind, target, "error")
            assert err.sem == pytest.approx(np.std(ok, ddof=1) / np.sqrt(len(ok)), abs=1e-12)
            assert err.samples == len(ok)
            assert ok.min() - 1e-12 <= err.ci_low <= err.mean <= err.ci_high <= ok.max() + 1e-12
    fails = [counted.get(k, d, "failure") for k in KINDS for d in DEGREES]
    assert all(0.0 <= r.ci_low <= r.mean <= r.ci_high <= 1.0 for r in fails)
    again = run(samples, change=True)
    assert again.rows == counted.rows  # the bootstrap is seeded


def test_cluster_standard_error_with_repeats():
    values = np.array([1.0, 3.0, 2.0, 2.0, 10.0, 12.0])
    samples = np.array([0, 0, 1, 1, 2, 2])
    row = rb.table.summarize("k", 0.5, "error", values, samples, bootstrap=200)
    means = np.array([2.0, 2.0, 11.0])
    assert row.mean == pytest.approx(means.mean())
    assert row.sem == pytest.approx(np.std(means, ddof=1) / np.sqrt(3))
    assert (row.count, row.samples) == (6, 3)
    assert 2.0 <= row.ci_low <= row.ci_high <= 11.0


# --- mixtures: the drawn kind ----------------------------------------------------------------


def test_mixture_cases_record_the_drawn_kind(samples, tmp_path):
    t = rb.evaluate(toy_predict, samples, toy_error, "mixture", (0.0, 0.3), seed=SEED,
                    progress=False)  # fmt: skip
    mixture = rb.resolve_kinds("mixture")[0][1]
    for c in t.cases:
        if c.requested == 0:
            assert c.drawn == ""
            continue
        rng = np.random.default_rng(rb.case_seed(SEED, c.sample, "mixture"))
        assert c.drawn == mixture(samples[c.sample].image, BOX, degree=0.3, rng=rng).kind
    split = t.by_drawn_kind()
    for drawn in {c.drawn for c in t.cases if c.drawn}:
        mine = [c for c in t.cases if c.drawn == drawn]
        label = f"mixture:{drawn}"
        assert split.get(label, 0.3, "failure").mean == pytest.approx(
            np.mean([c.failed for c in mine])
        )
        ok = [c.error for c in mine if not c.failed]
        if ok:
            assert split.get(label, 0.3, "error").mean == pytest.approx(np.mean(ok))
        assert split.get(label, 0.0, "failure").count == N
    t.cases_to_csv(tmp_path / "cases.csv")
    header = (tmp_path / "cases.csv").read_text().splitlines()[0].split(",")
    assert "drawn" in header and "failed" in header


# --- names: bbox, the deprecated module ------------------------------------------------------


def test_sample_bbox_and_the_old_box_name():
    image = np.zeros((8, 8), np.uint8)
    assert rb.Sample(image, bbox=(1, 2, 3, 4)).bbox == (1, 2, 3, 4)
    with pytest.warns(DeprecationWarning, match="bbox"):
        s = rb.Sample(image, box=(1, 2, 3, 4))
    assert s.bbox == (1, 2, 3, 4)
    with pytest.warns(DeprecationWarning, match="bbox"):
        assert s.box == (1, 2, 3, 4)
    with pytest.raises(TypeError, match="not both"):
        rb.Sample(image, (0, 0, 1, 1), box=(0, 0, 1, 1))
    assert rb.as_sample({"image": image, "bbox": (1, 1, 5, 5)}).bbox == (1, 1, 5, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert rb.as_sample({"image": image, "box": (1, 1, 5, 5)}).bbox == (1, 1, 5, 5)
    with pytest.raises(ValueError, match="not both"):
        rb.as_sample({"image": image, "box": (1, 1, 5, 5), "bbox": (1, 1, 5, 5)})


def test_the_names_deprecated_in_0_1_0_are_gone():
    import importlib

    for name in ("occluders.eval", "occluders.eval_cli", "occluders.eval_plots"):
        with pytest.raises(ImportError):
            importlib.import_module(name)


def test_tables_of_the_older_six_columns_still_read(tmp_path):
    path = tmp_path / "old.csv"
    path.write_text("kind,degree,metric,mean,std,count\nbars,0.5,error,2.5,1.0,4\n")
    row = rb.Table.from_csv(path).get("bars", 0.5)
    assert (row.mean, row.std, row.count) == (2.5, 1.0, 4) and math.isnan(row.sem)


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"workers": 0}, "workers"), ({"compression": 10}, "compression")]
)
def test_write_test_set_arguments(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        rb.write_test_set(tmp_path / "t", make_samples(1), "bars", 0.3, progress=False, **kwargs)
    assert not (tmp_path / "t").exists()
