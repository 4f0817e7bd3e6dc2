"""Sharded robustness evaluation: shards merged equal one run over every sample, to the last digit.

In Python (``evaluate(shard=)``, ``Table.merge``, shard files) and on the command line (``--shard``,
``occluders robustness merge``, two processes, one of them under torchrun), with the refusals of
shards that do not belong together.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import occluders as occ
from occluders import robustness as rb
from occluders.cli import main
from occluders.robustness.shards import read_shard, write_shard

H = W = 32
BOX = (4, 6, 28, 26)
_xs, _ys = np.meshgrid(np.arange(BOX[0], BOX[2]) + 0.5, np.arange(BOX[1], BOX[3]) + 0.5)
GRID = np.stack([_xs.ravel(), _ys.ravel()], axis=1)[::9]  # 54 keypoints over the box


def make_samples(n=7, seed=1):
    rng = np.random.default_rng(seed)
    return [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, GRID, GRID)
        for _ in range(n)
    ]


def predict(images):
    """Off by 5 px where a keypoint's pixel is black, a sub-pixel offset from the image, and a
    failure now and then (so the notes and failure rows are exercised too)."""
    out = []
    for im in images:
        rows, cols = np.floor(GRID[:, 1]).astype(int), np.floor(GRID[:, 0]).astype(int)
        hidden = (im[rows, cols] == 0).all(-1)
        offset = (im.astype(np.float64).mean() % 1.0) * 0.5
        p = GRID + np.stack([5.0 * hidden + offset, np.zeros(len(GRID))], axis=1)
        out.append(None if im[0, 0, 0] % 9 == 0 else p)
    return out


def error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)


SETTINGS = dict(
    kinds=("circles", "mixture", "bars"), degrees=(0.0, 0.3, 0.6), change=True, seed=3,
    repeats=2, pck=(0.1,), per_joint=True, batch_size=5, progress=False,
)  # fmt: skip


def assert_same(a, b):
    assert len(a.rows) == len(b.rows)
    for x, y in zip(a.rows, b.rows, strict=True):
        for name in x.__dataclass_fields__:
            u, v = getattr(x, name), getattr(y, name)
            same = u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v))
            assert same, (x, y, name)
    assert len(a.cases) == len(b.cases)
    for c, d in zip(a.cases, b.cases, strict=True):
        assert repr(c) == repr(d)  # repr: NaN errors compare equal there
    assert a.notes == b.notes


@pytest.fixture(scope="module")
def whole():
    return rb.evaluate(predict, make_samples(), error, **SETTINGS)


@pytest.mark.parametrize("count", [1, 2, 3, 7])
def test_merged_shards_equal_the_whole_run(whole, count):
    parts = [rb.evaluate(predict, make_samples(), error, shard=(i, count), **SETTINGS)
             for i in range(count)]  # fmt: skip
    assert whole.notes and any(c.failed for c in whole.cases)  # failures are part of the test
    assert_same(whole, rb.Table.merge(parts))
    assert_same(whole, rb.Table.merge(reversed(parts)))  # in any order


def test_a_shard_evaluates_its_samples_with_the_whole_runs_occlusions(whole):
    part = rb.evaluate(predict, make_samples(), error, shard=(1, 3), **SETTINGS)
    assert {c.sample for c in part.cases} == {1, 4}
    mine = [c for c in whole.cases if c.sample in (1, 4)]
    assert sorted(map(repr, part.cases)) == sorted(map(repr, mine))
    assert part.shard is not None and (part.shard.index, part.shard.count) == (1, 3)


def test_shard_files_round_trip_and_merge_to_the_whole_run(whole, tmp_path):
    paths = []
    for i in range(3):
        part = rb.evaluate(predict, make_samples(), error, shard=(i, 3), **SETTINGS)
        paths.append(write_shard(part, tmp_path / f"part{i}"))
        assert_same(part, read_shard(paths[-1]))
    assert [p.suffix for p in paths] == [".npz"] * 3
    assert_same(whole, rb.Table.merge(paths))
    whole.to_csv(tmp_path / "whole.csv")
    rb.Table.merge(paths).to_csv(tmp_path / "merged.csv")
    assert (tmp_path / "whole.csv").read_bytes() == (tmp_path / "merged.csv").read_bytes()


def test_merge_refuses_shards_that_do_not_make_one_run(tmp_path):
    samples = make_samples()
    parts = [rb.evaluate(predict, samples, error, shard=(i, 3), **SETTINGS) for i in range(3)]
    with pytest.raises(ValueError, match="missing shard"):
        rb.Table.merge(parts[:2])
    with pytest.raises(ValueError, match=r"missing shard\(s\) 1 of 3"):
        rb.Table.merge([parts[0], parts[2]])
    with pytest.raises(ValueError, match=r"shard\(s\) 2 of 3 given twice"):
        rb.Table.merge([*parts, parts[2]])
    other = rb.evaluate(predict, samples, error, shard=(2, 3), **{**SETTINGS, "seed": 4})
    with pytest.raises(ValueError, match="shards of different runs"):
        rb.Table.merge([parts[0], parts[1], other])
    moved = [rb.Sample(s.image, (3, 6, 28, 26), s.keypoints, s.target) for s in samples]
    other = rb.evaluate(predict, moved, error, shard=(2, 3), **SETTINGS)
    with pytest.raises(ValueError, match="other samples or settings"):
        rb.Table.merge([parts[0], parts[1], other])
    two = rb.evaluate(predict, samples, error, shard=(1, 2), **SETTINGS)
    with pytest.raises(ValueError, match="shard 1 is one of 2"):
        rb.Table.merge([parts[0], two])
    with pytest.raises(ValueError, match="takes the tables of shards"):
        rb.Table.merge([rb.evaluate(predict, samples, error, **SETTINGS)])
    bad = tmp_path / "not_a_shard.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a readable shard file"):
        read_shard(bad)


@pytest.mark.parametrize(
    "shard", [(3, 3), (-1, 2), (0, 0), (1.0, 2), "1/2", (0, 1, 2), ("0", "2"), (True, 2)]
)
def test_bad_shards_are_refused_by_name(shard):
    with pytest.raises((TypeError, ValueError), match="shard must be"):
        rb.evaluate(predict, make_samples(2), error, shard=shard, **SETTINGS)


def test_a_shard_without_samples_is_refused():
    with pytest.raises(ValueError, match="shard 3 of 4 has no samples: there are only 3"):
        rb.evaluate(predict, make_samples(3), error, shard=(3, 4), **SETTINGS)


def test_auto_reads_torchruns_environment(monkeypatch):
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "2")
    part = rb.evaluate(predict, make_samples(4), error, shard="auto", **SETTINGS)
    assert (part.shard.index, part.shard.count) == (1, 2)
    monkeypatch.setenv("RANK", "2")
    with pytest.raises(ValueError, match="RANK='2' and WORLD_SIZE='2' are not"):
        rb.evaluate(predict, make_samples(4), error, shard="auto", **SETTINGS)
    monkeypatch.delenv("RANK")
    with pytest.raises(ValueError, match=r"needs an initialised torch\.distributed"):
        rb.evaluate(predict, make_samples(4), error, shard="auto", **SETTINGS)


# -- the command line ---------------------------------------------------------------------------

MODEL = """
import numpy as np

GRID = np.array(GRID_JSON)


def predict(images):
    out = []
    for im in images:
        rows, cols = np.floor(GRID[:, 1]).astype(int), np.floor(GRID[:, 0]).astype(int)
        hidden = (im[rows, cols] == 0).all(-1)
        out.append(None if im[0, 0, 0] % 7 == 0 else
                   GRID + np.stack([5.0 * hidden, np.zeros(len(GRID))], axis=1))
    return out
""".replace("GRID_JSON", json.dumps(GRID.tolist()))


@pytest.fixture
def dataset(tmp_path):
    rng = np.random.default_rng(2)
    items = []
    for i in range(5):
        image = rng.integers(1, 256, (H, W, 3), dtype=np.uint8)
        Image.fromarray(image).save(tmp_path / f"{i}.png")
        items.append({"image": f"{i}.png", "bbox": list(BOX), "keypoints": GRID.tolist()})
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(MODEL)
    return tmp_path


def run_args(dataset, out):
    model = f"{dataset / 'model.py'}:predict"
    return ["robustness", str(dataset / "data.json"), "--predict", model,
            "--kinds", "rectangle", "bars", "mixture", "--degrees", "0", "0.3", "0.6",
            "--repeats", "2", "--change", "--pck", "0.2", "--per-joint", "--no-plot",
            "--quiet", "--no-progress", "--out", str(out)]  # fmt: skip


RESULTS = ("table.csv", "cases.csv", "scores.csv", "table_by_drawn_kind.csv")


def test_cli_shards_merge_to_the_single_run_byte_for_byte(dataset, capsys):
    assert main(run_args(dataset, dataset / "single")) == 0
    out = dataset / "sharded"
    for i in range(3):
        assert main([*run_args(dataset, out), "--shard", f"{i}/3"]) == 0
    assert sorted(p.name for p in (out / "shards").iterdir()) == [
        "shard-0000-of-0003.npz", "shard-0001-of-0003.npz", "shard-0002-of-0003.npz"
    ]  # fmt: skip
    assert not (out / "table.csv").exists()
    assert main(["robustness", "merge", str(out), "--no-plot", "--quiet"]) == 0
    for name in RESULTS:
        assert (out / name).read_bytes() == (dataset / "single" / name).read_bytes(), name
    marker = json.loads((out / "robustness.json").read_text())
    single = json.loads((dataset / "single" / "robustness.json").read_text())
    assert {k: v for k, v in marker.items() if k != "files"} == {
        k: v for k, v in single.items() if k != "files"
    }
    assert "shards" in marker["files"] and (out / "shards").is_dir()  # kept, merge again
    assert main(["robustness", "merge", str(out), "--no-plot", "--quiet"]) == 0
    assert (out / "table.csv").read_bytes() == (dataset / "single" / "table.csv").read_bytes()


def test_cli_merge_names_missing_and_foreign_shards(dataset, capsys):
    out = dataset / "sharded"
    assert main([*run_args(dataset, out), "--shard", "0/3"]) == 0
    assert main([*run_args(dataset, out), "--shard", "2/3"]) == 0
    capsys.readouterr()
    assert main(["robustness", "merge", str(out)]) == 2
    assert "missing shard(s) 1 of 3" in capsys.readouterr().err
    assert not (out / "table.csv").exists()
    # A shard already written is refused before any prediction, unless --overwrite.
    assert main([*run_args(dataset, out), "--shard", "2/3"]) == 2
    assert "shard 2 of 3 is already written" in capsys.readouterr().err
    assert main([*run_args(dataset, out), "--shard", "2/3", "--overwrite"]) == 0
    # Shards of a run in another number of shards, in the same OUT.
    assert main([*run_args(dataset, out), "--shard", "1/2"]) == 2
    assert "holds the shards of a run in 3 shards, not 2" in capsys.readouterr().err
    # A shard of another run (another seed) under the right name.
    other = dataset / "other"
    assert main([*run_args(dataset, other), "--shard", "1/3", "--seed", "5"]) == 0
    shutil.copy(other / "shards" / "shard-0001-of-0003.npz", out / "shards")
    capsys.readouterr()
    assert main(["robustness", "merge", str(out)]) == 2
    assert "shards of different runs" in capsys.readouterr().err
    assert main(["robustness", "merge", str(dataset / "nothing")]) == 2
    assert "holds no shard files" in capsys.readouterr().err


def test_cli_shard_argument_errors(dataset, capsys):
    for bad in ("3/3", "0/0", "a/b", "1", "-1/2"):
        with pytest.raises(SystemExit) as exit_info:
            main([*run_args(dataset, dataset / "o"), f"--shard={bad}"])
        assert exit_info.value.code == 2
        assert "argument --shard: a shard is I/N with 0 <= I < N" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*run_args(dataset, dataset / "o"), "--shard", " 0/2"])  # digits only
    assert "got ' 0/2'" in capsys.readouterr().err
    assert main([*run_args(dataset, dataset / "o"), "--shard", "5/6"]) == 2
    assert "the dataset has 5 samples, so use at most 5 shards" in capsys.readouterr().err
    args = [a for a in run_args(dataset, dataset / "o") if a != f"{dataset / 'model.py'}:predict"]
    args.remove("--predict")
    assert main([*args, "--shard", "0/2"]) == 2
    assert "--shard evaluates a model (--predict)" in capsys.readouterr().err
    (dataset / "busy").mkdir()
    (dataset / "busy" / "notes.txt").write_text("mine")
    assert main([*run_args(dataset, dataset / "busy"), "--shard", "0/2"]) == 2
    assert "holds files this command did not write (notes.txt)" in capsys.readouterr().err
    assert (dataset / "busy" / "notes.txt").read_text() == "mine"


def test_two_processes_then_merge_equal_the_single_run(dataset):
    assert main(run_args(dataset, dataset / "single")) == 0
    out = dataset / "two"
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "occluders.cli", *run_args(dataset, out), "--shard", f"{i}/2"]
        )
        for i in range(2)
    ]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    assert main(["robustness", "merge", str(out), "--no-plot", "--quiet"]) == 0
    for name in RESULTS:
        assert (out / name).read_bytes() == (dataset / "single" / name).read_bytes(), name


def test_torchrun_with_shard_auto_then_merge_equal_the_single_run(dataset):
    pytest.importorskip("torch.distributed.run")
    assert main(run_args(dataset, dataset / "single")) == 0
    out = dataset / "torchrun"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
               "--master-port", "0", "--no-python", sys.executable, "-m", "occluders.cli",
               *run_args(dataset, out), "--shard", "auto"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(p.name for p in (out / "shards").iterdir()) == [
        "shard-0000-of-0002.npz", "shard-0001-of-0002.npz"
    ]  # fmt: skip
    assert main(["robustness", "merge", str(out), "--no-plot", "--quiet"]) == 0
    for name in RESULTS:
        assert (out / name).read_bytes() == (dataset / "single" / name).read_bytes(), name


def test_the_library_merge_of_cli_shards_is_the_single_table(dataset):
    assert main(run_args(dataset, dataset / "single")) == 0
    out = dataset / "lib"
    for i in range(2):
        assert main([*run_args(dataset, out), "--shard", f"{i}/2"]) == 0
    merged = rb.Table.merge(sorted((out / "shards").glob("*.npz")))
    single = rb.Table.from_csv(dataset / "single" / "table.csv")
    merged.to_csv(out / "again.csv")
    assert (out / "again.csv").read_bytes() == (dataset / "single" / "table.csv").read_bytes()
    assert len(single.rows) == len(merged.rows)


def _kp(samples):
    """COCO-17 keypoints on the box for each sample: the aim's joints are its first rows."""
    return [rb.Sample(s.image, s.bbox, np.column_stack([GRID[:17], np.full(17, 2.0)]), s.target)
            for s in samples]  # fmt: skip


@pytest.mark.parametrize(
    "change",
    [
        {"aim": occ.Aim("left_leg")},
        {"aim": occ.Aim("arms", jitter=0.2)},
        {"aim": occ.Aim("arms"), "joint_radius": 0.3},
    ],
    ids=["other joints", "other jitter", "a joint radius"],
)
def test_shards_of_runs_aimed_otherwise_do_not_merge(change):
    samples = _kp(make_samples())
    base = {**SETTINGS, "per_joint": False, "pck": None, "change": False, "aim": occ.Aim("arms")}
    parts = [rb.evaluate(predict, samples, error17, shard=(i, 2), **base) for i in range(2)]
    assert rb.Table.merge(parts).rows  # the same run merges
    other = rb.evaluate(predict, samples, error17, shard=(1, 2), **{**base, **change})
    with pytest.raises(ValueError, match=r"different runs|other samples or settings"):
        rb.Table.merge([parts[0], other])


def test_shards_of_runs_on_other_regions_do_not_merge():
    samples = make_samples()
    person = np.zeros((H, W), bool)
    person[8:24, 8:24] = True
    lower = np.zeros((H, W), bool)
    lower[16:24, 8:24] = True

    def on(region):
        return [rb.Sample(s.image, s.bbox, s.keypoints, s.target, region=region) for s in samples]

    parts = [rb.evaluate(predict, on(person), error, shard=(i, 2), **SETTINGS) for i in range(2)]
    assert rb.Table.merge(parts).rows
    for others in (on(lower), samples):
        other = rb.evaluate(predict, others, error, shard=(1, 2), **SETTINGS)
        with pytest.raises(ValueError, match=r"different runs|other samples or settings"):
            rb.Table.merge([parts[0], other])


def error17(prediction, sample):
    return np.linalg.norm(prediction[:17] - sample.target[:17], axis=-1)
