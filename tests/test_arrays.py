"""Odd arrays and arguments: channel-first layouts, many channels, non-finite pixels, huge counts,
and degrees the controller cannot reach."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import occluders as occ
import occluders.kinds._segment_kernels_numpy as numpy_kernels
import occluders.kinds.objects as objects_module
from occluders.bank import BankWriter
from occluders.core.occlusion import check_image
from occluders.kinds.objects import Objects, _blend

GEOMETRIC = ("circles", "rectangle", "rectangles", "bars")
KINDS = (*GEOMETRIC, "objects")
TOP = {np.dtype(np.uint8): 255, np.dtype(np.uint16): 65535}


def _soft_disk(size: int = 40, radius: float = 12.0, margin: float = 4.0) -> np.ndarray:
    """A grey disk whose alpha falls from 255 to 0 over ``margin`` pixels, in a transparent
    square: its patches have a soft edge and an alpha-0 border."""
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    r = np.hypot(xx - size / 2, yy - size / 2)
    alpha = np.clip((radius + margin - r) / margin, 0.0, 1.0)
    rgba = np.zeros((size, size, 4), np.uint8)
    rgba[..., 0], rgba[..., 1], rgba[..., 2] = 200, 120, 40
    rgba[..., 3] = np.floor(alpha * 255 + 0.5).astype(np.uint8)
    return rgba


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("arrays") / "soft"
    with BankWriter(path, "test") as w:
        w.add(
            segment_id="d", image_id="d", object_index=0, class_name="disk",
            box=(0, 0, 40, 40), area=int((_soft_disk()[..., 3] >= 128).sum()), rgba=_soft_disk(),
        )  # fmt: skip
        w.commit()
    return path


@pytest.fixture(scope="module")
def make(bank_path):
    def make(kind: str, **kwargs) -> occ.Occluder:
        if kind == "objects":
            return Objects(bank_path, **kwargs)
        return occ.make_occluder(kind, **kwargs)

    return make


def _image(shape, dtype, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return rng.random(shape).astype(dtype)
    return rng.integers(0, TOP[dtype] + 1, shape).astype(dtype)


# ---------------------------------------------------------------------------------------------
# Channel-first arrays


@pytest.mark.parametrize(
    "shape", [(3, 96, 96), (3, 512, 512), (1, 64, 80), (4, 64, 64), (3, 20, 5)]
)
@pytest.mark.parametrize("kind", KINDS)
def test_channel_first_arrays_are_refused(make, kind, shape):
    image = np.zeros(shape, np.uint8)
    with pytest.raises(ValueError, match=r"channel-first .*np\.moveaxis\(image, 0, -1\)"):
        make(kind)(image, degree=0.3, rng=0)


def test_channel_first_is_refused_by_policies_and_the_check():
    image = np.zeros((3, 96, 96), np.float32)
    for call in (
        lambda: check_image(image),
        lambda: occ.Mixture(list(GEOMETRIC))(image, degree=0.3, rng=0),
        lambda: occ.RandomOcclusion("circles", p=1.0)(image, rng=0),
    ):
        with pytest.raises(ValueError, match=r"\(3, 96, 96\) looks channel-first"):
            call()


@pytest.mark.parametrize("shape", [(96, 96, 3), (3, 96, 4), (2, 96, 96), (5, 96, 96), (4, 4)])
def test_channel_last_arrays_near_the_rule_are_accepted(shape):
    image = np.zeros(shape, np.uint8)
    assert check_image(image) is image
    res = occ.Rectangle()(image, degree=0.5, rng=0)
    assert res.image.shape == shape and res.mask.shape == shape[:2]


# ---------------------------------------------------------------------------------------------
# Any number of channels


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("channels", [None, 1, 3, 4, 5, 129, 512])
@pytest.mark.parametrize("kind", KINDS)
def test_any_number_of_channels(make, kind, channels, dtype):
    h, w, box = 40, 48, (4, 4, 44, 36)
    shape = (h, w) if channels is None else (h, w, channels)
    image = _image(shape, dtype, seed=channels or 0)
    if channels is not None and channels > 5:  # channels beyond the fifth repeat the fourth
        image[..., 5:] = image[..., 3:4]
    before = image.copy()
    occluder = make(kind)
    res = occluder(image, box, degree=0.3, rng=3)
    assert res.image.shape == shape and res.image.dtype == image.dtype
    assert np.array_equal(image, before)
    # The mask does not depend on the pixels, the dtype or the channels.
    ref = occluder(np.zeros((h, w), np.uint8), box, degree=0.3, rng=3)
    assert np.array_equal(res.mask, ref.mask) and res.degree == ref.degree
    assert abs(res.degree - 0.3) <= 0.02
    if kind != "objects":
        assert np.array_equal(res.image[~res.mask], image[~res.mask])
        assert (res.image[res.mask] == 0).all()  # black
    elif channels is not None and channels > 5:
        five = occluder(np.ascontiguousarray(image[..., :5]), box, degree=0.3, rng=3).image
        assert np.array_equal(res.image[..., :5], five)
        assert (res.image[..., 5:] == res.image[..., 3:4]).all()


@pytest.mark.parametrize("channels", [129, 512])
@pytest.mark.parametrize("kind", GEOMETRIC)
def test_every_fill_with_many_channels(kind, channels):
    image = _image((24, 30, channels), np.uint16, seed=channels)
    mean = np.floor(image.reshape(-1, channels).mean(axis=0) + 0.5)
    per_channel = tuple(float(v) for v in range(channels))
    for fill in ("black", "white", "mean", "random", "noise", 1000, per_channel):
        res = occ.make_occluder(kind, fill=fill)(image, degree=0.4, rng=1)
        assert np.array_equal(res.image[~res.mask], image[~res.mask]), fill
        painted = res.image[res.mask].astype(np.float64)  # (pixels, channels)
        expected = {"black": 0.0, "white": 65535.0, "mean": mean, 1000: 1000.0}.get(
            fill if not isinstance(fill, tuple) else None, None
        )
        if isinstance(fill, tuple):
            expected = np.array(per_channel)
        if expected is not None:
            assert (painted == expected).all(), fill
        elif fill == "random":
            assert (painted == painted[0]).all()  # one colour per occlusion


# ---------------------------------------------------------------------------------------------
# Non-finite pixels


def _nonfinite(shape, dtype, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = rng.random(shape).astype(dtype)
    pick = rng.random(shape)
    image[pick < 0.1] = np.inf
    image[(pick >= 0.1) & (pick < 0.2)] = -np.inf
    image[(pick >= 0.2) & (pick < 0.3)] = np.nan
    return image


def _bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint32 if a.dtype == np.float32 else np.uint64)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("channels", [None, 1, 3, 4, 5])
@pytest.mark.parametrize("kind", [*KINDS, "objects-numpy-kernels"])
def test_nonfinite_pixels_outside_the_mask_are_kept(make, monkeypatch, kind, channels, dtype):
    if kind == "objects-numpy-kernels":  # as installed without a C compiler
        monkeypatch.setattr(objects_module, "_kernels", numpy_kernels)
        monkeypatch.setattr(objects_module, "_warned_numpy", True)  # its warning is tested apart
        kind = "objects"
    shape = (64, 72) if channels is None else (64, 72, channels)
    image = _nonfinite(shape, dtype, seed=channels or 0)
    before = image.copy()
    occluder = make(kind, count=(3, 5)) if kind != "rectangle" else make(kind)
    for seed, degree in enumerate((0.1, 0.3, 0.6)):
        res = occluder(image, (6, 6, 60, 58), degree=degree, rng=seed)
        assert np.array_equal(_bits(image), _bits(before))
        outside = ~res.mask if channels is None else np.repeat(~res.mask[..., None], channels, 2)
        kept = outside & ~np.isfinite(image)
        assert kept.any()
        assert np.array_equal(_bits(res.image[kept]), _bits(image[kept]))
        # and no pixel outside the mask turns non-finite, or finite, by the blend
        assert np.array_equal(np.isfinite(res.image[outside]), np.isfinite(image[outside]))
        if kind != "objects":
            assert np.array_equal(_bits(res.image[outside]), _bits(image[outside]))


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16])
def test_the_blend_keeps_nonfinite_pixels_it_does_not_cover(dtype):
    values = np.array([np.inf, -np.inf, np.nan, 0.25]) if dtype != np.uint16 else None
    region = np.empty((4, 4, 3), dtype)
    if values is None:
        region[...] = 1000
    else:
        region[...] = values[:, None, None]
    alpha = np.array([0, 60, 127, 255], np.uint8)[None, :].repeat(4, axis=0)
    colour = np.full((4, 4, 3), 102, np.uint8)
    out = region.copy()
    _blend(out, alpha, colour)
    top = TOP.get(np.dtype(dtype), 1.0)
    opaque = np.float64(top) * 102 / 255
    if values is None:
        assert (out[:, 0] == 1000).all() and (np.abs(out[:, 3] - opaque) <= 0.5).all()
        return
    # alpha 0: bit-identical; partial opacity: an infinity or a NaN stays what it was
    assert np.array_equal(_bits(out[:, 0]), _bits(region[:, 0]))
    for j in (1, 2):
        assert np.array_equal(_bits(out[:3, j]), _bits(region[:3, j]))
        a = alpha[0, j] / 255
        assert np.allclose(out[3, j], 0.25 + a * (102 / 255 - 0.25))
    # full opacity: the segment's colour, whatever was there
    assert np.allclose(out[:, 3], 102 / 255)


# ---------------------------------------------------------------------------------------------
# Counts


BOUNDS = [
    (occ.Circles, "count", 1000),
    (occ.Rectangles, "count", 1000),
    (occ.Bars, "count", 100),
    (Objects, "count", 100),
]


@pytest.mark.parametrize(("cls", "arg", "bound"), BOUNDS)
def test_counts_have_an_upper_bound(bank_path, cls, arg, bound):
    extra = (bank_path,) if cls is Objects else ()
    assert cls.MAX_COUNT == bound
    for value in (bound + 1, (1, bound + 1), 10**8, (2, 10**18)):
        with pytest.raises(ValueError, match=rf"{arg} must satisfy 1 <= lo <= hi <= {bound}"):
            cls(*extra, **{arg: value})
    occluder = cls(*extra, **{arg: bound})  # the bound itself works
    res = occluder(np.zeros((96, 96), np.uint8), degree=0.3, rng=0)
    assert res.mask.any()


def test_the_documented_bounds_are_the_enforced_ones():
    for cls, _, bound in BOUNDS:
        assert f"at most {bound}" in cls.__doc__, cls.__name__
    with pytest.raises(ValueError, match="count"):
        occ.make_occluder("circles", count=10**8)


# ---------------------------------------------------------------------------------------------
# Degrees the controller cannot reach


class _Speck(occ.Occluder):
    """One disk that can grow to a radius of at most 10 pixels (none is fine-tuned)."""

    name = "speck"

    def layout(self, rng, box):
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        return occ.Layout((occ.Disk(cx, cy, 1.0, subpixel=True),), 2.0, max_scale=10.0)


def test_degree_warning_is_a_user_warning():
    assert issubclass(occ.DegreeWarning, UserWarning)
    assert "DegreeWarning" in occ.__all__


@pytest.mark.parametrize("kind", KINDS)
def test_a_box_too_small_for_the_target_gets_its_closest_count_without_a_warning(make, kind):
    # 9 pixels: the nearest counts to 0.3 * 9 = 2.7 are 3 (0.333) and 2 (0.222). 3 is the best
    # the pixels allow: no warning, though 0.333 is 0.033 from the target.
    image = np.zeros((12, 12, 3), np.uint8)
    for degree, best in ((0.3, 3), (0.05, 0), (0.55, 5), (0.95, 9)):
        with warnings.catch_warnings():
            warnings.simplefilter("error", occ.DegreeWarning)
            res = make(kind)(image, (4, 4, 7, 7), degree=degree, rng=0)
        assert res.degree == best / 9
    # One pixel: 0 or all of it.
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        assert make(kind)(image, (4, 4, 5, 5), degree=0.3, rng=0).degree == 0.0
        assert make(kind)(image, (4, 4, 5, 5), degree=0.7, rng=0).degree == 1.0


def test_the_miss_rule():
    from occluders.core.control import misses

    assert not misses(3, 9, 0.3, 0.002)  # the closest count: the grid, not the controller
    assert misses(2, 9, 0.3, 0.002)  # 2/9 is farther than 3/9 and more than 0.02 away
    assert not misses(2, 9, 0.3, 0.1)  # within the tolerance the caller chose
    assert not misses(31, 100, 0.3, 0.002)  # within 0.02
    assert misses(35, 100, 0.3, 0.002)
    assert not misses(0, 0, 0.3, 0.002)  # an empty box has no degree to miss


def test_a_kind_that_cannot_cover_enough_warns_with_the_degree_it_reached():
    image = np.zeros((100, 100), np.uint8)
    with pytest.warns(occ.DegreeWarning, match=r"reached 0\.03\d+ .*target 0\.5000") as record:
        res = _Speck()(image, degree=0.5, rng=0)
    message = str(record[0].message)
    assert "5000 of its pixels, 0.5000, would have been closest" in message
    assert 'silence with warnings.filterwarnings("ignore", category=occluders.DegreeWarning)' in (
        message
    )
    assert res.degree == pytest.approx(math.pi * 10**2 / 10_000, abs=0.002)  # pixel centres
    assert record[0].filename == __file__
    # through a mixture and a policy, the warning still points at the caller
    for call in (
        lambda: occ.Mixture([_Speck()])(image, degree=0.5, rng=0),
        lambda: occ.RandomOcclusion(_Speck(), degree=0.5, p=1.0)(image, rng=0),
    ):
        with pytest.warns(occ.DegreeWarning) as record:
            call()
        assert record[0].filename == __file__


def test_no_warning_within_the_tolerance_the_caller_chose():
    image = np.zeros((100, 100), np.uint8)
    reached = _Speck()(image, degree=0.01, rng=0)  # within reach: no warning
    assert abs(reached.degree - 0.01) <= 0.002
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        # 0.0314 is reachable at most; 0.06 misses by 0.029, inside a tolerance of 0.05
        res = type("Loose", (_Speck,), {})(tolerance=0.05)(image, degree=0.06, rng=0)
        assert 0.02 < abs(res.degree - 0.06) <= 0.05
        for kind in GEOMETRIC:
            occ.make_occluder(kind)(np.zeros((96, 96), np.uint8), degree=0.3, rng=0)
    with pytest.warns(occ.DegreeWarning):
        _Speck()(image, degree=0.06, rng=0)


@pytest.mark.parametrize(("cls", "bound"), [(occ.Circles, 1000), (occ.Bars, 100)])
def test_many_shapes_on_small_boxes_are_topped_up_to_the_pixel(cls, bound):
    # Boxes of 6 to 48 pixels, where one shape's smallest step is many times the tolerance:
    # the controller's step 3 still lands on the target rounded to a pixel, without a warning.
    occluder = cls(count=bound)
    rng = np.random.default_rng(5)
    image = np.zeros((48, 48), np.uint8)
    for i in range(30):
        s = int(rng.integers(6, 48))
        degree = float(rng.uniform(0.02, 0.9))
        with warnings.catch_warnings():
            warnings.simplefilter("error", occ.DegreeWarning)
            res = occluder(image, (0, 0, s, s), degree=degree, rng=i)
        covered = np.count_nonzero(res.mask[:s, :s])
        allowed = max(occluder.tolerance * s * s, 0.5)  # the controller's stopping rule
        assert abs(covered - degree * s * s) <= allowed, (s, degree, res.degree)
        assert res.degree == covered / (s * s)
