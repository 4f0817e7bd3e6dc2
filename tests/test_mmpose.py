"""The MMPose transform: registry, exact degrees, keypoint visibility, seeding, pipelines.

Runs with mmengine and mmcv (or mmcv-lite); the MMPose pipeline test also needs mmpose (with
torch). Without them every test skips, except the one checking the error message on import.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from bankgen import write_bank

TOL = 0.005


@pytest.fixture(scope="module")
def mm():
    """The module under test, skipping where mmcv (or mmcv-lite) and mmengine are missing."""
    pytest.importorskip("mmengine")
    pytest.importorskip("mmcv.transforms")
    import occluders.mmpose as module

    return module


def sample(h=120, w=160, boxes=((10, 10, 70, 110),), k=5, value=200, seed=0):
    """A synthetic MMPose results dict: gray BGR image, boxes, keypoints inside the boxes."""
    rng = np.random.default_rng(seed)
    bbox = np.asarray(boxes, np.float32).reshape(-1, 4)
    kps = np.stack(
        [np.stack([rng.uniform(b[0], b[2], k), rng.uniform(b[1], b[3], k)], -1) for b in bbox]
    ).astype(np.float32)
    return {
        "img": np.full((h, w, 3), value, np.uint8),
        "bbox": bbox,
        "keypoints": kps,
        "keypoints_visible": np.ones(kps.shape[:2], np.float32),
    }


def box_degree(mask, box):
    x0, y0, x1, y1 = (int(v) for v in box)
    return float(mask[y0:y1, x0:x1].mean())


def test_import_error_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mmcv", None)
    monkeypatch.setitem(sys.modules, "mmcv.transforms", None)
    monkeypatch.delitem(sys.modules, "occluders.mmpose", raising=False)
    with pytest.raises(ImportError, match="pip install mmengine mmcv-lite"):
        import occluders.mmpose  # noqa: F401


def test_occluders_does_not_import_mmcv():
    code = "import sys, occluders; print(any(m.split('.')[0] in ('mmcv', 'mmengine', 'mmpose') for m in sys.modules))"  # noqa: E501
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_builds_from_config_through_the_registries(mm):
    from mmcv.transforms import TRANSFORMS

    cfg = dict(type="OccluderOcclude", kind="circles", degree=0.3, prob=1.0, seed=0)
    t = TRANSFORMS.build(cfg)
    assert isinstance(t, mm.OccluderOcclude) and t.degree == (0.3, 0.3)
    try:
        from mmpose.registry import TRANSFORMS as POSE
    except ImportError:
        return
    assert isinstance(POSE.build(dict(cfg)), mm.OccluderOcclude)


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_degree_exact_in_each_person_box(mm, kind):
    # circles and bars reach beyond their box (into the other person's): one person for them
    boxes = ((5, 5, 60, 100), (90, 20, 150, 115))
    if kind in ("circles", "bars"):
        boxes = boxes[:1]
    for seed in range(4):
        results = sample(boxes=boxes, seed=seed)
        img = results["img"].copy()
        t = mm.OccluderOcclude(kind=kind, degree=(0.1, 0.7), prob=1.0, people="all", seed=seed)
        out = t(results)
        mask = out[mm.OCCLUSION_MASK_KEY]
        assert mask.dtype == np.bool_ and mask.shape == img.shape[:2]
        # the pixels: black where the mask is, untouched elsewhere
        assert (out["img"][mask] == 0).all() and (out["img"][~mask] == img[~mask]).all()
        for i, box in enumerate(boxes):
            measured = box_degree(mask, box)
            assert out[mm.DEGREE_KEY][i] == pytest.approx(measured, abs=1e-6)
            target = out[mm.TARGET_KEY][i]
            assert 0.1 <= target <= 0.7 and abs(measured - target) <= TOL
        assert out[mm.BOXES_KEY].tolist() == [list(b) for b in boxes]


def test_keypoints_visible_lowered_exactly_where_covered(mm):
    results = sample(k=40)
    results["keypoints_visible"][0, :5] = 0.0  # unlabelled joints stay 0
    before = results["keypoints_visible"].copy()
    out = mm.OccluderOcclude(kind="rectangles", degree=0.5, prob=1.0, occluded_value=0, seed=3)(
        results
    )
    flags = out[mm.FLAGS_KEY]
    pixels = np.floor(results["keypoints"][0]).astype(int)
    expected = out[mm.OCCLUSION_MASK_KEY][pixels[:, 1], pixels[:, 0]]
    assert flags.shape == (1, 40) and (flags[0] == expected).all() and 0 < flags.sum() < 40
    assert (out["keypoints_visible"] == np.where(flags, 0.0, before)).all()
    assert out["keypoints_visible"].dtype == np.float32


@pytest.mark.parametrize(
    ("value", "visible", "covered"),
    [(None, 1.0, 1.0), (None, 2.0, 1.0), (0.5, 1.0, 0.5), (0.0, 0.7, 0.0)],
)
def test_occluded_value(mm, value, visible, covered):
    results = sample(k=30)
    results["keypoints_visible"][:] = visible
    before = results["keypoints_visible"].copy()
    out = mm.OccluderOcclude(kind="bars", degree=0.5, prob=1.0, occluded_value=value, seed=1)(
        results
    )
    flags = out[mm.FLAGS_KEY]
    assert flags.any()
    expected = np.where(flags, np.float32(covered), before)
    assert (out["keypoints_visible"] == expected).all()


def test_visible_weights_layout_lowers_only_the_visibility(mm):
    results = sample(k=30)
    results["keypoints_visible"] = np.stack(
        [np.ones((1, 30), np.float32), np.full((1, 30), 0.8, np.float32)], -1
    )
    out = mm.OccluderOcclude(kind="circles", degree=0.6, prob=1.0, occluded_value=0, seed=2)(
        results
    )
    flags = out[mm.FLAGS_KEY]
    assert flags.any()
    assert (out["keypoints_visible"][..., 0] == np.where(flags, 0.0, 1.0)).all()
    assert (out["keypoints_visible"][..., 1] == 0.8).all()


def test_inputs_are_not_written_to(mm):
    results = sample(k=20)
    arrays = {k: v for k, v in results.items()}
    copies = {k: v.copy() for k, v in results.items()}
    out = mm.OccluderOcclude(kind="rectangle", degree=0.5, prob=1.0, occluded_value=0, seed=0)(
        results
    )
    assert out["img"] is not arrays["img"] and out[mm.FLAGS_KEY].any()
    for k, v in arrays.items():
        assert (v == copies[k]).all(), k


def test_prob_is_respected_and_seeded_calls_repeat(mm):
    t = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=0.3, seed=11)
    applied = [
        t(sample(h=40, w=40, boxes=((5, 5, 35, 35),)))[mm.OCCLUSION_MASK_KEY].any()
        for _ in range(600)
    ]
    # binomial(600, 0.3): mean 180, sd 11.2; 5 sd either side
    assert 124 <= sum(applied) <= 236
    again = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=0.3, seed=11)
    repeat = [
        again(sample(h=40, w=40, boxes=((5, 5, 35, 35),)))[mm.OCCLUSION_MASK_KEY].any()
        for _ in range(600)
    ]
    assert repeat == applied
    never = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=0.0, seed=0)(sample())
    assert not never[mm.OCCLUSION_MASK_KEY].any() and (never[mm.DEGREE_KEY] == 0).all()


def test_same_seed_same_output_and_global_rng_untouched(mm):
    state = np.random.get_state()  # noqa: NPY002 (checking it is untouched)
    a = mm.OccluderOcclude(kind="mixture", degree=(0.2, 0.6), prob=1.0, seed=5)(sample())
    b = mm.OccluderOcclude(kind="mixture", degree=(0.2, 0.6), prob=1.0, seed=5)(sample())
    c = mm.OccluderOcclude(kind="mixture", degree=(0.2, 0.6), prob=1.0, seed=6)(sample())
    assert (a["img"] == b["img"]).all() and not (a["img"] == c["img"]).all()
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == state[0] and (after[1] == state[1]).all() and after[2:] == state[2:]
    gen = mm.OccluderOcclude(kind="bars", degree=0.3, prob=1.0, seed=np.random.default_rng(5))
    d = gen(sample())
    assert abs(d[mm.DEGREE_KEY][0] - 0.3) <= TOL


@pytest.mark.parametrize(("order", "blue_channel"), [("bgr", 0), ("rgb", 2)])
def test_objects_from_a_bank_in_bgr(mm, tmp_path, order, blue_channel):
    write_bank(tmp_path / "bank", tag=0)  # segments coloured (R, G, B) = (0, k, 255): blue
    results = sample(h=100, w=100, boxes=((20, 20, 80, 80),), value=128)
    t = mm.OccluderOcclude(
        kind="objects", bank=tmp_path / "bank", degree=0.4, prob=1.0, channel_order=order, seed=0
    )
    out = t(results)
    mask = out[mm.OCCLUSION_MASK_KEY]
    assert abs(box_degree(mask, (20, 20, 80, 80)) - 0.4) <= TOL
    inner = out["img"][mask].astype(int)
    red_channel = 2 - blue_channel
    assert (inner[:, blue_channel] > inner[:, red_channel]).mean() > 0.95


def test_float_images_in_0_255(mm):
    results = sample()
    results["img"] = np.full((120, 160, 3), 180.0, np.float32)
    out = mm.OccluderOcclude(kind="circles", degree=0.3, prob=1.0, fill="white", seed=0)(results)
    mask = out[mm.OCCLUSION_MASK_KEY]
    assert out["img"].dtype == np.float32
    assert (out["img"][mask] == 255.0).all() and (out["img"][~mask] == 180.0).all()


def test_image_box_and_missing_bbox(mm):
    results = sample()
    del results["bbox"]
    out = mm.OccluderOcclude(kind="rectangle", degree=0.25, prob=1.0, seed=0)(results)
    assert out[mm.BOXES_KEY].tolist() == [[0, 0, 160, 120]]
    assert abs(out[mm.OCCLUSION_MASK_KEY].mean() - 0.25) <= TOL


def test_second_transform_adds_to_mask_and_flags(mm):
    first = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=1.0, seed=0)
    second = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=1.0, seed=1)
    one = first(sample(k=30))
    mask_one, flags_one = one[mm.OCCLUSION_MASK_KEY].copy(), one[mm.FLAGS_KEY].copy()
    two = second(one)
    assert (two[mm.OCCLUSION_MASK_KEY] >= mask_one).all() and (two[mm.FLAGS_KEY] >= flags_one).all()
    assert two[mm.DEGREE_KEY][0] == pytest.approx(
        box_degree(two[mm.OCCLUSION_MASK_KEY], (10, 10, 70, 110))
    )


def test_inside_mmcv_compose_with_a_following_transform(mm):
    from mmcv.transforms import Compose

    pipeline = Compose(
        [
            dict(type="OccluderOcclude", kind="bars", degree=0.4, prob=1.0, seed=0),
            dict(type="Normalize", mean=[0, 0, 0], std=[1, 1, 1], to_rgb=True),
        ]
    )
    out = pipeline(sample())
    assert out["img"].dtype == np.float32 and abs(out[mm.DEGREE_KEY][0] - 0.4) <= TOL
    assert (out["img"][out[mm.OCCLUSION_MASK_KEY]] == 0).all()


def test_custom_imports_config_registers_the_transform(tmp_path):
    pytest.importorskip("mmengine")
    pytest.importorskip("mmcv.transforms")
    config = tmp_path / "cfg.py"
    config.write_text(
        textwrap.dedent(
            """
            custom_imports = dict(imports=["occluders.mmpose"], allow_failed_imports=False)
            pipeline = [dict(type="OccluderOcclude", kind="circles", degree=0.3, prob=1.0)]
            """
        )
    )
    code = textwrap.dedent(
        f"""
        from mmengine.config import Config
        cfg = Config.fromfile({str(config)!r})
        from mmcv.transforms import TRANSFORMS
        print(type(TRANSFORMS.build(cfg.pipeline[0])).__name__)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "OccluderOcclude"


def pipeline_of(codec):
    """MMPose's top-down training steps around OccluderOcclude (built in MMPose's scope)."""
    from mmengine.dataset import Compose

    return Compose(
        [
            dict(type="GetBBoxCenterScale"),
            dict(type="RandomBBoxTransform", scale_factor=[0.6, 1.4], rotate_factor=80),
            dict(type="TopdownAffine", input_size=codec["input_size"]),
            dict(type="OccluderOcclude", kind="rectangles", degree=0.5, prob=1.0,
                 occluded_value=0, seed=0),
            dict(type="GenerateTarget", encoder=codec),
        ]
    )  # fmt: skip


def test_topdown_pipeline_with_mmpose(mm):
    pytest.importorskip("torch")
    try:
        import mmpose.datasets.transforms  # noqa: F401
    except ImportError as error:
        pytest.skip(f"mmpose's transforms do not import here: {error}")
    from mmengine.registry import DefaultScope

    codec = dict(
        type="SimCCLabel", input_size=(192, 256), sigma=(4.9, 5.66), simcc_split_ratio=2.0,
        normalize=False, use_dark=False,
    )  # fmt: skip
    with DefaultScope.overwrite_default_scope("mmpose"):
        pipeline = pipeline_of(codec)
    results = sample(h=300, w=260, boxes=((40, 30, 200, 280),), k=60)
    out = pipeline(results)
    mask = out[mm.OCCLUSION_MASK_KEY]
    assert mask.shape == (256, 192) and out["img"].shape == (256, 192, 3)
    box = out[mm.BOXES_KEY][0]
    assert abs(box_degree(mask, box) - 0.5) <= TOL
    # the box is the person box seen through TopdownAffine's warp
    from mmpose.structures.bbox import get_warp_matrix

    rot = float(out["bbox_rotation"][0]) if "bbox_rotation" in out else 0.0
    warp = get_warp_matrix(out["input_center"], out["input_scale"], rot, (192, 256))
    corners = np.array([[40, 30], [200, 30], [40, 280], [200, 280]], np.float64)
    mapped = corners @ warp[:, :2].T + warp[:, 2]
    lo = np.clip(np.floor(mapped.min(0) + 0.5), 0, None)
    hi = np.minimum(np.floor(mapped.max(0) + 0.5), (192, 256))
    assert np.abs(box - np.concatenate([lo, hi])).max() <= 1
    # flags at the transformed keypoints; zero weight in GenerateTarget where covered
    flags = out[mm.FLAGS_KEY][0]
    points = out["transformed_keypoints"][0]
    inside = (points[:, 0] >= 0) & (points[:, 0] < 192) & (points[:, 1] >= 0) & (points[:, 1] < 256)
    cols, rows = np.floor(points[inside]).astype(int).T
    assert (flags[inside] == mask[rows, cols]).all() and flags.any()
    assert (out["keypoint_weights"][0][flags] == 0).all()


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        (dict(kind="nope"), ValueError, "kind"),
        (dict(kind=3), TypeError, "kind"),
        (dict(degree=1.5), ValueError, "degree"),
        (dict(degree="0.3"), TypeError, "degree"),
        (dict(prob=2.0), ValueError, "prob"),
        (dict(prob="x"), TypeError, "prob"),
        (dict(people="everyone"), ValueError, "people"),
        (dict(box="person"), ValueError, "box"),
        (dict(channel_order="RGB"), ValueError, "channel_order"),
        (dict(occluded_value="0"), TypeError, "occluded_value"),
        (dict(occluded_value=float("nan")), ValueError, "occluded_value"),
        (dict(seed=-1), ValueError, "seed"),
        (dict(seed=1.5), TypeError, "seed"),
        (dict(kind="objects"), ValueError, "bank"),
        (dict(kind_params=[1]), TypeError, "kind_params"),
        (dict(kind="circles", kind_params={"bars": {}}), ValueError, "kind_params"),
    ],
)
def test_bad_arguments_name_the_argument(mm, kwargs, error, name):
    with pytest.raises(error, match=name):
        mm.OccluderOcclude(**kwargs)


def test_bad_results_are_refused(mm):
    t = mm.OccluderOcclude(kind="circles", degree=0.3, prob=1.0, seed=0)
    with pytest.raises(ValueError, match="img"):
        t({"bbox": np.zeros((1, 4), np.float32)})
    with pytest.raises(ValueError, match="bbox"):
        t({"img": np.zeros((10, 10, 3), np.uint8), "bbox": np.zeros((1, 3), np.float32)})
    with pytest.raises(ValueError, match="reversed"):
        t({"img": np.zeros((10, 10, 3), np.uint8), "bbox": np.array([[8, 2, 2, 8]], np.float32)})
    bad = sample()
    bad["keypoints_visible"] = np.ones((1, 3), np.float32)
    with pytest.raises(ValueError, match="keypoints_visible"):
        t(bad)


def test_box_outside_the_image_is_skipped(mm):
    results = sample(boxes=((10, 10, 70, 110), (500, 500, 600, 600)))
    out = mm.OccluderOcclude(kind="circles", degree=0.3, prob=1.0, people="all", seed=0)(results)
    assert out[mm.BOXES_KEY][1].tolist() == [0, 0, 0, 0] and out[mm.DEGREE_KEY][1] == 0
    assert abs(out[mm.DEGREE_KEY][0] - 0.3) <= TOL


def test_pickles_and_reprs(mm):
    import pickle

    t = mm.OccluderOcclude(kind=["circles", "bars"], degree=0.3, prob=1.0, seed=4)
    u = pickle.loads(pickle.dumps(t))
    assert (u(sample())["img"] == t(sample())["img"]).all()
    assert repr(t).startswith("OccluderOcclude(kind=('circles', 'bars'), degree=(0.3, 0.3)")


def test_bool_visibility_becomes_false(mm):
    results = sample(k=30)
    results["keypoints_visible"] = np.ones((1, 30), np.bool_)
    out = mm.OccluderOcclude(kind="bars", degree=0.5, prob=1.0, seed=1)(results)
    flags = out[mm.FLAGS_KEY]
    assert flags.any() and (out["keypoints_visible"] == ~flags).all()


def test_the_config_line_with_objects_and_integer_degrees(mm, tmp_path):
    from mmcv.transforms import TRANSFORMS

    write_bank(tmp_path / "bank", tag=3)
    cfg = dict(type="OccluderOcclude", kind="objects", bank=str(tmp_path / "bank"), degree=(0, 0.7))
    t = TRANSFORMS.build(dict(cfg, prob=1.0, seed=0))
    for _ in range(5):
        out = t(sample(h=100, w=100, boxes=((20, 20, 80, 80),)))
        achieved, target = out[mm.DEGREE_KEY][0], out[mm.TARGET_KEY][0]
        assert 0 <= target <= 0.7 and abs(achieved - target) <= TOL


def test_no_keypoints_placeholder_after_topdown_affine(mm):
    results = {
        "img": np.zeros((64, 48, 3), np.uint8),
        "bbox": np.array([[0, 0, 100, 100]], np.float32),
        "input_center": np.array([50.0, 50.0]),
        "input_scale": np.array([100.0, 133.3]),
        "input_size": (48, 64),
        "transformed_keypoints": np.zeros([]),
        "keypoints_visible": np.ones((1, 1, 1)),
    }
    out = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=1.0, seed=0)(results)
    assert mm.FLAGS_KEY not in out and abs(out[mm.DEGREE_KEY][0] - 0.3) <= TOL
    assert out[mm.BOXES_KEY][0].tolist() == [0, 8, 48, 56]  # 100 x 100 in a 100 x 133 crop


def test_docs_python_blocks_run(mm):
    from docblocks import run_page

    run_page("docs/mmpose.md", name="__docs__")


class _Occluded:
    """A map-style dataset: one occluded sample per index (top level, so workers can pickle it)."""

    def __init__(self, transform):
        self.transform = transform

    def __len__(self):
        return 8

    def __getitem__(self, i):
        return self.transform(sample(h=40, w=40, boxes=((5, 5, 35, 35),)))["occlusion_mask"]


@pytest.mark.parametrize("seed", [None, 7])
def test_dataloader_workers_draw_apart_and_reproduce(mm, seed):
    torch = pytest.importorskip("torch")
    transform = mm.OccluderOcclude(kind="circles", degree=0.3, prob=1.0, seed=seed)

    def run():
        torch.manual_seed(0)
        loader = torch.utils.data.DataLoader(_Occluded(transform), batch_size=None, num_workers=2)
        return [m.numpy() for m in loader]

    first, second = run(), run()
    assert all((a == b).all() for a, b in zip(first, second, strict=True))
    # the DataLoader alternates workers: items 0 and 1 come from different workers
    assert not (first[0] == first[1]).all()


def test_inside_mmengine_compose_in_mmcv_scope(mm):
    pytest.importorskip("torch")  # mmengine.dataset imports it
    from mmengine.dataset import Compose
    from mmengine.registry import DefaultScope

    with DefaultScope.overwrite_default_scope("mmcv"):
        pipeline = Compose(
            [
                dict(type="OccluderOcclude", kind="rectangles", degree=0.35, prob=1.0, seed=0),
                dict(type="RandomFlip", prob=0.0),
            ]
        )
    out = pipeline(sample())
    assert abs(out[mm.DEGREE_KEY][0] - 0.35) <= TOL and "flip" in out


def test_frames_of_a_list_get_the_same_occlusion(mm):
    results = sample()
    first = results["img"]
    results["img"] = [first, np.full_like(first, 90)]
    out = mm.OccluderOcclude(kind="circles", degree=0.4, prob=1.0, seed=0)(results)
    a, b = out["img"]
    mask = out[mm.OCCLUSION_MASK_KEY]
    assert isinstance(out["img"], list) and (a[mask] == 0).all() and (b[mask] == 0).all()
    assert (a[~mask] == 200).all() and (b[~mask] == 90).all()


def test_people_random_occludes_one_person(mm):
    boxes = ((5, 5, 60, 100), (90, 20, 150, 115))
    chosen = set()
    for seed in range(12):
        out = mm.OccluderOcclude(
            kind="rectangle", degree=0.3, prob=1.0, people="random", seed=seed
        )(sample(boxes=boxes))
        targets = out[mm.TARGET_KEY]
        assert (targets > 0).sum() == 1
        chosen.add(int(np.argmax(targets)))
    assert chosen == {0, 1}


def test_bottom_up_resize_keys_do_not_mean_a_crop(mm):
    # BottomupResize writes input_center/input_scale/input_size but moves bbox and keypoints
    # itself (no transformed_keypoints): the boxes are the rows of bbox.
    results = sample(boxes=((10, 10, 70, 110), (90, 20, 150, 115)))
    results.update(input_center=np.array([80.0, 60.0]), input_scale=np.array([160.0, 120.0]),
                   input_size=(160, 120))  # fmt: skip
    out = mm.OccluderOcclude(kind="rectangle", degree=0.3, prob=1.0, people="all", seed=0)(results)
    assert out[mm.BOXES_KEY].tolist() == [[10, 10, 70, 110], [90, 20, 150, 115]]
    assert (np.abs(out[mm.DEGREE_KEY] - 0.3) <= TOL).all()


# -- one vocabulary with the other adapters ------------------------------------------------------


def test_an_occluder_object_is_applied_as_it_is(mm):
    import occluders as occ

    t = mm.OccluderOcclude(occ.Circles(count=(2, 4), fill="white"), degree=0.3, prob=1.0, seed=0)
    named = mm.OccluderOcclude(
        "circles", degree=0.3, prob=1.0, seed=0,
        kind_params={"circles": {"count": [2, 4], "fill": "white"}},
    )  # fmt: skip
    out, again = t(sample()), named(sample())
    assert abs(out[mm.DEGREE_KEY][0] - 0.3) <= 0.005
    assert (out["img"][out[mm.OCCLUSION_MASK_KEY]] == 255).all()
    assert (out["img"] == again["img"]).all()
    assert "kind=Circles(count=(2, 4)" in repr(t)


def test_an_occluder_object_with_name_arguments_is_refused(mm):
    import occluders as occ

    with pytest.raises(
        ValueError, match=r"occluder object.*bank apply only to kinds given by name"
    ):
        mm.OccluderOcclude(occ.Circles(), bank="/banks/voc")


def test_a_config_dict_as_kind_is_refused_with_what_to_write(mm):
    with pytest.raises(TypeError, match="config file gives kind by name, with its arguments in"):
        mm.OccluderOcclude(kind={"type": "Circles", "count": 3})


def test_mask_key_is_the_deprecated_name_of_occlusion_mask_key(mm):
    from occluders import adapters

    assert mm.OCCLUSION_MASK_KEY is adapters.OCCLUSION_MASK_KEY
    assert mm.DEGREE_KEY is adapters.DEGREE_KEY and mm.FLAGS_KEY is adapters.FLAGS_KEY
    with pytest.warns(DeprecationWarning, match="OCCLUSION_MASK_KEY"):
        assert mm.MASK_KEY == "occlusion_mask"
