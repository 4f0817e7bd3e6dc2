"""``occluders robustness --clips``: the command line of the clip evaluation."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
from PIL import Image

import occluders as occ
from occluders import robustness as rb
from occluders.cli import main
from occluders.cli import robustness as cli_robustness
from occluders.robustness.shards import shard_name

T, H, W = 6, 32, 32
N = 3
MISS = 5.0  # how far the toy model is off on a keypoint whose pixel is covered
BOXES = [[4 + t, 6, 24 + t, 28] for t in range(T)]  # the person moves one pixel per frame
BASE = np.array([[10.5, 12.5], [16.5, 20.5], [20.5, 24.5]])
KP = BASE[None] + np.stack([np.arange(T, dtype=float), np.zeros(T)], -1)[:, None]  # (T, K, 2)

MODEL = f"""
import numpy as np

KP = np.array({KP.tolist()})


def hidden(clip):
    x, y = KP[..., 0].astype(int), KP[..., 1].astype(int)
    return (clip[np.arange(len(clip))[:, None], y, x] == 0).all(-1)


def predict(clips):
    return [KP + {MISS} * np.stack([hidden(c), 0 * hidden(c)], -1) for c in clips]


def frame_error(prediction, sample):
    return np.linalg.norm(prediction - np.asarray(sample.target), axis=-1).mean(axis=1)


def broken(clips):
    raise RuntimeError("the model broke")
"""

RUN = ("--kinds", "circles", "bars", "--motions", "static", "drift", "--degrees", "0", "0.3",
       "--speed", "1", "2", "--seed", "3", "--bootstrap", "50", "--no-plot", "--quiet")  # fmt: skip
SETTINGS = dict(
    kinds=["circles", "bars"], degrees=[0.0, 0.3], motions=["static", "drift"], speed=(1.0, 2.0),
    seed=3, bootstrap=50, progress=False,
)  # fmt: skip


def clips_of(seed=1):
    rng = np.random.default_rng(seed)
    return [rng.integers(1, 256, (T, H, W, 3), dtype=np.uint8) for _ in range(N)]


@pytest.fixture
def dataset(tmp_path):
    (tmp_path / "clips").mkdir()
    items = []
    for i, clip in enumerate(clips_of()):
        np.save(tmp_path / "clips" / f"{i}.npy", clip)
        items.append({"clip": f"clips/{i}.npy", "boxes": BOXES, "keypoints": KP.tolist(),
                      "target": KP.tolist(), "scale": 10.0 + i})  # fmt: skip
    (tmp_path / "data.json").write_text(json.dumps({"samples": items}))
    (tmp_path / "model.py").write_text(MODEL)
    return tmp_path


def model(dataset, name="predict"):
    spec = importlib.util.spec_from_file_location("clip_cli_model", dataset / "model.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


def samples(scale=True):
    return [
        rb.ClipSample(clip, BOXES, KP, KP, 10.0 + i if scale else None)
        for i, clip in enumerate(clips_of())
    ]


def cli(dataset, *args, out="out", data="data.json"):
    return main(["robustness", str(dataset / data), "--clips", "--out", str(dataset / out),
                 "--predict", f"{dataset / 'model.py'}:predict", *args])  # fmt: skip


def written(dataset, out="out"):
    return rb.Table.from_csv(dataset / out / "table.csv")


def direct(dataset, tmp_path, **options):
    """The table.csv of evaluate_clips called directly, as text."""
    table = rb.evaluate_clips(
        model(dataset), samples(), options.pop("error", rb.clip_keypoint_error),
        **{**SETTINGS, **options},
    )  # fmt: skip
    table.to_csv(tmp_path / "direct.csv")
    return table, (tmp_path / "direct.csv").read_text()


def test_the_table_is_that_of_evaluate_clips(dataset, tmp_path):
    assert cli(dataset, *RUN) == 0
    _, text = direct(dataset, tmp_path)
    assert (dataset / "out" / "table.csv").read_text() == text
    assert set(written(dataset).kinds) == {"circles/static", "circles/drift", "bars/static",
                                           "bars/drift"}  # fmt: skip
    row = written(dataset).get("bars/drift", 0.3, "error_occluded")
    assert row.mean == pytest.approx(MISS)  # the toy misses exactly the covered keypoints
    for name in ("cases.csv", "scores.csv", "robustness.json"):
        assert (dataset / "out" / name).exists()
    meta = json.loads((dataset / "out" / "robustness.json").read_text())
    assert meta["clips"] is True and meta["motions"] == ["static", "drift"]


def test_every_motion_by_default(dataset):
    assert cli(dataset, "--kinds", "bars", "--degrees", "0.3", "--no-plot", "--quiet",
               "--bootstrap", "0") == 0  # fmt: skip
    assert written(dataset).kinds == tuple(f"bars/{m}" for m in occ.video.MOTIONS)


@pytest.mark.parametrize(
    ("spec", "schedule"),
    [
        ("2:5", rb.Window(2, 5)),
        ("ramp", occ.Ramp()),
        ("ramp:0.25:0.5:0.25", occ.Ramp(floor=0.25, rise=0.5, fall=0.25)),
        ("0,0,0.5,1,1,0", np.array([0, 0, 0.5, 1, 1, 0])),
    ],
)
def test_a_schedule_gives_the_recovery_rows_of_evaluate_clips(dataset, tmp_path, spec, schedule):
    assert cli(dataset, *RUN, "--schedule", spec) == 0
    _, text = direct(dataset, tmp_path, schedule=schedule)
    assert (dataset / "out" / "table.csv").read_text() == text
    table = written(dataset)
    assert table.get("bars/drift", 0.3, "error_during").mean > 0
    if isinstance(schedule, rb.Window):
        assert table.get("bars/drift", 0.3, "error_before").mean == 0.0
        assert table.get("bars/drift", 0.3, "error_after").mean == 0.0  # the toy recovers


def test_a_ramp_occludes_every_frame_so_only_the_during_rows(dataset):
    assert cli(dataset, *RUN, "--schedule", "ramp") == 0
    metrics = {r.metric for r in written(dataset).rows}
    assert "error_during" in metrics and "error_before" not in metrics


def test_options_shared_with_images_reach_evaluate_clips(dataset, tmp_path):
    args = ("--normalize", "scale", "--pck", "0.2", "--per-joint", "--change", "--repeats", "2",
            "--with-boxes", "--batch-size", "2", "--fill", "white")  # fmt: skip
    white = MODEL.replace("== 0).all", "== 255).all")  # hidden under a white fill
    (dataset / "model.py").write_text(white.replace("(clips):", "(clips, boxes=None):"))
    assert cli(dataset, *RUN, *args) == 0
    kinds = dict(rb.resolve_kinds(["circles", "bars"], fill="white"))
    _, text = direct(dataset, tmp_path, kinds=kinds, normalize="scale", pck=0.2, per_joint=True,
                     change=True, repeats=2, with_boxes=True, batch_size=2)  # fmt: skip
    assert (dataset / "out" / "table.csv").read_text() == text
    table = written(dataset)
    assert 0 < table.get("bars/drift", 0.3, "error_occluded").mean <= MISS / 10.0
    assert table.get("bars/drift", 0.3, "error[0]").count == 2 * N * T  # pooled over frames


def test_mpjpe_and_a_custom_error_are_per_frame(dataset, tmp_path):
    assert cli(dataset, *RUN, "--error", "mpjpe") == 0
    _, text = direct(dataset, tmp_path, error=rb.clip_mpjpe)
    assert (dataset / "out" / "table.csv").read_text() == text
    assert cli(dataset, *RUN, "--error", f"{dataset / 'model.py'}:frame_error", "--overwrite") == 0
    _, text = direct(dataset, tmp_path, error=model(dataset, "frame_error"))
    assert (dataset / "out" / "table.csv").read_text() == text
    assert "failure_frame" in {r.metric for r in written(dataset).rows}


def test_a_folder_of_frames_is_the_same_clip(dataset, tmp_path):
    items = json.loads((dataset / "data.json").read_text())["samples"]
    for i, clip in enumerate(clips_of()):
        folder = dataset / "frames" / str(i)
        folder.mkdir(parents=True)
        for t in range(T):
            # Sorted by name: 8.png comes before 10.png only when padded, so pad.
            Image.fromarray(clip[t]).save(folder / f"{t:03d}.png")
        del items[i]["clip"]
        items[i]["frames"] = f"frames/{i}/"
    (dataset / "frames.json").write_text(json.dumps(items))
    assert cli(dataset, *RUN, data="frames.json", out="from_frames") == 0
    assert cli(dataset, *RUN) == 0
    a = (dataset / "from_frames" / "table.csv").read_text()
    assert a == (dataset / "out" / "table.csv").read_text()


def test_grey_and_16_bit_clips_are_read_as_rgb8(dataset):
    grey = np.random.default_rng(2).integers(1, 256, (T, H, W), dtype=np.uint8)
    np.save(dataset / "clips" / "grey.npy", grey)
    np.save(dataset / "clips" / "deep.npy", grey.astype(np.uint16) * 257)
    read = cli_robustness.load_clip_dataset(_with(dataset, 0, clip="clips/grey.npy"))
    assert read[0].clip.shape == (T, H, W, 3) and read[0].clip.dtype == np.uint8
    assert (read[0].clip == grey[..., None]).all()
    read = cli_robustness.load_clip_dataset(_with(dataset, 0, clip="clips/deep.npy"))
    assert (read[0].clip == grey[..., None]).all()


def test_defaults_boxes_the_whole_frame_and_keypoints_optional(dataset):
    items = [{"clip": f"clips/{i}.npy"} for i in range(N)]
    (dataset / "bare.json").write_text(json.dumps(items))
    read = cli_robustness.load_clip_dataset(dataset / "bare.json")
    assert (read[0].boxes == [0, 0, W, H]).all() and read[0].keypoints is None
    # Without keypoints the default error is none, and the change is measured.
    assert cli(dataset, "--kinds", "bars", "--motions", "drift", "--degrees", "0", "0.3",
               "--no-plot", "--quiet", data="bare.json") == 0  # fmt: skip
    metrics = {r.metric for r in written(dataset).rows}
    assert "change" in metrics and "error" not in metrics


def test_keypoints_marked_missing_are_nan_and_a_region_is_read(dataset):
    kp = KP.tolist()
    kp[1][0] = None
    kp[2][1] = [1.0, 2.0, 0]  # COCO's "not labelled"
    region = np.zeros((T, H, W), np.uint8)
    for t, (x0, y0, x1, y1) in enumerate(BOXES):
        region[t, y0 + 2 : y1 - 2, x0 + 2 : x1 - 2] = 255
    np.save(dataset / "region.npy", region)
    read = cli_robustness.load_clip_dataset(
        _with(dataset, 0, keypoints=kp, region="region.npy", scale=list(range(1, T + 1)))
    )
    assert np.isnan(read[0].keypoints[1, 0]).all() and np.isnan(read[0].keypoints[2, 1]).all()
    assert np.isfinite(read[0].keypoints[0]).all()
    assert read[0].region.dtype == np.bool_ and (read[0].region == (region > 0)).all()
    assert read[0].scale.tolist() == list(range(1, T + 1))


def _with(dataset, i, **fields):
    """The dataset with sample ``i``'s fields replaced (None removes one); its path."""
    items = json.loads((dataset / "data.json").read_text())["samples"]
    for key, value in fields.items():
        if value is None:
            items[i].pop(key, None)
        else:
            items[i][key] = value
    path = dataset / "edited.json"
    path.write_text(json.dumps({"samples": items}))
    return path


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ({"clip": "clips/missing.npy"}, ["sample 1", "clip", "missing.npy"]),
        ({"clip": None}, ["sample 1", "'clip'", "'frames'"]),
        ({"frames": "clips/"}, ["sample 1", "'clip' or 'frames'"]),
        ({"clip": "model.py"}, ["sample 1", "clip", "model.py"]),
        ({"clip": "flat.npy"}, ["sample 1", "clip", "(T, H, W"]),
        ({"clip": "float.npy"}, ["sample 1", "clip", "float"]),
        ({"boxes": BOXES[:3]}, ["sample 1", "boxes", "6 frames"]),
        ({"boxes": [[0, 0, 10]] * T}, ["sample 1", "boxes", "frame 0"]),
        ({"boxes": [[20, 0, 10, 10]] * T}, ["sample 1", "boxes"]),
        ({"keypoints": KP.tolist()[:2]}, ["sample 1", "keypoints", "6 frames"]),
        ({"keypoints": [[[1, 2]], *KP.tolist()[1:]]}, ["sample 1", "keypoints", "frame 1"]),
        ({"keypoints": [[["a", 2]]] * T}, ["sample 1", "keypoints", "frame 0"]),
        ({"scale": "big"}, ["sample 1", "scale"]),
        ({"scale": [1.0, 2.0]}, ["sample 1", "scale"]),
        ({"region": "flat.npy"}, ["sample 1", "region"]),
        ({"region": "nowhere.npy"}, ["sample 1", "region", "nowhere.npy"]),
        ({"image": "a.png"}, ["sample 1", "unknown", "image"]),
    ],
)
def test_bad_samples_exit_2_naming_the_sample_and_field(dataset, capsys, fields, words):
    np.save(dataset / "flat.npy", np.zeros((H, W), np.uint8))
    np.save(dataset / "float.npy", np.zeros((T, H, W, 3), np.float32))
    path = _with(dataset, 1, **fields)
    assert cli(dataset, *RUN, data=path.name) == 2
    err = capsys.readouterr().err
    assert err.startswith("occluders: error: ") and err.count("\n") == 1
    for word in words:
        assert word in err
    assert not (dataset / "out").exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--schedule", "5:9"), ["--schedule 5:9", "sample 0", "9 frames"]),
        (("--schedule", "0,1,0"), ["--schedule", "sample 0", "6"]),
        (("--write-test-set",), ["--write-test-set", "--clips"]),
        (("--normalize", "scale"), ["--normalize scale", "sample 0", "'scale'"]),
    ],
)
def test_bad_options_exit_2_naming_the_option(dataset, capsys, args, words):
    path = _with(dataset, 0, scale=None)
    assert cli(dataset, *RUN, *args, data=path.name) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err
    assert not (dataset / "out").exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--schedule", "ramp:2"), ["--schedule", "ramp"]),
        (("--schedule", "5:2"), ["--schedule", "START:STOP"]),
        (("--schedule", "soon"), ["--schedule", "ramp"]),
        (("--schedule", "0,0,0,0,0,0"), ["--schedule", "maximum 1"]),
        (("--schedule", "0,2,1"), ["--schedule", "[0, 1]"]),
        (("--speed", "3", "1"), ["--speed", "LO"]),
        (("--speed", "-1", "1"), ["--speed"]),
        (("--motions", "fly"), ["--motions", "drift"]),
    ],
)
def test_bad_clip_options_are_argument_errors(dataset, capsys, args, words):
    with pytest.raises(SystemExit) as exit_:
        cli(dataset, *args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err


@pytest.mark.parametrize("option", [("--motions", "drift"), ("--speed", "1", "2"),
                                    ("--schedule", "ramp")])  # fmt: skip
def test_clip_options_need_clips(dataset, capsys, option):
    code = main(["robustness", str(dataset / "data.json"), "--out", str(dataset / "out"),
                 *option])  # fmt: skip
    assert code == 2
    assert f"{option[0]} needs --clips" in capsys.readouterr().err


def test_clips_need_a_model(dataset, capsys):
    code = main(["robustness", str(dataset / "data.json"), "--clips", "--out",
                 str(dataset / "out")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "--clips" in err and "--predict" in err


def test_the_models_exception_exits_3(dataset, capsys):
    model_ = f"{dataset / 'model.py'}:broken"
    code = main(["robustness", str(dataset / "data.json"), "--clips", "--out",
                 str(dataset / "out"), "--predict", model_, *RUN])  # fmt: skip
    assert code == 3
    err = capsys.readouterr().err
    assert "your predict" in err and "the model broke" in err
    assert not (dataset / "out").exists()


def test_out_is_not_replaced_without_overwrite(dataset, capsys):
    (dataset / "out").mkdir()
    (dataset / "out" / "mine.txt").write_text("keep me")
    assert cli(dataset, *RUN) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (dataset / "out" / "mine.txt").read_text() == "keep me"
    assert cli(dataset, *RUN, "--overwrite") == 0
    assert not (dataset / "out" / "mine.txt").exists()
    assert cli(dataset, *RUN) == 0  # an earlier run's results are replaced


def test_an_input_clip_inside_out_is_refused(dataset, capsys):
    assert cli(dataset, *RUN, "--overwrite", out="clips") == 2
    assert "input" in capsys.readouterr().err
    assert (dataset / "clips" / "0.npy").exists()


def test_shards_and_merge_equal_the_whole_run(dataset, capsys):
    args = (*RUN, "--schedule", "1:4", "--pck", "0.5", "--change")
    assert cli(dataset, *args, out="whole") == 0
    for i in range(2):
        assert cli(dataset, *args, "--shard", f"{i}/2", out="sharded") == 0
    names = sorted(p.name for p in (dataset / "sharded" / "shards").iterdir())
    assert names == [shard_name(0, 2), shard_name(1, 2)]
    assert main(["robustness", "merge", str(dataset / "sharded"), "--quiet", "--no-plot"]) == 0
    for name in ("table.csv", "cases.csv", "scores.csv"):
        whole = (dataset / "whole" / name).read_text()
        assert (dataset / "sharded" / name).read_text() == whole, name
    meta = json.loads((dataset / "sharded" / "robustness.json").read_text())
    assert meta["clips"] is True


def test_shards_of_another_schedule_are_refused_by_merge(dataset, capsys):
    assert cli(dataset, *RUN, "--shard", "0/2", "--schedule", "1:4", out="sharded") == 0
    assert cli(dataset, *RUN, "--shard", "1/2", "--schedule", "2:4", out="sharded") == 0
    assert main(["robustness", "merge", str(dataset / "sharded"), "--quiet"]) == 2
    assert "cannot merge" in capsys.readouterr().err


def test_plots_of_a_clip_run(dataset, capsys):
    pytest.importorskip("matplotlib")
    assert cli(dataset, "--kinds", "bars", "--motions", "drift", "static", "--degrees", "0",
               "0.3", "--bootstrap", "0", "--schedule", "2:5") == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "bars/drift" in out
    for name in ("error.png", "error.csv", "table.csv"):
        assert (dataset / "out" / name).exists()


def test_clip_keypoint_error_per_frame_and_keypoint():
    sample = rb.as_clip_sample(rb.ClipSample(clips_of()[0], BOXES, KP))
    assert (rb.clip_keypoint_error(KP + np.array([3.0, 4.0]), sample) == 5.0).all()
    kp = KP.copy()
    kp[2, 1] = np.nan
    error = rb.clip_keypoint_error(KP, rb.ClipSample(clips_of()[0], BOXES, kp))
    assert error.shape == (T, 3) and np.isnan(error[2, 1]) and np.isfinite(error).sum() == 3 * T - 1
    with pytest.raises(ValueError, match=r"\(6, 3, 2\+\)"):
        rb.clip_keypoint_error(KP[:, :2], sample)
    with pytest.raises(ValueError, match="keypoints"):
        rb.clip_keypoint_error(KP, rb.ClipSample(clips_of()[0], BOXES))
    up = KP + np.array([0.0, 2.0])
    assert (rb.clip_mpjpe(up, rb.ClipSample(clips_of()[0], BOXES, None, KP)) == 2).all()
    with pytest.raises(ValueError, match="target"):
        rb.clip_mpjpe(KP[:3], rb.ClipSample(clips_of()[0], BOXES, None, KP))


def test_aim_reaches_evaluate_clips(dataset, tmp_path):
    args = ("--aim", "0", "--skeleton", "coco", "--joint-radius", "0.2", "--per-joint")
    assert cli(dataset, *RUN, *args) == 0
    aim = occ.Aim([0], skeleton="coco")
    _, text = direct(dataset, tmp_path, aim=aim, joint_radius=0.2, per_joint=True)
    assert (dataset / "out" / "table.csv").read_text() == text
    table = written(dataset)
    assert (
        table.get("bars/static", 0.3, "error[0]").mean
        > table.get("bars/static", 0.3, "error[2]").mean
    )  # the aimed joint is covered more than the others


def test_a_mixture_is_split_by_the_drawn_kind(dataset):
    assert cli(dataset, *RUN, "--kinds", "mixture") == 0
    split = rb.Table.from_csv(dataset / "out" / "table_by_drawn_kind.csv")
    assert split.kinds and all(k.startswith("mixture/") and ":" in k for k in split.kinds)
