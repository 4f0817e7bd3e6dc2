"""The robustness toolkit under hostile but realistic use: non-finite errors, models that edit
their input, odd image files, output directories that hold a user's files, user code that
raises, and bad samples. Each answer is computed from the pixels the test renders itself."""

from __future__ import annotations

import json

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb
from occluders.cli import robustness as cli_robustness

H = W = 32
BOX = (4, 6, 28, 26)
KP = np.array([[6.5, 8.5], [12.5, 14.5], [20.5, 18.5], [25.5, 23.5]])
KINDS = ("circles", "bars")
DEGREES = (0.0, 0.3, 0.6)
SEED = 7  # a seed whose cases hide some and all of the keypoints (both are tested)


def make_samples(n=8, seed=11):
    rng = np.random.default_rng(seed)
    return [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, KP, KP) for _ in range(n)
    ]


def hidden(image):
    """Which of KP lie on a black (occluded) pixel."""
    return (image[KP[:, 1].astype(int), KP[:, 0].astype(int)] == 0).all(-1)


def rendered(samples, kinds=KINDS, degrees=DEGREES, seed=SEED):
    """(kind, target) -> list of hidden-keypoint flags per sample, from the occluded pixels."""
    out = {}
    for kind in kinds:
        for target in degrees:
            flags = []
            for i, s in enumerate(samples):
                if target == 0:
                    flags.append(hidden(s.image))
                    continue
                rng = np.random.default_rng(rb.case_seed(seed, i, kind))
                im = occ.make_occluder(kind)(s.image, BOX, degree=target, rng=rng).image
                flags.append(hidden(im))
            out[(kind, target)] = flags
    return out


def run(predict, samples, error=rb.keypoint_error, **kwargs):
    args = {"kinds": KINDS, "degrees": DEGREES, "seed": SEED, "batch_size": 3, "progress": False}
    args.update(kwargs)
    return rb.evaluate(predict, samples, error, **args)


def predict_inf(images):
    """Finds every keypoint it sees exactly; answers inf for the ones it cannot see."""
    out = []
    for im in images:
        p = KP.copy()
        p[hidden(im)] = np.inf
        out.append(p)
    return out


@pytest.fixture(scope="module")
def samples():
    return make_samples()


@pytest.fixture(scope="module")
def flags(samples):
    return rendered(samples)


# --- Non-finite errors are failures, never dropped -------------------------------------------


def test_inf_for_hidden_joints_is_a_joint_failure(samples, flags):
    table = run(predict_inf, samples)
    saw_partial = saw_full = False
    for (kind, target), per_sample in flags.items():
        partial = [f for f in per_sample if not f.all()]
        full = [f for f in per_sample if f.all()]
        saw_partial |= any(f.any() for f in partial)
        saw_full |= bool(full)
        # A case whose every keypoint is inf has no finite error: a failure of the case.
        assert table.get(kind, target, "failure").mean == pytest.approx(len(full) / len(per_sample))
        if partial:
            want = np.mean([f.mean() for f in partial])  # per sample, then over samples
            assert table.get(kind, target, "failure_joint").mean == pytest.approx(want)
            assert table.get(kind, target, "error").mean == 0.0  # the joints it answered
        if any(f.any() for f in partial):
            assert table.get(kind, target, "failure_joint_occluded").mean == 1.0
            assert table.get(kind, target, "failure_joint_visible").mean == 0.0
    assert saw_partial and saw_full  # the data exercise both
    assert any("not finite" in n and "failure_joint" in n for n in table.notes), table.notes
    bad = sum(int(f.sum()) for per in flags.values() for f in per if not f.all())
    # Degree 0 is predicted once, not once per kind.
    bad -= sum(int(f.sum()) for f in flags[(KINDS[1], 0.0)] if not f.all())
    assert any(n.startswith(f"warning: {bad} of ") for n in table.notes), table.notes


def test_inf_joints_with_penalty_get_the_penalty(samples, flags):
    table = run(predict_inf, samples, on_failure="penalty", failure_error=50.0, pck=0.5)
    for (kind, target), per_sample in flags.items():
        if target == 0:
            continue
        per_case = [50.0 * f.mean() for f in per_sample]  # 0 where found, 50 where inf
        assert table.get(kind, target, "error").mean == pytest.approx(np.mean(per_case))
        if any(f.any() for f in per_sample):
            assert table.get(kind, target, "error_occluded").mean == 50.0
            assert table.get(kind, target, "pck@0.5_occluded").mean == 0.0  # never correct


def test_inf_joints_with_raise_name_the_keypoints(samples):
    with pytest.raises(rb.PredictionFailed, match=r"not finite at keypoint\(s\) "):
        run(predict_inf, samples, on_failure="raise")


def test_a_non_finite_scalar_error_fails_the_case(samples, flags):
    def error(prediction, sample):
        return float(np.linalg.norm(prediction - sample.target, axis=-1).mean())  # inf if any

    table = run(predict_inf, samples, error)
    for (kind, target), per_sample in flags.items():
        rate = np.mean([f.any() for f in per_sample])
        assert table.get(kind, target, "failure").mean == pytest.approx(rate)
        if rate < 1:
            assert table.get(kind, target, "error").mean == 0.0
    assert table.select(metric="failure_joint").rows == ()
    assert any("because the error has no finite value" in n for n in table.notes), table.notes


def test_nan_at_a_labelled_keypoint_fails_but_not_at_an_unlabelled_one():
    kp = KP.copy()
    kp[3] = np.nan  # keypoint 3 is not labelled
    rng = np.random.default_rng(0)
    samples = [rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, kp, kp)]

    def predict(images):
        return [np.where(np.arange(4)[:, None] == 0, np.nan, KP) for _ in images]  # 0 is NaN

    table = rb.evaluate(predict, samples, rb.keypoint_error, "bars", [0], progress=False)
    # Keypoint 0 (labelled, NaN) failed; keypoint 3 (unlabelled) has no error at all.
    assert table.get("bars", 0.0, "failure_joint").mean == pytest.approx(1 / 3)
    assert table.get("bars", 0.0, "failure").mean == 0.0
    assert table.get("bars", 0.0, "error").mean == 0.0


def test_a_prediction_without_a_finite_value_is_a_failure(samples):
    def predict(images):
        return [np.full((4, 2), np.inf) for _ in images]

    table = run(predict, samples)
    assert all(r.mean == 1.0 for r in table.select(metric="failure").rows)


# --- predict may modify what it is given -----------------------------------------------------


def predict_found(images):
    out = []
    for im in images:
        p = KP.copy()
        p[hidden(im), 0] += 10.0
        out.append(p)
    return out


def test_predict_that_edits_its_input_changes_nothing(samples):
    before = [s.image.copy() for s in samples]

    def predict_in_place(images):
        out = predict_found(images)
        for im in images:
            im[:] = 0  # e.g. normalisation in place
        return out

    edited = run(predict_in_place, samples)
    for s, b in zip(samples, before, strict=True):
        np.testing.assert_array_equal(s.image, b)
    clean = run(predict_found, samples)
    assert [(r.kind, r.degree, r.metric, r.mean) for r in edited] == [
        (r.kind, r.degree, r.metric, r.mean) for r in clean
    ]
    assert clean.get("bars", 0.6, "error").mean > 0  # the curve is not flat


# --- The command line ------------------------------------------------------------------------

MODEL = """
import numpy as np

KP = np.array({kp})


def hidden(im):
    return (im[KP[:, 1].astype(int), KP[:, 0].astype(int)] == 0).all(-1)


def predict(images):
    out = []
    for im in images:
        p = KP.copy()
        p[hidden(im), 0] += 10.0
        out.append(p)
    return out


def in_place(images):
    out = predict(images)
    for im in images:
        im -= im  # normalisation in place
    return out


def inf(images):
    out = []
    for im in images:
        p = KP.copy()
        p[hidden(im)] = np.inf
        out.append(p)
    return out


def called(images):
    raise AssertionError("predict must not be called")


def broken(images):
    x = np.zeros((2, 3))
    return x @ x  # a shape bug, on line {bug_line}


def error(prediction, sample):
    raise KeyError("no such joint")
"""
BUG_LINE = MODEL.splitlines().index("    return x @ x  # a shape bug, on line {bug_line}") + 1


@pytest.fixture
def dataset(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(2)
    items = []
    for i in range(4):
        Image.fromarray(rng.integers(1, 256, (H, W, 3), dtype=np.uint8)).save(tmp_path / f"{i}.png")
        items.append({"image": f"{i}.png", "bbox": list(BOX), "keypoints": KP.tolist()})
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(MODEL.format(kp=KP.tolist(), bug_line=BUG_LINE))
    return tmp_path


def cli(dataset, *args, out=None):
    from occluders.cli import main

    out = dataset / "out" if out is None else out
    return main(["robustness", str(dataset / "data.json"), "--out", str(out), "--quiet",
                 "--no-plot", "--bootstrap", "0", *args])  # fmt: skip


def model(dataset, name):
    return ["--predict", f"{dataset / 'model.py'}:{name}", "--kinds", "bars", "--degrees", "0",
            "0.6"]  # fmt: skip


def rows(path):
    return [(r.kind, r.degree, r.metric, r.mean) for r in rb.Table.from_csv(path)]


def test_cli_a_model_returning_inf_reports_joint_failures(dataset):
    assert cli(dataset, *model(dataset, "inf")) == 0
    table = rb.Table.from_csv(dataset / "out" / "table.csv")
    assert table.get("bars", 0.6, "failure_joint").mean > 0
    assert table.get("bars", 0.6, "failure_joint_occluded").mean == 1.0
    assert table.get("bars", 0.0, "failure_joint").mean == 0.0


def test_cli_an_in_place_model_gets_the_same_numbers(dataset):
    assert cli(dataset, *model(dataset, "predict")) == 0
    clean = rows(dataset / "out" / "table.csv")
    assert cli(dataset, *model(dataset, "in_place"), out=dataset / "out2") == 0
    assert rows(dataset / "out2" / "table.csv") == clean
    assert rb.Table.from_csv(dataset / "out" / "table.csv").get("bars", 0.6).mean > 0


@pytest.mark.parametrize(
    ("mode", "make"),
    [
        ("I;16", lambda g: g.astype(np.uint16) * 257 + 100),
        ("1", lambda g: g > 128),
        ("L", lambda g: g),
        ("LA", lambda g: np.stack([g, 255 - g], axis=-1)),
        ("RGBA", lambda g: np.stack([g, 255 - g, g // 2, np.full_like(g, 7)], axis=-1)),
        ("P", lambda g: g),
    ],
)
def test_cli_images_are_rgb_uint8_whatever_the_file(dataset, mode, make):
    from PIL import Image

    grey = np.random.default_rng(3).integers(1, 256, (H, W), dtype=np.uint8)
    array = make(grey)
    im = Image.fromarray(array) if mode != "P" else Image.fromarray(array).convert("P")
    if mode == "I;16":
        im = Image.fromarray(array.astype(np.uint16))
    im.save(dataset / "0.png")
    saved = dataset / "seen.npz"
    (dataset / "spy.py").write_text(
        "import numpy as np\n"
        "calls = []\n"
        "def predict(images):\n"
        "    calls.append(len(images))\n"
        f"    if len(calls) == 1: np.savez({str(saved)!r}, *images)\n"
        "    for im in images:\n"
        "        assert im.dtype == np.uint8 and im.ndim == 3 and im.shape[2] == 3, im.shape\n"
        "    return [np.zeros((4, 2)) for _ in images]\n"
    )
    assert cli(dataset, "--predict", f"{dataset / 'spy.py'}:predict", "--kinds", "bars",
               "--degrees", "0", "0.3") == 0  # fmt: skip
    got = np.load(saved)["arr_0"]
    assert got.dtype == np.uint8 and got.shape == (H, W, 3)
    with Image.open(dataset / "0.png") as f:
        if mode == "I;16":
            want = np.repeat(np.round(np.asarray(f).astype(float) / 257)[..., None], 3, 2)
        else:
            want = np.asarray(f.convert("RGB"))  # grey repeated, alpha dropped, palette expanded
    np.testing.assert_array_equal(got, want)


RESULTS = ["cases.csv", "robustness.json", "scores.csv", "table.csv"]  # with --no-plot


def test_cli_refuses_a_directory_of_user_files_and_keeps_them(dataset, capsys):
    out = dataset / "results"
    out.mkdir()
    (out / "table.csv").write_text("my own table\n")
    (out / "notes.txt").write_text("my notes\n")
    assert cli(dataset, *model(dataset, "called"), out=out) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--overwrite" in err, err
    assert (out / "table.csv").read_text() == "my own table\n"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "table.csv"]
    # --overwrite replaces the directory, with everything in it.
    assert cli(dataset, *model(dataset, "predict"), "--overwrite", out=out) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "cases.csv",
        "robustness.json",
        "scores.csv",
        "table.csv",
    ]
    assert not list(dataset.glob(".results.*"))


def test_cli_reruns_replace_its_own_results_without_a_mix(dataset):
    out = dataset / "out"
    assert cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "mixture",
               "--degrees", "0", "0.3", "--write-test-set") == 0  # fmt: skip
    assert (out / "table_by_drawn_kind.csv").exists() and (out / "test_set").is_dir()
    assert cli(dataset, *model(dataset, "predict")) == 0  # its own results: replaced
    assert sorted(p.name for p in out.iterdir()) == [
        "cases.csv",
        "robustness.json",
        "scores.csv",
        "table.csv",
    ]
    (out / "mine.txt").write_text("a file of the user's")
    assert cli(dataset, *model(dataset, "called")) == 2
    assert (out / "mine.txt").exists() and (out / "table.csv").exists()


@pytest.mark.parametrize("where", ["dataset", "dot"])
def test_cli_refuses_an_out_that_holds_an_input(dataset, monkeypatch, capsys, where):
    monkeypatch.chdir(dataset)
    out = dataset if where == "dataset" else "."
    before = sorted(p.name for p in dataset.iterdir())
    assert cli(dataset, *model(dataset, "called"), "--overwrite", out=out) == 2
    assert "holds" in capsys.readouterr().err
    assert sorted(p.name for p in dataset.iterdir()) == before


@pytest.mark.parametrize("target", ["file", "/dev/null", "/proc/occluders-out", "under-file"])
def test_cli_a_bad_out_is_reported_before_any_prediction(dataset, capsys, target):
    (dataset / "file").write_text("x")
    out = {"file": dataset / "file", "under-file": dataset / "file" / "out"}.get(target, target)
    assert cli(dataset, *model(dataset, "called"), out=out) == 2  # "called" raises if called
    err = capsys.readouterr().err
    assert err.startswith("occluders: error: ") and "--out" in err and "Traceback" not in err
    assert (dataset / "file").read_text() == "x"


def test_cli_an_exception_in_predict_is_reported_as_the_users(dataset, capsys):
    assert cli(dataset, *model(dataset, "broken")) == cli_robustness.EXIT_USER_CODE == 3
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("occluders: error: your predict (") and f"model.py:{BUG_LINE})" in last
    assert "raised ValueError: matmul" in last
    assert not (dataset / "out").exists()


def test_cli_an_exception_in_the_error_function_is_reported_as_the_users(dataset, capsys):
    assert cli(dataset, *model(dataset, "predict"), "--error", f"{dataset / 'model.py'}:error") == 3
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "your error function (" in last and "raised KeyError" in last


def test_cli_a_module_with_a_syntax_error_is_one_line(dataset, capsys):
    (dataset / "bad.py").write_text("def predict(images):\n    return [\n")
    assert cli(dataset, "--predict", f"{dataset / 'bad.py'}:predict") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and err[0].startswith("occluders: error: cannot import") and "line" in err[0]
    )


def test_cli_a_module_that_raises_while_imported(dataset, capsys):
    (dataset / "weights.py").write_text("open('/no/such/weights.pt')\ndef predict(images): pass\n")
    assert cli(dataset, "--predict", f"{dataset / 'weights.py'}:predict") == 3
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "your module" in last and "weights.py:1)" in last and "FileNotFoundError" in last


def test_cli_a_reversed_box_names_the_sample(dataset, capsys):
    data = json.loads((dataset / "data.json").read_text())
    data["samples"][2]["bbox"] = [28, 6, 4, 26]
    (dataset / "data.json").write_text(json.dumps(data))
    assert cli(dataset, *model(dataset, "predict")) == 2
    err = capsys.readouterr().err
    assert "sample 2" in err and "reversed (x1 < x0)" in err and "normalising" not in err


def test_api_a_reversed_box_names_the_sample(samples):
    bad = [*samples[:1], rb.Sample(samples[1].image, (20, 6, 4, 26), KP, KP)]
    with pytest.raises(ValueError, match=r"sample 1: bbox .* is reversed \(x1 < x0\)"):
        run(predict_found, bad)


def test_every_kind_names_a_reversed_box_as_such(samples):
    with pytest.raises(ValueError, match=r"is reversed \(x1 < x0 and y1 < y0\)"):
        occ.Circles()(samples[0].image, bbox=(20, 26, 4, 6), degree=0.3)
    with pytest.raises(ValueError, match="is empty after rounding"):
        occ.Circles()(samples[0].image, bbox=(4, 6, 4.2, 26), degree=0.3)


@pytest.mark.parametrize(
    ("kinds", "message"),
    [
        (["circles", "circles"], "--kinds: circles given more than once"),
        (["objects"], "--kinds objects needs --bank BANK"),
        (["bars", "mixture+objects"], "--kinds mixture+objects needs --bank BANK"),
    ],
)
def test_cli_kinds_errors_speak_of_the_command_line(dataset, capsys, kinds, message):
    assert cli(dataset, "--predict", f"{dataset / 'model.py'}:called", "--kinds", *kinds) == 2
    assert message in capsys.readouterr().err


# --- Killed at every step of the install: the old results or the new, never a mix -------------


def _snapshot(out):
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())} if out.exists() else None


@pytest.mark.parametrize("mode", ["exchange", "no-exchange"])
def test_cli_killed_at_every_install_step(dataset, mode):
    from killsteps import kill_at

    out = dataset / "out"
    base = ["robustness", str(dataset / "data.json"), "--out", str(out), "--quiet", "--no-plot",
            "--bootstrap", "0", *model(dataset, "predict")]  # fmt: skip
    from occluders.cli import main

    assert main([*base, "--seed", "1"]) == 0
    old = _snapshot(out)
    assert main([*base, "--seed", "2", "--out", str(dataset / "probe")]) == 0
    new = _snapshot(dataset / "probe")
    new["robustness.json"] = old["robustness.json"].replace(b'"seed": 1', b'"seed": 2')
    assert old["table.csv"] != new["table.csv"]
    kills = missing = 0
    for k in range(1, 40):
        if kill_at(k, mode, [*base, "--seed", "2"], cwd=dataset):
            break
        kills += 1
        state = _snapshot(out)
        if state is None:  # between the two renames of the fallback: put back by the next run
            assert mode == "no-exchange"
            missing += 1
            called = [*base, "--seed", "1", "--predict", f"{dataset / 'model.py'}:called"]
            assert main(called) == 3  # its model raises: no new results
            state = _snapshot(out)
        assert state in (old, new), (k, sorted(state or {}))
        if state == new:  # back to the old results for the next k
            assert main([*base, "--seed", "1"]) == 0
        assert _snapshot(out) == old
    else:
        raise AssertionError("the run never finished")
    assert kills >= 3 and missing == (mode == "no-exchange")
    assert _snapshot(out) == new
    assert not list(dataset.glob(".out.*"))  # leftovers of the killed runs removed
