"""occlude_batch(kind=occ.People(bank)): people pasted over each sample, and where they went.

The batched People is the batched Objects on a people bank (the same layouts, controller and
paste); its result's ``people`` holds each pasted person's keypoints, visibility, box, mask and
depth, as the per-image ``occ.People`` gives them in its ``PastedPerson``.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

sys.path.insert(0, str(Path(__file__).parent))

import peoplegen as pg  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.bank import BankWriter, SegmentBank  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.core.skeletons import COCO, H36M  # noqa: E402
from occluders.torch import BatchOcclusion, BatchPeople, occlude_batch  # noqa: E402
from occluders.torch.batch_objects import ObjectLayout  # noqa: E402
from occluders.torch.batch_people import place_keypoints  # noqa: E402

TOL = 0.005
# Figures small enough to fit the device atlas's tiles unreduced (batch_objects.ATLAS_SIDE).
SIZES = ((140, 70), (120, 56), (136, 84), (100, 60), (128, 64))
LEFT_RIGHT = ((5, 6), (11, 12), (15, 16))  # shoulders, hips, ankles

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CUDA = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)"
)


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = pg.write_people_bank(tmp_path_factory.mktemp("batchpeople") / "bank", SIZES)
    return SegmentBank(path)


@pytest.fixture(scope="module")
def people(bank):
    return occ.People(bank)


@pytest.fixture(scope="module")
def object_bank(tmp_path_factory):
    from bankgen import write_bank

    path = tmp_path_factory.mktemp("batchpeopleobjects") / "bank"
    write_bank(path)
    return path


def _gen(seed: int = 0, device: str = "cpu") -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed)


def _contract_batch(b, seed, h=120, w=110, device="cpu"):
    """Random boxes of at least 64x64 in (h, w) images, targets uniform in [0.05, 0.7]."""
    g = torch.Generator().manual_seed(seed)
    bw = torch.randint(64, w + 1, (b,), generator=g)
    bh = torch.randint(64, h + 1, (b,), generator=g)
    x0 = (torch.rand(b, generator=g) * (w - bw + 1)).floor()
    y0 = (torch.rand(b, generator=g) * (h - bh + 1)).floor()
    boxes = torch.stack([x0, y0, x0 + bw, y0 + bh], 1).to(device)
    targets = (0.05 + 0.65 * torch.rand(b, generator=g, dtype=torch.float64)).to(device)
    images = torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8).to(device)
    return images, boxes, targets


def _check_contract(errors: np.ndarray) -> None:
    assert np.mean(errors <= TOL) >= 0.99, np.sort(errors)[-10:]
    assert errors.max() <= 0.02


def _box_degrees(res: BatchOcclusion) -> np.ndarray:
    masks, boxes = res.masks.cpu().numpy(), res.boxes.cpu().numpy()
    return np.array(
        [
            degree_of_occlusion(m, tuple(int(v) for v in b))
            for m, b in zip(masks, boxes, strict=True)
        ]
    )


def _near(masks: torch.Tensor, r: int) -> torch.Tensor:
    """(..., H, W) bool: the pixels within ``r`` pixels (Chebyshev) of ``masks``."""
    shape = masks.shape
    flat = masks.reshape(-1, 1, *shape[-2:]).float()
    grown = torch.nn.functional.max_pool2d(flat, 2 * r + 1, 1, r)
    return grown.reshape(shape) > 0


# -- the degree contract -------------------------------------------------------------------------


def test_the_degree_contract_on_boxes(people):
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for seed in range(2):
            images, boxes, targets = _contract_batch(60, 10 + seed)
            res = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(seed))
            errors.append((res.degrees.double() - targets).abs().numpy())
            np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)
            assert res.kinds == ("people",) * 60 and isinstance(res.people, BatchPeople)
    _check_contract(np.concatenate(errors))


def test_the_degree_contract_on_regions(people):
    rng = np.random.default_rng(3)
    h, w, b = 120, 110, 50
    yy, xx = np.mgrid[:h, :w]
    regions = []
    for _ in range(b):
        a, c = rng.uniform(34, 50), rng.uniform(44, 56)
        cx, cy = rng.uniform(a, w - a), rng.uniform(c, h - c)
        regions.append(((xx + 0.5 - cx) / a) ** 2 + ((yy + 0.5 - cy) / c) ** 2 <= 1)
    regions = torch.from_numpy(np.stack(regions))
    assert int(regions.sum((1, 2)).min()) >= 4096
    targets = torch.from_numpy(rng.uniform(0.05, 0.7, b))
    images = torch.from_numpy(rng.integers(0, 256, (b, 3, h, w), dtype=np.uint8))
    res = occlude_batch(
        images, None, region=regions, degree=targets, kind=people, generator=_gen(3)
    )
    covered = (res.masks & regions).sum((1, 2)) / regions.sum((1, 2))
    assert torch.equal(res.degrees, covered.float())
    _check_contract((res.degrees.double() - targets).abs().numpy())
    _check_people(res, people.bank)


# -- where the pasted people went ----------------------------------------------------------------


def _check_people(res: BatchOcclusion, bank: SegmentBank) -> dict[str, int]:
    """Check every sample's pasted people against the masks; return what was seen."""
    p = res.people
    assert p is not None
    b, n = p.valid.shape
    h, w = res.masks.shape[1:]
    k = len(p.skeleton)
    assert p.keypoints.shape == (b, n, k, 3) and p.keypoints.dtype == torch.float32
    assert p.masks.shape == (b, n, h, w) and p.masks.dtype == torch.bool
    assert p.boxes.shape == (b, n, 4) and p.boxes.dtype == torch.int64
    seen = {"labelled": 0, "visible": 0, "under": 0, "outside": 0, "flipped": 0, "people": 0}
    for i in range(b):
        valid = p.valid[i]
        m = int(valid.sum())
        # The pasted people are the first slots, in depth order, and they make up the mask.
        assert valid[:m].all() and not valid[m:].any()
        assert p.depths[i].tolist() == list(range(1, m + 1)) + [0] * (n - m)
        if res.kinds[i] == "people":
            assert torch.equal(p.masks[i].any(0), res.masks[i]), i
        else:  # another kind of a mixture
            assert m == 0
        assert not p.masks[i, m:].any() and (p.segments[i, m:] == -1).all()
        assert (
            torch.isnan(p.keypoints[i, m:, :, :2]).all() and (p.keypoints[i, m:, :, 2] == 0).all()
        )
        seen["people"] += m
        for j in range(m):
            mask = p.masks[i, j]
            ys, xs = mask.nonzero(as_tuple=True)
            want = [0, 0, 0, 0] if ys.numel() == 0 else [
                int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1
            ]  # fmt: skip
            assert p.boxes[i, j].tolist() == want, (i, j)
            later = p.masks[i, j + 1 : m].any(0)
            flipped = bool(p.flipped[i, j])
            seen["flipped"] += flipped
            stored = bank.keypoints(int(p.segments[i, j]))
            rows = COCO.flip_index if flipped else np.arange(k)
            src_v = stored[rows, 2]
            kp = p.keypoints[i, j].double()
            x, y, v = kp.unbind(1)
            labelled = torch.from_numpy(src_v > 0)
            assert torch.isnan(kp[~labelled, :2]).all() and (v[~labelled] == 0).all()
            inside = labelled & (x >= 0) & (x < w) & (y >= 0) & (y < h)
            assert (v[labelled & ~inside] == 0).all()
            seen["outside"] += int((labelled & ~inside).sum())
            near = _near(mask, 1)
            for r in inside.nonzero()[:, 0].tolist():
                col, row = math.floor(float(x[r])), math.floor(float(y[r]))
                # A labelled keypoint in the image lies on its person's pixels (the figures'
                # keypoints are all inside their bodies), within a pixel where it is tiny.
                assert near[row, col], (i, j, r)
                hidden = bool(later[row, col]) or not bool(mask[row, col])
                assert float(v[r]) == (1 if hidden or src_v[r] == 1 else 2), (i, j, r)
                seen["labelled"] += 1
                seen["visible"] += float(v[r]) == 2
                seen["under"] += bool(later[row, col])
    return seen


def test_pasted_keypoints_land_on_the_pasted_pixels(people, bank):
    seen: dict[str, int] = {}
    for seed in range(3):
        images, boxes, targets = _contract_batch(40, 20 + seed)
        res = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(seed))
        for key, value in _check_people(res, bank).items():
            seen[key] = seen.get(key, 0) + value
    assert seen["people"] > 120 and seen["labelled"] > 1000 and seen["visible"] > 500
    assert seen["under"] > 20 and seen["flipped"] > 30


def test_visible_keypoints_show_their_own_colour(people, bank):
    # Each figure paints a disk of its own colour around every keypoint: where a paste is
    # large enough and no later person is near, the pixel under a visible keypoint shows
    # that keypoint's colour, so the row a flip swapped to is the joint seen there.
    images = torch.full((24, 3, 120, 110), 30, dtype=torch.uint8)
    boxes = torch.tensor([[20, 10, 90, 110]] * 24)
    res = occlude_batch(images, boxes, degree=(0.2, 0.6), kind=people, generator=_gen(5))
    p = res.people
    shown = {False: 0, True: 0}
    for i in range(24):
        for j in range(int(p.valid[i].sum())):
            if float(p.scales[i, j]) < 0.5:
                continue
            rows = COCO.flip_index if bool(p.flipped[i, j]) else np.arange(17)
            clear = ~_near(p.masks[i, j + 1 :].any(0), math.ceil(float(p.scales[i].max())) + 1)
            rgba = bank[int(p.segments[i, j])]
            stored = bank.keypoints(int(p.segments[i, j]))
            for r, (x, y, v) in enumerate(p.keypoints[i, j].tolist()):
                if v != 2:
                    continue
                col, row = math.floor(x), math.floor(y)
                if not clear[row, col]:
                    continue
                want = pg.stored_colour(rgba, *stored[rows[r], :2])
                assert want == pg.keypoint_colour(rows[r])
                assert tuple(res.images[i, :, row, col].tolist()) == want, (i, j, r)
                shown[bool(p.flipped[i, j])] += 1
    assert min(shown.values()) > 30


def test_a_flip_swaps_the_left_and_right_keypoints(people):
    # The figures' left side is on the image's right: a mirrored figure keeps its left
    # keypoints there, because the skeleton's flip pairs swap the rows.
    images, boxes, _ = _contract_batch(40, 30)
    res = occlude_batch(images, boxes, degree=0.3, kind=people, generator=_gen(30))
    p = res.people
    counts = {False: 0, True: 0}
    for i, j in p.valid.nonzero().tolist():
        kp = p.keypoints[i, j]
        for left, right in LEFT_RIGHT:
            assert kp[left, 0] > kp[right, 0], (i, j, left)
        counts[bool(p.flipped[i, j])] += 1
    assert min(counts.values()) > 10
    no_flip = occ.People(people.bank, flip=False)
    res = occlude_batch(images, boxes, degree=0.3, kind=no_flip, generator=_gen(30))
    assert not res.people.flipped.any() and res.people.valid.any()


def test_the_visible_masks_partition_the_mask_and_pasted_gives_per_image_people(people):
    images, boxes, _ = _contract_batch(16, 31)
    res = occlude_batch(images, boxes, degree=0.45, kind=people, generator=_gen(31))
    p = res.people
    visible = p.visible_masks()
    assert visible.shape == p.masks.shape and torch.equal(visible.any(1), res.masks)
    assert (visible.sum(1) <= 1).all()  # one person shows per pixel
    assert torch.equal(visible & ~p.masks, torch.zeros_like(visible))
    for i in range(16):
        pasted = p.pasted(i)
        assert len(pasted) == int(p.valid[i].sum())
        for j, person in enumerate(pasted):
            assert isinstance(person, occ.PastedPerson) and person.depth == j + 1
            np.testing.assert_array_equal(person.mask, p.masks[i, j].numpy())
            np.testing.assert_array_equal(person.keypoints, p.keypoints[i, j].double().numpy())
            box = tuple(p.boxes[i, j].tolist())
            assert person.box == (None if box == (0, 0, 0, 0) else box)
            assert person.segment == int(p.segments[i, j]) and person.angle == 0.0
            assert person.flipped == bool(p.flipped[i, j])
            with pytest.raises(ValueError, match="read-only"):
                person.keypoints[0, 0] = 1


def test_a_seeded_generator_gives_the_same_people(people):
    images, boxes, targets = _contract_batch(12, 32)
    a = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(7))
    b = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(7))
    assert torch.equal(a.images, b.images) and torch.equal(a.masks, b.masks)
    for name in ("valid", "boxes", "masks", "depths", "flipped", "scales", "segments"):
        assert torch.equal(getattr(a.people, name), getattr(b.people, name)), name
    assert torch.equal(a.people.keypoints.nan_to_num(-1), b.people.keypoints.nan_to_num(-1))
    c = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(8))
    assert not torch.equal(a.masks, c.masks)


def test_inputs_are_never_mutated_and_other_dtypes_give_the_same_people(people, bank):
    images, boxes, targets = _contract_batch(10, 33)
    before = (images.clone(), boxes.clone(), bank.keypoints_at(np.arange(len(bank))))
    a = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(9))
    assert torch.equal(images, before[0]) and torch.equal(boxes, before[1])
    np.testing.assert_array_equal(bank.keypoints_at(np.arange(len(bank))), before[2])
    f = occlude_batch(images.float() / 255, boxes, degree=targets, kind=people, generator=_gen(9))
    assert torch.equal(a.masks, f.masks) and torch.equal(a.people.masks, f.people.masks)
    assert torch.equal(a.people.keypoints.nan_to_num(-1), f.people.keypoints.nan_to_num(-1))


def test_degree_zero_pastes_nobody_and_an_empty_batch_has_no_people(people):
    images, boxes, _ = _contract_batch(6, 34)
    degree = torch.tensor([0.0, 0.3, 0.0, 0.5, 0.2, 0.0])
    res = occlude_batch(images, boxes, degree=degree, kind=people, generator=_gen(10))
    zero = degree == 0
    assert not res.people.valid[zero].any() and res.people.valid[~zero].any(1).all()
    assert not res.masks[zero].any() and not res.people.masks[zero].any()
    empty = occlude_batch(images[:0], boxes[:0], degree=0.3, kind=people, generator=_gen(10))
    assert empty.people is not None and empty.people.keypoints.shape == (0, 2, 17, 3)
    assert empty.people.masks.shape == (0, 2, 120, 110) and empty.people.skeleton == COCO


# -- the same numbers give the same keypoints in both executions -----------------------------------


@pytest.mark.parametrize("flip", [True, False])
def test_the_same_numbers_give_the_per_image_keypoints(bank, flip):
    """Fed the numpy People's draws (segment, size, position, flip) and one scale, the batched
    layout carries each person's keypoints where the per-image People puts them."""
    kind = occ.People(bank, count=(1, 4), size=(0.3, 1.0), flip=flip)
    rng = np.random.default_rng(11)
    corners = rng.integers([0, 0, 30, 40], [60, 50, 150, 160], (12, 4))
    boxes = [(int(x), int(y), int(x + w), int(y + h)) for x, y, w, h in corners]
    numbers = [kind.draws(rng) for _ in boxes]
    top = kind.count[1]
    u = np.zeros((len(boxes), top, len(kind.DRAWS)))
    valid = np.zeros((len(boxes), top), bool)
    for i, d in enumerate(numbers):
        u[i, : len(d)], valid[i, : len(d)] = d, True
    batched = ObjectLayout.build(kind, torch.tensor(boxes, dtype=torch.float64),
                                 torch.from_numpy(valid), torch.from_numpy(u))  # fmt: skip
    flips = 0
    for scale in (0.35, 1.0, 2.7):
        got = place_keypoints(kind, batched, torch.full((len(boxes),), scale, dtype=torch.float64))
        assert got.dtype == torch.float64 and got.shape == (len(boxes), top, 17, 3)
        for i, (box, d) in enumerate(zip(boxes, numbers, strict=True)):
            layout = kind.layout_of(box, d, clip=(0, 0, 400, 400))
            picks = kind.picks_of(d)
            everywhere = np.ones((400, 400), np.bool_)
            for j, seg in enumerate(layout.shapes):
                # The per-image People's own placement, on a mask that shows every keypoint.
                want = kind._place(seg, scale, int(picks[j]), everywhere, [])
                x, y, v = got[i, j].unbind(1)
                inside = (v > 0) & (x >= 0) & (x < 400) & (y >= 0) & (y < 400)
                v = torch.where(inside, v, 0.0)  # the visibility rule on that mask
                mine = torch.stack([x, y, v], 1).numpy()
                np.testing.assert_allclose(mine, want, rtol=0, atol=1e-9, err_msg=f"{i} {j}")
                flips += seg.flip
    assert (flips > 0) == flip


def test_the_batched_keypoints_are_the_layout_s_at_the_solved_scale(people, monkeypatch):
    from occluders.torch import batch_people

    seen = []
    place = batch_people.place_keypoints

    def spying(kind, layout, scale):
        out = place(kind, layout, scale)
        seen.append(out)
        return out

    monkeypatch.setattr(batch_people, "place_keypoints", spying)
    images, boxes, targets = _contract_batch(8, 35)
    res = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(12))
    (placed,) = seen
    valid = res.people.valid
    np.testing.assert_allclose(
        res.people.keypoints[valid][..., :2].nan_to_num(-1).numpy(),
        placed[valid][..., :2].float().nan_to_num(-1).numpy(), rtol=0, atol=0,
    )  # fmt: skip


# -- with other kinds, aimed, and bad input -------------------------------------------------------


def test_people_in_a_mixture(people, bank):
    mix = occ.Mixture([people, occ.Circles(fill="white")])
    images, boxes, _ = _contract_batch(40, 36)
    res = occlude_batch(images, boxes, degree=0.25, kind=mix, generator=_gen(13))
    assert set(res.kinds) == {"people", "circles"}
    assert torch.all((res.degrees - 0.25).abs() <= TOL)
    is_people = torch.tensor([k == "people" for k in res.kinds])
    p = res.people
    assert p.valid.shape == (40, people.count[1])
    assert p.valid[is_people].any(1).all() and not p.valid[~is_people].any()
    assert not p.masks[~is_people].any()
    for i in (~is_people).nonzero()[:, 0].tolist():
        assert torch.all(res.images[i][:, res.masks[i]] == 255)
    _check_people(res, bank)
    # Objects join it without pasted people of their own.
    objects = occ.Objects(bank)
    res = occlude_batch(images, boxes, degree=0.25, kind=occ.Mixture([people, objects]),
                        generator=_gen(14))  # fmt: skip
    assert set(res.kinds) == {"people", "objects"}
    is_objects = torch.tensor([k == "objects" for k in res.kinds])
    assert not res.people.valid[is_objects].any() and res.people.valid[~is_objects].any(1).all()


def test_kinds_without_people_have_none_and_objects_take_a_people_bank(bank):
    images, boxes, _ = _contract_batch(6, 37)
    assert (
        occlude_batch(images, boxes, degree=0.3, kind="circles", generator=_gen(1)).people is None
    )
    res = occlude_batch(images, boxes, degree=0.3, kind=occ.Objects(bank), generator=_gen(1))
    assert res.people is None and res.kinds == ("objects",) * 6
    # The same draws as People make: the same pixels, without the people's rows.
    twin = occlude_batch(images, boxes, degree=0.3, kind=occ.People(bank, count=(1, 7),
                         size=(0.2, 1.0)), generator=_gen(1))  # fmt: skip
    assert torch.equal(res.images, twin.images) and torch.equal(res.masks, twin.masks)


def test_aimed_people(people):
    person = np.array(pg.LAYOUT)
    images, boxes, targets = _contract_batch(30, 38)
    b = boxes.double()
    xy = b[:, None, :2] + torch.from_numpy(person) * (b[:, None, 2:] - b[:, None, :2])
    kp = torch.cat([xy, torch.full((30, 17, 1), 2.0, dtype=torch.float64)], 2)
    res = occlude_batch(images, boxes, degree=targets, kind=people, aim=occ.Aim("legs"),
                        keypoints=kp, generator=_gen(15))  # fmt: skip
    _check_contract((res.degrees.double() - targets).abs().numpy())
    assert all(a is not None and set(a) <= set(range(11, 17)) for a in res.aimed)
    # Each person's anchor, its deepest opaque pixel, sits on its joint: the joint is covered.
    covered = 0
    for i, aimed in enumerate(res.aimed):
        for j, joint in enumerate(aimed):
            x, y = (math.floor(float(c)) for c in kp[i, joint, :2])
            covered += bool(res.people.masks[i, j, y, x])
    assert covered >= 0.9 * sum(len(a) for a in res.aimed)
    _check_people(res, people.bank)


def _h36m_bank(path: Path) -> Path:
    with BankWriter(path, "test", {"people": True}, skeleton=H36M) as w:
        rgba, kp = pg.figure(100, 60)
        w.add(segment_id="h/0", image_id="h0", object_index=0, class_name="person",
              box=(0, 0, rgba.shape[1], rgba.shape[0]), area=int((rgba[..., 3] > 0).sum()),
              rgba=rgba, keypoints=kp)  # fmt: skip
        w.commit({})
    return path


def test_bad_input_is_refused_naming_it(people, bank, object_bank, tmp_path):
    images, boxes, _ = _contract_batch(2, 39)
    with pytest.raises(ValueError, match=r"kind='people'.*People\(bank\)"):
        occlude_batch(images, boxes, degree=0.3, kind="people")
    with pytest.raises(ValueError, match=r"kind='people'.*bank=.*objects.*People\("):
        occlude_batch(images, boxes, degree=0.3, kind="people", bank=bank.path)
    with pytest.raises(ValueError, match=r"kind=\['circles', 'people'\].*People\("):
        occlude_batch(images, boxes, degree=0.3, kind=["circles", "people"], bank=bank.path)
    with pytest.raises(ValueError, match=r"object bank.*People needs a people bank"):
        occ.People(object_bank)
    with pytest.raises(ValueError, match="bank"):
        occlude_batch(images, boxes, degree=0.3, kind=people, bank=bank.path)
    other = occ.People(_h36m_bank(tmp_path / "h36m"))
    with pytest.raises(ValueError, match=r"kind.*skeletons.*coco.*h36m"):
        occlude_batch(images, boxes, degree=0.3, kind=occ.Mixture([people, other]))


# -- CUDA -----------------------------------------------------------------------------------------


@CUDA
def test_people_on_cuda_tensors(people, bank):
    images, boxes, targets = _contract_batch(120, 40, device="cuda")
    res = occlude_batch(images, boxes, degree=targets, kind=people, generator=_gen(16, "cuda"))
    assert res.people.keypoints.device.type == "cuda" and res.people.masks.device.type == "cuda"
    _check_contract((res.degrees.double() - targets).abs().cpu().numpy())
    cpu = BatchOcclusion(res.images.cpu(), res.masks.cpu(), res.degrees.cpu(), res.boxes.cpu(),
                         res.targets.cpu(), res.kinds, people=res.people.to("cpu"))  # fmt: skip
    _check_people(cpu, bank)
