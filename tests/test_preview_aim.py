"""occluders preview --aim JOINT ... [--joint-radius R] and preview_grid(aim=, joint_radius=)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders.cli import main
from occluders.preview import preview_grid

ROOT = Path(__file__).resolve().parents[1]
GREY = np.full((120, 100, 3), 128, np.uint8)
BOX = (10, 5, 90, 115)
KEYPOINTS = np.array([[50.0, 20.0, 2], [30.0, 60.0, 2], [70.0, 60.0, 2], [50.0, 100.0, 0]])
YELLOW = np.array([255, 220, 0])


def _count(image, colour, tol=40):
    return int((np.abs(image.astype(int) - colour).max(axis=2) <= tol).sum())


def test_each_cell_is_the_aimed_call():
    aim = occ.Aim([0], skeleton=None)
    results = []

    def recording(*args, **kwargs):
        results.append(occ.Circles(count=1)(*args, **kwargs))
        return results[-1]

    preview_grid(GREY, BOX, [("c", recording)], [0.05], seed=1, cell=60, keypoints=KEYPOINTS,
                 aim=aim)  # fmt: skip
    (res,) = results
    assert res.aimed == (0,) and res.occluded(KEYPOINTS)[0]
    again = occ.Circles(count=1)(
        GREY, BOX, degree=0.05, rng=np.random.default_rng((1, 0, 0)), aim=aim, keypoints=KEYPOINTS
    )
    np.testing.assert_array_equal(res.mask, again.mask)


def test_joint_radius_measures_on_the_joints_neighbourhood():
    aim = occ.Aim([1, 2], skeleton=None)
    results = []

    def recording(*args, **kwargs):
        results.append(occ.Rectangles()(*args, **kwargs))
        return results[-1]

    grid = preview_grid(GREY, BOX, [("r", recording)], [0.6], cell=60, keypoints=KEYPOINTS,
                        aim=aim, joint_radius=0.1)  # fmt: skip
    (res,) = results
    region = aim.region(GREY.shape, KEYPOINTS, BOX, radius=0.1)
    np.testing.assert_array_equal(res.region, region)
    assert abs(res.degree - 0.6) <= 0.005
    assert _count(grid, YELLOW) > 20  # the neighbourhood's outline
    with pytest.raises(ValueError, match="joint_radius"):
        preview_grid(GREY, BOX, [("r", recording)], [0.6], keypoints=KEYPOINTS, joint_radius=0.1)
    with pytest.raises(ValueError, match="keypoints"):
        preview_grid(GREY, BOX, [("r", recording)], [0.6], aim=aim)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--aim", "head"], "--keypoints"),
        (["--joint-radius", "0.1"], "--aim"),
        (["--aim", "hed", "--keypoints", "KP"], "--aim"),
        (["--aim", "head", "--keypoints", "KP", "--joint-radius", "0"], "--joint-radius"),
    ],
)
def test_cli_refuses_aims_it_cannot_honour(tmp_path, capsys, extra, words):
    kp = ROOT / "docs/images/astronaut_keypoints.json"
    extra = [str(kp) if a == "KP" else a for a in extra]
    try:
        status = main(["preview", *extra, "--out", str(tmp_path / "o.png")])
    except SystemExit as e:  # argparse's own refusal of a bad value
        status = e.code
    assert status == 2
    assert words in capsys.readouterr().err


def test_the_docs_joints_figure_is_made_as_the_docs_say(tmp_path):
    keypoints = json.loads((ROOT / "docs/images/astronaut_keypoints.json").read_text())
    rows = np.array(keypoints["keypoints"], float)
    assert rows.shape == (17, 3) and set(rows[:, 2]) <= {0, 1, 2}
    assert (rows[11:, 2] == 0).all()  # hips, knees and ankles are out of the photograph
    out = tmp_path / "preview_joints.jpg"
    args = ["preview", "--keypoints", str(ROOT / "docs/images/astronaut_keypoints.json")]
    args += ["--aim", "head", "--joint-radius", "0.1", "--show-mask", "--no-progress"]
    assert main([*args, "--out", str(out)]) == 0
    grid = cv2.imread(str(out))
    assert grid is not None and grid.shape[0] > 1000
