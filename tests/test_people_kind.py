"""occ.People: people pasted over the target to the degree, and where each pasted person went."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import peoplegen as pg

import occluders as occ
from occluders.bank import SegmentBank
from occluders.core.skeletons import COCO

TOL = 0.005


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    return SegmentBank(pg.write_people_bank(tmp_path_factory.mktemp("people") / "bank"))


@pytest.fixture(scope="module")
def people(bank):
    return occ.People(bank)


def _image(h=200, w=200, value=30):
    return np.full((h, w, 3), value, np.uint8)


def _far_from(people, shape):
    """Pixels no person of ``people`` touches, even with its soft edge (alpha below 0.5).

    The interpolated edge of a stored pixel spans ``scale`` image pixels.
    """
    near = np.zeros(shape, np.uint8)
    for p in people:
        r = int(np.ceil(p.scale)) + 1
        near |= cv2.dilate(p.mask.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    return near == 0


def test_the_degree_is_met_for_boxes_and_regions(people):
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(300):
        H, W = rng.integers(96, 260, 2)
        w, h = rng.integers(64, min(W, 200) + 1), rng.integers(64, min(H, 200) + 1)
        x0, y0 = rng.integers(0, W - w + 1), rng.integers(0, H - h + 1)
        box = (int(x0), int(y0), int(x0 + w), int(y0 + h))
        degree = float(rng.uniform(0.05, 0.7))
        res = people(_image(H, W), bbox=box, degree=degree, rng=rng)
        assert res.degree == occ.degree_of_occlusion(res.mask, res.box)
        errors.append(abs(res.degree - degree))
    errors = np.array(errors)
    assert (errors <= TOL).mean() >= 0.99 and errors.max() <= 0.02
    yy, xx = np.mgrid[:200, :200]
    person = ((xx - 100) / 40) ** 2 + ((yy - 100) / 80) ** 2 <= 1
    for seed in range(20):
        res = people(_image(), region=person, degree=0.3, rng=seed)
        assert abs(res.degree - 0.3) <= TOL and res.degree == res.mask[person].mean()


def _check_keypoints_on_pixels(res, bank):
    """Every visible pasted keypoint is on its person's pixels, showing the keypoint's colour."""
    shown = 0
    for i, p in enumerate(res.pasted):
        rgba, stored = bank[p.segment], bank.keypoints(p.segment)
        rows = COCO.flip_index if p.flipped else np.arange(17)
        clear = _far_from(res.pasted[i + 1 :], res.mask.shape)
        for r, (x, y, v) in enumerate(p.keypoints):
            if v != 2:
                continue
            col, row = int(np.floor(x)), int(np.floor(y))
            assert p.mask[row, col], "a visible keypoint is on its person's pixels"
            assert res.mask[row, col]
            # Where the paste is opaque (a stored scale of 0.5 or more keeps the keypoint's
            # colour disk wider than the interpolation, and no later person's edge is near),
            # the pasted pixel shows the keypoint's colour: the flip's row swap included.
            if p.scale >= 0.5 and clear[row, col]:
                want = pg.stored_colour(rgba, *stored[rows[r], :2])
                assert want == pg.keypoint_colour(rows[r])
                assert tuple(int(c) for c in res.image[row, col]) == want, (i, r, p)
                shown += 1
    return shown


def test_pasted_keypoints_land_on_the_pasted_pixels(people, bank):
    shown = flipped = 0
    for seed in range(150):
        box = (40, 40, 160, 160) if seed % 2 else (60, 20, 140, 180)
        res = people(_image(), bbox=box, degree=0.05 + 0.6 * (seed % 7) / 6, rng=seed)
        shown += _check_keypoints_on_pixels(res, bank)
        flipped += sum(p.flipped for p in res.pasted)
    assert shown > 1000 and flipped > 30


def test_keypoints_follow_a_tilted_fit(bank):
    # Box-like edges make the controller tilt the fine segment now and then; the keypoints
    # follow it through the same warp.
    people = occ.People(bank, count=1, tolerance=0.0)
    tilted = 0
    for seed in range(120):
        res = people(_image(), bbox=(50, 50, 114, 114), degree=0.05 + 0.01 * (seed % 5), rng=seed)
        _check_keypoints_on_pixels(res, bank)
        tilted += sum(p.angle != 0 for p in res.pasted)
    assert tilted >= 3


def test_the_people_make_up_the_mask_and_their_boxes_hold_them(people):
    for seed in range(40):
        res = people(_image(), bbox=(30, 30, 170, 170), degree=0.4, rng=seed)
        assert isinstance(res, occ.PeopleOcclusion) and isinstance(res, occ.Occlusion)
        assert 1 <= len(res.pasted) <= 2 and res.kind == "people" and res.skeleton == COCO
        union = np.zeros_like(res.mask)
        for depth, p in enumerate(res.pasted, start=1):
            assert p.depth == depth and p.mask.dtype == np.bool_ and p.mask.shape == (200, 200)
            union |= p.mask
            if p.box is None:
                assert not p.mask.any()
                continue
            x0, y0, x1, y1 = p.box
            inside = np.zeros_like(p.mask)
            inside[y0:y1, x0:x1] = True
            assert p.mask[inside].any() and not p.mask[~inside].any()
            # Tight: each side of the box touches the mask.
            assert p.mask[y0].any() and p.mask[y1 - 1].any()
            assert p.mask[:, x0].any() and p.mask[:, x1 - 1].any()
        np.testing.assert_array_equal(union, res.mask)
        visible = [res.visible_mask(i) for i in range(len(res.pasted))]
        np.testing.assert_array_equal(np.logical_or.reduce(visible), res.mask)
        for i in range(len(visible)):
            for j in range(i + 1, len(visible)):
                assert not (visible[i] & visible[j]).any()  # one person shows per pixel
        assert res.keypoints.shape == (len(res.pasted), 17, 3)
        # The unchanged pixels are those no person touches.
        untouched = _far_from(res.pasted, (200, 200))
        assert (res.image[untouched] == 30).all() and not res.mask[untouched].any()


def test_a_flip_swaps_the_left_and_right_keypoints(people):
    # The figures' left side is on the image's right: a mirrored figure still has its left
    # keypoints there, because the rows swap (the colour check above pins which row is which).
    seen = {False: 0, True: 0}
    for seed in range(60):
        res = people(_image(), bbox=(40, 40, 160, 160), degree=0.3, rng=seed)
        for p in res.pasted:
            kp = p.keypoints
            for left, right in ((5, 6), (11, 12), (15, 16)):  # shoulders, hips, ankles
                assert kp[left, 0] > kp[right, 0]
            seen[p.flipped] += 1
    assert min(seen.values()) > 10
    no_flip = occ.People(people.bank, flip=False)
    for seed in range(20):
        res = no_flip(_image(), bbox=(40, 40, 160, 160), degree=0.3, rng=seed)
        assert not any(p.flipped for p in res.pasted)


def test_visibility_outside_the_image_under_later_people_and_unlabelled(people, bank):
    outside = under = unlabelled = 0
    for seed in range(200):
        # A box at the image's corner: people stick out of the image.
        res = people(_image(120, 120), bbox=(0, 0, 64, 64), degree=0.5, rng=seed)
        h, w = res.mask.shape
        for i, p in enumerate(res.pasted):
            stored = bank.keypoints(p.segment)
            rows = COCO.flip_index if p.flipped else np.arange(17)
            x, y, v = p.keypoints.T
            src_v = stored[rows, 2]
            out = ~((x >= 0) & (x < w) & (y >= 0) & (y < h))
            labelled = src_v > 0
            assert (v[out] == 0).all() and np.isfinite(p.keypoints[out & labelled, :2]).all()
            outside += int((out & labelled).sum())
            assert (v[~labelled] == 0).all() and np.isnan(p.keypoints[~labelled, :2]).all()
            unlabelled += int((~labelled).sum())
            assert (v <= src_v).all()  # never more visible than in the source
            later = np.zeros((h, w), np.bool_)
            for q in res.pasted[i + 1 :]:
                later |= q.mask
            for r in np.flatnonzero(labelled & ~out):
                col, row = int(np.floor(x[r])), int(np.floor(y[r]))
                hidden = later[row, col] or not p.mask[row, col]
                assert v[r] == (1 if hidden or src_v[r] == 1 else 2)
                under += bool(later[row, col])
    assert outside > 20 and under > 20 and unlabelled > 0


def test_the_target_keypoints_under_a_pasted_person_are_flagged(people):
    target = np.array([[x, y, 2] for x in range(45, 160, 10) for y in range(45, 160, 10)], float)
    flagged = 0
    for seed in range(10):
        res = people(_image(), bbox=(40, 40, 160, 160), degree=0.4, rng=seed)
        flags = res.occluded(target)
        cols, rows = np.floor(target[:, 0]).astype(int), np.floor(target[:, 1]).astype(int)
        np.testing.assert_array_equal(flags, res.mask[rows, cols])
        union = np.logical_or.reduce([p.mask for p in res.pasted])
        np.testing.assert_array_equal(flags, union[rows, cols])
        flagged += int(flags.sum())
    assert flagged > 100


def test_a_seeded_generator_gives_the_same_people(people):
    def run(rng):
        return people(_image(), bbox=(40, 40, 160, 160), degree=0.35, rng=rng)

    a, b = run(np.random.default_rng(7)), run(np.random.default_rng(7))
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert len(a.pasted) == len(b.pasted)
    for p, q in zip(a.pasted, b.pasted, strict=True):
        np.testing.assert_array_equal(p.keypoints, q.keypoints)
        assert (p.box, p.flipped, p.scale, p.segment) == (q.box, q.flipped, q.scale, q.segment)
    c = run(7)
    np.testing.assert_array_equal(a.image, c.image)
    rng = np.random.default_rng(7)
    first, second = run(rng), run(rng)  # the generator advances
    assert not np.array_equal(first.mask, second.mask)


def test_inputs_are_never_mutated_and_outputs_are_read_only(people, bank):
    image = np.random.default_rng(0).integers(0, 256, (200, 200, 3), dtype=np.uint8)
    region = np.zeros((200, 200), np.bool_)
    region[40:160, 60:140] = True
    before = (image.copy(), region.copy(), bank.keypoints_at(np.arange(len(bank))))
    res = people(image, bbox=(40, 40, 160, 160), region=region, degree=0.3, rng=0)
    np.testing.assert_array_equal(image, before[0])
    np.testing.assert_array_equal(region, before[1])
    np.testing.assert_array_equal(bank.keypoints_at(np.arange(len(bank))), before[2])
    p = res.pasted[0]
    for array in (p.keypoints, p.mask):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1
    again = people(image, bbox=(40, 40, 160, 160), region=region, degree=0.3, rng=0)
    np.testing.assert_array_equal(again.pasted[0].keypoints, p.keypoints)


def test_other_images_dtypes_and_channels(people):
    for image in (
        np.full((160, 160), 0.2, np.float32),
        np.full((160, 160, 4), 1000, np.uint16),
        np.full((160, 160, 1), 7, np.uint8),
    ):
        res = people(image, bbox=(20, 20, 140, 140), degree=0.3, rng=1)
        assert res.image.dtype == image.dtype and res.image.shape == image.shape
        assert abs(res.degree - 0.3) <= TOL
        untouched = _far_from(res.pasted, (160, 160))
        np.testing.assert_array_equal(res.image[untouched], image[untouched])


def test_degree_zero_pastes_nobody(people):
    res = people(_image(), bbox=(40, 40, 160, 160), degree=0.0, rng=0)
    assert isinstance(res, occ.PeopleOcclusion) and res.pasted == () and not res.mask.any()
    assert res.keypoints.shape == (0, 17, 3)
    region = np.zeros((200, 200), np.bool_)
    region[50:60, 50:60] = True
    res = people(_image(), region=region, degree=0.0, rng=0)
    assert res.pasted == () and res.region is not None


def test_the_result_prints_pickles_and_keeps_the_occlusion_fields(people):
    res = people(_image(), bbox=(40, 40, 160, 160), degree=0.3, rng=3)
    text = repr(res)
    assert text.startswith("PeopleOcclusion(kind='people', degree=0.") and text.endswith(
        f"pasted=<{len(res.pasted)} people>)"
    )
    assert repr(res.pasted[0]).startswith("PastedPerson(depth=1, box=")
    plain = occ.Occlusion(res.image, res.mask, res.degree, res.box, res.requested, res.kind)
    assert repr(plain).startswith("Occlusion(kind='people'")
    assert text[len("PeopleOcclusion(") :].startswith(repr(plain)[len("Occlusion(") : -1])
    back = pickle.loads(pickle.dumps(res))
    assert isinstance(back, occ.PeopleOcclusion) and back.skeleton == COCO
    np.testing.assert_array_equal(back.image, res.image)
    np.testing.assert_array_equal(back.pasted[-1].keypoints, res.pasted[-1].keypoints)
    assert (back.degree, back.box, back.requested) == (res.degree, res.box, res.requested)
    with pytest.raises(AttributeError):
        res.pasted = ()


def test_people_join_policies_and_build_by_name(people, bank):
    res = occ.Mixture([people])(_image(), bbox=(40, 40, 160, 160), degree=0.3, rng=0)
    assert isinstance(res, occ.PeopleOcclusion) and res.pasted
    res = occ.RandomOcclusion(people, degree=0.3, p=1.0)(_image(), bbox=(40, 40, 160, 160), rng=0)
    assert isinstance(res, occ.PeopleOcclusion)
    made = occ.make_occluder("people", bank=bank.path, count=3)
    assert isinstance(made, occ.People) and made.count == (3, 3)
    built = occ.build_occluder("people", kind_params={"people": {"bank": str(bank.path)}})
    assert isinstance(built, occ.People)
    with pytest.raises(ValueError, match="needs a people bank"):
        occ.build_occluder("people")
    assert "people" in occ.kind_names()
    assert repr(people).startswith("People(bank=") and "classes" not in repr(people)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"count": 0}, ValueError, "count"),
        ({"count": (1, 101)}, ValueError, "count"),
        ({"count": "2"}, TypeError, "count"),
        ({"size": (0, 1)}, ValueError, "size"),
        ({"flip": "yes"}, TypeError, "flip"),
        ({"bgr": 1}, TypeError, "bgr"),
        ({"split": "val"}, ValueError, "split"),
        ({"tolerance": 0.5}, ValueError, "tolerance"),
    ],
)
def test_bad_arguments_are_refused_naming_them(bank, kwargs, error, match):
    with pytest.raises(error, match=match):
        occ.People(bank, **kwargs)


def test_bad_banks_and_calls_are_refused_naming_them(people, tmp_path):
    with pytest.raises(TypeError, match="bank"):
        occ.People(3)
    with pytest.raises(ValueError, match="no train/test split"):
        occ.People(people.bank.path, split="train")
    with pytest.raises(ValueError, match="degree"):
        people(_image(), degree=1.5)
    with pytest.raises(ValueError, match="region"):
        people(_image(), region=np.ones((10, 10), bool), degree=0.3)
    with pytest.raises(ValueError, match="bbox"):
        people(_image(), bbox=(10, 10, 5, 20), degree=0.3)
    with pytest.raises(TypeError, match="rng"):
        people(_image(), degree=0.3, rng="seed")
