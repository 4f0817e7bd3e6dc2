"""The Ultralytics transform: exact degrees, keypoint visibility, formats, pipelines, training.

Runs with the ``ultralytics`` package (an optional test dependency); without it every test
skips, except the two that check the import error and that occluders does not import it. The
last tests train a YOLO pose model from its configuration (no weights, offline, on the CPU) on a
dataset generated in a temporary folder.
"""

from __future__ import annotations

import atexit
import os
import pickle
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from bankgen import write_bank

# Ultralytics reads these when it is imported: no network, and its settings file in a folder of
# the test run's own instead of the user's.
os.environ.setdefault("YOLO_OFFLINE", "1")
if "YOLO_CONFIG_DIR" not in os.environ:
    _CONFIG = tempfile.mkdtemp(prefix="occluders-yolo-config-")
    os.environ["YOLO_CONFIG_DIR"] = _CONFIG
    atexit.register(shutil.rmtree, _CONFIG, True)

TOL = 0.005
K = 17
FLIP_IDX = [0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15]


@pytest.fixture(scope="module")
def ul():
    """The module under test, skipping where Ultralytics is not installed."""
    pytest.importorskip("ultralytics")
    import occluders.ultralytics as module

    return module


def to_format(xyxy, fmt, w, h, normalized):
    """Boxes (N, 4) x0, y0, x1, y1 in pixels, in Ultralytics' ``fmt``, normalised or not."""
    b = np.asarray(xyxy, np.float32).reshape(-1, 4)
    x0, y0, x1, y1 = b.T
    if fmt == "xywh":
        b = np.stack([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0], -1)
    elif fmt == "ltwh":
        b = np.stack([x0, y0, x1 - x0, y1 - y0], -1)
    if normalized:
        b = b / np.array([w, h, w, h], np.float32)
    return b.astype(np.float32)


def sample(
    h=120, w=160, boxes=((10, 10, 70, 110),), k=K, value=200, seed=0, fmt="xyxy",
    normalized=False, visibility=2.0, columns=3, cls=None,
):  # fmt: skip
    """A labels dict as Ultralytics' pipeline hands it to a transform: BGR image, Instances."""
    from ultralytics.utils.instance import Instances

    rng = np.random.default_rng(seed)
    xyxy = np.asarray(boxes, np.float32).reshape(-1, 4)
    kps = np.zeros((len(xyxy), k, columns), np.float32)
    for i, b in enumerate(xyxy):
        kps[i, :, 0] = rng.uniform(b[0], b[2], k)
        kps[i, :, 1] = rng.uniform(b[1], b[3], k)
    if columns == 3:
        kps[..., 2] = visibility
    if normalized:
        kps[..., 0] /= w
        kps[..., 1] /= h
    instances = Instances(
        to_format(xyxy, fmt, w, h, normalized),
        segments=np.zeros((0, 1000, 2), np.float32),  # what Ultralytics passes without polygons
        keypoints=kps,
        bbox_format=fmt,
        normalized=normalized,
    )
    classes = np.zeros((len(xyxy), 1), np.float32) if cls is None else np.asarray(cls, np.float32)
    return {
        "img": np.full((h, w, 3), value, np.uint8),
        "cls": classes.reshape(-1, 1),
        "instances": instances,
    }


def pixel_keypoints(instances, w, h):
    kp = np.array(instances.keypoints, np.float64)
    if instances.normalized:
        kp[..., 0] *= w
        kp[..., 1] *= h
    return kp


def box_degree(mask, box):
    x0, y0, x1, y1 = (int(v) for v in box)
    return float(mask[y0:y1, x0:x1].mean())


# -- without Ultralytics -------------------------------------------------------------------------


def test_import_error_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ultralytics", None)
    monkeypatch.setitem(sys.modules, "ultralytics.data.augment", None)
    monkeypatch.delitem(sys.modules, "occluders.ultralytics", raising=False)
    with pytest.raises(ImportError, match=r"occluders\[ultralytics\]"):
        import occluders.ultralytics  # noqa: F401


def test_occluders_does_not_import_ultralytics():
    code = "import sys, occluders; print(any(m.startswith('ultralytics') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- the transform on hand-made labels -----------------------------------------------------------


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_degree_exact_in_each_person_box(ul, kind):
    # circles and bars reach beyond their box (into the other person's): one person for them
    boxes = ((5, 5, 60, 100), (90, 20, 150, 115))
    if kind in ("circles", "bars"):
        boxes = boxes[:1]
    for seed in range(4):
        labels = sample(boxes=boxes, seed=seed)
        img = labels["img"].copy()
        out = ul.Occlude(kind=kind, degree=(0.1, 0.7), p=1.0, seed=seed)(labels)
        mask = out[ul.OCCLUSION_MASK_KEY]
        assert mask.dtype == np.bool_ and mask.shape == img.shape[:2]
        # the pixels: black where the mask is, untouched elsewhere
        assert (out["img"][mask] == 0).all() and (out["img"][~mask] == img[~mask]).all()
        for i, box in enumerate(boxes):
            measured = box_degree(mask, box)
            assert out[ul.DEGREE_KEY][i] == pytest.approx(measured, abs=1e-6)
            target = out[ul.TARGET_KEY][i]
            assert 0.1 <= target <= 0.7 and abs(measured - target) <= TOL
        assert out[ul.BOXES_KEY].tolist() == [list(b) for b in boxes]
        assert out[ul.DEGREE_KEY].dtype == np.float32 and out[ul.BOXES_KEY].dtype == np.int64


@pytest.mark.parametrize("normalized", [False, True])
@pytest.mark.parametrize("fmt", ["xyxy", "xywh", "ltwh"])
def test_every_box_format_normalised_or_not_reads_the_same_pixels(ul, fmt, normalized):
    boxes = ((8, 6, 72, 100), (92, 24, 150, 112))
    reference = ul.Occlude(kind="rectangles", degree=0.4, p=1.0, occluded_value=0, seed=3)(
        sample(boxes=boxes, k=40)
    )
    labels = sample(boxes=boxes, k=40, fmt=fmt, normalized=normalized)
    instances = labels["instances"]
    out = ul.Occlude(kind="rectangles", degree=0.4, p=1.0, occluded_value=0, seed=3)(labels)
    assert out[ul.BOXES_KEY].tolist() == [list(b) for b in boxes]
    assert (out[ul.OCCLUSION_MASK_KEY] == reference[ul.OCCLUSION_MASK_KEY]).all()
    assert (out[ul.FLAGS_KEY] == reference[ul.FLAGS_KEY]).all() and out[ul.FLAGS_KEY].any()
    # the format and normalisation are the ones passed in; only the visibility column changed
    result = out["instances"]
    assert result is not instances
    assert result._bboxes.format == fmt and result.normalized == normalized
    assert (result.bboxes == instances.bboxes).all()
    assert (result.keypoints[..., :2] == instances.keypoints[..., :2]).all()
    expected = np.where(out[ul.FLAGS_KEY], 0.0, 2.0)
    assert (result.keypoints[..., 2] == expected).all()


def test_keypoint_flags_are_the_mask_at_each_keypoint(ul):
    labels = sample(boxes=((10, 10, 70, 110), (90, 20, 150, 115)), k=40)
    labels["instances"].keypoints[0, :5, 2] = 0.0  # unlabelled or out of the frame
    before = labels["instances"].keypoints.copy()
    out = ul.Occlude(kind="rectangles", degree=0.5, p=1.0, seed=3)(labels)
    flags, mask = out[ul.FLAGS_KEY], out[ul.OCCLUSION_MASK_KEY]
    cols, rows = np.floor(before[..., :2]).astype(int).transpose(2, 0, 1)
    assert flags.shape == (2, 40) and (flags == mask[rows, cols]).all()
    assert 0 < flags.sum() < 80
    # covered and labelled: 2 -> 1 (COCO's "labelled, not visible"); everything else as it was
    after = out["instances"].keypoints[..., 2]
    assert (after == np.where(flags & (before[..., 2] > 0), 1.0, before[..., 2])).all()
    assert set(np.unique(after[flags]).tolist()) <= {0.0, 1.0}
    assert (after[~flags] == before[..., 2][~flags]).all()


@pytest.mark.parametrize(
    ("value", "visible", "covered"),
    [(None, 2.0, 1.0), (None, 1.0, 1.0), (0, 2.0, 0.0), (0.5, 2.0, 0.5), (1.5, 1.0, 1.0)],
)
def test_occluded_value(ul, value, visible, covered):
    labels = sample(k=30, visibility=visible)
    out = ul.Occlude(kind="bars", degree=0.5, p=1.0, occluded_value=value, seed=1)(labels)
    flags = out[ul.FLAGS_KEY]
    assert flags.any()
    after = out["instances"].keypoints[..., 2]
    assert (after == np.where(flags, np.float32(covered), np.float32(visible))).all()


def test_inputs_are_not_written_to(ul):
    labels = sample(k=30, fmt="xywh", normalized=True)
    image, instances = labels["img"], labels["instances"]
    kps, bboxes = instances.keypoints, instances.bboxes
    copies = (image.copy(), kps.copy(), bboxes.copy())
    out = ul.Occlude(kind="rectangle", degree=0.5, p=1.0, seed=0)(labels)
    assert out is labels and out[ul.FLAGS_KEY].any()
    assert out["img"] is not image and out["instances"] is not instances
    assert (image == copies[0]).all() and (kps == copies[1]).all() and (bboxes == copies[2]).all()
    assert instances.keypoints is kps and instances.bboxes is bboxes
    assert instances._bboxes.format == "xywh" and instances.normalized


def test_later_steps_do_not_reach_the_instances_passed_in(ul):
    from ultralytics.data.augment import Format

    labels = sample(k=30)  # xyxy in pixels: Format converts and normalises in place
    instances = labels["instances"]
    kps, bboxes = instances.keypoints.copy(), instances.bboxes.copy()
    out = ul.Occlude(kind="rectangle", degree=0.5, p=1.0, seed=0)(labels)
    assert out["instances"] is not instances
    formatted = Format(bbox_format="xywh", normalize=True, return_keypoint=True)(out)
    assert formatted["bboxes"].max() <= 1 and (formatted["keypoints"][..., 2] == 1).any()
    assert instances._bboxes.format == "xyxy" and not instances.normalized
    assert (instances.keypoints == kps).all() and (instances.bboxes == bboxes).all()


def test_nothing_covered_keeps_the_instances(ul):
    labels = sample(k=5)
    labels["instances"].keypoints[..., :2] = 1.0  # every keypoint outside the box
    instances = labels["instances"]
    out = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, seed=0)(labels)
    assert not out[ul.FLAGS_KEY].any() and out["instances"] is instances


@pytest.mark.parametrize("keypoints", [True, False])
def test_no_instances(ul, keypoints):
    from ultralytics.utils.instance import Instances

    image = np.full((40, 50, 3), 90, np.uint8)
    empty = Instances(
        np.zeros((0, 4), np.float32),
        keypoints=np.zeros((0, K, 3), np.float32) if keypoints else None,
        bbox_format="xywh",
        normalized=True,
    )
    labels = {"img": image, "cls": np.zeros((0, 1), np.float32), "instances": empty}
    out = ul.Occlude(kind="circles", degree=0.5, p=1.0, seed=0)(labels)
    assert out["img"] is image and out["instances"] is empty
    assert not out[ul.OCCLUSION_MASK_KEY].any() and out[ul.OCCLUSION_MASK_KEY].shape == (40, 50)
    assert out[ul.DEGREE_KEY].shape == (0,) and out[ul.TARGET_KEY].shape == (0,)
    assert out[ul.BOXES_KEY].shape == (0, 4)
    if keypoints:
        assert out[ul.FLAGS_KEY].shape == (0, K)
    else:
        assert ul.FLAGS_KEY not in out
    # no instances key at all: no person either
    bare = ul.Occlude(kind="circles", degree=0.5, p=1.0, seed=0)({"img": image})
    assert bare["img"] is image and bare[ul.DEGREE_KEY].shape == (0,)


def test_keypoints_without_visibility_are_flagged_only(ul):
    labels = sample(k=30, columns=2)
    before = labels["instances"].keypoints.copy()
    out = ul.Occlude(kind="bars", degree=0.5, p=1.0, seed=1)(labels)
    assert out[ul.FLAGS_KEY].any() and out["instances"] is labels["instances"]
    assert (out["instances"].keypoints == before).all()


def test_detection_instances_without_keypoints(ul):
    from ultralytics.utils.instance import Instances

    labels = {
        "img": np.full((100, 100, 3), 50, np.uint8),
        "cls": np.array([[0.0], [2.0]], np.float32),
        "instances": Instances(
            np.array([[10, 10, 50, 90], [60, 10, 95, 60]], np.float32),
            bbox_format="xyxy",
            normalized=False,
        ),
    }
    out = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, classes=[0], seed=0)(labels)
    assert ul.FLAGS_KEY not in out
    assert out[ul.TARGET_KEY].tolist() == [pytest.approx(0.3), 0.0]
    assert abs(out[ul.DEGREE_KEY][0] - 0.3) <= TOL and out[ul.DEGREE_KEY][1] == 0


def test_people_first_and_random(ul):
    boxes = ((5, 5, 60, 100), (90, 20, 150, 115))
    first = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, people="first", seed=0)(
        sample(boxes=boxes)
    )
    assert first[ul.TARGET_KEY][0] == pytest.approx(0.3) and first[ul.TARGET_KEY][1] == 0
    chosen = set()
    for seed in range(12):
        out = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, people="random", seed=seed)(
            sample(boxes=boxes)
        )
        targets = out[ul.TARGET_KEY]
        assert (targets > 0).sum() == 1
        chosen.add(int(np.argmax(targets)))
    assert chosen == {0, 1}


def test_classes_choose_the_people(ul):
    boxes = ((5, 5, 60, 100), (90, 20, 150, 115))
    out = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, classes=[1], seed=0)(
        sample(boxes=boxes, cls=[0, 1])
    )
    assert out[ul.TARGET_KEY][0] == 0 and out[ul.TARGET_KEY][1] == pytest.approx(0.3)
    assert not out[ul.FLAGS_KEY][0].any()
    with pytest.raises(ValueError, match="cls"):
        labels = sample(boxes=boxes)
        del labels["cls"]
        ul.Occlude(kind="rectangle", degree=0.3, p=1.0, classes=[0], seed=0)(labels)


def test_box_outside_the_image_is_skipped(ul):
    labels = sample(boxes=((10, 10, 70, 110), (500, 500, 600, 600)))
    out = ul.Occlude(kind="circles", degree=0.3, p=1.0, seed=0)(labels)
    assert out[ul.BOXES_KEY][1].tolist() == [0, 0, 0, 0] and out[ul.DEGREE_KEY][1] == 0
    assert out[ul.TARGET_KEY][1] == 0 and abs(out[ul.DEGREE_KEY][0] - 0.3) <= TOL


def test_p_is_respected_and_seeded_calls_repeat(ul):
    def run(t):
        return [t(sample(h=40, w=40, boxes=((5, 5, 35, 35),), k=1))[ul.OCCLUSION_MASK_KEY].any()
                for _ in range(600)]  # fmt: skip

    applied = run(ul.Occlude(kind="rectangle", degree=0.3, p=0.3, seed=11))
    # binomial(600, 0.3): mean 180, sd 11.2; 5 sd either side
    assert 124 <= sum(applied) <= 236
    assert run(ul.Occlude(kind="rectangle", degree=0.3, p=0.3, seed=11)) == applied
    never = ul.Occlude(kind="rectangle", degree=0.3, p=0.0, seed=0)(sample())
    assert not never[ul.OCCLUSION_MASK_KEY].any() and (never[ul.DEGREE_KEY] == 0).all()


def test_same_seed_same_output_and_global_rng_untouched(ul):
    state = np.random.get_state()  # noqa: NPY002 (checking it is untouched)
    a = ul.Occlude(kind="mixture", degree=(0.2, 0.6), p=1.0, seed=5)(sample())
    b = ul.Occlude(kind="mixture", degree=(0.2, 0.6), p=1.0, seed=5)(sample())
    c = ul.Occlude(kind="mixture", degree=(0.2, 0.6), p=1.0, seed=6)(sample())
    assert (a["img"] == b["img"]).all() and not (a["img"] == c["img"]).all()
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == state[0] and (after[1] == state[1]).all() and after[2:] == state[2:]
    gen = ul.Occlude(kind="bars", degree=0.3, p=1.0, seed=np.random.default_rng(5))
    assert abs(gen(sample())[ul.DEGREE_KEY][0] - 0.3) <= TOL


class _Occluded:
    """A map-style dataset: one occluded sample per index (top level, so workers can pickle it)."""

    def __init__(self, transform):
        self.transform = transform

    def __len__(self):
        return 8

    def __getitem__(self, i):
        return self.transform(sample(h=40, w=40, boxes=((5, 5, 35, 35),), k=1))["occlusion_mask"]


@pytest.mark.parametrize("seed", [None, 7])
def test_dataloader_workers_draw_apart_and_reproduce(ul, seed):
    torch = pytest.importorskip("torch")
    transform = ul.Occlude(kind="circles", degree=0.3, p=1.0, seed=seed)

    def run():
        # seeded as Ultralytics' build_dataloader seeds its loaders
        generator = torch.Generator().manual_seed(6148914691236517205)
        loader = torch.utils.data.DataLoader(
            _Occluded(transform), batch_size=None, num_workers=2, generator=generator
        )
        return [m.numpy() for m in loader]

    first, second = run(), run()
    assert all((a == b).all() for a, b in zip(first, second, strict=True))
    # the DataLoader alternates workers: items 0 and 1 come from different workers
    assert not (first[0] == first[1]).all()


@pytest.mark.parametrize(("order", "blue_channel"), [("bgr", 0), ("rgb", 2)])
def test_objects_from_a_bank_in_bgr(ul, tmp_path, order, blue_channel):
    write_bank(tmp_path / "bank", tag=0)  # segments coloured (R, G, B) = (0, k, 255): blue
    labels = sample(h=100, w=100, boxes=((20, 20, 80, 80),), value=128)
    t = ul.Occlude(
        kind="objects", bank=tmp_path / "bank", degree=0.4, p=1.0, channel_order=order, seed=0
    )
    out = t(labels)
    mask = out[ul.OCCLUSION_MASK_KEY]
    assert abs(box_degree(mask, (20, 20, 80, 80)) - 0.4) <= TOL
    inner = out["img"][mask].astype(int)
    assert (inner[:, blue_channel] > inner[:, 2 - blue_channel]).mean() > 0.95


def test_second_transform_adds_to_mask_and_flags(ul):
    one = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, seed=0)(sample(k=30))
    mask_one, flags_one = one[ul.OCCLUSION_MASK_KEY].copy(), one[ul.FLAGS_KEY].copy()
    two = ul.Occlude(kind="rectangle", degree=0.3, p=1.0, seed=1)(one)
    assert (two[ul.OCCLUSION_MASK_KEY] >= mask_one).all() and (two[ul.FLAGS_KEY] >= flags_one).all()
    assert two[ul.DEGREE_KEY][0] == pytest.approx(
        box_degree(two[ul.OCCLUSION_MASK_KEY], (10, 10, 70, 110))
    )


def test_return_mask_false_leaves_the_mask_out(ul):
    out = ul.Occlude(kind="circles", degree=0.3, p=1.0, return_mask=False, seed=0)(sample())
    assert ul.OCCLUSION_MASK_KEY not in out and abs(out[ul.DEGREE_KEY][0] - 0.3) <= TOL


def test_pickles_and_reprs(ul):
    t = ul.Occlude(kind=["circles", "bars"], degree=0.3, p=1.0, seed=4)
    u = pickle.loads(pickle.dumps(t))
    assert (u(sample())["img"] == t(sample())["img"]).all()
    assert repr(t).startswith("Occlude(kind=('circles', 'bars'), degree=(0.3, 0.3), p=1.0")


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        (dict(kind="nope"), ValueError, "kind"),
        (dict(kind=3), TypeError, "kind"),
        (dict(degree=1.5), ValueError, "degree"),
        (dict(degree="0.3"), TypeError, "degree"),
        (dict(p=2.0), ValueError, "p"),
        (dict(p="x"), TypeError, "p"),
        (dict(people="everyone"), ValueError, "people"),
        (dict(classes=0), TypeError, "classes"),
        (dict(classes=[0.5]), TypeError, "classes"),
        (dict(channel_order="RGB"), ValueError, "channel_order"),
        (dict(occluded_value="0"), TypeError, "occluded_value"),
        (dict(occluded_value=float("nan")), ValueError, "occluded_value"),
        (dict(return_mask=1), TypeError, "return_mask"),
        (dict(seed=-1), ValueError, "seed"),
        (dict(seed=1.5), TypeError, "seed"),
        (dict(kind="objects"), ValueError, "bank"),
        (dict(kind_params=[1]), TypeError, "kind_params"),
        (dict(kind="circles", kind_params={"bars": {}}), ValueError, "kind_params"),
    ],
)
def test_bad_arguments_name_the_argument(ul, kwargs, error, name):
    with pytest.raises(error, match=name):
        ul.Occlude(**kwargs)


def test_bad_labels_are_refused(ul):
    t = ul.Occlude(kind="circles", degree=0.3, p=1.0, seed=0)
    with pytest.raises(TypeError, match="labels"):
        t([np.zeros((10, 10, 3), np.uint8)])
    with pytest.raises(ValueError, match="img"):
        t({"instances": sample()["instances"]})
    with pytest.raises(TypeError, match="instances"):
        t({"img": np.zeros((10, 10, 3), np.uint8), "instances": np.zeros((1, 4))})
    reversed_box = sample(k=0, fmt="xywh")
    reversed_box["instances"].bboxes[0, 2] = -5.0  # a negative width
    with pytest.raises(ValueError, match="reversed"):
        t(reversed_box)
    with pytest.raises(ValueError, match="occluded_value"):
        labels = sample(k=30)
        labels["instances"].keypoints = labels["instances"].keypoints.astype(np.uint8)
        ul.Occlude(kind="bars", degree=0.5, p=1.0, occluded_value=0.5, seed=1)(labels)


def test_docs_python_blocks_run(ul):
    from docblocks import run_page

    run_page("docs/ultralytics.md", name="__docs__")


# -- in an Ultralytics dataset and trainer -----------------------------------------------------


@pytest.fixture(scope="module")
def yolo_data(tmp_path_factory):
    """A tiny YOLO-pose dataset on disk: 8 noisy 96 px images, one person with 17 keypoints each.

    Returns the data yaml's path. Train and val are the same images.
    """
    import cv2

    root = tmp_path_factory.mktemp("yolo-pose")
    (root / "images" / "train").mkdir(parents=True)
    (root / "labels" / "train").mkdir(parents=True)
    rng = np.random.default_rng(0)
    size = 96
    for n in range(8):
        image = rng.integers(60, 200, (size, size, 3), dtype=np.uint8)
        x0, y0 = rng.integers(4, 24, 2)
        x1, y1 = x0 + rng.integers(48, 68), y0 + rng.integers(56, 70)
        kps = np.stack([rng.uniform(x0, x1, K), rng.uniform(y0, y1, K)], -1) / size
        cv2.imwrite(str(root / "images" / "train" / f"{n}.jpg"), image)
        box = [(x0 + x1) / 2 / size, (y0 + y1) / 2 / size, (x1 - x0) / size, (y1 - y0) / size]
        row = ["0", *(f"{v:.6f}" for v in box)]
        for x, y in kps:
            row += [f"{x:.6f}", f"{y:.6f}", "2"]
        (root / "labels" / "train" / f"{n}.txt").write_text(" ".join(row) + "\n")
    data = root / "data.yaml"
    data.write_text(
        f"path: {root}\ntrain: images/train\nval: images/train\nkpt_shape: [{K}, 3]\n"
        f"flip_idx: {FLIP_IDX}\nnames:\n  0: person\n"
    )
    return data


def pose_dataset(data, imgsz=64):
    from ultralytics.cfg import get_cfg
    from ultralytics.data import YOLODataset
    from ultralytics.data.utils import check_det_dataset

    info = check_det_dataset(str(data))
    hyp = get_cfg(overrides={"imgsz": imgsz})
    dataset = YOLODataset(
        img_path=info["train"], imgsz=imgsz, augment=True, hyp=hyp, data=info, task="pose"
    )
    return dataset, hyp


def test_add_to_dataset_goes_before_format_and_survives_close_mosaic(ul, yolo_data):
    from ultralytics.data.augment import Format

    dataset, hyp = pose_dataset(yolo_data)
    t = ul.Occlude(kind="rectangle", degree=0.4, p=1.0, seed=0)
    assert ul.add_to_dataset(dataset, t) is True
    steps = dataset.transforms.transforms
    assert steps[-2] is t and isinstance(steps[-1], Format)
    assert ul.add_to_dataset(dataset, t) is False and dataset.transforms.transforms.count(t) == 1
    # a second transform goes after the first
    second = ul.Occlude(kind="circles", degree=0.1, p=1.0, seed=1)
    ul.add_to_dataset(dataset, second)
    assert dataset.transforms.transforms[-3:-1] == [t, second]

    dataset.close_mosaic(hyp)  # what the trainer does for the last close_mosaic epochs
    rebuilt = dataset.transforms.transforms
    assert rebuilt is not steps and rebuilt[-3:-1] == [t, second]
    assert isinstance(rebuilt[-1], Format) and rebuilt.count(t) == 1
    item = dataset[0]
    assert item["img"].shape[1:] == (64, 64) and item[ul.OCCLUSION_MASK_KEY].shape == (64, 64)
    assert (item[ul.TARGET_KEY] > 0).all()
    # sent to a spawned worker, the dataset rebuilds with the transforms too
    copy = pickle.loads(pickle.dumps(dataset))
    copy.close_mosaic(hyp)
    kinds = [type(s).__name__ for s in copy.transforms.transforms[-3:]]
    assert kinds == ["Occlude", "Occlude", "Format"]


def test_add_to_dataset_and_trainer_refuse_what_they_cannot_use(ul, yolo_data):
    from ultralytics.data.augment import Compose

    dataset, _ = pose_dataset(yolo_data)
    t = ul.Occlude(kind="rectangle", degree=0.4, p=1.0, seed=0)
    with pytest.raises(TypeError, match="dataset"):
        ul.add_to_dataset([1, 2], t)
    with pytest.raises(TypeError, match="transform"):
        ul.add_to_dataset(dataset, "occlude")
    dataset.transforms = Compose([lambda labels: labels])
    with pytest.raises(ValueError, match="Format"):
        ul.add_to_dataset(dataset, t)
    with pytest.raises(TypeError, match="target"):
        ul.add_to_trainer(object(), t)
    with pytest.raises(TypeError, match="transform"):
        ul.add_to_trainer(dataset, None)


def test_trainer_callback_restarts_a_loader_that_has_started(ul, yolo_data):
    from types import SimpleNamespace

    from ultralytics.data import build_dataloader

    dataset, _ = pose_dataset(yolo_data)
    loader = build_dataloader(dataset, batch=2, workers=1, shuffle=False)
    assert loader.num_workers == 1
    # its worker runs, with the dataset as it was
    assert ul.OCCLUSION_MASK_KEY not in next(iter(loader))
    assert loader.iterator is not None
    callbacks: dict[str, list] = {}
    model = SimpleNamespace(add_callback=lambda e, f: callbacks.setdefault(e, []).append(f))
    t = ul.Occlude(kind="rectangle", degree=0.4, p=1.0, seed=0)
    ul.add_to_trainer(model, t)
    assert sorted(callbacks) == ["on_pretrain_routine_end", "on_train_epoch_start"]
    trainer = SimpleNamespace(train_loader=loader)
    started = loader.iterator
    callbacks["on_pretrain_routine_end"][0](trainer)
    # restarted: a new iterator (Ultralytics 8.3.0) or none until the next batch (later ones)
    assert t in dataset.transforms.transforms and loader.iterator is not started
    batch = next(iter(loader))  # from a new worker, which has the transform
    assert all((targets > 0).all() for targets in batch[ul.TARGET_KEY])
    running = loader.iterator
    callbacks["on_train_epoch_start"][0](trainer)  # already there: nothing to do
    assert dataset.transforms.transforms.count(t) == 1 and loader.iterator is running
    callbacks["on_train_epoch_start"][0](SimpleNamespace(train_loader=None))  # no loader yet


def train_args(data, tmp_path, **overrides):
    """A tiny offline CPU run: no weights, AMP check or plots."""
    args = dict(
        data=str(data), epochs=1, imgsz=64, batch=4, workers=0, device="cpu", pretrained=False,
        amp=False, plots=False, val=False, project=str(tmp_path / "runs"), name="train",
        exist_ok=True, verbose=False, seed=0, deterministic=False,
    )  # fmt: skip
    args.update(overrides)
    return args


def recording_trainer(seen):
    """A PoseTrainer that keeps what each training batch held before it went to the model."""
    from ultralytics.models.yolo.pose import PoseTrainer

    class Recording(PoseTrainer):
        def preprocess_batch(self, batch):
            seen.append(
                {
                    "epoch": self.epoch,
                    "img": batch["img"].numpy().copy(),  # uint8 (B, 3, H, W), as loaded
                    "keypoints": batch["keypoints"].numpy().copy(),
                    **{k: batch[k] for k in ("occlusion_mask", "occlusion_degree",
                                             "occlusion_target", "occlusion_boxes",
                                             "keypoints_occluded")},
                }
            )  # fmt: skip
            return super().preprocess_batch(batch)

    return Recording


def check_batches(seen, ul, occluded_value=1.0):
    """The batches the model saw: occluded to the degree, flags and visibilities changed."""
    covered = 0
    for batch in seen:
        flags_rows = []
        for b, mask in enumerate(batch[ul.OCCLUSION_MASK_KEY]):
            image = batch["img"][b]
            assert mask.shape == image.shape[1:]
            assert (image[:, mask] == 0).all()  # black where occluded (in any channel order)
            targets, degrees = batch[ul.TARGET_KEY][b], batch[ul.DEGREE_KEY][b]
            for box, target, degree in zip(batch[ul.BOXES_KEY][b], targets, degrees, strict=True):
                x0, y0, x1, y1 = box.tolist()
                area = (x1 - x0) * (y1 - y0)
                assert target == pytest.approx(0.4)  # p=1: every person is occluded
                assert degree == pytest.approx(box_degree(mask, box), abs=1e-6)
                assert abs(degree - target) <= max(TOL, 1 / area)
            flags_rows.append(batch[ul.FLAGS_KEY][b])
        flags = np.concatenate(flags_rows)  # one row per instance, in the batch's order
        visible = batch["keypoints"][..., 2]
        assert flags.shape == visible.shape
        # every keypoint was labelled 2; the geometric transforms set 0 out of the frame, and
        # only the occlusion lowers a keypoint, exactly where it covers one
        assert np.isin(visible[~flags], [0.0, 2.0]).all()
        assert np.isin(visible[flags], [0.0, occluded_value]).all()
        if occluded_value != 0:
            assert ((visible == occluded_value) == (flags & (visible != 0))).all()
        covered += int((flags & np.isin(visible, [occluded_value])).sum())
    assert covered > 0


def test_training_with_add_to_trainer_occludes_every_batch(ul, yolo_data, tmp_path):
    from ultralytics import YOLO

    seen: list[dict] = []
    model = YOLO("yolo11n-pose.yaml")
    ul.add_to_trainer(model, ul.Occlude(kind="rectangle", degree=0.4, p=1.0, seed=0))
    # two epochs, the second after close_mosaic rebuilt the pipeline (on the CPU, trainers load
    # the data in the main process)
    args = train_args(yolo_data, tmp_path, epochs=2, close_mosaic=1)
    model.train(trainer=recording_trainer(seen), **args)
    assert {batch["epoch"] for batch in seen} == {0, 1}
    check_batches(seen, ul)


def test_training_with_a_trainer_subclass(ul, yolo_data, tmp_path):
    from ultralytics import YOLO

    seen: list[dict] = []
    base = recording_trainer(seen)

    class Occluding(base):  # the pattern of docs/ultralytics.md, on the recording trainer
        def build_dataset(self, img_path, mode="train", batch=None):
            dataset = super().build_dataset(img_path, mode, batch)
            if mode == "train":
                ul.add_to_dataset(
                    dataset, ul.Occlude(kind="rectangle", degree=0.4, p=1.0, occluded_value=0)
                )
            return dataset

    model = YOLO("yolo11n-pose.yaml")
    model.train(trainer=Occluding, **train_args(yolo_data, tmp_path))
    assert seen
    check_batches(seen, ul, occluded_value=0.0)


# -- one vocabulary with the other adapters ------------------------------------------------------


def test_an_occluder_object_is_applied_as_it_is(ul):
    import occluders as occ

    t = ul.Occlude(occ.Circles(count=(2, 4), fill="white"), degree=0.3, p=1.0, seed=0)
    named = ul.Occlude(
        "circles", degree=0.3, p=1.0, seed=0,
        kind_params={"circles": {"count": [2, 4], "fill": "white"}},
    )  # fmt: skip
    out, again = t(sample()), named(sample())
    assert abs(out[ul.DEGREE_KEY][0] - 0.3) <= TOL
    assert (out["img"][out[ul.OCCLUSION_MASK_KEY]] == 255).all()
    assert (out["img"] == again["img"]).all()
    assert "kind=Circles(count=(2, 4)" in repr(t)


def test_an_occluder_object_with_name_arguments_is_refused(ul):
    import occluders as occ

    with pytest.raises(ValueError, match=r"occluder object.*kind_params apply only to kinds given"):
        ul.Occlude(occ.Circles(), kind_params={"circles": {"count": 2}})


def test_mask_key_is_the_deprecated_name_of_occlusion_mask_key(ul):
    from occluders import adapters

    assert ul.OCCLUSION_MASK_KEY is adapters.OCCLUSION_MASK_KEY
    assert ul.BOXES_KEY is adapters.BOXES_KEY and ul.TARGET_KEY is adapters.TARGET_KEY
    with pytest.warns(DeprecationWarning, match="OCCLUSION_MASK_KEY"):
        assert ul.MASK_KEY == "occlusion_mask"


def test_record_mask_is_the_deprecated_spelling_of_return_mask(ul):
    with pytest.warns(DeprecationWarning, match="spelled return_mask"):
        t = ul.Occlude(kind="circles", degree=0.3, p=1.0, record_mask=False, seed=0)
    assert t.return_mask is False and ul.OCCLUSION_MASK_KEY not in t(sample())
    with pytest.warns(DeprecationWarning, match=r"Occlude\.return_mask"):
        assert t.record_mask is False
    state = pickle.loads(pickle.dumps(t)).__dict__
    assert state["return_mask"] is False and "record_mask" not in state
    with pytest.raises(ValueError, match="pass return_mask only"), pytest.warns(DeprecationWarning):
        ul.Occlude(return_mask=False, record_mask=True)
