"""The Human3.6M pose example end to end on a tiny fake release in the official layout.

The fixture fabricates ``S*/Videos/*.mp4`` (OpenCV), ``S*/MyPoseFeatures/D3_Positions/*.cdf``
(cdflib) and ``metadata.xml``, then runs ``prepare``; the tests train a few steps on the CPU,
evaluate, measure robustness, and run the scripts' ``--help``.
"""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
cdflib = pytest.importorskip("cdflib", reason="the Human3.6M example reads .cdf files with cdflib")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pose3d"
sys.path.insert(0, str(EXAMPLE))

from pose3d import synthetic  # noqa: E402
from pose3d.augment import Augmentation  # noqa: E402
from pose3d.cameras import read_cameras  # noqa: E402
from pose3d.data import PoseCrops, set_epoch, training_set, worker_init  # noqa: E402
from pose3d.evaluation import evaluate  # noqa: E402
from pose3d.h36m import adaptive_subsample, read_d3_positions  # noqa: E402
from pose3d.prepared import Annotations, PrepareOptions, prepare  # noqa: E402
from pose3d.skeleton import select_joints  # noqa: E402
from pose3d.training import TrainOptions, load_model, occluder_for, train  # noqa: E402
from torch.utils.data import DataLoader, DistributedSampler  # noqa: E402

import occluders as occ  # noqa: E402

OPTIONS = PrepareOptions(train_subjects=("S1",), test_subjects=("S9", "S11"))
NO_COLOUR = Augmentation(brightness=0, contrast=0, saturation=0, hue=0, blur=0)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One intra-op thread: OpenMP with 2 threads on 2 shared cores can be 10x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    root = tmp_path_factory.mktemp("h36m")
    synthetic.write_release(root)
    return root


@pytest.fixture(scope="module")
def prepared(release, tmp_path_factory):
    out = tmp_path_factory.mktemp("prepared")
    report = prepare(release, release / "metadata.xml", out, OPTIONS, progress=False)
    return out, report


@pytest.fixture(scope="module")
def trained(prepared, tmp_path_factory):
    """A few training steps on the CPU (128 px crops, batch 4), without augmentation."""
    out = tmp_path_factory.mktemp("run")
    options = TrainOptions(
        data=str(prepared[0]),
        out=str(out),
        side=128,
        batch_size=4,
        lr=1e-3,
        workers=0,
        augment=False,
        log_every=2,
        max_steps=10,
        progress=False,
    )
    with pytest.warns(UserWarning, match="randomly initialised"):
        summary = train(options)
    return out, options, summary


def red_centroid(image_rgb: np.ndarray) -> np.ndarray:
    img = image_rgb.astype(int)
    red = (img[..., 0] > 150) & (img[..., 1] < 120) & (img[..., 2] < 120)
    ys, xs = np.nonzero(red)
    assert len(xs) > 3, "the head blob is not in the image"
    return np.array([xs.mean() + 0.5, ys.mean() + 0.5])


# --- prepare -----------------------------------------------------------------------------


def test_the_fixture_is_in_the_official_layout(release):
    assert (release / "S9" / "Videos" / "Walking 1.54138969.mp4").is_file()
    cdf = release / "S9" / "MyPoseFeatures" / "D3_Positions" / "Walking 1.cdf"
    assert cdflib.CDF(str(cdf)).varget("Pose").shape == (1, 130, 96)
    assert read_d3_positions(cdf).shape == (130, 32, 3)
    capture = cv2.VideoCapture(str(release / "S1" / "Videos" / "WalkingDog.60457274.mp4"))
    assert capture.get(cv2.CAP_PROP_FRAME_HEIGHT) == 302  # 1002 rows scaled by 0.3, even
    capture.release()
    xml, js = (
        read_cameras(release / "metadata.xml"),
        read_cameras(release / "camera-parameters.json"),
    )
    for key in (("S1", "54138969"), ("S11", "60457274")):
        for name in ("R", "t", "K", "dist"):
            np.testing.assert_allclose(getattr(xml[key], name), getattr(js[key], name), atol=1e-6)


def test_prepare_follows_the_protocol(prepared, release):
    out, report = prepared
    ann = Annotations(out)
    assert report["examples"] == len(ann)
    assert report["notes"] == ["skipped Directions.54138969.mp4 of S11: known corrupt video"]
    test = Annotations(out, split="test")
    # S9 "Walking 1" has 130 frames: test frames 0, 64, 128 in each of the 4 cameras
    s9 = test.subset(np.flatnonzero(test["subject"] == "S9"))
    assert sorted(set(s9["camera"].tolist())) == sorted(synthetic.CAMERA_IDS)
    for cam in synthetic.CAMERA_IDS:
        assert s9["frame"][s9["camera"] == cam].tolist() == [0, 64, 128]
    s11 = test.subset(np.flatnonzero(test["subject"] == "S11"))
    assert "54138969" not in s11["camera"].tolist() and len(s11) == 3 * 2  # 70 frames: 0, 64
    train = Annotations(out, split="train")
    for seq in ("Directions 1", "WalkingDog"):
        world = select_joints(
            read_d3_positions(release / "S1/MyPoseFeatures/D3_Positions" / f"{seq}.cdf")
        )
        keep = adaptive_subsample(world, 30.0)
        assert 1 < len(keep) < len(world)
        rows = np.flatnonzero((train["sequence"] == seq) & (train["camera"] == "55011271"))
        assert train["frame"][rows].tolist() == keep.tolist()
        np.testing.assert_allclose(train["joints"][rows], world[keep], atol=1e-3)
    assert set(train["action"].tolist()) == {"Directions", "WalkDog"}
    assert report["per_split"] == {"test": len(test), "train": len(train)}


def test_prepared_images_and_cameras_agree_with_the_labels(prepared):
    ann = Annotations(prepared[0])
    for i in range(0, len(ann), 9):
        image = ann.image(i)
        assert image.shape[0] == image.shape[1] and image.dtype == np.uint8
        head = ann.camera(i).project(ann["joints"][i].astype(float))[synthetic.HEAD]
        np.testing.assert_allclose(red_centroid(image), head, atol=1.5)
        x0, y0, x1, y1 = ann["box"][i]
        assert 0 < x0 < x1 < image.shape[1] and 0 < y0 < y1 < image.shape[0]


def test_prepare_resumes_and_checks_its_settings(prepared, release):
    out, report = prepared
    parts = sorted((out / "parts").rglob("*.npz"))
    assert len(parts) == report["videos"] == 15
    before = {p: p.stat().st_mtime_ns for p in parts}
    old = Annotations(out)
    assert prepare(release, release / "metadata.xml", out, OPTIONS, progress=False) == report
    assert {p: p.stat().st_mtime_ns for p in parts} == before  # nothing redone
    # An interrupted run: one video unfinished, no annotations yet.
    parts[3].unlink()
    (out / "annotations.npz").unlink()
    with pytest.raises(FileNotFoundError, match=r"run prepare\.py first"):
        Annotations(out)
    prepare(release, release / "camera-parameters.json", out, OPTIONS, workers=2, progress=False)
    assert parts[3].exists()
    assert all(p.stat().st_mtime_ns == t for p, t in before.items() if p != parts[3])
    new = Annotations(out)
    for name in ("image", "frame", "camera", "split"):
        np.testing.assert_array_equal(new[name], old[name])
    np.testing.assert_allclose(new["K"], old["K"], atol=1e-6)
    with pytest.raises(ValueError, match="other settings"):
        prepare(
            release,
            release / "metadata.xml",
            out,
            PrepareOptions(train_subjects=("S1",), test_subjects=("S9", "S11"), test_step=32),
            progress=False,
        )


# --- data -----------------------------------------------------------------------------------


def test_crops_put_the_labels_on_the_pixels(prepared):
    ann = Annotations(prepared[0])
    for augmentation in (None, NO_COLOUR):
        crops = PoseCrops(ann, 128, augmentation, seed=5)
        for i in range(0, len(ann), 11):
            item = crops[i]
            assert item["image"].shape == (128, 128, 3)
            head = item["keypoints"][synthetic.HEAD]
            if augmentation is None or ((head > 4) & (head < 124)).all():  # in the crop
                np.testing.assert_allclose(red_centroid(item["image"]), head, atol=1.5)
            assert item["root_depth"] == item["joints"][0, 2] > 0
            x0, y0, x1, y1 = item["bbox"]
            assert (item["keypoints"] >= [x0, y0]).all() and (item["keypoints"] <= [x1, y1]).all()
    plain = PoseCrops(ann, 128)[0]
    assert max(plain["bbox"][2] - plain["bbox"][0], plain["bbox"][3] - plain["bbox"][1]) == (
        pytest.approx(0.8 * 128, abs=0.5)
    )  # the box's larger side covers 80 % of the crop


def test_training_items_are_reproducible_and_independent_of_workers_and_ranks(prepared):
    ann = Annotations(prepared[0], split="train")
    policy = occ.RandomOcclusion("rectangles", degree=(0.2, 0.6), p=1.0)
    dataset = training_set(ann, 64, Augmentation(), policy, seed=11)

    def load(rank, workers):
        sampler = DistributedSampler(dataset, num_replicas=2, rank=rank, shuffle=True, seed=11)
        loader = DataLoader(
            dataset,
            batch_size=8,
            sampler=sampler,
            num_workers=workers,
            worker_init_fn=worker_init,
        )
        batches = [b for _, b in zip(range(2), loader, strict=False)]
        return {
            int(i): (img.numpy(), float(d))
            for b in batches
            for i, img, d in zip(b["index"], b["image"], b["occlusion_degree"], strict=True)
        }

    set_epoch(dataset, 3)
    rank0, rank1 = load(0, 0), load(1, 2)
    assert len(rank0) == len(rank1) == 16 and not set(rank0) & set(rank1)
    again = load(1, 0)  # no workers instead of two: the same items
    assert again.keys() == rank1.keys()
    for i, (img, degree) in rank1.items():
        np.testing.assert_array_equal(again[i][0], img)
        assert again[i][1] == degree and 0.19 <= degree <= 0.61
    degrees = [d for _, d in rank0.values()] + [d for _, d in rank1.values()]
    assert len(set(degrees)) == len(degrees)  # every item its own occlusion
    set_epoch(dataset, 4)
    i = next(iter(rank0))
    assert not np.array_equal(dataset[i]["image"], rank0[i][0])  # a new epoch, a new draw
    assert dataset.dataset.epoch == dataset.epoch == 4


def test_occlusion_kinds_by_name():
    assert occluder_for("none", None, "train") is None
    assert isinstance(occluder_for("bars", None, "train"), occ.Bars)
    mixture = occluder_for("mixture", None, "train")
    assert [k.name for k in mixture.kinds] == ["circles", "rectangle", "rectangles", "bars"]
    with pytest.raises(ValueError, match="--bank"):
        occluder_for("objects", None, "train")
    with pytest.raises(ValueError, match="must be one of"):
        occluder_for("stripes", None, "train")


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    """A segment bank: magenta discs in the train split, cyan discs in the test split."""
    bank_mod = pytest.importorskip("occluders.bank")
    pytest.importorskip("occluders.kinds.objects")
    out = tmp_path_factory.mktemp("bank") / "bank"
    with bank_mod.BankWriter(out, "test") as writer:
        for k, (split, colour) in enumerate(
            [("train", (255, 0, 255)), ("test", (0, 255, 255))] * 2
        ):
            rgba = np.zeros((40, 40, 4), np.uint8)
            cv2.circle(rgba, (20, 20), 18, (*colour, 255), -1)
            writer.add(
                segment_id=f"s{k}",
                image_id=f"i{k}",
                object_index=0,
                class_name=split,
                box=(0, 0, 40, 40),
                area=1000,
                rgba=rgba,
                split=split,
            )
        writer.commit()
    return out


def magenta(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., 0] > 200) & (rgb[..., 1] < 60) & (rgb[..., 2] > 200)


def cyan(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., 0] < 60) & (rgb[..., 1] > 200) & (rgb[..., 2] > 200)


def test_objects_come_from_the_train_split_for_training(prepared, bank):
    ann = Annotations(prepared[0], split="train")
    policy = occ.RandomOcclusion(occluder_for("objects", str(bank), "train"), degree=0.4, p=1.0)
    item = training_set(ann, 96, NO_COLOUR, policy, seed=2)[0]
    assert item["occlusion_degree"] == pytest.approx(0.4, abs=0.006)
    image = item["image"].astype(int)
    assert magenta(image).sum() > 200  # train objects
    assert cyan(image).sum() == 0  # no test objects


# --- training, evaluation, robustness ----------------------------------------------------------


def read_log(run: Path) -> list[list[str]]:
    return [line.split(",") for line in (run / "log.csv").read_text().splitlines()[1:]]


def test_a_few_training_steps_lower_the_loss(trained):
    run, _, summary = trained
    assert summary["steps"] == 10
    losses = [float(r[2]) for r in read_log(run)]
    assert len(losses) == 5 and all(np.isfinite(losses))
    assert losses[-1] < 0.8 * losses[0], losses
    assert (run / "model.pt").exists() and (run / "checkpoint.pt").exists()


def test_training_resumes_from_its_checkpoint(trained, tmp_path):
    run, options, _ = trained
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    for name in ("checkpoint.pt", "log.csv"):
        (resumed / name).write_bytes((run / name).read_bytes())
    options = TrainOptions(
        **{
            **vars(options),
            "out": str(resumed),
            "max_steps": 12,
            "workers": 2,
            "occlusion": "circles",
            "augment": True,
        }
    )
    with pytest.warns(UserWarning, match="randomly initialised"):
        summary = train(options)
    assert summary["steps"] == 12
    rows = read_log(resumed)
    assert rows[:5] == read_log(run) and [int(r[0]) for r in rows[5:]] == [12]
    ckpt = torch.load(resumed / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == 12 and ckpt["epoch"] * 42 + ckpt["step_in_epoch"] == 12


def test_distributed_training_with_gloo_and_two_processes(prepared, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--standalone",
        str(EXAMPLE / "train.py"),
        "--data",
        str(prepared[0]),
        "--out",
        str(out),
        "--side",
        "64",
        "--batch-size",
        "4",
        "--max-steps",
        "2",
        "--log-every",
        "1",
        "--workers",
        "1",
        "--occlusion",
        "bars",
        "--device",
        "cpu",
        "--no-progress",
    ]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count('"world_size": 2') == 1  # the summary, printed by rank 0 only
    assert [int(r[0]) for r in read_log(out)] == [1, 2]
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["world_size"] == 2 and ckpt["per_rank_batch"] == 2


def test_evaluate_reports_per_action_and_both_averages(trained, prepared, capsys):
    run = trained[0]
    model = load_model(run / "model.pt")
    assert model.config.side == 128
    table, raw = evaluate(model, str(prepared[0]), batch_size=8, progress=False)
    test = Annotations(prepared[0], split="test")
    assert table.actions == ("Directions", "Walking")
    assert sum(table.counts) == len(test) == len(raw["mpjpe"])
    assert table.mean_all == pytest.approx(raw["mpjpe"].mean())
    assert table.mean_of_actions == pytest.approx(np.mean(table.means))
    np.testing.assert_allclose(
        raw["true"][:, 0, 2],
        [PoseCrops(test, 128)[i]["root_depth"] for i in range(len(test))],
        rtol=1e-6,
    )
    script = runpy.run_path(str(EXAMPLE / "evaluate.py"))
    csv_path = run / "table.csv"
    assert (
        script["main"](
            [
                "--data",
                str(prepared[0]),
                "--model",
                str(run / "model.pt"),
                "--workers",
                "0",
                "--batch-size",
                "8",
                "--csv",
                str(csv_path),
                "--no-progress",
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "Avg" in printed and "AvgA" in printed and f"{table.mean_all:.1f}" in printed
    # The paper's seven models are printed beside the model's row, with their Avg.
    lines = printed.splitlines()
    baseline = next(line for line in lines if line.startswith("paper: ours (no occlusion"))
    assert baseline.split()[-2:] == ["63.3", "-"]
    assert sum(line.startswith("paper: ") for line in lines) == 7
    assert csv_path.read_text().splitlines()[0] == "action,mpjpe_mm,poses"


def test_robustness_measures_error_against_degree(trained, prepared, tmp_path):
    from pose3d.robust import crop_samples, robustness

    model = load_model(trained[0] / "model.pt")
    samples = crop_samples(prepared[0], 128, limit=4)
    result = robustness(
        {"none": model, "again": model},
        samples,
        tmp_path,
        kinds=["circles", "bars"],
        degrees=[0.0, 0.3],
        batch_size=4,
        progress=False,
    )
    table = result["tables"]["none"]
    assert table.kinds == ("circles", "bars")
    for kind in ("circles", "bars"):
        assert table.get(kind, 0.3, "degree").mean == pytest.approx(0.3, abs=0.006)
        assert table.get(kind, 0.3, "error").count == 4
    # Degree 0 is the plain test crop: the same MPJPE as evaluate() on those crops.
    _, raw = evaluate(model, str(prepared[0]), batch_size=8, progress=False)
    assert table.get("circles", 0.0, "error").mean == pytest.approx(
        raw["mpjpe"][:4].mean(), rel=1e-4
    )
    m = result["matrix"]
    assert m.train == ("none", "again") and m.test == ("circles", "bars")
    np.testing.assert_allclose(m.values[0], m.values[1])  # same model, same seeded occlusions
    for name in (
        "fig4_degree.png",
        "fig4_degree.csv",
        "fig5_matrix.png",
        "fig5_matrix.csv",
        "table_none.csv",
    ):
        assert (tmp_path / name).stat().st_size > 0


def test_bench_runs_on_the_cpu():
    bench = runpy.run_path(str(EXAMPLE / "bench.py"))["bench"]
    results = bench(torch.device("cpu"), [1, 2], side=64, min_time=0.0, repeats=1, warmup=1)
    assert [r["batch"] for r in results] == [1, 2]
    assert all(r["images_per_s"] > 0 for r in results)


# --- scripts --------------------------------------------------------------------------------


@pytest.mark.parametrize("script", ["prepare", "train", "evaluate", "robustness", "bench"])
def test_script_help(script, capsys):
    main = runpy.run_path(str(EXAMPLE / f"{script}.py"))["main"]
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_a_script_runs_from_the_command_line(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            str(EXAMPLE / "prepare.py"),
            "--demo",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert '"examples"' in result.stdout and (tmp_path / "prepared" / "annotations.npz").exists()


def test_robustness_objects_come_from_the_test_split(trained, prepared, bank, tmp_path):
    from pose3d import robust

    seen = []
    predict = robust.make_predictor(load_model(trained[0] / "model.pt"))

    def spy(model, device="cpu", dtype=None):
        def run(images):
            seen.extend(images)
            return predict(images)

        return run

    samples = robust.crop_samples(prepared[0], 128, limit=2)
    original = robust.make_predictor
    robust.make_predictor = spy
    try:
        result = robust.robustness(
            {"none": None},
            samples,
            tmp_path,
            kinds=["objects", "mixture"],
            bank=str(bank),
            degrees=[0.0, 0.4],
            progress=False,
        )
    finally:
        robust.make_predictor = original
    assert result["tables"]["none"].kinds == ("objects", "mixture")
    occluded = np.stack(seen[2:4]).astype(int)  # after the 2 clean crops: objects at 40 %
    assert cyan(occluded).sum() > 200  # test objects
    assert magenta(occluded).sum() == 0  # no train objects
