"""Occlusion sensitivity maps: each expected map is computed here from the pixels the test
models look at and the documented placement of the occluder (centre at the box-normalised
cell centre, side ``size * sqrt(box area)`` rounded, left/top edge rounded half up)."""

from __future__ import annotations

import csv
import json
import math
import sys

import numpy as np
import pytest

from occluders import robustness as rb
from occluders.bank import split_bank
from occluders.cli import robustness as cli_robustness

H = W = 48
BOX = (6, 4, 42, 44)  # 36 x 40 pixels
SIZE = 0.25  # side 0.25 * sqrt(36 * 40) = 9.5 -> 9 pixels
GRID = 8
PATCH = (14, 12, 20, 18)  # x0, y0, x1, y1: the only pixels the region model looks at
KP = np.array([[16.5, 14.5], [33.5, 36.5]])  # two keypoints far apart


def images(n, seed=0, shape=(H, W, 3)):
    """Random images without a black pixel, so black means "under the occluder"."""
    rng = np.random.default_rng(seed)
    return [rng.integers(1, 256, shape, dtype=np.uint8) for _ in range(n)]


def make_samples(n=3, seed=0):
    return [rb.Sample(im, BOX, KP, KP) for im in images(n, seed)]


def black(im):
    return (im == 0).all(-1)


def region_error(prediction, sample):
    """The prediction is the black fraction of PATCH (the model only reports it)."""
    return float(prediction)


def predict_region(images):
    x0, y0, x1, y1 = PATCH
    return [black(im)[y0:y1, x0:x1].mean() for im in images]


def predict_keypoints(images):
    """Finds each keypoint unless its pixel is black; then it is 10 px off."""
    out = []
    for im in images:
        p = KP.copy()
        p[black(im)[KP[:, 1].astype(int), KP[:, 0].astype(int)], 0] += 10.0
        out.append(p)
    return out


def square(box, size, u, v, shape=(H, W)):
    """The documented square at box-normalised (u, v), clipped to the image."""
    x0, y0, x1, y1 = box
    side = max(1, math.floor(size * math.sqrt((x1 - x0) * (y1 - y0)) + 0.5))
    cx, cy = x0 + u * (x1 - x0), y0 + v * (y1 - y0)
    left, top = math.floor(cx - side / 2 + 0.5), math.floor(cy - side / 2 + 0.5)
    return max(left, 0), max(top, 0), min(left + side, shape[1]), min(top + side, shape[0])


def overlap(a, b):
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0) * max(h, 0)


def centres(n):
    return (np.arange(n) + 0.5) / n


def expected_squares(box=BOX, size=SIZE, grid=GRID):
    """(n, n) array of the squares, as (x0, y0, x1, y1) tuples."""
    c = centres(grid)
    return [[square(box, size, u, v) for u in c] for v in c]


def covers(sq, point):
    x, y = int(point[0]), int(point[1])
    return sq[0] <= x < sq[2] and sq[1] <= y < sq[3]


def run(predict, samples, error=rb.keypoint_error, **kwargs):
    args = {"size": SIZE, "grid": GRID, "batch_size": 7, "progress": False}
    args.update(kwargs)
    return rb.sensitivity(predict, samples, error, **args)


# --- The map is where the model looks ---------------------------------------------------------


def test_the_map_is_the_covered_fraction_of_the_region_the_model_looks_at():
    samples = make_samples()
    smap = run(predict_region, samples, region_error)
    area = (PATCH[2] - PATCH[0]) * (PATCH[3] - PATCH[1])
    squares = expected_squares()
    want = np.array([[overlap(sq, PATCH) / area for sq in row] for row in squares])
    np.testing.assert_allclose(smap.error, want)
    assert smap.clean_error == 0.0 and smap.clean_failure == 0.0
    np.testing.assert_allclose(smap.increase, want)  # the increase over a clean error of 0
    assert want.max() > 0.5 and (want == 0).mean() > 0.5  # a peak, and nothing elsewhere
    y, x, peak = smap.peak()
    r, c = np.unravel_index(want.argmax(), want.shape)
    assert (y, x, peak) == (smap.y[r], smap.x[c], want.max())
    assert (smap.count == len(samples)).all() and (smap.failure == 0).all()
    box_area = (BOX[2] - BOX[0]) * (BOX[3] - BOX[1])
    degree = np.array([[overlap(sq, BOX) / box_area for sq in row] for row in squares])
    np.testing.assert_allclose(smap.degree, degree)
    np.testing.assert_allclose(smap.x, centres(GRID))
    assert smap.joint_error is None and smap.joints == 0 and smap.shape == (GRID, GRID)


def test_per_joint_maps_peak_at_their_keypoint():
    smap = run(predict_keypoints, make_samples())
    assert smap.joints == 2 and smap.joint_error.shape == (GRID, GRID, 2)
    squares = expected_squares()
    for k in range(2):
        hit = np.array([[covers(sq, KP[k]) for sq in row] for row in squares])
        assert hit.any() and not hit.all()
        np.testing.assert_allclose(smap.joint_error[..., k], np.where(hit, 10.0, 0.0))
        y, x, _ = smap.peak(joint=k)
        r, c = list(smap.y).index(y), list(smap.x).index(x)
        assert hit[r, c]
        # The keypoint's own cells: the overall error is this joint's share of the mean.
        np.testing.assert_allclose(smap.error[hit], 10.0 / 2)
    np.testing.assert_array_equal(smap.clean_joint_error, [0.0, 0.0])
    assert smap.values("increase", joint=1).shape == (GRID, GRID)


def test_a_disc_covers_the_keypoints_within_its_radius():
    smap = run(predict_keypoints, make_samples(), kind="disc")
    side = SIZE * math.sqrt((BOX[2] - BOX[0]) * (BOX[3] - BOX[1]))
    radius = side / math.sqrt(math.pi)  # the area of the square
    c = centres(GRID)
    for k in range(2):
        for r, v in enumerate(c):
            for col, u in enumerate(c):
                cx, cy = BOX[0] + u * (BOX[2] - BOX[0]), BOX[1] + v * (BOX[3] - BOX[1])
                d = math.hypot(int(KP[k, 0]) + 0.5 - cx, int(KP[k, 1]) + 0.5 - cy)
                if d < radius - 1:
                    assert smap.joint_error[r, col, k] == 10.0
                elif d > radius + 1:
                    assert smap.joint_error[r, col, k] == 0.0
    # Inside the box a disc covers its nominal area (rasterised: a little more).
    np.testing.assert_allclose(smap.degree[2:-2, 2:-2], SIZE**2, rtol=0.2)


# --- Failures --------------------------------------------------------------------------------

HEAD = (24, 8)  # x, y of the pixel a detector needs to see


def predict_or_none(images):
    out = predict_keypoints(images)
    return [None if black(im)[HEAD[1], HEAD[0]] else p for im, p in zip(images, out, strict=True)]


def head_cells():
    return np.array([[covers(sq, HEAD) for sq in row] for row in expected_squares()])


def test_the_failure_map_is_one_where_the_detector_is_blinded():
    smap = run(predict_or_none, make_samples())
    hit = head_cells()
    assert hit.any() and not hit.all()
    np.testing.assert_array_equal(smap.failure, hit.astype(float))
    assert np.isnan(smap.error[hit]).all() and (smap.count[hit] == 0).all()
    np.testing.assert_array_equal(smap.joint_failure[hit], 1.0)
    assert any("predictions failed" in n for n in smap.notes), smap.notes


def test_penalty_is_the_error_where_it_fails():
    smap = run(predict_or_none, make_samples(), on_failure="penalty", failure_error=50.0)
    hit = head_cells()
    np.testing.assert_array_equal(smap.error[hit], 50.0)
    np.testing.assert_array_equal(smap.joint_error[hit], 50.0)
    assert (smap.failure[hit] == 1).all() and (smap.failure[~hit] == 0).all()
    assert (smap.count == 3).all()


def test_raise_names_the_sample_and_position():
    with pytest.raises(rb.PredictionFailed, match=r"sample 0 \(the square centred at x="):
        run(predict_or_none, make_samples(), on_failure="raise")


def test_inf_for_a_covered_keypoint_is_a_joint_failure():
    def predict_inf(images):
        return [np.where(p != KP, np.inf, p) for p in predict_keypoints(images)]

    smap = run(predict_inf, make_samples())
    for k in range(2):
        hit = np.array([[covers(sq, KP[k]) for sq in row] for row in expected_squares()])
        np.testing.assert_array_equal(smap.joint_failure[..., k], hit.astype(float))
        assert (smap.joint_count[hit, k] == 0).all()
    assert (smap.failure == 0).all() and np.nanmax(smap.error) == 0.0
    assert any("not finite" in n for n in smap.notes), smap.notes


def test_a_model_that_always_fails():
    smap = run(lambda images: [None] * len(images), make_samples(2))
    assert (smap.failure == 1).all() and smap.clean_failure == 1.0
    assert np.isnan(smap.error).all() and math.isnan(smap.clean_error)
    assert smap.notes[0].startswith("warning: every prediction failed")


# --- Boxes of any size add up on the box-normalised grid --------------------------------------

RELATIVE = (0.5, 0.25, 0.75, 0.5)  # the region the boxed model looks at, in box coordinates


def predict_relative(images, boxes):
    out = []
    for im, (x0, y0, x1, y1) in zip(images, boxes, strict=True):
        w, h = x1 - x0, y1 - y0
        a, b, c, d = RELATIVE
        rows = slice(y0 + round(b * h), y0 + round(d * h))
        out.append(black(im)[rows, x0 + round(a * w) : x0 + round(c * w)].mean())
    return out


def test_boxes_of_different_sizes_add_up_cell_by_cell():
    small = rb.Sample(images(1, 3, (32, 32, 3))[0], (4, 4, 28, 28))
    large = rb.Sample(images(1, 4, (64, 80, 3))[0], (8, 6, 72, 54))
    kwargs = {"size": 0.2, "grid": 10, "with_boxes": True}
    maps = [run(predict_relative, [s], region_error, **kwargs) for s in (small, large)]
    peaks = [np.unravel_index(np.argmax(m.error), m.shape) for m in maps]
    assert peaks[0] == peaks[1]
    both = run(predict_relative, [small, large], region_error, **kwargs)
    np.testing.assert_allclose(both.error, (maps[0].error + maps[1].error) / 2)
    assert (both.count == 2).all()
    assert maps[0].error.max() > 0.3 and maps[1].error.max() > 0.3


# --- Reproducible, counted, and safe for in-place models ---------------------------------------


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    from bankgen import write_bank

    path = tmp_path_factory.mktemp("sens") / "bank"
    write_bank(path, sizes=[(12, 9), (7, 15), (20, 20), (9, 11), (14, 6)])
    split_bank(path, test_fraction=1.0)
    return path


def predict_red(images):
    """The fraction of box pixels whose red channel is 0 (the bank's segments are (0, k, 255))."""
    x0, y0, x1, y1 = BOX
    return [(im[y0:y1, x0:x1, 0] == 0).mean() for im in images]


def test_objects_are_reproducible_and_anchored_at_the_cell_centre(bank):
    samples = make_samples(2)
    first = run(predict_red, samples, region_error, kind="objects", bank=bank, seed=3)
    again = run(predict_red, samples, region_error, kind="objects", bank=str(bank), seed=3)
    np.testing.assert_array_equal(first.error, again.error)
    np.testing.assert_array_equal(first.degree, again.degree)
    assert first.error.max() > 0
    others = [run(predict_red, samples, region_error, kind="objects", bank=bank, seed=s).degree
              for s in (4, 5)]  # fmt: skip
    assert any(not np.array_equal(first.degree, o) for o in others)
    # Each segment's anchor (the centre of the bank's elliptic segments) is the cell centre.
    checked = 0
    for r, c, res in rb.sliding_occlusions(samples[0], 0, kind="objects", bank=bank, size=SIZE,
                                           grid=GRID, seed=3):  # fmt: skip
        if not (2 <= r < GRID - 2 and 2 <= c < GRID - 2):
            continue
        ys, xs = np.nonzero(res.mask)
        u, v = centres(GRID)[c], centres(GRID)[r]
        cx, cy = BOX[0] + u * (BOX[2] - BOX[0]), BOX[1] + v * (BOX[3] - BOX[1])
        assert abs(xs.mean() + 0.5 - cx) < 1.5 and abs(ys.mean() + 0.5 - cy) < 1.5
        checked += 1
    assert checked == (GRID - 4) ** 2


def test_noise_fill_is_reproducible():
    samples = make_samples(2)
    a = [res.image for _, _, res in rb.sliding_occlusions(samples[1], 1, fill="noise", grid=3)]
    b = [res.image for _, _, res in rb.sliding_occlusions(samples[1], 1, fill="noise", grid=3)]
    c = [res.image for _, _, res in rb.sliding_occlusions(samples[1], 1, fill="noise", grid=3,
                                                          seed=1)]  # fmt: skip
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize("batch_size", [1, 7, 200])
def test_the_cost_is_the_images_predict_receives(batch_size):
    samples = make_samples(3)
    seen = []

    def spy(images):
        assert len(images) <= batch_size
        seen.extend(im.copy() for im in images)
        return predict_keypoints(images)

    smap = run(spy, samples, batch_size=batch_size, stride=0.3, grid=None)
    cost = rb.sensitivity_cost(samples, size=SIZE, stride=0.3)
    assert cost == rb.sensitivity_cost(3, size=SIZE, stride=0.3)
    assert (cost.rows, cost.cols, cost.positions) == (4, 4, 16) == (*smap.shape, 16)
    assert len(seen) == cost.predictions == 16 * 3 + 3
    assert str(cost) == "51 predictions (16 positions x 3 samples + 3 clean)"
    # The clean images first, then each sample's positions, as sliding_occlusions makes them.
    for s, im in zip(samples, seen[:3], strict=True):
        np.testing.assert_array_equal(im, s.image)
    occluded = [res.image for i, s in enumerate(samples)
                for _, _, res in rb.sliding_occlusions(s, i, size=SIZE, stride=0.3)]  # fmt: skip
    for got, want in zip(seen[3:], occluded, strict=True):
        np.testing.assert_array_equal(got, want)


def test_the_progress_bar_states_the_cost(capsys):
    run(predict_keypoints, make_samples(2), grid=3, progress=True)
    assert "20 predictions (9 positions x 2 samples + 2 clean)" in capsys.readouterr().err


def test_predict_may_edit_its_input_in_place():
    samples = make_samples(2)
    before = [s.image.copy() for s in samples]

    def in_place(images):
        out = predict_keypoints(images)
        for im in images:
            im[...] = 0  # "normalisation" in place
        return out

    edited = run(in_place, samples)
    for s, b in zip(samples, before, strict=True):
        np.testing.assert_array_equal(s.image, b)
    clean = run(predict_keypoints, samples)
    np.testing.assert_array_equal(edited.error, clean.error)
    assert clean.error.max() > 0


def test_normalize_divides_the_error():
    samples = make_samples(1)
    px = run(predict_keypoints, samples)
    heights = run(predict_keypoints, samples, normalize="height")
    np.testing.assert_allclose(heights.error, px.error / (BOX[3] - BOX[1]))


# --- Files -----------------------------------------------------------------------------------


def test_csv_and_npz_hold_the_map(tmp_path):
    smap = run(predict_or_none, make_samples(2))
    assert smap.to_csv(tmp_path / "m.csv") == tmp_path / "m.csv"
    with open(tmp_path / "m.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["y", "x", "joint", "mean", "count", "failure", "clean", "degree"]
    assert len(rows) == GRID * GRID * 3  # overall and two joints per cell
    overall = [r for r in rows if r["joint"] == "all"]
    got = np.array([float(r["failure"]) for r in overall]).reshape(GRID, GRID)
    np.testing.assert_array_equal(got, smap.failure)
    joint1 = [r for r in rows if r["joint"] == "1"]
    np.testing.assert_array_equal(
        np.array([float(r["mean"]) for r in joint1]).reshape(GRID, GRID), smap.joint_error[..., 1]
    )
    smap.to_npz(tmp_path / "m.npz")
    back = rb.SensitivityMap.from_npz(tmp_path / "m.npz")
    for name in ("error", "count", "failure", "degree", "joint_error", "joint_failure", "x"):
        np.testing.assert_array_equal(getattr(back, name), getattr(smap, name))
    assert (back.kind, back.size, back.notes, back.samples) == (
        smap.kind, smap.size, smap.notes, 2)  # fmt: skip
    assert not smap.error.flags.writeable
    assert not list(tmp_path.glob(".*"))  # no temporary files left


def test_plots_write_png_and_csv(tmp_path):
    pytest.importorskip("matplotlib")
    samples = make_samples(2)
    smap = run(predict_keypoints, samples)
    png, data = rb.plot_sensitivity(smap, tmp_path / "map.png", samples[0].image, BOX, unit="px")
    assert png.stat().st_size > 1000 and data == tmp_path / "map.csv"
    with open(data, newline="") as f:
        rows = list(csv.DictReader(f))
    np.testing.assert_allclose(
        np.array([float(r["increase"]) for r in rows]).reshape(GRID, GRID), smap.increase
    )
    png, data = rb.plot_sensitivity_joints(smap, tmp_path / "joints.png", ["head", "foot"])
    with open(data, newline="") as f:
        assert {r["joint"] for r in csv.DictReader(f)} == {"head", "foot"}
    rb.plot_sensitivity(smap, tmp_path / "alone.png", joint=1, value="failure")
    with pytest.raises(ValueError, match="names has 1 names"):
        rb.plot_sensitivity_joints(smap, tmp_path / "j.png", ["head"])
    with pytest.raises(ValueError, match=r"\.png"):
        rb.plot_sensitivity(smap, tmp_path / "map.jpg")


def test_plots_without_matplotlib_raise_missing_matplotlib(tmp_path, monkeypatch):
    from occluders.robustness.plots import MissingMatplotlib

    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import fails
    smap = run(predict_keypoints, make_samples(1), grid=2)
    with pytest.raises(MissingMatplotlib):
        rb.plot_sensitivity(smap, tmp_path / "map.png")
    assert not list(tmp_path.iterdir())


# --- Bad arguments ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"size": 0}, ValueError, r"size must be in \(0, 1\]"),
        ({"size": 1.5}, ValueError, r"size must be in \(0, 1\]"),
        ({"size": math.nan}, ValueError, "size"),
        ({"size": "big"}, TypeError, "size must be a number"),
        ({"stride": 0, "grid": None}, ValueError, r"stride must be in \(0, 1\]"),
        ({"stride": -0.1, "grid": None}, ValueError, "stride"),
        ({"stride": 0.1}, ValueError, "stride or grid, not both"),
        ({"grid": 0}, ValueError, "grid must be a positive int"),
        ({"grid": (2, 3, 4)}, TypeError, "grid must be"),
        ({"kind": "circles"}, ValueError, "kind must be one of square, disc, objects"),
        ({"kind": "objects"}, ValueError, "needs bank="),
        ({"bank": "somewhere"}, ValueError, "bank applies only to kind='objects'"),
        ({"on_failure": "ignore"}, ValueError, "on_failure must be one of"),
        ({"on_failure": "penalty"}, TypeError, "needs failure_error="),
        ({"failure_error": 5.0}, ValueError, "failure_error applies only"),
        ({"batch_size": 0}, ValueError, "batch_size"),
        ({"seed": -1}, TypeError, "seed"),
        ({"fill": "purple"}, ValueError, "fill must be one of"),
        ({"fill": 300}, ValueError, r"fill values must lie in \[0, 255\]"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, exc, match):
    calls = []

    def predict(images):
        calls.append(1)
        return predict_keypoints(images)

    with pytest.raises(exc, match=match):
        run(predict, make_samples(1), **kwargs)
    assert not calls  # refused before the first prediction


def test_bad_callables_and_samples():
    with pytest.raises(TypeError, match="predict must be callable"):
        rb.sensitivity(None, make_samples(1), rb.keypoint_error)
    with pytest.raises(TypeError, match="error must be callable"):
        rb.sensitivity(predict_keypoints, make_samples(1), "keypoints")
    with pytest.raises(ValueError, match="samples must not be empty"):
        rb.sensitivity(predict_keypoints, [], rb.keypoint_error)
    with pytest.raises(ValueError, match="predict returned 1 predictions for 3 images"):
        run(lambda images: [KP], make_samples(3), batch_size=3)


def test_sliding_occlusions_and_the_cost_check_their_arguments_at_once():
    with pytest.raises(ValueError, match="size must be in"):
        rb.sliding_occlusions(make_samples(1)[0], size=2)  # not only once iterated
    with pytest.raises(TypeError, match="index must be a non-negative int"):
        rb.sliding_occlusions(make_samples(1)[0], -1)
    with pytest.raises(TypeError, match="samples must be a sequence or a non-negative count"):
        rb.sensitivity_cost(-1)
    with pytest.raises(ValueError, match="stride must be in"):
        rb.sensitivity_cost(3, stride=2)


def test_an_objects_bank_without_a_test_split(tmp_path):
    from bankgen import write_bank

    write_bank(tmp_path / "bank")
    with pytest.raises(ValueError, match="no train/test split"):
        run(predict_keypoints, make_samples(1), kind="objects", bank=tmp_path / "bank")


# --- The command line ------------------------------------------------------------------------

MODEL = f"""
import numpy as np

KP = np.array({KP.tolist()})


def predict(images):
    out = []
    for im in images:
        p = KP.copy()
        p[(im[KP[:, 1].astype(int), KP[:, 0].astype(int)] == 0).all(-1), 0] += 10.0
        out.append(p)
    return out


def never(images):
    return [None] * len(images)


def called(images):
    raise AssertionError("predict must not be called")


def broken(images):
    return {{}}["no such key"]
"""


@pytest.fixture
def dataset(tmp_path):
    from PIL import Image

    items = []
    for i, im in enumerate(images(3, 7)):
        Image.fromarray(im).save(tmp_path / f"{i}.png")
        items.append({"image": f"{i}.png", "bbox": list(BOX), "keypoints": KP.tolist()})
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(MODEL)
    return tmp_path


def cli(dataset, *args, model="predict", out=None):
    from occluders.cli import main

    out = dataset / "out" if out is None else out
    return main(["sensitivity", str(dataset / "data.json"), "--predict",
                 f"{dataset / 'model.py'}:{model}", "--out", str(out), "--grid", "4",
                 "--size", str(SIZE), *args])  # fmt: skip


def test_cli_prints_the_cost_first_and_writes_the_map(dataset, capsys):
    pytest.importorskip("matplotlib")
    assert cli(dataset) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "51 predictions (16 positions x 3 samples + 3 clean)"
    assert any(line.startswith("largest error increase: +") for line in out), out
    names = sorted(p.name for p in (dataset / "out").iterdir())
    assert names == ["robustness.json", "sensitivity.csv", "sensitivity.npz", "sensitivity.png",
                     "sensitivity_joints.csv", "sensitivity_joints.png",
                     "sensitivity_plot.csv"]  # fmt: skip
    marker = json.loads((dataset / "out" / "robustness.json").read_text())
    assert marker["command"] == "sensitivity" and marker["files"] == names[1:]
    smap = rb.SensitivityMap.from_npz(dataset / "out" / "sensitivity.npz")
    samples = cli_robustness.load_dataset(dataset / "data.json")
    want = run(predict_keypoints, samples, grid=4)
    np.testing.assert_array_equal(smap.joint_error, want.joint_error)
    assert cli(dataset, "--quiet", "--no-plot") == 0  # its own results: replaced
    assert sorted(p.name for p in (dataset / "out").iterdir()) == [
        "robustness.json", "sensitivity.csv", "sensitivity.npz"]  # fmt: skip
    assert capsys.readouterr().out == ""


def test_cli_without_matplotlib_a_warning_and_exit_zero(dataset, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import fails
    assert cli(dataset) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if "matplotlib" in line]
    assert len(warnings) == 1 and warnings[0].startswith("occluders: warning:")
    assert (dataset / "out" / "sensitivity.csv").exists()
    assert not (dataset / "out" / "sensitivity.png").exists()


def test_cli_every_prediction_failing_exits_one(dataset, capsys):
    assert cli(dataset, "--no-plot", model="never") == 1
    captured = capsys.readouterr()
    assert "every prediction failed" in captured.err
    assert (dataset / "out" / "sensitivity.csv").exists()


@pytest.mark.parametrize("target", ["file", "/dev/null", "under-file", "user-dir"])
def test_cli_a_bad_out_is_refused_before_any_prediction(dataset, capsys, target):
    (dataset / "file").write_text("x")
    (dataset / "mine").mkdir()
    (dataset / "mine" / "notes.txt").write_text("my notes")
    out = {"file": dataset / "file", "under-file": dataset / "file" / "out",
           "user-dir": dataset / "mine"}.get(target, target)  # fmt: skip
    assert cli(dataset, model="called", out=out) == 2  # "called" raises if called
    captured = capsys.readouterr()
    assert captured.err.startswith("occluders: error: ") and "--out" in captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert (dataset / "file").read_text() == "x"
    assert (dataset / "mine" / "notes.txt").read_text() == "my notes"


@pytest.mark.parametrize(
    ("args", "model", "status", "message"),
    [
        ([], "broken", 3, "your predict ("),
        (["--error", "no_such_module_xyz:error"], "predict", 2, "cannot import"),
        (["--kind", "objects"], "called", 2, "--kind objects needs --bank"),
        (["--on-failure", "penalty"], "called", 2, "--failure-error"),
        (["--stride", "0.2"], "called", 2, "--stride or --grid"),
    ],
)
def test_cli_exit_statuses(dataset, capsys, args, model, status, message):
    assert cli(dataset, "--no-plot", *args, model=model) == status
    err = capsys.readouterr().err
    assert message in err.strip().splitlines()[-1], err
    assert not (dataset / "out").exists()


def test_cli_objects_from_a_bank(dataset, bank, capsys):
    assert cli(dataset, "--no-plot", "--kind", "objects", "--bank", str(bank)) == 0
    smap = rb.SensitivityMap.from_npz(dataset / "out" / "sensitivity.npz")
    assert smap.kind == "objects" and smap.degree.max() > 0
    assert cli(dataset, "--no-plot", "--kind", "objects", "--bank", str(dataset)) == 2
    captured = capsys.readouterr()
    assert "bank.json" in captured.err  # not a bank: refused before the cost line
    assert captured.out.count(" predictions (") == 1


@pytest.mark.parametrize(("tty", "args", "shown"), [(True, [], True), (True, ["--no-progress"],
                         False), (False, [], False)])  # fmt: skip
def test_cli_shows_a_bar_on_a_terminal_only(dataset, monkeypatch, capsys, tty, args, shown):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    assert cli(dataset, "--no-plot", *args) == 0
    assert ("sensitivity: 51 predictions" in capsys.readouterr().err) is shown


@pytest.mark.parametrize("size", ["0", "1.5", "x"])
def test_cli_size_outside_zero_one_is_an_argument_error(dataset, capsys, size):
    with pytest.raises(SystemExit) as e:
        cli(dataset, "--size", size, model="called")
    assert e.value.code == 2
    assert "--size must be a number in (0, 1]" in capsys.readouterr().err
