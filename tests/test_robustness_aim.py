"""Robustness with occluders aimed at joints: which joints a model depends on."""

from __future__ import annotations

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb

H = W = 256
BOX = (40, 16, 216, 240)
RELATIVE = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),
    (0.63, 0.95), (0.37, 0.95),
])  # fmt: skip
X0, Y0, X1, Y1 = BOX
KEYPOINTS = RELATIVE * (X1 - X0, Y1 - Y0) + (X0, Y0)
LEGS = (11, 12, 13, 14, 15, 16)
HEAD = (0, 1, 2, 3, 4)


def _samples(n: int = 4) -> list[rb.Sample]:
    rng = np.random.default_rng(0)
    return [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, KEYPOINTS, KEYPOINTS)
        for _ in range(n)
    ]


def _predict(images):
    """Finds every keypoint unless its pixel is black (occluded), then misses it by 10 px."""
    rows, cols = KEYPOINTS[:, 1].astype(int), KEYPOINTS[:, 0].astype(int)
    return [KEYPOINTS + 10.0 * (im[rows, cols] == 0).all(-1)[:, None] for im in images]


def _error(prediction, sample):
    return np.linalg.norm(prediction - sample.target, axis=-1)


def test_aimed_cases_centre_their_shapes_on_the_chosen_joints():
    aim = occ.Aim("legs")
    covered = {"legs": 0, "head": 0}
    for _, res in rb.occluded_test_set(_samples(), ("circles", "bars"), (0.2,), aim=aim):
        assert res.aimed is not None and set(res.aimed) <= set(LEGS)
        assert abs(res.degree - 0.2) <= 0.005  # still the box's degree
        flags = res.occluded(KEYPOINTS)
        covered["legs"] += int(flags[list(LEGS)].sum())
        covered["head"] += int(flags[list(HEAD)].sum())
    assert covered["legs"] >= 3 * max(covered["head"], 1)


def test_aimed_cases_keep_the_cases_seeds():
    plain = [c for c, _ in rb.occluded_test_set(_samples(2), ("rectangles",), (0.3,))]
    aimed = [
        c for c, _ in rb.occluded_test_set(_samples(2), ("rectangles",), (0.3,), aim=occ.Aim(13))
    ]
    assert [c.seed for c in plain] == [c.seed for c in aimed]


def test_the_degree_of_the_joints_neighbourhood():
    aim = occ.Aim("left_leg")
    for case, res in rb.occluded_test_set(
        _samples(), ("circles", "rectangle", "bars"), (0.0, 0.5, 0.9), aim=aim, joint_radius=0.15
    ):
        region = aim.region(res.image.shape, KEYPOINTS, BOX, radius=0.15)
        np.testing.assert_array_equal(res.region, region)
        assert res.degree == pytest.approx(res.mask[region].mean())
        assert abs(res.degree - case.requested) <= 0.005
        assert case.degree == res.degree


def test_per_joint_curves_show_which_joints_the_model_depends_on():
    table = rb.evaluate(
        _predict, _samples(), _error, kinds=("circles",), degrees=(0.0, 0.3, 0.9),
        aim=occ.Aim("legs"), joint_radius=0.1, per_joint=True, bootstrap=10, progress=False,
    )  # fmt: skip
    knee = [table.get("circles", d, "error[13]").mean for d in (0.0, 0.3, 0.9)]
    nose = [table.get("circles", d, "error[0]").mean for d in (0.0, 0.3, 0.9)]
    assert knee[0] == 0.0 and knee[0] < knee[1] < knee[2] == pytest.approx(10 * np.sqrt(2), abs=3)
    assert nose == [0.0, 0.0, 0.0]
    degree = table.get("circles", 0.9, "degree")
    assert abs(degree.mean - 0.9) <= 0.005  # the legs' neighbourhoods, 90% covered


def test_bad_aims_are_refused_by_name():
    samples = _samples(1)
    with pytest.raises(TypeError, match="aim"):
        list(rb.occluded_test_set(samples, ("circles",), (0.3,), aim="legs"))
    with pytest.raises(ValueError, match=r"joint_radius.*aim"):
        list(rb.occluded_test_set(samples, ("circles",), (0.3,), joint_radius=0.1))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="joint_radius"):
            list(
                rb.occluded_test_set(
                    samples, ("circles",), (0.3,), aim=occ.Aim(0), joint_radius=bad
                )
            )
    no_keypoints = [rb.Sample(samples[0].image, BOX)]
    with pytest.raises(ValueError, match=r"sample 0.*keypoints"):
        list(rb.occluded_test_set(no_keypoints, ("circles",), (0.3,), aim=occ.Aim(0)))
    region = np.zeros((H, W), bool)
    region[50:200, 60:200] = True
    with_region = [rb.Sample(samples[0].image, BOX, KEYPOINTS, region=region)]
    with pytest.raises(ValueError, match=r"sample 0.*region.*joint_radius"):
        list(
            rb.occluded_test_set(
                with_region, ("circles",), (0.3,), aim=occ.Aim(0), joint_radius=0.1
            )
        )
    missing = KEYPOINTS.copy()
    missing[list(LEGS)] = np.nan
    with pytest.raises(ValueError, match=r"sample 0.*no joint"):
        list(
            rb.occluded_test_set(
                [rb.Sample(samples[0].image, BOX, missing)], ("circles",), (0.3,),
                aim=occ.Aim("legs"), joint_radius=0.1,
            )
        )  # fmt: skip


MODEL = """
import numpy as np

KP = np.array({kp})


def predict(images):
    rows, cols = KP[:, 1].astype(int), KP[:, 0].astype(int)
    return [KP + 10.0 * (im[rows, cols] == 0).all(-1)[:, None] for im in images]
"""


def test_the_command_line_aims_and_measures_on_the_joints(tmp_path, capsys):
    import csv
    import json

    from PIL import Image

    from occluders.cli import main

    rng = np.random.default_rng(1)
    items = []
    for i in range(3):
        Image.fromarray(rng.integers(1, 256, (H, W, 3), dtype=np.uint8)).save(tmp_path / f"{i}.png")
        items.append({"image": f"{i}.png", "bbox": list(BOX), "keypoints": KEYPOINTS.tolist()})
    (tmp_path / "data.json").write_text(json.dumps(items))
    (tmp_path / "model.py").write_text(MODEL.format(kp=KEYPOINTS.tolist()))
    args = ["robustness", str(tmp_path / "data.json"), "--out", str(tmp_path / "out")]
    args += ["--predict", f"{tmp_path / 'model.py'}:predict", "--kinds", "circles"]
    args += ["--degrees", "0", "0.9", "--aim", "left_leg", "--joint-radius", "0.1"]
    args += ["--per-joint", "--bootstrap", "0", "--no-plot", "--quiet"]
    assert main(args) == 0
    with open(tmp_path / "out" / "table.csv") as f:
        rows = {(r["degree"], r["metric"]): float(r["mean"]) for r in csv.DictReader(f)}
    assert abs(rows[("0.9", "degree")] - 0.9) <= 0.005  # of the left leg's neighbourhood
    assert rows[("0.9", "error[13]")] >= 10 * np.sqrt(2) * 2 / 3  # the left knee: 2 in 3 or more
    assert rows[("0.0", "error[13]")] == 0.0
    assert rows[("0.9", "error[0]")] == 0.0  # the nose is never covered
    for bad, words in (
        (["--aim", "left_kne"], "--aim"),
        (["--joint-radius", "0.1"], "--aim"),
    ):
        base = [*args[: args.index("--aim")], "--per-joint", "--no-plot", "--quiet", "--overwrite"]
        assert main(base + bad) == 2
        assert words in capsys.readouterr().err
