"""The robustness toolkit: closed-form errors, the manifest, tables, plots and the CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from PIL import Image

import occluders as occ
from occluders import robustness as ev
from occluders.cli import main
from occluders.robustness import test_set as test_set_module
from occluders.robustness.plots import plot_degree_curves, plot_transfer_matrix

H = W = 32
BOX = (4, 6, 28, 26)  # 24 x 20 pixels
MISS = 5.0  # how far the toy predictor is off on an occluded keypoint
DEGREES = (0.0, 0.2, 0.5)
KINDS = ("circles", "rectangle", "bars")

# One keypoint at the centre of every pixel of the box: the fraction of occluded keypoints is
# then exactly the achieved degree.
_xs, _ys = np.meshgrid(np.arange(BOX[0], BOX[2]) + 0.5, np.arange(BOX[1], BOX[3]) + 0.5)
GRID = np.stack([_xs.ravel(), _ys.ravel()], axis=1)
N_KP = len(GRID)
BOX_AREA = (BOX[2] - BOX[0]) * (BOX[3] - BOX[1])


def make_samples(n=5, seed=7):
    rng = np.random.default_rng(seed)
    return [
        ev.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, GRID, GRID)
        for _ in range(n)
    ]


def toy_predict(images):
    """Right on a keypoint unless its pixel is black (black fill), then MISS pixels off in x."""
    out = []
    for im in images:
        rows = np.floor(GRID[:, 1]).astype(int)
        cols = np.floor(GRID[:, 0]).astype(int)
        hidden = (im[rows, cols] == 0).all(-1)
        out.append(GRID + np.stack([MISS * hidden, np.zeros(N_KP)], axis=1))
    return out


def toy_error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)


@pytest.fixture(scope="module")
def table():
    return ev.evaluate(
        toy_predict, make_samples(), toy_error, KINDS, DEGREES, change=True, seed=3,
        batch_size=4, progress=False,
    )  # fmt: skip


# --- evaluate: closed-form results ----------------------------------------------------------


def test_error_is_miss_times_achieved_degree(table):
    assert len(table.cases) == 5 * len(KINDS) * len(DEGREES)
    for c in table.cases:
        assert c.error == pytest.approx(MISS * c.degree, abs=1e-12)
        assert c.change == pytest.approx(MISS * c.degree, abs=1e-12)
        assert c.degree == pytest.approx(c.requested, abs=0.01 if c.requested else 0)
    for kind in KINDS:
        for d in DEGREES:
            deg = [c.degree for c in table.cases if c.kind == kind and c.requested == d]
            row = table.get(kind, d, "error")
            assert row.count == 5
            assert row.mean == pytest.approx(MISS * np.mean(deg), abs=1e-12)
            assert row.std == pytest.approx(MISS * np.std(deg), abs=1e-12)
            assert table.get(kind, d, "degree").mean == pytest.approx(np.mean(deg), abs=1e-12)


def test_keypoint_split_is_exact(table):
    for kind in KINDS:
        assert table.get(kind, 0.0, "error_visible").count == 5 * N_KP
        with pytest.raises(KeyError):
            table.get(kind, 0.0, "error_occluded")  # no occluded keypoints at degree 0
        for d in DEGREES[1:]:
            deg = [c.degree for c in table.cases if c.kind == kind and c.requested == d]
            hidden = round(sum(deg) * BOX_AREA)
            occluded = table.get(kind, d, "error_occluded")
            visible = table.get(kind, d, "error_visible")
            assert (occluded.mean, occluded.std, occluded.count) == (MISS, 0.0, hidden)
            assert (visible.mean, visible.std, visible.count) == (0.0, 0.0, 5 * N_KP - hidden)
            assert table.get(kind, d, "change_occluded").mean == MISS


def test_degree_zero_is_the_clean_prediction_under_every_kind(table):
    for kind in KINDS:
        assert table.get(kind, 0.0, "error").mean == 0.0
        assert table.get(kind, 0.0, "change").mean == 0.0


def test_table_structure(table):
    assert table.kinds == KINDS
    assert table.degrees == DEGREES
    assert table.metrics == (
        "degree", "failure", "failure_joint", "failure_joint_occluded", "failure_joint_visible",
        "error", "error_occluded", "error_visible", "change", "change_occluded", "change_visible",
    )  # fmt: skip
    # Every keypoint error of this model is finite: the joint failure rates are all 0.
    assert {r.mean for r in table.select(metric="failure_joint").rows} == {0.0}
    kinds_in_order = [r.kind for r in table]
    assert kinds_in_order == sorted(kinds_in_order, key=KINDS.index)
    text = table.format("error")
    assert text.splitlines()[0].split() == ["error", "0%", "20%", "50%"]
    assert len(text.splitlines()) == 1 + len(KINDS)


def test_results_do_not_depend_on_batch_size_or_progress(table):
    other = ev.evaluate(
        toy_predict, make_samples(), toy_error, KINDS, DEGREES, change=True, seed=3,
        batch_size=1, progress=True,
    )  # fmt: skip
    assert other.rows == table.rows
    assert other.cases == table.cases


def test_seed_changes_the_test_set(table):
    other = ev.evaluate(
        toy_predict, make_samples(), toy_error, KINDS, DEGREES, seed=4, progress=False
    )
    assert [c.seed for c in other.cases] != [c.seed for c in table.cases]
    # The seeds give other layouts: the same kind and target, other occluded pixels.
    sample = make_samples()[0]
    a, b = (
        next(c for c in t.cases if c.sample == 0 and c.kind == "circles" and c.requested == 0.5)
        for t in (table, other)
    )
    masks = [
        occ.make_occluder("circles")(sample.image, sample.bbox, degree=0.5,
                                     rng=np.random.default_rng(c.seed)).mask
        for c in (a, b)
    ]  # fmt: skip
    assert not np.array_equal(*masks)


def test_predict_sees_batches_and_boxes():
    calls = []

    def predict(images, boxes):
        calls.append((len(images), list(boxes)))
        return [np.zeros(1)] * len(images)

    samples = make_samples(3)
    ev.evaluate(
        predict, samples, lambda p, s: 0.0, ["circles"], (0.0, 0.3, 0.6), batch_size=4,
        with_boxes=True, progress=False,
    )  # fmt: skip
    assert [n for n, _ in calls] == [3, 4, 2]  # 3 clean, then 6 occluded in batches of 4
    assert all(b == BOX for _, boxes in calls for b in boxes)


def test_change_only_for_models_without_ground_truth():
    t = ev.evaluate(
        toy_predict, make_samples(2), None, ["bars"], (0.0, 0.4), change=True, progress=False
    )
    assert "error" not in t.metrics
    assert t.get("bars", 0.4, "change_occluded").mean == MISS
    assert all(math.isnan(c.error) for c in t.cases)


def test_scalar_errors_have_no_split():
    t = ev.evaluate(
        toy_predict, make_samples(2), lambda p, s: 1.5, ["circles"], (0.0, 0.5), progress=False
    )
    assert t.metrics == ("degree", "failure", "error")
    assert t.get("circles", 0.5).mean == 1.5


def test_nan_keypoint_errors_are_ignored():
    def error(p, s):
        e = toy_error(p, s)
        e[:10] = np.nan
        return e

    t = ev.evaluate(toy_predict, make_samples(2), error, ["circles"], (0.0,), progress=False)
    assert t.get("circles", 0.0, "error_visible").count == 2 * (N_KP - 10)


def test_samples_as_tuples_and_mappings():
    s = make_samples(1)[0]
    for item in [
        (s.image, s.bbox),
        {"image": s.image, "box": s.bbox},
        {"image": s.image, "bbox": s.bbox},
    ]:
        t = ev.evaluate(
            lambda ims: [0] * len(ims), [item], lambda p, smp: 2.0, "rectangle", 0.1, progress=False
        )
        assert t.get("rectangle", 0.1).mean == 2.0


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"error": None}, ValueError, "give an error function"),
        ({"kinds": ["nope"]}, ValueError, "unknown occluder kind"),
        ({"kinds": ["objects"]}, ValueError, "needs a segment bank"),
        ({"kinds": [occ.RandomOcclusion("circles")]}, TypeError, "RandomOcclusion"),
        ({"kinds": [occ.Circles(), "circles"]}, ValueError, "share the label"),
        ({"kinds": [3]}, TypeError, "kind name"),
        ({"degrees": [0.2, 1.5]}, ValueError, "degrees"),
        ({"degrees": []}, ValueError, "degrees"),
        ({"degrees": "0.5"}, TypeError, r"degrees must be a number in \[0, 1\] or an iterable"),
        ({"degrees": None}, TypeError, r"degrees must be a number in \[0, 1\]; got None"),
        ({"batch_size": 0}, ValueError, "batch_size"),
        ({"seed": -1}, TypeError, "seed"),
        ({"change": "yes"}, TypeError, "change"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    args = {"error": toy_error, "kinds": ["circles"], "degrees": DEGREES, "progress": False}
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        ev.evaluate(toy_predict, make_samples(1), **args)


def test_wrong_number_of_predictions():
    with pytest.raises(ValueError, match="returned 1 predictions for 2 images"):
        ev.evaluate(lambda ims: [0], make_samples(2), lambda p, s: 0.0, "bars", 0.0, progress=False)


def test_error_length_must_match_keypoints():
    with pytest.raises(ValueError, match="keypoints"):
        ev.evaluate(
            toy_predict, make_samples(1), lambda p, s: np.zeros(3), "bars", 0.0, progress=False
        )


def test_kinds_by_mapping_and_mixture():
    kinds = ev.resolve_kinds({"white circles": occ.Circles(fill="white"), "mix": "mixture"})
    assert [k for k, _ in kinds] == ["white circles", "mix"]
    assert isinstance(kinds[1][1], occ.Mixture)
    assert [k for k, _ in ev.resolve_kinds(None)] == list(ev.GEOMETRIC_KINDS)


def test_inputs_are_not_modified():
    samples = make_samples(2)
    before = [s.image.copy() for s in samples]
    ev.evaluate(toy_predict, samples, toy_error, KINDS, (0.5,), progress=False)
    assert all((s.image == b).all() for s, b in zip(samples, before, strict=True))


# --- the occluded test set and its manifest ------------------------------------------------


def test_on_the_fly_set_matches_evaluate_and_case_seed(table):
    samples = make_samples()
    pairs = list(ev.occluded_test_set(samples, KINDS, DEGREES, seed=3))
    assert len(pairs) == len(table.cases)
    by_key = {(c.kind, c.requested, c.sample): c for c in table.cases}
    for case, res in pairs:
        assert case.degree == res.degree == by_key[(case.kind, case.requested, case.sample)].degree
        assert case.seed == ev.case_seed(3, case.sample, case.kind)
        if case.requested:
            again = occ.make_occluder(case.kind)(
                samples[case.sample].image, BOX, degree=case.requested, rng=case.seed
            )
            assert (again.image == res.image).all()


def test_cases_do_not_depend_on_other_kinds_or_samples():
    samples = make_samples()
    a = {
        (c.kind, c.requested, c.sample): r.image
        for c, r in ev.occluded_test_set(samples, ["bars"], (0.4,))
    }
    b = {
        (c.kind, c.requested, c.sample): r.image
        for c, r in ev.occluded_test_set(
            samples + make_samples(2, 9), ["circles", "bars"], (0.2, 0.4)
        )
    }
    for key, image in a.items():
        assert (b[key] == image).all()


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_written_test_set_is_deterministic_and_complete(tmp_path):
    samples = make_samples(3)
    cases = ev.write_test_set(tmp_path / "a", samples, KINDS, DEGREES, seed=5, progress=False)
    ev.write_test_set(tmp_path / "b", samples, KINDS, DEGREES, seed=5, progress=False)
    rows_a = read_rows(tmp_path / "a" / ev.MANIFEST)
    assert tuple(rows_a[0]) == ev.MANIFEST_COLUMNS
    assert len(rows_a) == 1 + 3 * len(KINDS) * len(DEGREES) == 1 + len(cases)
    assert rows_a == read_rows(tmp_path / "b" / ev.MANIFEST)
    for entry in ev.read_manifest(tmp_path / "a"):
        other = tmp_path / "b" / entry.image.relative_to(tmp_path / "a")
        assert entry.image.read_bytes() == other.read_bytes()
        image = np.asarray(Image.open(entry.image))
        if entry.case.requested == 0:
            assert entry.mask is None
            assert (image == samples[entry.case.sample].image).all()
            continue
        mask = np.asarray(Image.open(entry.mask)) > 0
        assert entry.case.degree == occ.degree_of_occlusion(mask, entry.case.box)
        assert ((image == 0).all(-1) == mask).all()
    on_the_fly = [c for c, _ in ev.occluded_test_set(samples, KINDS, DEGREES, seed=5)]
    assert [e.case for e in ev.read_manifest(tmp_path / "a")] == on_the_fly
    info = json.loads((tmp_path / "a" / ev.TEST_SET_INFO).read_text())
    assert (
        info["seed"] == 5
        and info["degrees"] == list(DEGREES)
        and list(info["kinds"]) == list(KINDS)
    )


def test_interrupted_write_leaves_no_manifest(tmp_path, monkeypatch):
    samples = make_samples(2)
    ev.write_test_set(tmp_path, samples, ["bars"], (0.3,), progress=False)
    assert (tmp_path / ev.MANIFEST).exists()
    calls = []

    def failing(path, image, compression):
        calls.append(path)
        if len(calls) > 3:
            raise OSError("disk full")
        return real(path, image, compression)

    real = test_set_module.write_png
    monkeypatch.setattr(test_set_module, "write_png", failing)
    with pytest.raises(OSError, match="disk full"):
        ev.write_test_set(tmp_path, samples, ["bars", "circles"], (0.3,), progress=False)
    assert not (tmp_path / ev.MANIFEST).exists()
    with pytest.raises(FileNotFoundError):
        ev.read_manifest(tmp_path)
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]  # no temporary files left


def test_float_images_are_written_losslessly(tmp_path):
    rng = np.random.default_rng(0)
    sample = ev.Sample(rng.uniform(0.1, 1.0, (H, W)).astype(np.float32), BOX)
    ev.write_test_set(tmp_path, [sample], ["circles"], (0.0, 0.3), progress=False)
    entries = ev.read_manifest(tmp_path)
    assert all(e.image.suffix == ".npy" for e in entries)
    assert (np.load(entries[0].image) == sample.image).all()
    res = next(r for c, r in ev.occluded_test_set([sample], ["circles"], (0.3,)))
    assert (np.load(entries[1].image) == res.image).all()


# --- tables, plots, matrix ------------------------------------------------------------------


def test_table_csv_round_trip(table, tmp_path):
    table.to_csv(tmp_path / "t.csv")
    again = ev.Table.from_csv(tmp_path / "t.csv")
    assert again.rows == table.rows
    table.cases_to_csv(tmp_path / "c.csv")
    rows = read_rows(tmp_path / "c.csv")
    assert tuple(rows[0]) == ev.CASE_COLUMNS and len(rows) == 1 + len(table.cases)


def assert_png(path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] > 100 and im.size[1] > 100


def test_degree_curves_plot_and_csv(table, tmp_path):
    png, csv_path = plot_degree_curves({"model a": table, "model b": table}, tmp_path / "fig4.png")
    assert (png, csv_path) == (tmp_path / "fig4.png", tmp_path / "fig4.csv")
    assert_png(png)
    rows = read_rows(csv_path)
    assert rows[0] == [
        "model", "kind", "degree", "metric", "mean", "std", "count", "samples", "sem", "ci_low",
        "ci_high",
    ]  # fmt: skip
    body = rows[1:]
    assert len(body) == 2 * 2 * len(KINDS) * len(DEGREES)  # error and failure, two models
    assert {r[3] for r in body} == {"error", "failure"}
    for _model, kind, degree, metric, mean, std, count, samples, sem, lo, hi in body:
        row = table.get(kind, float(degree), metric)
        assert (float(mean), float(std), int(count), int(samples)) == (
            row.mean, row.std, row.count, row.samples
        )  # fmt: skip
        assert (float(sem), float(lo), float(hi)) == (row.sem, row.ci_low, row.ci_high)
    assert {r[0] for r in body} == {"model a", "model b"}


def test_degree_curves_single_table_and_split_metric(table, tmp_path):
    _, csv_path = plot_degree_curves(table, tmp_path / "occ.png", "error_occluded", failure=False)
    assert_png(tmp_path / "occ.png")
    assert len(read_rows(csv_path)) == 1 + len(KINDS) * (len(DEGREES) - 1)  # none at degree 0


def test_plot_errors(table, tmp_path):
    with pytest.raises(ValueError, match=r"\.png"):
        plot_degree_curves(table, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="no rows"):
        plot_degree_curves(table, tmp_path / "x.png", "nonsense")
    assert not list(tmp_path.iterdir())


def test_transfer_matrix_and_plot(table, tmp_path):
    half = ev.Table(
        tuple(ev.Row(r.kind, r.degree, r.metric, r.mean / 2, r.std, r.count) for r in table)
    )
    m = ev.transfer_matrix({"none": table, "circles": half})
    assert m.train == ("none", "circles") and m.test == KINDS
    assert m.degrees == DEGREES[1:]
    for j, kind in enumerate(KINDS):
        rows = [table.get(kind, d) for d in DEGREES[1:]]
        expected = sum(r.mean * r.count for r in rows) / sum(r.count for r in rows)
        assert m.values[0, j] == pytest.approx(expected)
        assert m.values[1, j] == pytest.approx(expected / 2)
        assert m.counts[0, j] == 5 * (len(DEGREES) - 1)
    png, csv_path = plot_transfer_matrix(m, tmp_path / "fig5.png")
    assert_png(png)
    rows = read_rows(csv_path)
    assert rows[0] == ["train", "test", "metric", "mean", "count"]
    assert len(rows) == 1 + 2 * len(KINDS)
    assert float(rows[1 + len(KINDS)][3]) == pytest.approx(m.values[1, 0])
    at_half = ev.transfer_matrix({"none": table}, degrees=[0.5])
    assert at_half.values[0, 0] == table.get(KINDS[0], 0.5).mean


# --- the command line -----------------------------------------------------------------------


PREDICTOR = """
import numpy as np

def predict(images):
    # keypoints are the box corners; right unless the pixel is black
    out = []
    for im in images:
        kp = np.array([[4.5, 6.5], [27.5, 25.5]])
        hit = [(im[int(y), int(x)] == 0).all() for x, y in kp]
        out.append(kp + np.array([[5.0 * h, 0.0] for h in hit]))
    return out
"""


@pytest.fixture
def dataset(tmp_path):
    rng = np.random.default_rng(1)
    items = []
    for i in range(3):
        Image.fromarray(rng.integers(1, 256, (H, W, 3), dtype=np.uint8)).save(tmp_path / f"{i}.png")
        items.append(
            {"image": f"{i}.png", "box": list(BOX), "keypoints": [[4.5, 6.5], [27.5, 25.5, 2]]}
        )
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(PREDICTOR)
    return tmp_path


def test_cli_evaluates_a_python_predictor(dataset, capsys):
    out = dataset / "out"
    rc = main([
        "robustness", str(dataset / "data.json"), "--predict", f"{dataset / 'model.py'}:predict",
        "--kinds", "circles", "bars", "--degrees", "0", "0.4", "--out", str(out), "--change",
        "--write-test-set",
    ])  # fmt: skip
    assert rc == 0
    table = ev.Table.from_csv(out / "table.csv")
    assert table.kinds == ("circles", "bars") and table.degrees == (0.0, 0.4)
    assert table.get("circles", 0.0).mean == 0.0
    assert table.get("bars", 0.4, "error_occluded").mean == 5.0
    assert_png(out / "error.png")
    assert_png(out / "change.png")
    assert len(read_rows(out / "error.csv")) == 1 + 2 * 2 * 2  # error and failure rows
    assert len(read_rows(out / "cases.csv")) == 1 + 3 * 2 * 2
    assert len(ev.read_manifest(out / "test_set")) == 3 * 2 * 2
    assert "error" in capsys.readouterr().out


def test_cli_without_predictor_writes_the_test_set(dataset):
    out = dataset / "out"
    assert main(["robustness", str(dataset / "data.json"), "--out", str(out), "--quiet"]) == 0
    entries = ev.read_manifest(out / "test_set")
    assert len(entries) == 3 * len(ev.GEOMETRIC_KINDS) * len(ev.DEFAULT_DEGREES)
    assert not (out / "table.csv").exists()


def test_cli_imports_a_module_from_the_working_directory(dataset, monkeypatch):
    monkeypatch.chdir(dataset)
    rc = main(["robustness", "data.json", "--predict", "model", "--kinds", "bars", "--degrees",
               "0.5", "--out", "out", "--quiet", "--no-plot"])  # fmt: skip
    assert rc == 0
    assert ev.Table.from_csv(dataset / "out" / "table.csv").get("bars", 0.5).count == 3


def test_cli_unlabelled_keypoints_and_change_only(dataset):
    data = json.loads((dataset / "data.json").read_text())
    for item in data["samples"]:
        item["keypoints"] = [None, [27.5, 25.5, 0]]  # both unlabelled
    (dataset / "unlabelled.json").write_text(json.dumps(data))
    out = dataset / "out"
    rc = main([
        "robustness", str(dataset / "unlabelled.json"), "--predict", str(dataset / "model.py"),
        "--error", "none", "--kinds", "rectangle", "--degrees", "0", "0.5", "--out", str(out),
        "--quiet", "--no-plot",
    ])  # fmt: skip
    assert rc == 0
    table = ev.Table.from_csv(out / "table.csv")
    assert "error" not in table.metrics and "change" in table.metrics
    assert "change_occluded" not in table.metrics  # unlabelled keypoints are never occluded
    assert not (out / "change.png").exists()


@pytest.mark.parametrize(
    ("args", "message", "status"),
    [
        (["--predict", "no_such_module_xyz:f"], "cannot import", 2),
        (["--predict", "json:no_such_function"], "no callable", 2),
        # The model raised: its traceback and exit status 3.
        (["--error", "keypoints", "--predict", "json:dumps"], "JSON serializable", 3),
    ],
)
def test_cli_errors(dataset, capsys, args, message, status):
    out = str(dataset / "out")
    rc = main(
        ["robustness", str(dataset / "data.json"), "--out", out, "--quiet", "--no-plot", *args]
    )
    assert rc == status
    assert message in capsys.readouterr().err


def test_cli_bad_dataset(tmp_path, capsys):
    (tmp_path / "d.json").write_text(json.dumps([{"image": "missing.png"}]))
    assert main(["robustness", str(tmp_path / "d.json"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read image" in capsys.readouterr().err
    (tmp_path / "d.json").write_text(json.dumps([{"img": "x.png"}]))
    assert main(["robustness", str(tmp_path / "d.json"), "--out", str(tmp_path / "o")]) == 2
    assert "'image'" in capsys.readouterr().err
