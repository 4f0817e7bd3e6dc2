"""The command line speaks the user's terms: option names, the user's paths, the right usage."""

from __future__ import annotations

import argparse
import io
import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import numpy as np
import pytest
from PIL import Image

import occluders as occ
from occluders.cli import args as cli_args
from occluders.cli import main
from occluders.cli.args import load_image as _load_image


def _run(args, capsys):
    try:
        status = main(args)
    except SystemExit as e:  # argparse errors
        status = e.code
    return status, capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--seed", "-1"], "argument --seed: must be a non-negative integer; got -1"),
        (["--degrees", "1.5"], "argument --degrees: " + cli_args.degree_message("1.5")),
        (["--cell", "0"], "argument --cell: must be an integer from 16 to 4096; got 0"),
        (["--cell", "100000"], "argument --cell: must be an integer from 16 to 4096; got 100000"),
        (["--kinds", "objects"], "--kinds objects needs --bank BANK"),
        (["--samples", "3"], "--samples applies only to --albumentations previews"),
    ],
)
def test_preview_messages_name_the_option(args, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, err = _run(["preview", *args], capsys)
    assert status == 2
    assert needle in err
    assert "pass bank=PATH" not in err
    if args[0] in ("--seed", "--degrees", "--cell"):
        # The subcommand's usage, not the top-level one.
        assert err.startswith("usage: occluders preview")
    assert not list(tmp_path.glob("*.png"))


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--seed", "-1"], "argument --seed: must be a non-negative integer; got -1"),
        (["--seed", "x"], "argument --seed: must be a non-negative integer; got x"),
        (["--degrees", "1.5"], "argument --degrees: " + cli_args.degree_message("1.5")),
        (["--degrees", "half"], "argument --degrees: " + cli_args.degree_message("half")),
    ],
)
def test_preview_and_robustness_word_shared_options_alike(
    args, needle, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data.json").write_text("[]")
    for command in (["preview"], ["robustness", "data.json"]):
        status, err = _run([*command, *args], capsys)
        assert status == 2
        assert err.startswith(f"usage: occluders {command[0]}")
        assert err.rstrip("\n").splitlines()[-1] == f"occluders {command[0]}: error: {needle}"
    assert not list(tmp_path.glob("*.png")) and not (tmp_path / "robustness").exists()


def test_the_shared_degree_validator_words_every_command_alike():
    with pytest.raises(argparse.ArgumentTypeError) as e:
        cli_args.degree("1.5")
    assert str(e.value) == cli_args.degree_message("1.5") == "a degree must be in [0, 1]; got 1.5"
    assert cli_args.degree("0.25") == 0.25
    with pytest.raises(argparse.ArgumentTypeError, match="a degree must be in"):
        cli_args.degree("half")


def test_out_in_a_missing_directory_names_the_users_path(tmp_path, capsys):
    target = tmp_path / "nonexistent_dir" / "x.png"
    status, err = _run(["preview", "--cell", "32", "--out", str(target)], capsys)
    assert status == 2
    assert f"cannot write {str(target)!r}" in err and "does not exist" in err
    assert ".x.png." not in err  # not the temporary file's name
    assert not (tmp_path / "nonexistent_dir").exists()


def test_out_below_a_file_says_it_is_not_a_directory(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    target = tmp_path / "afile" / "x.png"
    status, err = _run(["preview", "--out", str(target)], capsys)
    assert status == 2 and f"{str(tmp_path / 'afile')!r} is a file, not a directory" in err


def test_a_decompression_bomb_is_a_clear_error(tmp_path, capsys, monkeypatch):
    path = tmp_path / "big.png"
    Image.fromarray(np.zeros((100, 100), np.uint8)).save(path)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # 10,000 pixels: over twice the limit
    status, err = _run(["preview", str(path), "--out", str(tmp_path / "p.png")], capsys)
    assert status == 2 and f"cannot read image {str(path)!r}" in err and "Traceback" not in err
    assert not (tmp_path / "p.png").exists()


def test_a_keypoint_file_without_keypoints_is_rejected(tmp_path, capsys):
    bad = tmp_path / "notimage.txt"
    bad.write_text("this is not a keypoint file\n")
    status, err = _run(
        ["preview", "--keypoints", str(bad), "--out", str(tmp_path / "p.png")], capsys
    )
    assert status == 2
    assert "cannot read keypoints" in err and "no keypoints" in err
    assert not (tmp_path / "p.png").exists()


# -- images are loaded as they are ------------------------------------------------------------


def test_a_uint16_png_keeps_its_dtype_and_values(tmp_path):
    values = np.linspace(0, 65535, 64 * 48).reshape(48, 64).astype(np.uint16)
    path = tmp_path / "deep.png"
    Image.fromarray(values).save(path)
    loaded = _load_image(str(path))
    assert loaded.dtype == np.uint16 and loaded.shape == (48, 64)
    np.testing.assert_array_equal(loaded, values)
    assert (loaded == 65535).mean() < 0.01  # not saturated


def test_a_grayscale_image_stays_grayscale_and_noise_is_grey(tmp_path, capsys):
    grey = np.random.default_rng(0).integers(0, 256, (64, 80), dtype=np.uint8)
    path = tmp_path / "grey.png"
    Image.fromarray(grey).save(path)
    loaded = _load_image(str(path))
    assert loaded.dtype == np.uint8 and loaded.shape == (64, 80)
    np.testing.assert_array_equal(loaded, grey)
    out = tmp_path / "p.png"
    args = ["preview", str(path), "--fill", "noise", "--kinds", "rectangle", "--degrees", "0.5"]
    assert main([*args, "--cell", "64", "--out", str(out)]) == 0
    res = occ.Rectangle(fill="noise")(loaded, None, degree=0.5, rng=0)
    assert res.image.ndim == 2  # the noise is drawn in the image's one channel


def test_rgb_and_rgba_images_keep_their_channels(tmp_path):
    rgba = np.random.default_rng(1).integers(0, 256, (20, 30, 4), dtype=np.uint8)
    Image.fromarray(rgba).save(tmp_path / "a.png")
    np.testing.assert_array_equal(_load_image(str(tmp_path / "a.png")), rgba)
    Image.fromarray(rgba[..., :3]).save(tmp_path / "b.png")
    np.testing.assert_array_equal(_load_image(str(tmp_path / "b.png")), rgba[..., :3])


# -- progress bars ----------------------------------------------------------------------------


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


@pytest.mark.parametrize(
    ("tty", "no_progress", "shown"),
    [(True, False, True), (True, True, False), (False, False, False), (False, True, False)],
)
def test_one_progress_rule(tty, no_progress, shown):
    assert cli_args.progress_enabled(no_progress, stream=_Stream(tty)) is shown


def test_every_command_with_a_bar_takes_no_progress():
    from occluders.cli import build_parser

    parser = build_parser()
    for argv in (
        ["preview", "--no-progress"],
        ["bank", "from-folder", "DIR", "--out", "B", "--no-progress"],
        ["robustness", "DATA", "--no-progress"],
    ):
        args = parser.parse_args(argv)
        assert args.no_progress is True


# -- previews of saved pipelines show what training does ------------------------------------


def test_a_pipeline_without_bbox_params_occludes_the_whole_image_as_in_training():
    import albumentations as A

    from occluders.albumentations import Occlude
    from occluders.preview import pipeline_grid

    image = np.full((80, 60, 3), 200, np.uint8)
    t = Occlude(kind="rectangle", degree=0.5, p=1.0)
    pipeline_grid(image, A.Compose([t]), samples=1, cell=60, bbox=(10, 10, 30, 30))
    occlusion = t.params["occlusion"]
    assert occlusion.box == (0, 0, 60, 80)  # the whole image, as training would occlude
    # With bbox_params, the person box is used.
    t = Occlude(kind="rectangle", degree=0.5, p=1.0)
    box_pipeline = A.Compose([t], bbox_params=A.BboxParams(format="coco"))
    pipeline_grid(image, box_pipeline, samples=1, cell=60, bbox=(10, 10, 30, 30))
    assert t.params["occlusion"].box == (10, 10, 30, 30)
    # Under Occlude(bbox=KEY), the box comes under that key.
    t = Occlude(kind="rectangle", degree=0.5, p=1.0, bbox_key="person_box")
    pipeline_grid(image, A.Compose([t]), samples=1, cell=60, bbox=(10, 10, 30, 30))
    assert t.params["occlusion"].box == (10, 10, 30, 30)
