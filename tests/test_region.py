"""The degree of a region: occlusion measured on a boolean mask of the person, per image."""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import pytest
import vocgen

import occluders as occ
from occluders.bank import split_bank
from occluders.core import control
from occluders.core.occlusion import degree_of_occlusion
from occluders.kinds.objects import Objects
from occluders.voc import VocRules, extract_voc

H, W = 240, 256
DRAWS = 200


class Triangle(occ.Shape):
    """A kind's own shape: an upright triangle growing around its centroid."""

    __slots__ = ("cx", "cy", "side")

    def __init__(self, cx, cy, side):
        self.cx, self.cy, self.side = cx, cy, side
        self.area = math.sqrt(3) / 4 * side * side

    def _points(self, scale):
        s = self.side * scale
        h = s * math.sqrt(3) / 2
        return [(self.cx - s / 2, self.cy + h / 3), (self.cx + s / 2, self.cy + h / 3),
                (self.cx, self.cy - 2 * h / 3)]  # fmt: skip

    def draw(self, canvas, scale, ox=0, oy=0):
        pts = np.array([(x - ox, y - oy) for x, y in self._points(scale)]) * 16
        cv2.fillConvexPoly(canvas, np.rint(pts).astype(np.int32), 1, cv2.LINE_8, 4)

    def bounds(self, scale):
        xs, ys = zip(*self._points(scale), strict=True)
        return (min(xs) - 1, min(ys) - 1, max(xs) + 1, max(ys) + 1)


class RegionTriangles(occ.Occluder):
    name = "test-region-triangles"

    def layout(self, rng, box):
        x0, y0, x1, y1 = box
        u = rng.random((3, 2))
        shapes = tuple(Triangle(x0 + a * (x1 - x0), y0 + b * (y1 - y0), 1.0) for a, b in u)
        return occ.Layout(shapes, exponent=2.0, max_scale=8 * (x1 - x0 + y1 - y0), fine=0)


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A bank of ellipses, stars, rectangles and rings, some cut straight by the image border."""
    root = tmp_path_factory.mktemp("regionvoc")
    vocgen.make_devkit(root, 40, seed=3, size=(240, 180), special=False)
    out = root / "bank"
    rules = VocRules(
        include_truncated=True, include_difficult=True, exclude_classes=(), min_area=300
    )
    extract_voc(root, out, rules, workers=1)
    split_bank(out, 0.3, seed=0)
    return out


def blob(rng: np.random.Generator) -> np.ndarray:
    """A random region of at least 4,096 pixels: an ellipse, or a union of 2-5 discs."""
    yy, xx = np.mgrid[:H, :W]
    while True:
        if rng.random() < 0.5:
            cx, cy = rng.uniform(60, W - 60), rng.uniform(60, H - 60)
            a, b, t = rng.uniform(30, 90), rng.uniform(30, 90), rng.uniform(0, math.pi)
            u = (xx + 0.5 - cx) * math.cos(t) + (yy + 0.5 - cy) * math.sin(t)
            v = -(xx + 0.5 - cx) * math.sin(t) + (yy + 0.5 - cy) * math.cos(t)
            region = (u / a) ** 2 + (v / b) ** 2 <= 1
        else:
            region = np.zeros((H, W), np.bool_)
            for _ in range(rng.integers(2, 6)):
                cx, cy, r = rng.uniform(40, W - 40), rng.uniform(40, H - 40), rng.uniform(20, 50)
                region |= (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= r * r
        if region.sum() >= 4096:
            return region


def _image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def _kinds(bank_path):
    return {
        "circles": occ.Circles(),
        "rectangle": occ.Rectangle(),
        "rectangles": occ.Rectangles(),
        "bars": occ.Bars(),
        "objects": Objects(bank_path),
        "custom": RegionTriangles(),
    }


KIND_NAMES = ("circles", "rectangle", "rectangles", "bars", "objects", "custom")


def _check_result(res, region, requested, tolerance):
    """The degree is the mask's mean over the region, exactly; the box's degree is reported."""
    pixels = int(region.sum())
    covered = int(np.count_nonzero(res.mask[region]))
    assert res.degree == covered / pixels
    assert res.degree == degree_of_occlusion(res.mask, res.box, region)
    assert res.box_degree == degree_of_occlusion(res.mask, res.box)
    assert res.region_pixels == pixels
    np.testing.assert_array_equal(res.region, region)
    assert res.requested == requested
    # Never more than 0.02 beyond what the region's pixel grid allows.
    assert not control.misses(covered, pixels, requested, tolerance)
    return abs(res.degree - requested)


@pytest.mark.parametrize("name", KIND_NAMES)
@pytest.mark.parametrize("with_box", [False, True])
def test_degree_contract_on_regions(bank_path, name, with_box):
    kind = _kinds(bank_path)[name]
    rng = np.random.default_rng(11)
    image = _image(0)
    misses = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for i in range(DRAWS):
            region = blob(rng)
            requested = float(rng.uniform(0.05, 0.7))
            ys, xs = np.nonzero(region)
            bbox = None
            if with_box:  # a box around the region, wider than it
                bbox = (int(xs.min()) - 7, int(ys.min()) - 5, int(xs.max()) + 9, int(ys.max()) + 3)
            res = kind(image, bbox, region=region, degree=requested, rng=i)
            expected_box = occ.clip_box(bbox, image.shape) if with_box else (
                int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1
            )  # fmt: skip
            assert res.box == expected_box
            misses.append(_check_result(res, region, requested, kind.tolerance))
    misses = np.array(misses)
    assert np.mean(misses <= 0.005) >= 0.99, np.sort(misses)[-5:]


@pytest.mark.parametrize("name", KIND_NAMES)
def test_region_of_the_whole_box_is_the_box_path(bank_path, name):
    kind = _kinds(bank_path)[name]
    image = _image(1)
    box = (30, 20, 210, 230)
    region = np.zeros((H, W), np.bool_)
    region[20:230, 30:210] = True
    for seed in range(25):
        requested = 0.05 + 0.03 * seed
        a = kind(image, box, degree=requested, rng=seed)
        for bbox in (box, None):
            b = kind(image, bbox, region=region, degree=requested, rng=seed)
            assert b.box == a.box
            assert b.degree == a.degree == b.box_degree
            np.testing.assert_array_equal(b.mask, a.mask)
            np.testing.assert_array_equal(b.image, a.image)


def test_only_the_region_counts():
    image = _image(2)
    yy, xx = np.mgrid[:H, :W]
    region = ((xx + 0.5 - 128) / 40) ** 2 + ((yy + 0.5 - 120) / 100) ** 2 <= 1
    outside_covered = 0
    for seed in range(20):
        res = occ.Circles()(image, region=region, degree=0.4, rng=seed)
        _check_result(res, region, 0.4, 0.002)
        outside = res.mask & ~region
        outside_covered += int(outside.sum())
        # Outside the region the image changes where the mask is, and only there.
        changed = np.any(res.image != image, axis=2)
        assert not np.any(changed & ~res.mask)
    # The circles extend past the region: their pixels there are drawn but not counted.
    assert outside_covered > 0


def test_region_pixels_outside_the_shapes_box_stay_unchanged():
    image = _image(3)
    region = np.zeros((H, W), np.bool_)
    region[50:150, 60:160] = True
    region[60:70, 70:80] = False  # a hole
    res = occ.Rectangles()(image, region=region, degree=0.3, rng=4)
    assert res.box == (60, 50, 160, 150)
    assert not res.mask[:50].any() and not res.mask[150:].any()  # rectangles stay in the box
    _check_result(res, region, 0.3, 0.002)


def test_policies_pass_the_region_through(bank_path):
    image = _image(4)
    rng = np.random.default_rng(5)
    mixture = occ.Mixture(["circles", "rectangle", "bars", Objects(bank_path)])
    policy = occ.RandomOcclusion(occ.Bars(), degree=(0.1, 0.6), p=1.0)
    mixed_policy = occ.RandomOcclusion(mixture, degree=(0.1, 0.6), p=1.0)
    kinds = set()
    for seed in range(60):
        region = blob(rng)
        requested = float(rng.uniform(0.1, 0.6))
        res = mixture(image, region=region, degree=requested, rng=seed)
        kinds.add(res.kind)
        assert _check_result(res, region, requested, 0.002) <= 0.005
        for p in (policy, mixed_policy):
            res = p(image, region=region, rng=seed)
            assert 0.1 <= res.requested <= 0.6
            assert _check_result(res, region, res.requested, 0.002) <= 0.005
    assert kinds == {"circles", "rectangle", "bars", "objects"}


def test_policy_without_occlusion_reports_the_region():
    image = _image(5)
    region = np.zeros((H, W), np.bool_)
    region[10:100, 20:90] = True
    res = occ.RandomOcclusion(occ.Circles(), degree=0.3, p=0.0)(image, region=region, rng=0)
    assert res.kind == "none" and res.degree == 0.0 and res.box == (20, 10, 90, 100)
    assert res.region is not None and res.region_pixels == 90 * 70
    np.testing.assert_array_equal(res.image, image)
    res = occ.Circles()(image, region=region, degree=0.0, rng=0)
    assert res.kind == "none" and res.degree == 0.0 and res.region_pixels == 90 * 70


def test_region_is_never_modified_and_accepts_0_1_integers():
    image = _image(6)
    yy, xx = np.mgrid[:H, :W]
    region = ((xx - 128) / 60) ** 2 + ((yy - 120) / 80) ** 2 <= 1
    as_u8 = region.astype(np.uint8)
    keep_bool, keep_u8 = region.copy(), as_u8.copy()
    a = occ.Bars()(image, region=region, degree=0.3, rng=3)
    b = occ.Bars()(image, region=as_u8, degree=0.3, rng=3)
    np.testing.assert_array_equal(region, keep_bool)
    np.testing.assert_array_equal(as_u8, keep_u8)
    assert region.flags.writeable and as_u8.flags.writeable
    assert a.degree == b.degree
    np.testing.assert_array_equal(a.mask, b.mask)
    assert b.region.dtype == np.bool_ and not b.region.flags.writeable


def _bad_regions():
    good = np.zeros((H, W), np.bool_)
    good[50:100, 50:100] = True
    two = good.astype(np.uint8) * 2
    return [
        ("shape", np.zeros((H, W + 1), np.bool_) | True, ValueError, "shape"),
        ("3-d", np.ones((H, W, 1), np.bool_), ValueError, "shape"),
        ("empty", np.zeros((H, W), np.bool_), ValueError, "at least one pixel"),
        ("float", good.astype(np.float32), TypeError, "dtype"),
        ("not 0/1", two, ValueError, "only 0 and 1"),
        ("list", good.tolist(), TypeError, "numpy array"),
    ]


@pytest.mark.parametrize(
    "label, region, error, words", _bad_regions(), ids=[r[0] for r in _bad_regions()]
)
def test_bad_regions_are_refused_naming_region(bank_path, label, region, error, words):
    image = _image(7)
    calls = [
        lambda: occ.Circles()(image, region=region, degree=0.3, rng=0),
        lambda: Objects(bank_path)(image, region=region, degree=0.3, rng=0),
        lambda: occ.Mixture(["circles"])(image, region=region, degree=0.3, rng=0),
        lambda: occ.RandomOcclusion(occ.Bars(), p=1.0)(image, region=region, rng=0),
        lambda: occ.Circles()(image, region=region, degree=0.0, rng=0),
        lambda: degree_of_occlusion(np.zeros((H, W), np.bool_), (0, 0, W, H), region),
    ]
    for call in calls:
        with pytest.raises(error, match="region") as info:
            call()
        assert words in str(info.value)


def test_region_outside_the_box_is_refused():
    image = _image(8)
    region = np.zeros((H, W), np.bool_)
    region[50:100, 50:100] = True
    with pytest.raises(ValueError, match="region has 50 of its 2500 pixels outside the box"):
        occ.Circles()(image, (50, 50, 99, 100), region=region, degree=0.3, rng=0)
    with pytest.raises(ValueError, match="region has 2500 of its 2500 pixels outside"):
        occ.RandomOcclusion(occ.Circles(), p=1.0)(image, (150, 150, 200, 200), region=region)
    # Inside the box (the box may be larger, and is clipped first) is accepted.
    res = occ.Circles()(image, (40, 40, 400, 110), region=region, degree=0.3, rng=0)
    assert res.box == (40, 40, W, 110)


def test_occlusion_stays_backwards_compatible():
    mask = np.zeros((4, 4), np.bool_)
    res = occ.Occlusion(np.zeros((4, 4)), mask, 0.25, (0, 0, 4, 4), 0.3, "x")
    assert res.box_degree == 0.25 and res.region is None and res.region_pixels == 16
    assert "region" not in repr(res)
    region = np.zeros((4, 4), np.bool_)
    region[:2] = True
    res = occ.Occlusion(
        np.zeros((4, 4)), mask, 0.5, (0, 0, 4, 4), 0.3, "x", box_degree=0.25, region=region
    )
    assert res.box_degree == 0.25 and res.region_pixels == 8
    assert "region=<8 pixels>" in repr(res)


def test_degree_of_occlusion_of_a_region():
    mask = np.zeros((6, 8), np.bool_)
    mask[1:3, 2:6] = True  # 8 pixels
    region = np.zeros((6, 8), np.uint8)
    region[2:5, 1:5] = 1  # 12 pixels, 3 of them occluded
    assert degree_of_occlusion(mask, (0, 0, 8, 6), region) == 3 / 12
    assert degree_of_occlusion(mask, (1, 2, 5, 5), region) == 3 / 12
    assert degree_of_occlusion(mask, (0, 0, 8, 6)) == 8 / 48
    with pytest.raises(ValueError, match="region has 3 of its 12 pixels outside the box"):
        degree_of_occlusion(mask, (2, 2, 5, 5), region)


class SmallTriangles(RegionTriangles):
    """Triangles that cannot grow to cover much: their max_scale is small."""

    name = "test-region-small-triangles"

    def layout(self, rng, box):
        full = super().layout(rng, box)
        return occ.Layout(full.shapes, exponent=2.0, max_scale=10.0, fine=0)


def test_a_miss_warns_with_the_regions_pixel_count():
    region = np.zeros((H, W), np.bool_)
    region[20:220, 30:230] = True
    with pytest.warns(occ.DegreeWarning, match=r"in the region of 40000 pixels \(box \(30, 20"):
        res = SmallTriangles()(_image(9), region=region, degree=0.6, rng=0)
    assert res.degree < 0.5 and res.degree == res.mask[region].mean()
    # Where the pixel grid allows no closer count, nothing warns, as for a box.
    tiny = np.zeros((H, W), np.bool_)
    tiny[5:8, 5:8] = True
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        res = occ.Rectangle()(_image(9), region=tiny, degree=0.3, rng=0)
    assert res.degree == 3 / 9


def test_any_memory_layout_and_integer_dtype_gives_the_same_result():
    yy, xx = np.mgrid[:H, :W]
    region = ((xx - 128) / 50) ** 2 + ((yy - 120) / 70) ** 2 <= 1
    image = _image(10)
    a = occ.Circles()(image, region=region, degree=0.3, rng=0)
    strided = np.zeros((H, 2 * W), np.bool_)[:, ::2]
    strided[...] = region
    for other in (np.asfortranarray(region), strided, region.astype(np.int64),
                  np.asfortranarray(region.astype(np.uint8))):  # fmt: skip
        b = occ.Circles()(image, region=other, degree=0.3, rng=0)
        assert b.degree == a.degree
        np.testing.assert_array_equal(b.mask, a.mask)


def test_the_top_up_adds_pixels_of_the_region_only():
    yy, xx = np.mgrid[:H, :W]
    region = ((xx + 0.5 - 128) / 60) ** 2 + ((yy + 0.5 - 120) / 90) ** 2 <= 1
    window = region.view(np.uint8)
    box = occ.clip_box((68, 30, 188, 210), region.shape)
    pixels = int(region.sum())
    topped = 0
    for seed in range(40):
        kind = occ.Bars(count=1)
        layout = kind.layout(np.random.default_rng(seed), box)
        mask = np.zeros((H, W), np.uint8)
        requested = 0.05 + 0.015 * seed
        # Tolerance 0: only the top-up reaches the target to the pixel.
        solution = control.solve(layout, box, requested, 0.0, mask, region=region)
        assert solution.covered == int(np.count_nonzero(mask[region]))
        assert solution.covered == math.floor(requested * pixels + 0.5)
        drawn = np.zeros((H, W), np.uint8)
        layout.shapes[0].draw(drawn, solution.fine_scale)
        extra = (mask != 0) & (drawn == 0)
        topped += bool(extra.any())
        assert not np.any(extra & (window == 0))  # the top-up's pixels are the region's
    assert topped >= 10


def test_a_rectangle_on_a_region_rounds_its_sides():
    # Sides chosen for their product make a box's count exact; on a region that is not the
    # whole box they would make the count jump back and forth, so the sides are rounded.
    yy, xx = np.mgrid[:H, :W]
    region = ((xx + 0.5 - 128) / 60) ** 2 + ((yy + 0.5 - 120) / 90) ** 2 <= 1
    box = occ.clip_box((68, 30, 188, 210), region.shape)
    full = np.zeros((H, W), np.bool_)
    full[30:210, 68:188] = True
    for region_, exact in ((None, True), (full, True), (region, False)):
        layout = occ.Rectangle().layout(np.random.default_rng(3), box)
        control.solve(layout, box, 0.3, 0.002, np.zeros((H, W), np.uint8), region=region_)
        assert layout.shapes[0].exact is exact
    rect = occ.Rectangle().layout(np.random.default_rng(3), box).shapes[0]
    rect.count_on_region()
    for scale in (10.0, 40.0, 77.7):
        x0, y0, x1, y1 = rect.bounds(scale)
        assert (x1 - x0, y1 - y0) == (
            math.floor(rect.width * scale + 0.5),
            math.floor(rect.height * scale + 0.5),
        )
