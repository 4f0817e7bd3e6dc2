"""``occluders preview --video``: an animated GIF of clips, one row per motion."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from occluders.cli import main
from occluders.preview import default_image, preview_clip, preview_clip_of
from occluders.video import MOTIONS


def test_preview_video_writes_one_gif_frame_per_clip_frame(tmp_path, capsys):
    out = tmp_path / "clips.gif"
    args = ["preview", "--video", "--kinds", "circles", "bars", "--frames", "4", "--cell", "64"]
    assert main([*args, "--out", str(out)]) == 0
    assert "5 motions x 2 kind(s), 4 frames at degree 0.3" in capsys.readouterr().out
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == 4
        first = np.asarray(gif.convert("RGB"))
        gif.seek(3)
        last = np.asarray(gif.convert("RGB"))
    assert first.shape == last.shape and not np.array_equal(first, last)  # it moves


def test_preview_clip_labels_each_frame_with_its_degree():
    image, box = default_image()
    clip, boxes = preview_clip_of(image, box, frames=5, cell=64, step=2)
    assert clip.shape == (5, 64, 64, 3) and boxes.shape == (5, 4)
    assert (np.diff(boxes[:, 0]) >= 0).all() and boxes[-1, 0] > boxes[0, 0]  # the box drifts
    panned, _ = preview_clip_of(image, box, frames=5, cell=64, step=2, pan=True)
    assert not np.array_equal(panned[0], panned[-1])
    grids = preview_clip(clip, boxes, [("circles", "circles")], MOTIONS, 0.3, seed=0)
    assert grids.shape[0] == 5 and grids.dtype == np.uint8
    again = preview_clip(clip, boxes, [("circles", "circles")], MOTIONS, 0.3, seed=0)
    np.testing.assert_array_equal(grids, again)


@pytest.mark.parametrize(
    "args,message",
    [
        (["--video", "--out", "clips.png"], "give --out a .gif name"),
        (["--video", "--out", "c.gif", "--kinds", "objects"], "--kinds objects needs --bank"),
        (["--video", "--out", "c.gif", "--samples", "2"], "--samples do(es) not apply"),
        (["--frames", "4", "--out", "grid.png"], "--frames applies only to --video"),
    ],
)
def test_preview_video_errors(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        status = main(["preview", *args])
    except SystemExit as e:
        status = e.code
    assert status == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("*.gif")) and not list(tmp_path.glob("*.png"))
