"""occluders.torch.Occlude(add_people=True): the pasted people as extra rows of the sample."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

import torchvision  # noqa: E402
from torchvision import tv_tensors as tv  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))

import peoplegen as pg  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.torch import (  # noqa: E402
    AIMED_KEY,
    DEGREE_KEY,
    FLAGS_KEY,
    Occlude,
    PerBoxLabels,
)

H, W = 240, 320
LEFT_BOX, RIGHT_BOX = (20, 20, 150, 230), (170, 20, 300, 230)
K = 17


def _points(box):
    x0, y0, x1, y1 = box
    return pg.LAYOUT * (x1 - x0, y1 - y0) + (x0, y0)


class Recording(occ.People):
    """People that keeps the result of each step, to compare the rows with."""

    def _occlude(self, *args, **kwargs):
        res = super()._occlude(*args, **kwargs)
        self.results.append(res)
        return res


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    return pg.write_people_bank(tmp_path_factory.mktemp("people") / "bank")


def _recording(bank):
    people = Recording(bank)
    people.results = []
    return people


def _sample(boxes=(LEFT_BOX,), fmt="XYXY", visibility=True, labels=True, masks=False):
    image = tv.Image(torch.full((3, H, W), 30, dtype=torch.uint8))
    xyxy = torch.tensor(boxes, dtype=torch.float32)
    bboxes = tv.BoundingBoxes(xyxy, format="XYXY", canvas_size=(H, W))
    if fmt != "XYXY":
        bboxes = v2.functional.convert_bounding_box_format(bboxes, new_format=fmt)
    points = torch.tensor(np.stack([_points(b) for b in boxes]), dtype=torch.float32)
    sample = {
        "image": image,
        "boxes": bboxes,
        "keypoints": tv.KeyPoints(points, canvas_size=(H, W)),
    }
    if visibility:
        sample["visibility"] = torch.full((len(boxes), K), 2, dtype=torch.int64)
    if labels:
        sample["labels"] = torch.arange(1, len(boxes) + 1)
    if masks:
        sample["masks"] = tv.Mask(torch.zeros((len(boxes), H, W), dtype=torch.uint8))
    return sample


def _occlude(kind, **options):
    options.setdefault("degree", 0.4)
    options.setdefault("p", 1.0)
    options.setdefault("add_people", True)
    return Occlude(kind, **options)


def _under(keypoints, mask):
    """Which labelled keypoints of (K, 3) rows inside the image lie on ``mask``."""
    x, y, v = keypoints.T
    inside = (v > 0) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    out = np.zeros(len(keypoints), bool)
    out[inside] = mask[np.floor(y[inside]).astype(int), np.floor(x[inside]).astype(int)]
    return out


def _pasted(people):
    return [p for res in people.results for p in res.pasted]


def test_the_rows_are_the_pasted_people(bank):
    people = _recording(bank)
    t = _occlude(people, generator=torch.Generator().manual_seed(0))
    checked = 0
    for _ in range(6):
        people.results.clear()
        out = t(_sample())
        pasted = _pasted(people)
        n = len(pasted)
        assert out["boxes"].shape == (1 + n, 4) and out["keypoints"].shape == (1 + n, K, 2)
        assert type(out["boxes"]) is tv.BoundingBoxes and type(out["keypoints"]) is tv.KeyPoints
        assert out["boxes"].canvas_size == (H, W) and out["keypoints"].canvas_size == (H, W)
        for i, person in enumerate(pasted, 1):
            assert out["boxes"][i].tolist() == list(person.box)
            expected = np.nan_to_num(person.keypoints)
            np.testing.assert_allclose(out["keypoints"][i].numpy(), expected[:, :2], atol=1e-4)
            assert out["visibility"][i].tolist() == expected[:, 2].astype(int).tolist()
            # Flagged where a person pasted after it covers a labelled keypoint.
            later = np.zeros((H, W), bool)
            for p in pasted[i:]:
                later |= p.mask
            assert out[FLAGS_KEY][i].tolist() == _under(expected, later).tolist()
        assert out["labels"].tolist() == [1] * (1 + n)  # the occluded person's label
        assert out[FLAGS_KEY].shape == (1 + n, K)
        assert torch.equal(out["image"].permute(1, 2, 0), torch.from_numpy(people.results[0].image))
        checked += n
    assert checked >= 6


def test_visible_pasted_keypoints_lie_on_their_persons_pixels(bank):
    t = _occlude(occ.People(bank), people="all", generator=torch.Generator().manual_seed(1))
    seen = 0
    for _ in range(8):
        out = t(_sample(boxes=(LEFT_BOX, RIGHT_BOX), masks=True))
        masks = out["masks"].bool()
        n = len(out["boxes"]) - 2
        assert type(out["masks"]) is tv.Mask and masks.shape == (2 + n, H, W)
        assert not masks[:2].any()
        image = out["image"].permute(1, 2, 0).numpy()
        for i in range(2, 2 + n):
            ys, xs = torch.nonzero(masks[i], as_tuple=True)
            box = [xs.min().item(), ys.min().item(), xs.max().item() + 1, ys.max().item() + 1]
            assert out["boxes"][i].tolist() == box
            later = masks[i + 1 :].any(dim=0)
            for (x, y), v, flag in zip(
                out["keypoints"][i].tolist(),
                out["visibility"][i].tolist(),
                out[FLAGS_KEY][i],
                strict=True,
            ):
                r, c = int(np.floor(y)), int(np.floor(x))
                if v == 2:
                    assert masks[i, r, c] and not later[r, c] and not flag
                    assert (image[r, c] != 30).any()
                    seen += 1
                if flag:  # covered by a person pasted after it: at most "hidden"
                    assert later[r, c] and v <= 1
    assert seen >= 40


def test_counts_are_unchanged_without_the_option(bank):
    for t in (
        Occlude(occ.People(bank), degree=0.4, p=1.0),
        _occlude(occ.People(bank), add_people=False),
        _occlude("circles", degree=0.3),
    ):
        sample = _sample(masks=True)
        out = t(sample)
        for key in ("boxes", "keypoints", "visibility", "labels", "masks", FLAGS_KEY):
            assert len(out[key]) == 1, key


def test_other_kinds_add_no_rows(bank):
    people = _recording(bank)
    mixture = occ.Mixture([occ.Circles(), people])
    t = _occlude(mixture, generator=torch.Generator().manual_seed(2), return_mask=True)
    grew = same = 0
    for _ in range(12):
        people.results.clear()
        out = t(_sample())
        n = len(_pasted(people))
        assert out["boxes"].shape[0] == out["keypoints"].shape[0] == 1 + n
        assert out[DEGREE_KEY].shape == (1 + n,)
        grew, same = grew + (n > 0), same + (n == 0)
    assert grew and same


def test_several_target_people_and_later_steps_covering_earlier_people(bank):
    people = _recording(bank)
    t = _occlude(people, people="all", generator=torch.Generator().manual_seed(3),
                 return_mask=True)  # fmt: skip
    for _ in range(5):
        people.results.clear()
        out = t(_sample(boxes=(LEFT_BOX, RIGHT_BOX)))
        first, second = people.results
        n0, n1 = len(first.pasted), len(second.pasted)
        assert out["labels"].tolist() == [1, 2] + [1] * n0 + [2] * n1
        for i, p in enumerate(first.pasted):
            later = np.zeros((H, W), bool)
            for q in [*first.pasted[i + 1 :], *second.pasted]:
                later |= q.mask
            kp = np.nan_to_num(p.keypoints)
            covered = _under(kp, later)
            assert out[FLAGS_KEY][2 + i].tolist() == covered.tolist()
            expected = np.where(covered, np.minimum(kp[:, 2], 1), kp[:, 2])
            assert out["visibility"][2 + i].tolist() == expected.astype(int).tolist()
        # The degrees have one entry per row: the pasted people's, of their own pixels.
        degrees = out[DEGREE_KEY]
        assert degrees.shape == (2 + n0 + n1,)
        for i, p in enumerate(first.pasted):
            later = np.zeros((H, W), bool)
            for q in [*first.pasted[i + 1 :], *second.pasted]:
                later |= q.mask
            assert degrees[2 + i].item() == pytest.approx(later[p.mask].mean(), abs=1e-6)
        assert (degrees[2 + n0 + n1 - 1 :] == 0).all()  # nothing in front of the last one


def test_label_fill_values_and_keys(bank):
    t = _occlude(occ.People(bank), people_label=0, label_keys=("labels", "iscrowd"))
    sample = _sample()
    sample["iscrowd"] = torch.tensor([False])
    sample["area"] = torch.tensor([5.0])
    out = t(sample)
    n = len(out["boxes"]) - 1
    assert n >= 1
    assert out["labels"].tolist() == [1] + [0] * n and out["labels"].dtype == torch.int64
    assert out["iscrowd"].tolist() == [False] * (1 + n)
    assert out["area"].tolist() == [5.0]  # not named: left alone
    # A bool visibility: True where the pasted keypoint is seen.
    people = _recording(bank)
    sample = _sample()
    sample["visibility"] = torch.ones((1, K), dtype=torch.bool)
    out = _occlude(people)(sample)
    expected = [np.nan_to_num(p.keypoints)[:, 2] == 2 for p in _pasted(people)]
    assert out["visibility"][1:].tolist() == np.array(expected).tolist()
    # A label key named but missing from the sample is a ValueError naming the option.
    sample = _sample()
    with pytest.raises(ValueError, match="label_keys"):
        _occlude(occ.People(bank), label_keys=("labels", "category"))(sample)


@pytest.mark.parametrize("fmt", ["XYXY", "XYWH", "CXCYWH"])
def test_boxes_keep_their_format(bank, fmt):
    people = _recording(bank)
    out = _occlude(people, generator=torch.Generator().manual_seed(4))(_sample(fmt=fmt))
    assert out["boxes"].format == getattr(tv.BoundingBoxFormat, fmt)
    xyxy = v2.functional.convert_bounding_box_format(out["boxes"], new_format="XYXY")
    assert xyxy[1:].tolist() == [list(p.box) for p in _pasted(people)]


@pytest.mark.skipif(
    tuple(int(v) for v in torchvision.__version__.split("+")[0].split(".")[:2]) < (0, 25),
    reason="torchvision < 0.25's SanitizeBoundingBoxes indexes the (H, W) occlusion mask by box",
)
def test_a_later_flip_moves_the_rows_and_sanitize_keeps_the_labels(bank):
    pipeline = v2.Compose([
        _occlude(occ.People(bank), return_mask=True, generator=torch.Generator().manual_seed(5)),
        v2.RandomHorizontalFlip(p=1.0),
        v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels()),
    ])  # fmt: skip
    plain = _occlude(occ.People(bank), return_mask=True, generator=torch.Generator().manual_seed(5))
    a, b = plain(_sample()), pipeline(_sample())
    assert len(a["boxes"]) == len(b["boxes"]) >= 2
    assert torch.equal(b["boxes"][:, [0, 2]], W - a["boxes"][:, [2, 0]])
    # The pasted rows move as the sample's own rows do (torchvision's keypoint flip).
    mirror = b["keypoints"][0, 0, 0] + a["keypoints"][0, 0, 0]
    assert abs(mirror - W) <= 1
    assert torch.allclose(b["keypoints"][..., 0], mirror - a["keypoints"][..., 0])
    assert torch.equal(a["labels"], b["labels"]) and b[DEGREE_KEY].shape == (len(b["boxes"]),)


def test_inputs_are_not_modified(bank):
    sample = _sample(masks=True)
    kept = {k: v.clone() for k, v in sample.items()}
    out = _occlude(occ.People(bank))(sample)
    assert len(out["boxes"]) >= 2
    for k, v in kept.items():
        assert torch.equal(sample[k], v) and sample[k].shape == v.shape, k


def test_the_same_seed_gives_the_same_rows(bank):
    def run(seed):
        t = _occlude(occ.People(bank), degree=(0.2, 0.6),
                     generator=torch.Generator().manual_seed(seed))  # fmt: skip
        return [t(_sample()) for _ in range(3)]

    first, again, other = run(7), run(7), run(8)
    for a, b in zip(first, again, strict=True):
        assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["keypoints"], b["keypoints"])
    assert any(
        a["boxes"].shape != c["boxes"].shape or not torch.equal(a["boxes"], c["boxes"])
        for a, c in zip(first, other, strict=True)
    )


@pytest.mark.parametrize(
    ("options", "error", "name"),
    [
        ({"add_people": "yes"}, TypeError, "add_people"),
        ({"add_people": 1}, TypeError, "add_people"),
        ({"people_label": 3}, ValueError, "people_label"),
        ({"add_people": True, "people_label": "crowd"}, TypeError, "people_label"),
        ({"add_people": True, "people_label": float("inf")}, ValueError, "people_label"),
        ({"add_people": True, "label_keys": "labels"}, TypeError, "label_keys"),
        ({"add_people": True, "label_keys": ("labels", 3)}, TypeError, "label_keys"),
    ],
)
def test_bad_option_values_are_refused_by_name(bank, options, error, name):
    with pytest.raises(error, match=name):
        Occlude(occ.People(bank), **options)


def test_keypoints_of_another_layout_are_refused(bank):
    t = _occlude(occ.People(bank))
    sample = _sample()
    sample["keypoints"] = tv.KeyPoints(sample["keypoints"][0], canvas_size=(H, W))  # (K, 2)
    sample.pop("visibility")
    with pytest.raises(ValueError, match="add_people"):
        t(sample)
    sample = _sample()
    sample["keypoints"] = tv.KeyPoints(sample["keypoints"][:, :5], canvas_size=(H, W))
    sample.pop("visibility")
    with pytest.raises(ValueError, match="add_people"):
        t(sample)


def test_pickling_keeps_the_options(bank):
    t = _occlude(occ.People(bank), people_label=9, label_keys=("labels",),
                 generator=torch.Generator().manual_seed(6))  # fmt: skip
    copy = pickle.loads(pickle.dumps(t))
    assert (copy.add_people, copy.people_label, copy.label_keys) == (True, 9, ("labels",))
    a, b = t(_sample()), copy(_sample())
    assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["labels"], b["labels"])
    assert "add_people=True" in repr(t)


def _without_rows(labels=True):
    """A sample whose BoundingBoxes has no rows (a COCO image without people, say)."""
    sample = {
        "image": tv.Image(torch.full((3, H, W), 30, dtype=torch.uint8)),
        "boxes": tv.BoundingBoxes(torch.zeros((0, 4)), format="XYXY", canvas_size=(H, W)),
        "keypoints": tv.KeyPoints(torch.zeros((0, K, 2)), canvas_size=(H, W)),
        "visibility": torch.zeros((0, K), dtype=torch.int64),
        "masks": tv.Mask(torch.zeros((0, H, W), dtype=torch.uint8)),
    }
    if labels:
        sample["labels"] = torch.zeros((0,), dtype=torch.int64)
    return sample


def test_a_sample_without_rows_gets_a_label_and_a_degree_per_added_row(bank):
    # Without rows the whole image is occluded; the pasted people become the only rows, and
    # every per-box tensor gets one entry each.
    t = _occlude(occ.People(bank), people_label=7, return_mask=True,
                 generator=torch.Generator().manual_seed(8))  # fmt: skip
    added = 0
    for _ in range(4):
        out = t(_without_rows())
        n = len(out["boxes"])
        assert out["keypoints"].shape == (n, K, 2) and out["visibility"].shape == (n, K)
        assert out["masks"].shape == (n, H, W) and out[FLAGS_KEY].shape == (n, K)
        assert out["labels"].tolist() == [7] * n and out["labels"].dtype == torch.int64
        assert out[DEGREE_KEY].shape == ((n,) if n else (1,))
        added += n
    assert added >= 2


def test_a_sample_without_rows_needs_people_label_for_its_labels(bank):
    t = _occlude(occ.People(bank), generator=torch.Generator().manual_seed(9))
    with pytest.raises(ValueError, match="people_label"):
        t(_without_rows())
    out = t(_without_rows(labels=False))  # no per-box labels: nothing to fill
    assert len(out["boxes"]) >= 1 and "labels" not in out


@pytest.mark.skipif(
    tuple(int(v) for v in torchvision.__version__.split("+")[0].split(".")[:2]) < (0, 25),
    reason="torchvision < 0.25's SanitizeBoundingBoxes indexes the (H, W) occlusion mask by box",
)
def test_sanitize_keeps_the_rows_of_a_sample_without_rows_together(bank):
    pipeline = v2.Compose([
        _occlude(occ.People(bank), people_label=3, return_mask=True,
                 generator=torch.Generator().manual_seed(10)),
        v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels()),
    ])  # fmt: skip
    out = pipeline(_without_rows())
    n = len(out["boxes"])
    assert n >= 1 and out["labels"].tolist() == [3] * n and out[DEGREE_KEY].shape == (n,)


def test_an_earlier_occludes_aimed_joints_are_kept_for_the_own_rows(bank):
    aimed = Occlude("circles", degree=0.2, p=1.0, aim=occ.Aim("left_knee"),
                    generator=torch.Generator().manual_seed(11))  # fmt: skip
    plain = _occlude(occ.People(bank), generator=torch.Generator().manual_seed(12))
    both = _occlude(occ.People(bank), aim=occ.Aim("head"),
                    generator=torch.Generator().manual_seed(12))  # fmt: skip
    for second in (plain, both):
        first = aimed(_sample())
        out = second(first)
        n = len(out["boxes"]) - 1
        assert n >= 1 and out[AIMED_KEY].shape == (1 + n, K)
        assert (out[AIMED_KEY][0] >= first[AIMED_KEY][0]).all() and out[AIMED_KEY][0, 13]
        assert not out[AIMED_KEY][1:].any()  # the pasted people's rows: not aimed at
