"""occluders preview: --show-mask, --keypoints FILE and --albumentations PIPELINE."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import json

import albumentations as A
import cv2
import numpy as np
import pytest
from PIL import Image

import occluders as occ
from occluders.albumentations import Occlude
from occluders.cli import main
from occluders.preview import load_keypoints, pipeline_grid, preview_grid, to_rgb8

GREY = np.full((80, 60, 3), 128, np.uint8)
BOX = (10, 10, 50, 70)
TINT = np.array([140, 0, 140])  # black under the 55 % magenta overlay
RED = np.array([235, 30, 30])
CYAN = np.array([0, 200, 255])


def _count(image, colour, tol=12):
    return int((np.abs(image.astype(int) - colour).max(axis=2) <= tol).sum())


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# -- keypoint files ---------------------------------------------------------------------------


def test_keypoint_files_in_every_documented_form(tmp_path):
    expected = np.array([[1.0, 2.0, 2.0], [3.5, 4.0, 1.0]])
    forms = {
        "rows.json": json.dumps([[1, 2], [3.5, 4, 1]]),
        "coco.json": json.dumps([1, 2, 2, 3.5, 4, 1]),
        "object.json": json.dumps({"keypoints": [1, 2, 2, 3.5, 4, 1], "num_keypoints": 2}),
        "rows_object.json": json.dumps({"keypoints": [[1, 2, 2], [3.5, 4, 1]]}),
        "plain.csv": "1,2\n3.5,4,1\n",
        "header.csv": "x,y,v\n1, 2, 2\n\n3.5,4,1\n",
        "points.txt": "1,2,2\n3.5,4,1",
    }
    for name, text in forms.items():
        np.testing.assert_array_equal(load_keypoints(_write(tmp_path, name, text)), expected)
    assert load_keypoints(_write(tmp_path, "empty.json", "[]")).shape == (0, 3)


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("bad.json", "[[1, 2", "not valid JSON"),
        ("flat.json", "[1, 2, 3, 4]", "flat list"),
        ("row.json", "[[1, 2, 3, 4]]", r"rows \[x, y\]"),
        ("text.json", '[["a", 2]]', r"rows \[x, y\]"),
        ("dict.json", '{"points": []}', "no 'keypoints' key"),
        ("nan.csv", "1,nan\n", "non-finite"),
        ("cols.csv", "1\n", "line 1"),
        ("words.csv", "x,y\n1,2\nthree,4\n", "line 3"),
    ],
)
def test_bad_keypoint_files_are_clear_errors(tmp_path, name, text, match):
    with pytest.raises(ValueError, match=match):
        load_keypoints(_write(tmp_path, name, text))


def test_bad_keypoint_file_exits_with_status_2(tmp_path, capsys):
    path = _write(tmp_path, "bad.json", "{")
    out = tmp_path / "p.png"
    assert main(["preview", "--keypoints", path, "--out", str(out), "--cell", "32"]) == 2
    assert "cannot read keypoints" in capsys.readouterr().err
    assert not out.exists()
    missing = str(tmp_path / "missing.json")
    assert main(["preview", "--keypoints", missing, "--out", str(out)]) == 2


# -- the kinds grid ---------------------------------------------------------------------------


def test_show_mask_tints_exactly_the_occluded_cells():
    rows = [("rectangle", occ.Rectangle())]
    plain = preview_grid(GREY, BOX, rows, [0.5], cell=60)
    masked = preview_grid(GREY, BOX, rows, [0.5], cell=60, show_mask=True)
    assert plain.shape == masked.shape
    assert _count(plain, TINT) == 0
    # The tint covers the black occluder: same pixels, up to resizing at the edges. The cell's
    # image is at rows 50:110 (below the header and caption), columns 110:155.
    cell = (slice(50, 110), slice(110, 155))
    tinted = np.abs(masked[cell].astype(int) - TINT).max(axis=2) <= 12
    black = plain[cell].max(axis=2) <= 40
    # Cell (0, 0) is 60 px tall at scale 0.75: half of the 40x60 box, about 675 pixels.
    assert 0.8 * 675 <= tinted.sum() <= 1.1 * 675
    assert (tinted & black).sum() >= 0.95 * tinted.sum()
    assert (tinted & black).sum() >= 0.9 * black.sum()


def test_keypoints_are_marked_occluded_or_visible():
    # A full occlusion of the box: keypoints inside are occluded, the one outside is not.
    keypoints = np.array([[20.0, 20.0, 2], [40.0, 60.0, 2], [5.0, 75.0, 2], [30.0, 30.0, 0]])
    rows = [("rectangle", occ.Rectangle())]
    grid = preview_grid(GREY, BOX, rows, [1.0], cell=120, keypoints=keypoints)
    assert _count(grid, RED) > 0 and _count(grid, CYAN) > 0
    without = preview_grid(GREY, BOX, rows, [1.0], cell=120)
    assert _count(without, RED) == 0 and _count(without, CYAN) == 0
    # Only visible keypoints: no red; the unlabelled one (v = 0) is not drawn at all.
    none_hidden = preview_grid(GREY, BOX, rows, [0.0], cell=120, keypoints=keypoints)
    assert _count(none_hidden, RED) == 0
    single = preview_grid(GREY, BOX, rows, [0.0], cell=120, keypoints=keypoints[:1])
    assert _count(none_hidden, CYAN) == pytest.approx(3 * _count(single, CYAN), rel=0.2)


def test_cli_writes_the_grid_with_the_new_options(tmp_path, capsys):
    kp = _write(tmp_path, "kp.csv", "x,y\n200,100\n190,130\n150,250\n")
    out = tmp_path / "grid.png"
    args = ["preview", "--show-mask", "--keypoints", kp, "--kinds", "circles", "bars"]
    args += ["--degrees", "0.3", "0.6", "--cell", "64", "--seed", "3", "--out", str(out)]
    assert main(args) == 0
    assert "2 kind(s) x 2 degree(s)" in capsys.readouterr().out
    grid = np.asarray(Image.open(out))
    assert grid.ndim == 3 and _count(grid, TINT, tol=40) > 0
    # The existing options keep working alongside.
    image = tmp_path / "in.png"
    Image.fromarray(GREY).save(image)
    out2 = tmp_path / "grid2.png"
    args = ["preview", str(image), "--bbox", "10", "10", "50", "70", "--fill", "white"]
    assert main([*args, "--cell", "40", "--out", str(out2), "--show-mask"]) == 0
    assert out2.exists()


# -- albumentations pipelines -----------------------------------------------------------------


def _pipeline(**kw):
    return A.Compose(
        [
            Occlude(kind="rectangle", degree=(0.3, 0.6), p=1.0),
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.8, 1.0), p=1.0),
        ],
        bbox_params=A.BboxParams(format="coco", label_fields=["labels"]),
        keypoint_params=A.KeypointParams(format="xy", label_fields=["visibility"]),
        **kw,
    )


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".json"])
def test_cli_previews_a_saved_pipeline(tmp_path, capsys, suffix):
    path = tmp_path / f"pipe{suffix}"
    A.save(_pipeline(), str(path), data_format="json" if suffix == ".json" else "yaml")
    kp = _write(tmp_path, "kp.json", json.dumps([[200, 100], [190, 130, 2], [300, 400, 1]]))
    out = tmp_path / "pipe.png"
    args = ["preview", "--albumentations", str(path), "--samples", "3", "--show-mask"]
    assert main([*args, "--keypoints", kp, "--cell", "64", "--out", str(out)]) == 0
    assert f"3 sample(s) of {path}" in capsys.readouterr().out
    grid = np.asarray(Image.open(out))
    assert grid.shape[1] == 6 + 4 * (64 + 6)  # the input and 3 samples
    assert _count(grid, TINT, tol=40) > 0


def test_pipeline_grid_runs_the_pipeline_with_pixel_boxes_and_moves_the_mask():
    image = np.random.default_rng(0).integers(60, 200, (90, 70, 3), dtype=np.uint8)
    keypoints = np.array([[x, y, 2.0] for x in range(12, 48, 6) for y in range(12, 66, 6)])
    pipeline = A.Compose(
        [Occlude(kind="bars", degree=0.5, p=1.0), A.HorizontalFlip(p=1.0)],
        bbox_params=A.BboxParams(format="yolo"),
        keypoint_params=A.KeypointParams(format="xy"),
    )
    grid = pipeline_grid(image, pipeline, samples=2, cell=70, bbox=BOX, keypoints=keypoints)
    assert grid.shape[1] == 6 + 3 * (round(70 * 70 / 90) + 6)  # the longer side is 70
    assert _count(grid, RED) > 0  # occluded keypoints found through the moved mask
    again = pipeline_grid(image, pipeline, samples=2, cell=70, bbox=BOX, keypoints=keypoints)
    np.testing.assert_array_equal(grid, again)  # seeded
    other = pipeline_grid(image, pipeline, samples=2, seed=1, cell=70, bbox=BOX)
    assert not np.array_equal(grid, other)
    # A single transform works too, and float outputs are shown.
    single = pipeline_grid((image / 255.0).astype(np.float32), Occlude(p=1.0), samples=1, cell=40)
    assert single.dtype == np.uint8


@pytest.mark.parametrize(
    "keypoint_params",
    [None, A.KeypointParams(format="xy")],
    ids=["none", "no label fields"],
)
def test_previewing_a_pipeline_warns_of_no_field_the_preview_adds(keypoint_params):
    import warnings

    pipeline = A.Compose(
        [Occlude(kind="bars", degree=0.5, p=1.0), Occlude(kind="circles", visibility="v", p=1.0)],
        keypoint_params=keypoint_params,
    )
    keypoints = np.array([[20.0, 30.0, 2.0], [40.0, 50.0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pipeline_grid(GREY, pipeline, samples=2, cell=40, bbox=BOX, keypoints=keypoints)


def test_pipeline_errors_exit_with_status_2(tmp_path, capsys):
    out = tmp_path / "p.png"
    missing = str(tmp_path / "none.yaml")
    assert main(["preview", "--albumentations", missing, "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    garbage = _write(tmp_path, "garbage.json", json.dumps({"transform": {"x": 1}}))
    assert main(["preview", "--albumentations", garbage, "--out", str(out)]) == 2
    assert "cannot load the albumentations pipeline" in capsys.readouterr().err
    for name, text in (("broken.yaml", "a: ["), ("deep.json", "[" * 100_000 + "]" * 100_000)):
        bad = _write(tmp_path, name, text)
        assert main(["preview", "--albumentations", bad, "--out", str(out)]) == 2
        assert "cannot load the albumentations pipeline" in capsys.readouterr().err
    assert main(["preview", "--albumentations", str(tmp_path), "--out", str(out)]) == 2
    assert "is a directory, not a pipeline file" in capsys.readouterr().err
    path = tmp_path / "pipe.json"
    A.save(_pipeline(), str(path))
    args = ["preview", "--albumentations", str(path), "--out", str(out)]
    assert main([*args, "--kinds", "circles"]) == 2
    assert "do not apply" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main([*args, "--samples", "0"])
    assert e.value.code == 2
    assert "argument --samples: must be an integer of at least 1" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("channels", [1, 2, 4])
def test_a_pipeline_preview_shows_an_input_of_any_channel_count(channels, tmp_path, capsys):
    # Grey, grey and alpha, RGBA: the input cell shows the image as the samples are shown.
    image = np.random.default_rng(0).integers(1, 255, (60, 80, channels), dtype=np.uint8)
    grid = pipeline_grid(image, Occlude(kind="bars", p=1.0), samples=1, cell=40)
    assert grid.shape == (28 + 30 + 22 + 6, 6 + 2 * (40 + 6), 3)
    shown = grid[28 + 22 : 28 + 22 + 30, 6 : 6 + 40]
    expected = cv2.resize(to_rgb8(image), (40, 30), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(shown, expected)
    # An RGBA photo on the command line, as read from its file.
    path = tmp_path / "rgba.png"
    Image.fromarray(np.dstack([image[..., :1]] * 3 + [np.full((60, 80, 1), 200, np.uint8)])).save(
        path
    )
    pipe = tmp_path / "pipe.json"
    A.save(A.Compose([Occlude(p=1.0)]), str(pipe), data_format="json")
    out = tmp_path / "grid.png"
    assert main(["preview", "--albumentations", str(pipe), str(path), "--out", str(out)]) == 0
    assert np.asarray(Image.open(out)).shape[2] == 3
