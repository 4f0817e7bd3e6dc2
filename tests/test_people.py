"""Several people per image: which boxes, each occluded to its degree (albumentations too)."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import albumentations as A
import numpy as np
import pytest

from occluders.adapters import PersonStep, choose_people, occlude_people
from occluders.albumentations import OCCLUSION_MASK_KEY, Occlude
from occluders.core.occlusion import degree_of_occlusion
from occluders.kinds.geometric import Circles

IMAGE = np.random.default_rng(0).integers(1, 256, (120, 160, 3), dtype=np.uint8)
LEFT, RIGHT = (8, 10, 72, 110), (88, 10, 152, 110)  # pixel boxes, x1/y1 exclusive, disjoint
TOL = 0.005


def _pipeline(kind="circles", **kwargs):
    t = Occlude(kind=kind, p=1.0, return_mask=True, **kwargs)
    return A.Compose(
        [t],
        bbox_params=A.BboxParams(format="pascal_voc"),
        additional_targets={OCCLUSION_MASK_KEY: "mask"},
        seed=0,
    )


def _outside(mask, boxes):
    inside = np.zeros(mask.shape, np.bool_)
    for x0, y0, x1, y1 in boxes:
        inside[y0:y1, x0:x1] = True
    return mask & ~inside


def test_all_people_are_occluded_each_to_the_degree():
    # Rectangles stay inside their box, so each person's degree is exactly its own occluder's.
    pipeline = _pipeline(kind="rectangles", degree=0.3, people="all")
    for seed in range(5):
        pipeline.set_random_seed(seed)
        out = pipeline(image=IMAGE, bboxes=[LEFT, RIGHT])
        mask = out[OCCLUSION_MASK_KEY].astype(bool)
        for box in (LEFT, RIGHT):
            assert abs(degree_of_occlusion(mask, box) - 0.3) <= TOL
        assert not _outside(mask, [LEFT, RIGHT]).any()
        assert (out["image"][~mask] == IMAGE[~mask]).all()
        assert (out["image"][mask] == 0).all()  # black fill
        occlusions = pipeline.transforms[0].params["occlusions"]
        assert [o.box for o in occlusions] == [LEFT, RIGHT]
        assert all(abs(o.degree - 0.3) <= TOL for o in occlusions)


def test_a_neighbour_s_occluder_counts_in_the_reported_degree():
    """Circles and bars reach beyond their box: the degree is measured on the whole mask."""
    pipeline = _pipeline(kind="bars", degree=0.3, people="all")
    for seed in range(5):
        pipeline.set_random_seed(seed)
        mask = pipeline(image=IMAGE, bboxes=[LEFT, RIGHT])[OCCLUSION_MASK_KEY].astype(bool)
        for o in pipeline.transforms[0].params["occlusions"]:
            assert o.degree == degree_of_occlusion(mask, o.box)
            assert o.degree >= 0.3 - TOL


def test_each_person_draws_its_own_degree_from_the_range():
    pipeline = _pipeline(kind="rectangles", degree=(0.1, 0.6), people="all")
    out = pipeline(image=IMAGE, bboxes=[LEFT, RIGHT])
    occlusions = pipeline.transforms[0].params["occlusions"]
    targets = [o.requested for o in occlusions]
    assert targets[0] != targets[1]
    mask = out[OCCLUSION_MASK_KEY].astype(bool)
    for o in occlusions:
        assert abs(degree_of_occlusion(mask, o.box) - o.requested) <= TOL


def test_first_person_only_by_default():
    pipeline = _pipeline(kind="rectangles", degree=0.4)
    out = pipeline(image=IMAGE, bboxes=[LEFT, RIGHT])
    mask = out[OCCLUSION_MASK_KEY].astype(bool)
    assert abs(degree_of_occlusion(mask, LEFT) - 0.4) <= TOL
    assert degree_of_occlusion(mask, RIGHT) == 0.0


def test_first_is_what_the_transform_did_before_the_option():
    """people='first' draws nothing more, so a seed gives the same result as a one-box call."""
    a = _pipeline(degree=(0.1, 0.6))(image=IMAGE, bboxes=[LEFT, RIGHT])
    b = _pipeline(degree=(0.1, 0.6), people="first")(image=IMAGE, bboxes=[LEFT])
    assert np.array_equal(a["image"], b["image"])


def test_a_random_person_is_occluded():
    pipeline = _pipeline(kind="rectangles", degree=0.4, people="random")
    chosen = set()
    for seed in range(12):
        pipeline.set_random_seed(seed)
        mask = pipeline(image=IMAGE, bboxes=[LEFT, RIGHT])[OCCLUSION_MASK_KEY].astype(bool)
        degrees = [degree_of_occlusion(mask, box) for box in (LEFT, RIGHT)]
        assert sorted(degrees)[0] == 0.0 and abs(sorted(degrees)[1] - 0.4) <= TOL
        chosen.add(int(np.argmax(degrees)))
    assert chosen == {0, 1}


def test_frames_get_every_person_s_layout():
    t = Occlude(kind="circles", degree=0.3, p=1.0, people="all", return_mask=True)
    pipeline = A.Compose([t], bbox_params=A.BboxParams(format="pascal_voc"), seed=1)
    frames = np.stack([IMAGE, IMAGE[::-1].copy()])
    out = pipeline(images=frames, bboxes=[LEFT, RIGHT])
    mask = out[OCCLUSION_MASK_KEY].astype(bool)
    for frame, original in zip(out["images"], frames, strict=True):
        assert (frame[mask] == 0).all() and (frame[~mask] == original[~mask]).all()


def test_boxes_outside_the_image_are_skipped():
    pipeline = _pipeline(kind="rectangles", degree=0.3, people="all")
    out = pipeline(image=IMAGE, bboxes=[LEFT, (150.0, 5.0, 150.5, 6.0), RIGHT])
    mask = out[OCCLUSION_MASK_KEY].astype(bool)
    assert all(abs(degree_of_occlusion(mask, b) - 0.3) <= TOL for b in (LEFT, RIGHT))


def test_people_survives_to_dict_and_bad_values_are_refused():
    t = Occlude(kind="circles", people="all")
    assert A.from_dict(A.to_dict(t)).people == "all"
    with pytest.raises(ValueError, match="people"):
        Occlude(people="everyone")


def test_choose_and_occlude_people():
    rng = np.random.default_rng(0)
    assert choose_people(0, "all", rng) == []
    assert choose_people(3, "first", rng) == [0]
    assert choose_people(3, "all", rng) == [0, 1, 2]
    with pytest.raises(ValueError, match="people must be one of 'first', 'random', 'all'"):
        choose_people(3, "last", rng)
    image = IMAGE.copy()
    steps = [PersonStep(LEFT, 0.25, 1), PersonStep(RIGHT, 0.0, 2)]
    out, mask, occlusions = occlude_people(Circles(), image, steps)
    assert np.array_equal(image, IMAGE)  # the input is not modified
    assert [o.kind for o in occlusions] == ["circles", "none"]
    assert ((out != IMAGE).any(axis=-1) <= mask).all()
    assert abs(occlusions[0].degree - 0.25) <= TOL and occlusions[1].degree == 0.0
    again, _, _ = occlude_people(Circles(), IMAGE, steps)
    assert np.array_equal(out, again)
    untouched, empty, _ = occlude_people(Circles(), IMAGE, [])
    assert untouched is not IMAGE and np.array_equal(untouched, IMAGE) and not empty.any()
