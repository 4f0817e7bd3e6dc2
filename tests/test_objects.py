"""occ.Objects: the degree contract, alpha blending, dtypes and channels, options, integration."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).parent))

import vocgen
from bankgen import write_bank

import occluders as occ
from occluders.bank import SegmentBank, split_bank
from occluders.cli import main
from occluders.core.control import solve
from occluders.kinds.objects import Objects, Segment
from occluders.voc import VocRules, extract_voc


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A bank of ellipses, stars, rectangles and rings, some cut straight by the image border."""
    root = tmp_path_factory.mktemp("objvoc")
    vocgen.make_devkit(root, 40, seed=3, size=(240, 180), special=False)
    out = root / "bank"
    rules = VocRules(
        include_truncated=True, include_difficult=True, exclude_classes=(), min_area=300
    )
    extract_voc(root, out, rules, workers=1)
    split_bank(out, 0.3, seed=0)
    return out


@pytest.fixture(scope="module")
def objects(bank_path):
    return Objects(bank_path)


def _image(seed: int, h: int = 200, w: int = 240, c: int | None = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    im = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return im if c == 3 else (im[..., 0] if c is None else np.repeat(im[..., :1], c, axis=2))


def test_registered_and_made_by_name(bank_path):
    assert "objects" in occ.kind_names()
    o = occ.make_occluder("objects", bank=str(bank_path))
    assert isinstance(o, Objects) and len(o.bank) == len(SegmentBank(bank_path))
    assert "Objects(bank=" in repr(o)


def test_degree_contract(objects):
    """|achieved - target| <= 0.005 in >= 99% of draws, never > 0.02 (boxes >= 64x64)."""
    rng = np.random.default_rng(0)
    errors, image = [], _image(0, 200, 240)
    for i in range(3000):
        bw, bh = int(rng.integers(64, 241)), int(rng.integers(64, 201))
        x0, y0 = int(rng.integers(0, 241 - bw)), int(rng.integers(0, 201 - bh))
        target = float(rng.uniform(0.05, 0.7))
        res = objects(image, (x0, y0, x0 + bw, y0 + bh), degree=target, rng=i)
        assert res.degree == occ.degree_of_occlusion(res.mask, res.box)
        assert res.kind == "objects" and res.requested == target
        errors.append(abs(res.degree - target))
    errors = np.array(errors)
    assert np.mean(errors <= 0.005) >= 0.99
    assert errors.max() <= 0.02


@pytest.mark.parametrize("count", [1, (2, 3), 7])
def test_degree_contract_per_count_on_small_boxes(bank_path, count):
    o = Objects(bank_path, count=count)
    image = _image(1, 100, 100)
    errors = [
        abs(o(image, (10, 20, 74, 84), degree=d, rng=i).degree - d)
        for i, d in enumerate(np.linspace(0.05, 0.7, 150))
    ]
    assert np.mean(np.array(errors) <= 0.005) >= 0.99 and max(errors) <= 0.02


def test_high_degrees_get_close(objects):
    image = _image(2)
    for i, d in enumerate((0.8, 0.9, 1.0)):
        res = objects(image, (40, 30, 200, 170), degree=d, rng=i)
        assert abs(res.degree - d) <= 0.02


def test_alpha_blending_touches_only_segment_pixels(objects):
    image = _image(3)
    box = (30, 30, 210, 170)
    for seed in range(20):
        res = objects(image, box, degree=0.35, rng=seed)
        # Rebuild what the call drew (its layout comes first from the same generator).
        draws = objects.draws(np.random.default_rng(seed))
        layout = objects.layout_of(box, draws, clip=(0, 0, 240, 200))
        mask = np.zeros((200, 240), np.uint8)
        sol = solve(layout, box, 0.35, objects.tolerance, mask)
        assert np.array_equal(mask.view(bool), res.mask)
        touched = np.zeros((200, 240), bool)
        for i, seg in enumerate(layout.shapes):
            p = seg.patch(sol.fine_scale if i == layout.fine else sol.scale)
            if p is not None:
                x0, y0, alpha = p[:3]
                touched[y0 : y0 + alpha.shape[0], x0 : x0 + alpha.shape[1]] |= alpha > 0
        changed = (res.image != image).any(axis=2)
        assert not changed[~touched].any()  # untouched pixels are bit-identical
        assert res.mask[~touched].sum() == 0
        assert changed[res.mask].mean() > 0.9  # occluded pixels show the objects


def _red_square_bank(path: Path) -> Path:
    from occluders.bank import BankWriter

    rgba = np.zeros((40, 40, 4), np.uint8)
    rgba[..., 0] = 255
    rgba[..., 3] = 255
    with BankWriter(path, "test") as w:
        w.add(
            segment_id="r", image_id="r", object_index=0, class_name="red",
            box=(0, 0, 40, 40), area=1600, rgba=rgba,
        )  # fmt: skip
        w.commit()
    return path


def test_axis_aligned_square_meets_the_contract(tmp_path):
    """A square's straight edges move coverage a whole row at a time; the fit tilts it."""
    o = Objects(_red_square_bank(tmp_path / "red"), count=1)
    image = np.zeros((96, 96, 3), np.uint8)
    errors = [
        abs(o(image, (16, 16, 80, 80), degree=d, rng=i).degree - d)
        for i, d in enumerate(np.linspace(0.05, 0.7, 200))
    ]
    assert np.mean(np.array(errors) <= 0.005) >= 0.99 and max(errors) <= 0.02


def test_opaque_pixels_show_the_segment_colour(tmp_path):
    """A bank of one opaque red square: occluded pixels become red, others stay."""
    _red_square_bank(tmp_path / "red")
    o = Objects(tmp_path / "red", count=1, flip=False)
    image = np.full((120, 120, 3), 50, np.uint8)
    res = o(image, (20, 20, 100, 100), degree=0.3, rng=0)
    assert abs(res.degree - 0.3) <= 0.005
    inner = cv2.erode(res.mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert (res.image[inner] == (255, 0, 0)).all()
    outer = cv2.dilate(res.mask.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    assert (res.image[outer] == 50).all()
    bgr = Objects(tmp_path / "red", count=1, flip=False, bgr=True)(
        image, (20, 20, 100, 100), degree=0.3, rng=0
    )
    assert (bgr.image[inner] == (0, 0, 255)).all()
    assert np.array_equal(bgr.mask, res.mask)


def test_a_layout_pickles_and_draws_the_same(objects):
    layout = objects.layout(np.random.default_rng(4), (20, 20, 200, 180))
    again = pickle.loads(pickle.dumps(layout))
    a, b = np.zeros((200, 240), np.uint8), np.zeros((200, 240), np.uint8)
    assert layout.draw(a, 1.3) == again.draw(b, 1.3) == int(a.sum()) > 0
    assert np.array_equal(a, b)


def test_the_numpy_kernels_give_the_same_occlusions(objects, monkeypatch):
    """Without the compiled kernels (an install without a C compiler), the same results."""
    import occluders.kinds._segment_kernels_numpy as numpy_kernels
    import occluders.kinds.objects as objects_module

    image = _image(11)
    boxes = [(20, 10, 200, 190), (0, 0, 240, 200), (60, 40, 130, 120)]
    compiled = [objects(image, b, degree=d, rng=i) for i, (b, d) in
                enumerate(zip(boxes * 2, (0.1, 0.3, 0.5, 0.7, 0.2, 0.4), strict=True))]  # fmt: skip
    monkeypatch.setattr(objects_module, "_kernels", numpy_kernels)
    for i, (b, d) in enumerate(zip(boxes * 2, (0.1, 0.3, 0.5, 0.7, 0.2, 0.4), strict=True)):
        res = objects(image, b, degree=d, rng=i)
        assert np.array_equal(res.image, compiled[i].image)
        assert np.array_equal(res.mask, compiled[i].mask) and res.degree == compiled[i].degree
    gray = image[..., 0].copy()  # not blended in a kernel
    numpy_gray = objects(gray, boxes[0], degree=0.3, rng=0).image
    monkeypatch.undo()
    assert np.array_equal(numpy_gray, objects(gray, boxes[0], degree=0.3, rng=0).image)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
@pytest.mark.parametrize("channels", [None, 1, 2, 3, 4, 5])
def test_dtypes_and_channels(objects, dtype, channels):
    base = _image(4, 90, 110, channels)
    if dtype == np.uint16:
        image = base.astype(np.uint16) * 257
    elif np.dtype(dtype).kind == "f":
        image = base.astype(dtype) / 255
    else:
        image = base.copy()
    before = image.copy()
    res = objects(image, (10, 10, 100, 80), degree=0.4, rng=7)
    assert res.image.shape == image.shape and res.image.dtype == image.dtype
    assert np.array_equal(image, before)  # the input is not modified
    assert abs(res.degree - 0.4) <= 0.005
    if np.dtype(dtype).kind == "f":
        assert res.image.min() >= 0 and res.image.max() <= 1
    # the same occlusion whatever the dtype: same mask, pixel values within rounding
    ref = objects(base, (10, 10, 100, 80), degree=0.4, rng=7)
    assert np.array_equal(ref.mask, res.mask)
    scale = {np.uint8: 1.0, np.uint16: 1 / 257}.get(dtype, 255.0)
    # each of the (up to 7) overlapping blends rounds once
    assert np.abs(res.image.astype(np.float64) * scale - ref.image).max() <= 2.0
    if channels and channels >= 4:  # further channels move to full intensity by the opacity
        top = {np.uint8: 255, np.uint16: 65535}.get(dtype, 1.0)
        before4, after4 = image[..., 3].astype(float), res.image[..., 3].astype(float)
        assert (after4 >= before4).all()
        half = before4 + (128 / 255) * (top - before4) - top / 255
        assert (after4[res.mask] >= half[res.mask]).all()


def test_determinism_and_degree_zero(objects):
    image = _image(5)
    a = objects(image, (20, 20, 200, 180), degree=0.3, rng=11)
    b = objects(image, (20, 20, 200, 180), degree=0.3, rng=np.random.default_rng(11))
    assert np.array_equal(a.image, b.image) and np.array_equal(a.mask, b.mask)
    c = objects(image, (20, 20, 200, 180), degree=0.3, rng=12)
    assert not np.array_equal(a.mask, c.mask)
    z = objects(image, (20, 20, 200, 180), degree=0.0, rng=1)
    assert np.array_equal(z.image, image) and not z.mask.any() and z.kind == "none"


def test_box_clipping_and_corners(objects):
    image = _image(6, 100, 100)
    res = objects(image, (-30, -30, 70, 70), degree=0.5, rng=0)
    assert res.box == (0, 0, 70, 70)
    assert abs(res.degree - 0.5) <= 0.005
    res = objects(image, None, degree=0.25, rng=1)
    assert res.box == (0, 0, 100, 100) and abs(res.degree - 0.25) <= 0.005


def test_options_and_filters(bank_path):
    bank = SegmentBank(bank_path)
    cls = bank.class_names[0]
    o = Objects(bank, classes=cls, split="train")
    assert set(o.bank.column("class_name")) == {cls}
    assert set(o.bank.column("split")) == {"train"}
    picked = set()
    for i in range(30):  # only segments of the filtered view are used
        layout = o.layout(np.random.default_rng(i), (0, 0, 100, 100))
        for seg in layout.shapes:
            assert isinstance(seg, Segment)
            picked.add(seg.rgba.tobytes())
    allowed = {o.bank[i].tobytes() for i in range(len(o.bank))}
    assert picked <= allowed
    for i in range(20):
        n = len(Objects(bank, count=(2, 4)).layout(np.random.default_rng(i), (0, 0, 90, 90)).shapes)
        assert 2 <= n <= 4
    layout = Objects(bank, flip=False).layout(np.random.default_rng(0), (0, 0, 90, 90))
    assert not any(s.flip for s in layout.shapes)
    with pytest.raises(ValueError, match="count"):
        Objects(bank, count=(0, 3))
    with pytest.raises(ValueError, match="size"):
        Objects(bank, size=(0.0, 1.0))
    with pytest.raises(TypeError, match="flip"):
        Objects(bank, flip="yes")
    with pytest.raises(ValueError, match="not in bank"):
        Objects(bank, classes="unicorn")
    for classes in (5, ["cat", 5]):
        with pytest.raises(TypeError, match="classes must be a class name or a sequence of"):
            Objects(bank, classes=classes)
    with pytest.raises(TypeError, match="bank"):
        Objects(42)
    with pytest.raises(ValueError, match="degree"):
        Objects(bank)(_image(0), degree=1.5)


def test_flip_mirrors_about_the_anchor(bank_path):
    bank = SegmentBank(bank_path)
    rgba = bank[0]
    r = bank.record(0)
    kw = dict(cx=50.5, cy=50.5, factor=1.0, anchor=(r.anchor_x, r.anchor_y), opaque=r.opaque)
    a, b = Segment(rgba, **kw), Segment(rgba, flip=True, **kw)
    ca, cb = np.zeros((100, 100), np.uint8), np.zeros((100, 100), np.uint8)
    a.draw(ca, 1.0)
    b.draw(cb, 1.0)
    assert ca.sum() == cb.sum() == r.opaque
    assert np.array_equal(ca[:, ::-1][:, :-1], cb[:, 1:])  # mirrored about x = 50.5


def test_segment_at_scale_one_is_the_stored_mask(bank_path):
    bank = SegmentBank(bank_path)
    for i in range(min(len(bank), 10)):
        r = bank.record(i)
        seg = Segment(bank[i], 40.0 + r.anchor_x + 0.5, 30.0 + r.anchor_y + 0.5, 1.0,
                      (r.anchor_x, r.anchor_y), r.opaque)  # fmt: skip
        canvas = np.zeros((200, 200), np.uint8)
        seg.draw(canvas, 1.0)
        expected = (bank[i][..., 3] >= 128).astype(np.uint8)
        assert np.array_equal(canvas[30 : 30 + r.height, 40 : 40 + r.width], expected)
        assert canvas.sum() == r.opaque


def test_mixture_pickle_and_policy(bank_path):
    o = Objects(bank_path)
    mix = occ.Mixture([occ.Circles(), o], weights=[1, 3])
    kinds = set()
    for i in range(20):
        res = mix(_image(i), (20, 20, 200, 180), degree=0.3, rng=i)
        assert abs(res.degree - 0.3) <= 0.005
        kinds.add(res.kind)
    assert kinds == {"circles", "objects"}
    back = pickle.loads(pickle.dumps(o))
    image = _image(9)
    assert np.array_equal(back(image, degree=0.2, rng=3).image, o(image, degree=0.2, rng=3).image)
    policy = occ.RandomOcclusion(o, degree=(0.1, 0.5), p=1.0)
    res = policy(image, (20, 20, 200, 180), rng=4)
    assert 0.095 <= res.degree <= 0.505 and res.kind == "objects"


def test_preview_with_bank(bank_path, tmp_path, capsys):
    out = tmp_path / "preview.png"
    code = main(["preview", "--bank", str(bank_path), "--out", str(out), "--degrees", "0.2",
                 "0.5", "--cell", "96", "--kinds", "circles", "objects", "mixture"])  # fmt: skip
    assert code == 0
    assert "3 kind(s) x 2 degree(s)" in capsys.readouterr().out
    grid = np.asarray(Image.open(out))
    assert grid.ndim == 3 and grid.shape[2] == 3 and grid.shape[0] > 3 * 96


def test_without_compiled_kernels_objects_warns_when_used_not_at_import(tmp_path):
    # A fresh interpreter in which the compiled kernels cannot be imported (as after an install
    # without a C compiler).
    import subprocess
    import sys
    import textwrap

    bank = tmp_path / "bank"
    write_bank(bank)
    code = textwrap.dedent(f"""
        import sys, warnings
        sys.modules["occluders.kinds._segment_kernels"] = None  # import of it raises ImportError
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import occluders as occ
        assert not caught, [str(w.message) for w in caught]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            occ.Objects({str(bank)!r})
            occ.Objects({str(bank)!r})  # once per process
        messages = [str(w.message) for w in caught]
        slower = "about {occ.kinds.objects.NUMPY_SLOWDOWN} times slower"
        assert len(messages) == 1 and slower in messages[0], messages
        assert caught[0].filename == "<string>"  # the user's line
        print("ok")
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
