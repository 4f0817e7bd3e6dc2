"""The `occluders preview` command: the grid it writes, and its errors."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from occluders.cli import main
from occluders.preview import DEFAULT_IMAGE_BOX, default_image, preview_grid


def test_default_preview_writes_grid(tmp_path, capsys):
    out = tmp_path / "grid.png"
    assert main(["preview", "--out", str(out), "--cell", "128"]) == 0
    assert "wrote" in capsys.readouterr().out
    grid = np.asarray(Image.open(out))
    assert grid.dtype == np.uint8 and grid.shape[2] == 3
    # 5 rows (4 kinds + mixture) of 128 px cells, 4 columns of degrees, plus labels.
    assert grid.shape[0] > 5 * 128 and grid.shape[1] > 4 * 128
    assert (grid == 0).any()  # black occluders are visible
    assert not list(tmp_path.glob(".grid.png.*"))  # no temporary file left behind


def test_grid_cells_show_box_and_occlusion():
    image, box = default_image()
    assert image.shape == (512, 512, 3) and box == DEFAULT_IMAGE_BOX
    import occluders as occ

    rows = [("rect", occ.Rectangle())]
    grid = preview_grid(image, box, rows, [0.0, 0.5], seed=1, cell=256)
    left = 110  # label column
    cell0 = grid[28 + 22 : 28 + 22 + 256, left : left + 256]
    cell1 = grid[28 + 22 : 28 + 22 + 256, left + 262 : left + 262 + 256]
    green = (cell0[..., 1] > 200) & (cell0[..., 0] < 30) & (cell0[..., 2] < 30)
    assert green.sum() > 500  # the box outline
    assert (cell1.sum(axis=2) == 0).mean() > 0.15  # half of a box with ~47% of the area is black


def test_preview_is_deterministic_and_takes_options(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    src = tmp_path / "in.png"
    Image.fromarray(np.full((120, 90, 3), 200, np.uint8)).save(src)
    args = [str(src), "--bbox", "10", "10", "80", "110", "--kinds", "circles", "bars"]
    args += ["--degrees", "0.2", "0.6", "--seed", "3", "--fill", "white", "--cell", "64"]
    assert main(["preview", *args, "--out", str(a)]) == 0
    assert main(["preview", *args, "--out", str(b)]) == 0
    ia, ib = np.asarray(Image.open(a)), np.asarray(Image.open(b))
    np.testing.assert_array_equal(ia, ib)
    assert (ia == 0).sum() < (ia == 255).sum()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--degrees", "1.5"], "degree must be in [0, 1]"),
        (["--bbox", "600", "0", "700", "10"], "does not overlap"),
        (["missing.png"], "cannot read image"),
        (["--kinds", "objects"], "--kinds objects needs --bank BANK"),
        (["--out", "grid.txt"], "cannot tell an image format"),
    ],
)
def test_preview_errors(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        status = main(["preview", *args])
    except SystemExit as e:  # argparse usage errors
        status = e.code
    assert status == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("*.png"))


def test_console_script_runs(tmp_path):
    exe = shutil.which("occluders", path=os.path.dirname(sys.executable)) or shutil.which(
        "occluders"
    )
    assert exe, "the occluders console script is not installed"
    out = tmp_path / "p.png"
    done = subprocess.run(
        [exe, "preview", "--out", str(out), "--degrees", "0.3", "--kinds", "bars"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "wrote" in done.stdout
    assert Image.open(out).format == "PNG"
    help_text = subprocess.run(
        [exe, "preview", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for option in ("--bbox", "--kinds", "--degrees", "--seed", "--out", "--fill", "IMAGE"):
        assert option in help_text
