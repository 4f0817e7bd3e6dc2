"""The synthetic pose example: projection consistency, determinism, the model, a short training."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

# examples/ is not a package of the library; make examples/synthetic_pose importable.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

from synthetic_pose import (  # noqa: E402
    augment,
    data,
    experiments,
    model,
    objects,
    render,
    robust,
    skeleton,
    study,
)

from occluders import robustness as ev  # noqa: E402
from occluders.core.occlusion import keypoints_occluded  # noqa: E402

SEED = 11


@pytest.fixture(scope="module")
def pose_set():
    return data.make_set(12, SEED, masks=True)


# --- skeleton and camera --------------------------------------------------------------------


def test_random_pose_has_human36m_bone_lengths():
    rng = np.random.default_rng(0)
    reference = skeleton.random_pose(np.random.default_rng(1))
    for _ in range(20):
        scale = float(rng.uniform(0.9, 1.1))
        pose = skeleton.random_pose(rng, scale)
        for j, parent in enumerate(skeleton.PARENTS):
            if parent >= 0:
                length = np.linalg.norm(pose[j] - pose[parent])
                ref = np.linalg.norm(reference[j] - reference[parent])
                assert length == pytest.approx(scale * ref, rel=1e-9)
    assert np.linalg.norm(reference[2] - reference[1]) == pytest.approx(454.0)  # thigh
    # Body frame: x is the person's left.
    assert reference[4, 0] > 0 > reference[1, 0]
    assert reference[11, 0] > 0 > reference[14, 0]


def test_projection_and_back_projection_invert(pose_set):
    for i in range(len(pose_set)):
        cam = pose_set.camera(i)
        joints = pose_set.joints[i]
        uv = cam.project(joints)
        assert np.allclose(uv, pose_set.keypoints[i], atol=1e-9)
        u = cam.K @ joints.T
        assert np.allclose(u[:2] / u[2], uv.T)
        assert np.allclose(cam.back_project(uv, joints[:, 2]), joints, atol=1e-6)
        # The model's output format (u, v, z - z_root) with the known root depth.
        out = np.concatenate([uv, (joints[:, 2] - joints[0, 2])[:, None]], axis=1)
        assert np.allclose(data.back_project(out, cam.K, joints[0, 2]), joints, atol=1e-6)
        sample = robust.samples(pose_set)[i]
        assert np.abs(data.mpjpe_error(out, sample)).max() < 1e-6


def test_rendered_joints_are_where_the_camera_says(pose_set):
    size = pose_set.images.shape[1]
    for i in range(len(pose_set)):
        kp, mask = pose_set.keypoints[i], pose_set.masks[i]
        assert ((kp >= 0) & (kp < size)).all()
        # Every joint's pixel is covered by the figure.
        assert keypoints_occluded(mask, kp).all()
        # The figure lies near its joints: within the largest part radius of their hull.
        f, z = pose_set.K[i, 0, 0], pose_set.joints[i, :, 2].min()
        reach = max(render.HEAD_RADIUS, max(r for *_, r, _ in render.LIMBS)) * f / z + 1.5
        hull = cv2_hull(kp)
        rows, cols = np.nonzero(mask)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=1)
        assert max(distance_outside(hull, p) for p in centres) <= reach


def cv2_hull(points):
    import cv2

    return cv2.convexHull(points.astype(np.float32))


def distance_outside(hull, p):
    import cv2

    d = cv2.pointPolygonTest(hull, (float(p[0]), float(p[1])), True)
    return max(0.0, -d)


def test_render_on_flat_background_marks_joints():
    # Draw one figure directly: the pixels at the joints change, far pixels do not.
    rng = np.random.default_rng(3)
    joints, _ = skeleton.place_in_view(skeleton.random_pose(rng), rng)
    f = 0.025 * joints[0, 2]  # about 42 px for 1.7 m
    K = np.array([[f, 0.0, 64.0], [0.0, f, 64.0], [0.0, 0.0, 1.0]])
    cam = skeleton.Camera(K)
    canvas, mask = render.render_figure(np.zeros((128, 128, 3), np.uint8), joints, cam, rng, 1)
    kp = cam.project(joints)
    cols, rows = np.floor(kp).astype(int).T
    assert (mask[rows, cols] > 0).all()
    assert (canvas[rows, cols].max(-1) > 0).all()
    assert mask[0, 0] == 0 and (canvas[0, 0] == 0).all()


def test_boxes_are_tight_boxes_of_the_figure(pose_set):
    for i in range(len(pose_set)):
        assert tuple(pose_set.boxes[i]) == data.mask_box(pose_set.masks[i])
        x0, y0, x1, y1 = pose_set.boxes[i]
        kp = pose_set.keypoints[i]
        assert ((kp[:, 0] >= x0) & (kp[:, 0] < x1) & (kp[:, 1] >= y0) & (kp[:, 1] < y1)).all()
        side = max(x1 - x0, y1 - y0)
        assert 0.5 * 64 <= side <= 0.9 * 64  # the box fills about 65-85 % of the crop


def test_dataset_is_deterministic_by_seed(pose_set):
    again = data.make_set(12, SEED, masks=True)
    for name in ("images", "boxes", "joints", "keypoints", "K", "masks"):
        assert np.array_equal(getattr(again, name), getattr(pose_set, name))
    part = data.make_set(4, SEED, start=8)  # sample i depends only on (seed, i)
    assert np.array_equal(part.images, pose_set.images[8:])
    assert np.array_equal(part.joints, pose_set.joints[8:])
    other = data.make_set(4, SEED + 1)
    assert not np.array_equal(other.images, pose_set.images[:4])


def test_backgrounds_vary():
    rng = np.random.default_rng(0)
    images = [render.background(rng, 32) for _ in range(8)]
    assert all(im.std() > 1 for im in images)
    assert len({im.tobytes() for im in images}) == 8


def test_relative_depths_fit_the_volume():
    s = data.make_set(150, 5)
    rel = s.joints[:, :, 2] - s.joints[:, :1, 2]
    assert np.abs(rel).max() < 1000.0  # the 16 depth bins span +-1 m


# --- the model --------------------------------------------------------------------------------


def test_soft_argmax_decodes_a_peaked_volume():
    J, D, H, W, stride = 2, 16, 16, 16, 4
    logits = torch.full((1, D * J, H, W), -1e4)
    targets = [(9, 5, 12), (0, 15, 3)]  # (x, y, z) cells per joint
    for j, (x, y, z) in enumerate(targets):
        logits[0, z * J + j, y, x] = 0.0  # channel d * J + j
    out = model.soft_argmax(logits, J, D, stride, 2000.0)[0]
    for j, (x, y, z) in enumerate(targets):
        assert out[j, 0].item() == pytest.approx((x + 0.5) * stride)
        assert out[j, 1].item() == pytest.approx((y + 0.5) * stride)
        assert out[j, 2].item() == pytest.approx(((z + 0.5) / D - 0.5) * 2000.0)


def test_model_output_ranges_and_init_determinism():
    m = model.make_model(0)
    state = torch.random.get_rng_state()
    assert all(
        torch.equal(a, b)
        for a, b in zip(
            m.state_dict().values(), model.make_model(0).state_dict().values(), strict=True
        )
    )
    assert torch.equal(state, torch.random.get_rng_state())  # the global RNG is untouched
    out = model.predictor(m)([np.zeros((64, 64, 3), np.uint8)] * 3)
    assert out.shape == (3, 17, 3)
    assert (out[..., :2] >= 0).all() and (out[..., :2] <= 64).all()
    assert (np.abs(out[..., 2]) <= 1000).all()


def test_loss_is_zero_for_the_truth():
    s = data.make_set(3, 1)
    rel = s.joints[:, :, 2] - s.joints[:, :1, 2]
    pred = torch.from_numpy(np.concatenate([s.keypoints, rel[..., None]], -1))
    loss = model.pose_loss(pred, torch.from_numpy(s.joints), torch.from_numpy(s.K))
    assert loss.item() < 1e-9


def test_short_training_lowers_the_loss_and_evaluates():
    train_set = data.make_set(96, 21)
    test_set = data.make_set(6, 22)
    m = model.make_model(0)
    log = model.train(
        m,
        train_set,
        30,
        batch_size=16,
        augment=augment.augmentation("rectangles", p=0.5),
        progress=False,
    )
    assert log.steps == 30 and len(log.losses) == 10
    assert all(math.isfinite(v) for v in log.losses)
    assert np.mean(log.losses[-3:]) < np.mean(log.losses[:3])
    table = ev.evaluate(
        model.predictor(m),
        robust.samples(test_set),
        data.mpjpe_error,
        ["bars"],
        (0.0, 0.5),
        progress=False,
    )
    assert table.kinds == ("bars",)
    assert table.get("bars", 0.0).count == 6
    assert 0 < table.get("bars", 0.0).mean < 2000
    assert table.get("bars", 0.5, "degree").mean == pytest.approx(0.5, abs=0.01)


def test_constant_schedule_and_bad_arguments():
    train_set = data.make_set(16, 3)
    m = model.make_model(0, width=8)
    log = model.train(m, train_set, 4, batch_size=4, schedule="constant", progress=False)
    assert log.steps == 4
    with pytest.raises(ValueError, match="schedule must be one of cosine, constant"):
        model.train(m, train_set, 4, schedule="step", progress=False)
    with pytest.raises(ValueError, match="steps must be a positive int"):
        model.train(m, train_set, 0, progress=False)


# --- the generated object bank and the augmentations ----------------------------------------


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = tmp_path_factory.mktemp("bank") / "bank"
    counts = objects.build_object_bank(path, n=30, seed=4, test_fraction=0.3)
    return path, counts


def test_cutouts_are_deterministic_rgba_with_soft_edges():
    kind, a = objects.render_cutout(4, 7)
    kind2, b = objects.render_cutout(4, 7)
    assert kind == kind2 == objects.CLASSES[7 % 5] and np.array_equal(a, b)
    assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 4
    alpha = a[..., 3]
    assert (alpha == 255).any() and (alpha == 0).any() and ((alpha > 0) & (alpha < 255)).any()
    assert not np.array_equal(objects.render_cutout(5, 7)[1], a)
    with pytest.raises(ValueError, match="n must be a positive int"):
        objects.write_cutouts("unused", 0)


def test_object_bank_holds_out_test_objects(bank):
    path, counts = bank
    from occluders.bank import SegmentBank

    train_ids = {SegmentBank(path, split="train").record(i).segment_id for i in
                 range(len(SegmentBank(path, split="train")))}  # fmt: skip
    test_bank = SegmentBank(path, split="test")
    test_ids = {test_bank.record(i).segment_id for i in range(len(test_bank))}
    assert train_ids and test_ids and not train_ids & test_ids
    assert len(train_ids) + len(test_ids) == 30 == sum(counts.values())
    assert set(SegmentBank(path).class_names) == set(objects.CLASSES)
    # The test kind of the evaluation uses the test split only.
    ((label, occluder),) = robust.test_kinds(path, ["objects"])
    assert label == "objects" and occluder.split == "test"


def test_augmentations_per_kind(bank):
    path, _ = bank
    assert augment.augmentation("none") is None
    img = data.make_set(1, 2)
    box = tuple(int(v) for v in img.boxes[0])
    for kind in augment.TRAIN_KINDS[1:]:
        policy = augment.augmentation(kind, path, p=1.0, degree=(0.3, 0.3))
        res = policy(img.images[0], box, rng=np.random.default_rng(0))
        assert res.degree == pytest.approx(0.3, abs=0.01), kind
    assert augment.augmentation("objects", path).occluder.split == "train"
    with pytest.raises(ValueError, match="kind must be one of none, circles"):
        augment.augmentation("voc")
    with pytest.raises(ValueError, match="needs a bank"):
        augment.augmentation("objects")


def test_experiment_trial_and_table(tmp_path, bank):
    path, _ = bank
    args = experiments.parse_args(
        ["trial", "--kind", "circles", "--train-size", "16", "--steps", "2", "--batch-size", "4",
         "--width", "8", "--test-size", "4", "--bank", str(path), "--json",
         str(tmp_path / "a.json")]
    )  # fmt: skip
    row = experiments.trial(args)
    assert json.loads((tmp_path / "a.json").read_text()) == json.loads(json.dumps(row))
    assert row["setting"]["kind"] == "circles" and row["epochs"] == 0.5
    assert set(row["occluded_mm"]) == {"circles", "rectangle", "rectangles", "bars", "objects"}
    text = experiments.table(tmp_path, ["train_size"])
    assert text.splitlines()[2].startswith("| 16 | circles | 0.5 |")
    with pytest.raises(ValueError, match="no trial results"):
        experiments.table(tmp_path / "empty", [])


# --- the study --------------------------------------------------------------------------------


def _docs_images_state():
    return {p.name: p.stat().st_mtime_ns for p in study.DOCS_IMAGES.iterdir()}


def test_quick_defaults_to_a_temporary_directory():
    args = study.parse_args(["--quick"])
    out = Path(args.out)
    try:
        assert out.is_dir() and not any(out.iterdir())
        assert study.DOCS_IMAGES.resolve() not in out.resolve().parents
        assert out.resolve() != study.DOCS_IMAGES.resolve()
    finally:
        out.rmdir()
    assert Path(study.parse_args([]).out) == study.DOCS_IMAGES
    full = study.parse_args(["--full"])
    assert full.steps > study.parse_args([]).steps
    assert study.parse_args(["--quick", "--steps", "5"]).steps == 5
    with pytest.raises(SystemExit):
        study.parse_args(["--quick", "--full"])
    with pytest.raises(SystemExit):
        study.parse_args(["--steps", "0"])


def test_study_quick_run_writes_everything(tmp_path):
    before = _docs_images_state()
    summary = study.run(study.parse_args(["--quick", "--out", str(tmp_path), "--no-progress"]))
    assert _docs_images_state() == before  # nothing under docs/images is touched
    prefix = "synthetic"
    names = ["curves.png", "curves.csv", "matrix.png", "matrix.csv", "clean.csv", "summary.json",
             *(f"table_{k}.csv" for k in augment.TRAIN_KINDS)]  # fmt: skip
    for suffix in names:
        assert (tmp_path / f"{prefix}_{suffix}").is_file(), suffix
    assert json.loads((tmp_path / f"{prefix}_summary.json").read_text()) == json.loads(
        json.dumps(summary)
    )
    table = robust.load_table(tmp_path / f"{prefix}_table_objects.csv")
    assert table.kinds == (*ev.GEOMETRIC_KINDS, "objects")
    assert table.degrees == study.QUICK_DEGREES
    assert list(summary["clean_mm"]) == list(augment.TRAIN_KINDS)
    assert summary["train_kinds"] == list(augment.TRAIN_KINDS)
    assert set(summary["matrix_mm"]) == set(augment.TRAIN_KINDS)
    rows = (tmp_path / f"{prefix}_clean.csv").read_text().splitlines()
    assert rows[0].startswith("train_kind,clean_mm,std_mm,sem_mm,minus_none_mm,")
    assert [r.split(",")[0] for r in rows[1:]] == list(augment.TRAIN_KINDS)
    assert rows[1].endswith(",63.3") and rows[6].endswith(",55.8")


def test_study_page_quotes_the_committed_run():
    """The tables of docs/synthetic_study.md are those of docs/images/synthetic_summary.json."""
    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "synthetic_study.md").read_text(encoding="utf-8")
    summary = json.loads((root / "docs" / "images" / "synthetic_summary.json").read_text())
    assert summary["train_kinds"] == list(augment.TRAIN_KINDS)
    for kind, row in summary["clean"].items():
        line = f"| {kind} | {row['clean_mm']:.1f} ± {row['sem_mm']:.1f} |"
        assert line in page, line
    for train_kind, cells in summary["matrix_mm"].items():
        values = " | ".join(f"{cells[k]:.1f}" for k in summary["test_kinds"])
        assert f"| {train_kind} | {values} |" in page, train_kind
    assert "issue" not in page.lower()
