"""The robustness command line with failing models, the order of its outputs, and its options."""

from __future__ import annotations

import csv
import json
import sys

import numpy as np
import pytest
from PIL import Image

from occluders import robustness as rb
from occluders.cli import main
from occluders.cli import robustness as cli_robustness
from occluders.robustness import plots

H = W = 32
BOX = (4, 6, 28, 26)
HEAD = (15, 10)

MODEL = f"""
import numpy as np

KP = np.array([[4.5, 6.5], [27.5, 25.5]])


def predict(images):
    out = []
    for im in images:
        if (im[{HEAD[1]}, {HEAD[0]}] == 0).all():
            out.append(None)  # no person found
            continue
        hit = [(im[int(y), int(x)] == 0).all() for x, y in KP]
        out.append(KP + np.array([[5.0 * h, 0.0] for h in hit]))
    return out


def never(images):
    return [None] * len(images)
"""


@pytest.fixture
def dataset(tmp_path):
    rng = np.random.default_rng(1)
    items = []
    for i in range(4):
        Image.fromarray(rng.integers(1, 256, (H, W, 3), dtype=np.uint8)).save(tmp_path / f"{i}.png")
        key = "bbox" if i % 2 else "box"  # both spellings are read
        items.append({"image": f"{i}.png", key: list(BOX), "keypoints": [[4.5, 6.5], [27.5, 25.5]]})
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(MODEL)
    return tmp_path


def cli(dataset, *args):
    return main(["robustness", str(dataset / "data.json"), "--out", str(dataset / "out"), *args])


def expected_failure_rate(dataset, kind, target, seed=0):
    samples = cli_robustness.load_dataset(dataset / "data.json")
    occluder = rb.resolve_kinds(kind)[0][1]
    failed = []
    for i, s in enumerate(samples):
        rng = np.random.default_rng(rb.case_seed(seed, i, kind))
        im = occluder(s.image, s.bbox, degree=target, rng=rng).image
        failed.append(bool((im[HEAD[1], HEAD[0]] == 0).all()))
    return np.mean(failed)


def test_a_run_with_failures_prints_and_writes_the_failure_rate(dataset, capsys):
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "rectangle",
             "bars", "--degrees", "0", "0.3", "0.6", "--change")  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    table = rb.Table.from_csv(dataset / "out" / "table.csv")
    for kind in ("rectangle", "bars"):
        for target in (0.3, 0.6):
            rate = expected_failure_rate(dataset, kind, target)
            assert table.get(kind, target, "failure").mean == pytest.approx(rate)
    assert any(r.mean > 0 for r in table.select(metric="failure"))
    assert out.startswith("warning: ") and "predictions failed" in out.splitlines()[0]
    blocks = out.split("\n\n")
    names = [b.split()[0] for b in blocks[1:]]
    assert names[:6] == ["error", *rb.FAILURE_METRICS, "error_occluded"]
    assert "%" in blocks[2]
    for name in ("error.png", "error.csv", "change.png", "cases.csv"):
        assert (dataset / "out" / name).exists()
    with open(dataset / "out" / "error.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["metric"] for r in rows} == {"error", "failure"}  # the failure panel's numbers


def test_every_prediction_failing_exits_non_zero(dataset, capsys):
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:never", "--kinds", "bars",
             "--degrees", "0", "0.3")  # fmt: skip
    captured = capsys.readouterr()
    assert rc == 1
    assert "every prediction failed" in captured.err
    assert not [line for line in captured.out.splitlines() if line.startswith("error")]
    assert "failure" in captured.out and "100.0%" in captured.out
    assert not (dataset / "out" / "error.png").exists()


def test_results_come_before_plots(dataset, monkeypatch, capsys):
    def broken(*args, **kwargs):
        assert (dataset / "out" / "table.csv").exists()
        assert (dataset / "out" / "cases.csv").exists()
        assert "failure" in capsys.readouterr().out  # already printed
        raise RuntimeError("plot failed")

    monkeypatch.setattr(plots, "plot_degree_curves", broken)
    with pytest.raises(RuntimeError, match="plot failed"):
        cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "bars",
            "--degrees", "0", "0.3")  # fmt: skip


def test_without_matplotlib_a_warning_and_exit_zero(dataset, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import fails
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "bars",
             "--degrees", "0", "0.3")  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 0
    warnings = [line for line in err.splitlines() if "matplotlib" in line]
    assert len(warnings) == 1 and warnings[0].startswith("occluders: warning:")
    assert (dataset / "out" / "table.csv").exists()
    assert not (dataset / "out" / "error.png").exists()


@pytest.mark.parametrize(
    ("args", "status"),
    [
        (["--predict", "no_such_module_xyz:f"], 2),
        (["--predict", "json:dumps", "--error", "keypoints"], 3),  # the "model" raises
        (["--predict", "json:dumps", "--on-failure", "penalty"], 2),
    ],
)
def test_no_empty_out_folder_after_an_early_failure(dataset, args, status):
    assert cli(dataset, "--quiet", *args) == status
    assert not (dataset / "out").exists()
    assert not list(dataset.glob(".out.partial-*"))


def test_precision_normalize_and_labels(dataset, monkeypatch, capsys):
    labels = {}
    real = plots.plot_degree_curves

    def spy(table, path, metric, **kwargs):
        labels[metric] = kwargs["ylabel"]
        return real(table, path, metric, **kwargs)

    monkeypatch.setattr(plots, "plot_degree_curves", spy)
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "bars",
             "--degrees", "0", "0.3", "--normalize", "height", "--precision", "4", "--pck",
             "0.1")  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    error_block = next(b for b in out.split("\n\n") if b.startswith("error "))
    cells = error_block.splitlines()[1].split()[1:]
    assert all(len(c.split(".")[1]) == 4 for c in cells)
    assert labels["error"] == "error (box heights)"
    assert labels["pck@0.1"] == "PCK@0.1 (%)"
    capsys.readouterr()
    assert cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "bars",
               "--degrees", "0.3", "--ylabel", "my error (cm)", "--quiet") == 0  # fmt: skip
    assert labels["error"] == "my error (cm)"


def test_default_labels_say_the_metric_and_unit():
    assert plots.default_ylabel("error", "px") == "error (px)"
    assert plots.default_ylabel("failure") == "failure rate (%)"
    assert plots.default_ylabel("error_occluded", "mm") == "error of occluded keypoints (mm)"
    assert plots.default_ylabel("pck@0.2_visible") == "PCK@0.2 of visible keypoints (%)"
    assert plots.default_ylabel("error[knee]", "px") == "error of knee (px)"


def test_bands_are_clipped_to_the_metric_range():
    rows = [rb.Row("k", 0.1, "error", 0.5, 2.0, 10, 10, 1.0, -0.3, 1.2)]
    assert plots._band(rows, "std", "error")[0][0] == 0.0  # 0.5 - 2.0 clipped at 0
    assert plots._band(rows, "ci", "error")[0][0] == 0.0
    rows = [rb.Row("k", 0.1, "failure", 0.9, 0.3, 10, 10, 0.2, 0.7, 1.1)]
    lo, hi = plots._band(rows, "std", "failure")
    assert (lo[0], hi[0]) == (pytest.approx(0.6), 1.0)


def test_mixture_split_by_drawn_kind_is_written(dataset):
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "mixture",
             "--degrees", "0", "0.4", "--quiet", "--no-plot")  # fmt: skip
    assert rc == 0
    split = rb.Table.from_csv(dataset / "out" / "table_by_drawn_kind.csv")
    assert split.kinds and all(k.startswith("mixture:") for k in split.kinds)
    with open(dataset / "out" / "cases.csv", newline="") as f:
        drawn = {r["drawn"] for r in csv.DictReader(f) if float(r["target"]) > 0}
    assert {k.split(":")[1] for k in split.kinds} == drawn <= set(rb.GEOMETRIC_KINDS)


def test_repeats_and_penalty_from_the_command_line(dataset):
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "rectangle",
             "--degrees", "0", "0.6", "--repeats", "3", "--on-failure", "penalty",
             "--failure-error", "50", "--quiet", "--no-plot")  # fmt: skip
    assert rc == 0
    table = rb.Table.from_csv(dataset / "out" / "table.csv")
    row = table.get("rectangle", 0.6, "error")
    assert (row.count, row.samples) == (12, 4)
    assert table.get("rectangle", 0.0, "error").count == 4


@pytest.mark.parametrize(
    ("tty", "args", "shown"),
    [
        (True, (), True),
        (True, ("--no-progress",), False),
        (True, ("--quiet",), False),
        (False, (), False),
    ],
)
def test_progress_bar_follows_the_rule_of_every_command(
    dataset, monkeypatch, capsys, tty, args, shown
):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    rc = cli(dataset, "--predict", f"{dataset / 'model.py'}:predict", "--kinds", "bars",
             "--degrees", "0", "0.3", "--no-plot", "--bootstrap", "0", *args)  # fmt: skip
    assert rc == 0
    err = capsys.readouterr().err
    assert ("robustness: " in err and "%|" in err) is shown


def test_robustness_takes_the_shared_progress_option():
    from occluders.cli import build_parser

    args = build_parser().parse_args(["robustness", "data.json", "--no-progress"])
    assert args.no_progress is True
