"""Property tests of every geometric kind and the mixture: shapes, dtypes, pixels, degree, seeds."""

from __future__ import annotations

import math
import random
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import occluders as occ

KINDS = {
    "circles": occ.Circles,
    "rectangle": occ.Rectangle,
    "rectangles": occ.Rectangles,
    "bars": occ.Bars,
    "mixture": lambda: occ.Mixture(["circles", "rectangle", "rectangles", "bars"]),
}
DTYPES = [np.uint8, np.uint16, np.float32, np.float64]


def random_image(rng: np.random.Generator, h: int, w: int, channels: int | None, dtype):
    """An image with no pixel equal to 0, so that a black fill is always a visible change."""
    shape = (h, w) if channels is None else (h, w, channels)
    if np.dtype(dtype).kind == "u":
        top = np.iinfo(dtype).max
        return rng.integers(1, top, shape, endpoint=True).astype(dtype)
    return (rng.random(shape) * 0.99 + 0.01).astype(dtype)


@st.composite
def cases(draw):
    h = draw(st.integers(1, 160))
    w = draw(st.integers(1, 160))
    channels = draw(st.sampled_from([None, 1, 2, 3, 4, 5]))
    dtype = draw(st.sampled_from(DTYPES))
    # Boxes may stick out of the image on any side but must overlap it.
    x0 = draw(st.integers(-40, w - 1))
    y0 = draw(st.integers(-40, h - 1))
    x1 = draw(st.integers(max(x0, 0) + 1, w + 40))
    y1 = draw(st.integers(max(y0, 0) + 1, h + 40))
    degree = draw(st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0)))
    kind = draw(st.sampled_from(sorted(KINDS)))
    seed = draw(st.integers(0, 2**32 - 1))
    return h, w, channels, dtype, (x0, y0, x1, y1), degree, kind, seed


@settings(max_examples=400)
@given(cases())
def test_properties(case):
    h, w, channels, dtype, bbox, degree, kind, seed = case
    image = random_image(np.random.default_rng(seed), h, w, channels, dtype)
    before = image.copy()
    if channels is not None and channels > 4 and h in (1, 3, 4):  # looks channel-first
        with pytest.raises(ValueError, match="looks channel-first"):
            KINDS[kind]()(image, bbox, degree=degree, rng=seed)
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = KINDS[kind]()(image, bbox, degree=degree, rng=seed)
    # A miss beyond 0.02 (the default tolerance is smaller) warns, and only a miss the pixels
    # did not force: a count farther from the target than the closest one.
    warned = [w for w in caught if issubclass(w.category, occ.DegreeWarning)]
    box = occ.clip_box(bbox, image.shape)
    area = (box[2] - box[0]) * (box[3] - box[1])
    closest = abs(math.floor(degree * area + 0.5) / area - degree) if area else 0.0
    forced = abs(abs(res.degree - degree) - closest) <= 1e-9
    assert len(warned) == (abs(res.degree - degree) > 0.02 and not forced)

    np.testing.assert_array_equal(image, before)  # input never mutated
    assert res.image.shape == image.shape and res.image.dtype == image.dtype
    assert res.image is not image and not np.shares_memory(res.image, image)
    assert res.image.flags.c_contiguous
    assert res.mask.shape == (h, w) and res.mask.dtype == np.bool_

    box = occ.clip_box(bbox, image.shape)
    assert res.box == box
    assert res.requested == degree
    x0, y0, x1, y1 = box
    assert res.degree == res.mask[y0:y1, x0:x1].mean()
    assert 0.0 <= res.degree <= 1.0

    # Hard edges: unmasked pixels are bit-identical, masked pixels are black.
    np.testing.assert_array_equal(res.image[~res.mask], image[~res.mask])
    assert (res.image[res.mask] == 0).all()
    if degree == 0.0:
        assert not res.mask.any() and res.kind == "none"
    else:
        assert res.kind in {"circles", "rectangle", "rectangles", "bars"}
        # The hard bound of the contract (boxes of 64x64 or more); the statistical 0.005 bound
        # is checked over many draws in test_contract.py. Every kind can cover a whole box.
        if (x1 - x0) >= 64 and (y1 - y0) >= 64:
            assert abs(res.degree - degree) <= 0.02


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_same_seed_same_output_and_rng_advances(kind, photo):
    occluder = KINDS[kind]()
    a = occluder(photo, (30, 20, 200, 240), degree=0.4, rng=11)
    b = occluder(photo, (30, 20, 200, 240), degree=0.4, rng=np.random.default_rng(11))
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.degree == b.degree
    g = np.random.default_rng(5)
    first = occluder(photo, (30, 20, 200, 240), degree=0.4, rng=g)
    second = occluder(photo, (30, 20, 200, 240), degree=0.4, rng=g)
    assert not np.array_equal(first.mask, second.mask)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_global_random_state_untouched_and_irrelevant(kind, photo):
    occluder = KINDS[kind]()
    np_state, py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    a = occluder(photo, None, degree=0.3, rng=3)
    assert random.getstate() == py_state
    after = np.random.get_state()  # noqa: NPY002
    assert all(np.array_equal(x, y) for x, y in zip(np_state[1:3], after[1:3], strict=True))
    np.random.seed(999)  # noqa: NPY002 (the point: it must not matter)
    random.seed(999)
    b = occluder(photo, None, degree=0.3, rng=3)
    np.testing.assert_array_equal(a.mask, b.mask)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_whole_box_reachable(kind, photo):
    for seed in range(20):
        res = KINDS[kind]()(photo, (40, 30, 220, 250), degree=1.0, rng=seed)
        assert res.degree >= 0.998


def test_noncontiguous_and_readonly_inputs(photo):
    view = photo[::2, ::-1]
    view.flags.writeable = False
    res = occ.Circles()(view, degree=0.3, rng=0)
    assert res.image.shape == view.shape
    np.testing.assert_array_equal(res.image[~res.mask], view[~res.mask])


def test_grayscale_kinds_keep_shape():
    img = np.full((50, 60), 9, np.uint8)
    res = occ.Bars()(img, degree=0.5, rng=0)
    assert res.image.shape == (50, 60)
    img1 = img[..., None]
    res1 = occ.Bars()(img1, degree=0.5, rng=0)
    assert res1.image.shape == (50, 60, 1)
    np.testing.assert_array_equal(res1.mask, res.mask)


def test_kind_names_and_repr():
    assert {"circles", "rectangle", "rectangles", "bars"} <= set(occ.kind_names())
    c = occ.make_occluder("circles", count=(2, 3), fill="noise")
    assert isinstance(c, occ.Circles) and c.count == (2, 3)
    assert repr(c) == "Circles(count=(2, 3), size=(0.3, 1.0), fill='noise', tolerance=0.002)"
    with pytest.raises(ValueError, match="unknown occluder kind 'squares'"):
        occ.make_occluder("squares")


class TestConstructorErrors:
    @pytest.mark.parametrize(
        ("factory", "match"),
        [
            (lambda: occ.Circles(count=0), "count must satisfy 1 <= lo <= hi"),
            (lambda: occ.Circles(count=(3, 2)), "count must satisfy"),
            (lambda: occ.Circles(count=(1.5, 2)), "count must be an int"),
            (lambda: occ.Circles(size=(0, 1)), "size must satisfy 0 < lo <= hi"),
            (lambda: occ.Circles(size="big"), "size must be a number or a pair"),
            (lambda: occ.Rectangle(aspect=(2, 1)), "aspect must satisfy"),
            (lambda: occ.Rectangles(aspect=(0.3, float("inf"))), "aspect must satisfy"),
            (lambda: occ.Bars(thickness=(-1, 1)), "thickness must satisfy"),
            (lambda: occ.Bars(count=(1, 2, 3)), "count must be an int or a pair"),
            (lambda: occ.Circles(tolerance=0.5), r"tolerance must be in \[0, 0.1\]"),
            (lambda: occ.Circles(tolerance="0"), "tolerance must be a number"),
            (lambda: occ.Circles(fill="pink"), "fill must be one of"),
            (lambda: occ.Circles(fill=[]), "fill must not be an empty"),
            (lambda: occ.Circles(fill=(1, float("nan"))), "fill values must be finite"),
            (lambda: occ.Circles(fill=object()), "fill must be a name"),
        ],
    )
    def test_errors(self, factory, match):
        with pytest.raises((TypeError, ValueError), match=match):
            factory()


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"degree": 1.5}, ValueError, "degree must be in"),
        ({"degree": float("nan")}, ValueError, "degree must be in"),
        ({"degree": "0.3"}, TypeError, "degree must be a number"),
        ({"degree": 0.3, "rng": "seed"}, TypeError, "rng must be"),
        ({"degree": 0.3, "bbox": (0, 0, 0, 10)}, ValueError, "bbox .* is empty"),
        ({"degree": 0.3, "bbox": (300, 0, 400, 10)}, ValueError, "does not overlap"),
        ({"degree": 0.3, "bbox": (0, 0, float("nan"), 10)}, ValueError, "finite"),
    ],
)
def test_call_errors(kind, kwargs, error, match, photo):
    kwargs = dict(kwargs)
    bbox = kwargs.pop("bbox", None)
    with pytest.raises(error, match=match):
        KINDS[kind]()(photo, bbox, **kwargs)


def test_call_rejects_bad_images():
    with pytest.raises(TypeError, match="image dtype"):
        occ.Circles()(np.zeros((8, 8), np.int64), degree=0.3)
    with pytest.raises(ValueError, match="image must have shape"):
        occ.Circles()(np.zeros((8, 8, 3, 2), np.uint8), degree=0.3)
    with pytest.raises(TypeError, match=r"numpy\.ndarray"):
        occ.Circles()("image.png", degree=0.3)
