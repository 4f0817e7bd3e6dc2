"""occluders.torch.occlude_batch(aim=, keypoints=): each sample's shapes centred on its joints."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.torch import BatchOcclusion, occlude_batch  # noqa: E402

H, W = 176, 192
KINDS = ["circles", "rectangle", "rectangles", "bars", "mixture", "objects"]
# A standing person in relative box coordinates, COCO-17 order.
PERSON = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),
    (0.63, 0.95), (0.37, 0.95),
])  # fmt: skip
LEFT_ANKLE, NOSE, RIGHT_WRIST = 15, 0, 10

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A generated bank of four opaque ellipses (tests/bankgen.py)."""
    from bankgen import write_bank

    path = tmp_path_factory.mktemp("aimbank") / "bank"
    write_bank(path)
    return path


def _kind(name, bank_path):
    if name == "objects":
        return occ.Objects(bank_path)
    if name == "mixture":  # the geometric kinds and objects
        return occ.build_occluder("mixture", bank_path)
    return name


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _batch(b: int, seed: int):
    """Images, boxes of at least 64x64 (some past the image), keypoints (B, 17, 3), targets."""
    rng = np.random.default_rng(seed)
    images = torch.from_numpy(rng.integers(1, 256, (b, 3, H, W), dtype=np.uint8))
    boxes, points = [], []
    for _ in range(b):
        w, h = rng.integers(64, 150), rng.integers(90, 190)
        x0, y0 = rng.integers(-10, W - w + 10), rng.integers(-10, H - h + 10)
        boxes.append((x0, y0, x0 + w, y0 + h))
        points.append(PERSON * (w, h) + (x0, y0))
    kp = np.concatenate([np.stack(points), np.full((b, 17, 1), 2.0)], 2)
    targets = torch.from_numpy(rng.uniform(0.05, 0.7, b))
    return images, torch.tensor(boxes), torch.from_numpy(kp), targets


def _inside(res, kp):
    """(B, K) bool: the joints whose pixel is inside their sample's clipped box."""
    x, y = kp[..., 0], kp[..., 1]
    bx = res.boxes.double()[:, None]
    return (x >= bx[..., 0]) & (x < bx[..., 2]) & (y >= bx[..., 1]) & (y < bx[..., 3])


def _covered(masks, kp):
    """(B, K) bool: whether each joint's pixel is occluded (False outside the image)."""
    b, k = kp.shape[:2]
    col, row = kp[..., 0].floor().long(), kp[..., 1].floor().long()
    ok = (col >= 0) & (col < masks.shape[2]) & (row >= 0) & (row < masks.shape[1])
    i = torch.arange(b)[:, None].expand(b, k)
    return ok & masks[i, row.clamp(0, masks.shape[1] - 1), col.clamp(0, masks.shape[2] - 1)]


def _check(res, targets):
    """Each degree is exactly its mask's mean in its box; return the errors."""
    for i in range(res.masks.shape[0]):
        x0, y0, x1, y1 = res.boxes[i].tolist()
        inside = res.masks[i, y0:y1, x0:x1].double().mean()
        assert math.isclose(float(res.degrees[i]), float(inside), rel_tol=1e-6)
    return (res.degrees.double() - targets).abs().numpy()


# -- the degree contract -------------------------------------------------------------------------


@pytest.mark.parametrize("name", KINDS)
def test_degree_contract_when_aimed(bank_path, name):
    aim = occ.Aim(["legs", "right_arm"], jitter=0.02)
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for seed in range(2):
            images, boxes, kp, targets = _batch(100, seed)
            res = occlude_batch(
                images, boxes, degree=targets, kind=_kind(name, bank_path), aim=aim,
                keypoints=kp, generator=_gen(seed),
            )  # fmt: skip
            errors.append(_check(res, targets))
            assert len(res.aimed) == 100
            for aimed, usable in zip(res.aimed, _inside(res, kp), strict=True):
                assert aimed is not None and len(aimed) >= 1
                allowed = {j for j in aim.indices if bool(usable[j])}
                assert set(aimed) <= allowed
    errors = np.concatenate(errors)
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-5:]
    assert errors.max() <= 0.02


def test_the_shape_counts_of_aimed_samples_are_the_kinds():
    images, boxes, kp, targets = _batch(200, 4)
    for kind in (occ.Circles(count=(2, 4)), occ.Rectangles(count=3), occ.Bars(count=(1, 2))):
        res = occlude_batch(images, boxes, degree=targets, kind=kind, aim=occ.Aim("all"),
                            keypoints=kp, generator=_gen(0))  # fmt: skip
        counts = {len(a) for a in res.aimed}
        lo, hi = kind.count
        assert counts == set(range(lo, hi + 1)), (kind, counts)
    res = occlude_batch(images, boxes, degree=targets, kind="rectangle", aim=occ.Aim("all"),
                        keypoints=kp, generator=_gen(0))  # fmt: skip
    assert {len(a) for a in res.aimed} == {1}


# -- where the shapes go -------------------------------------------------------------------------


@pytest.mark.parametrize("name", KINDS)
def test_the_chosen_joint_is_covered_far_more_often_than_others(bank_path, name):
    images, boxes, kp, _ = _batch(120, 5)
    res = occlude_batch(
        images, boxes, degree=0.08, kind=_kind(name, bank_path), aim=occ.Aim("left_ankle"),
        keypoints=kp, generator=_gen(1),
    )  # fmt: skip
    inside = _inside(res, kp)
    covered = _covered(res.masks, kp)
    aimed = torch.tensor([a is not None for a in res.aimed])
    assert torch.equal(aimed, inside[:, LEFT_ANKLE])
    assert bool(covered[aimed, LEFT_ANKLE].all())  # centred on it, every time
    for other in (NOSE, RIGHT_WRIST):
        seen = inside[:, other] & aimed
        assert float(covered[seen, other].double().mean()) <= 0.25, other
    plain = occlude_batch(images, boxes, degree=0.08, kind=_kind(name, bank_path),
                          generator=_gen(1))  # fmt: skip
    on_box = _covered(plain.masks, kp)[aimed, LEFT_ANKLE].double().mean()
    assert float(on_box) <= 0.3  # on the box it is covered by chance only


def test_aimed_rectangles_are_pushed_back_into_the_box_over_their_joint():
    """A joint at the box's edge: the rectangle is inside the box and covers the joint."""
    images, boxes, kp, targets = _batch(60, 6)
    kp = kp.clone()
    bx = boxes.double()
    kp[:, 0, 0], kp[:, 0, 1] = bx[:, 2].clamp(max=W) - 0.5, bx[:, 3].clamp(max=H) - 0.5
    for kind in ("rectangle", "rectangles"):
        res = occlude_batch(images, boxes, degree=targets, kind=kind, aim=occ.Aim(0),
                            keypoints=kp, generator=_gen(2))  # fmt: skip
        assert bool(_covered(res.masks, kp)[:, 0].all()), kind
        for i in range(60):  # nothing outside the box
            x0, y0, x1, y1 = res.boxes[i].tolist()
            assert int(res.masks[i].sum()) == int(res.masks[i, y0:y1, x0:x1].sum())


def test_the_prior_sets_the_proportions_of_the_joints():
    images, boxes, kp, _ = _batch(200, 7)
    aim = occ.Aim(["left_wrist", "right_ankle"], prior={"left_wrist": 3, "right_ankle": 1})
    res = occlude_batch(images, boxes, degree=0.1, kind=occ.Circles(count=4), aim=aim,
                        keypoints=kp, generator=_gen(3))  # fmt: skip
    picks = [j for a in res.aimed if a is not None for j in a]
    assert set(picks) == {9, 16} and len(picks) >= 600
    assert 0.70 <= picks.count(9) / len(picks) <= 0.80


def test_jitter_moves_the_shapes_off_their_joints():
    images, boxes, kp, _ = _batch(100, 8)
    still = occlude_batch(images, boxes, degree=0.03, kind=occ.Circles(count=1),
                          aim=occ.Aim("nose"), keypoints=kp, generator=_gen(4))  # fmt: skip
    moved = occlude_batch(images, boxes, degree=0.03, kind=occ.Circles(count=1),
                          aim=occ.Aim("nose", jitter=0.3), keypoints=kp,
                          generator=_gen(4))  # fmt: skip
    assert bool(_covered(still.masks, kp)[:, NOSE].all())
    assert float(_covered(moved.masks, kp)[:, NOSE].double().mean()) < 0.7


# -- missing joints and the fallback to the box --------------------------------------------------


def test_missing_joints_are_never_aimed_at():
    images, boxes, kp, targets = _batch(80, 9)
    kp = kp.clone()
    kp[::2, 13, 2] = 0  # left knee not labelled on even samples
    kp[1::2, 15, :2] = math.nan  # left ankle unknown on odd samples
    kp[:, 11, 0] = -50.0  # left hip outside every box
    res = occlude_batch(images, boxes, degree=targets, kind="circles",
                        aim=occ.Aim("left_leg"), keypoints=kp, generator=_gen(5))  # fmt: skip
    for i, aimed in enumerate(res.aimed):
        left = {15} if i % 2 == 0 else {13}
        usable = {j for j in left if bool(_inside(res, kp)[i, j])}
        if usable:
            assert aimed is not None and set(aimed) <= usable
        else:
            assert aimed is None


def test_a_batch_with_no_joint_left_is_the_unaimed_call():
    images, boxes, kp, targets = _batch(24, 10)
    kp = kp.clone()
    kp[:, 11:, 2] = 0  # no leg joint labelled
    for name in ("circles", "rectangles", occ.Circles(fill="noise")):
        aimed = occlude_batch(images, boxes, degree=targets, kind=name, aim=occ.Aim("legs"),
                              keypoints=kp, generator=_gen(6))  # fmt: skip
        plain = occlude_batch(images, boxes, degree=targets, kind=name, generator=_gen(6))
        assert aimed.aimed == (None,) * 24 and plain.aimed == (None,) * 24
        assert torch.equal(aimed.images, plain.images) and torch.equal(aimed.masks, plain.masks)
        assert torch.equal(aimed.degrees, plain.degrees)


def test_samples_with_no_joint_left_are_occluded_as_without_an_aim(bank_path):
    """In a batch where others are aimed, their shapes are the unaimed call's."""
    images, boxes, kp, targets = _batch(40, 11)
    kp = kp.clone()
    kp[::3, :, 2] = 0  # every third sample: nothing labelled
    for name in ("circles", "rectangle", "rectangles", "bars", "mixture"):
        kind = _kind(name, bank_path)
        aimed = occlude_batch(images, boxes, degree=targets, kind=kind, aim=occ.Aim("all"),
                              keypoints=kp, generator=_gen(7))  # fmt: skip
        plain = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(7))
        for i in range(40):
            assert (aimed.aimed[i] is None) == (i % 3 == 0)
        fallback = torch.arange(0, 40, 3)
        assert torch.equal(aimed.masks[fallback], plain.masks[fallback]), name
        assert aimed.kinds == plain.kinds
        assert not torch.equal(aimed.masks, plain.masks)


def test_zero_targets_have_no_aimed_joints():
    images, boxes, kp, _ = _batch(6, 12)
    targets = torch.tensor([0.0, 0.3, 0.0, 0.2, 0.1, 0.0], dtype=torch.float64)
    res = occlude_batch(images, boxes, degree=targets, kind="bars", aim=occ.Aim("torso"),
                        keypoints=kp, generator=_gen(8))  # fmt: skip
    assert [a is None for a in res.aimed] == [True, False, True, False, False, True]
    assert int(res.masks[targets == 0].sum()) == 0


def test_aimed_on_regions_the_degree_is_the_regions():
    images, boxes, kp, targets = _batch(40, 22)
    regions = torch.zeros((40, H, W), dtype=torch.bool)
    for i, (x0, y0, x1, y1) in enumerate(occ.clip_box(tuple(bx), (H, W)) for bx in boxes.tolist()):
        regions[i, y0:y1, x0 + (x1 - x0) // 4 : x1 - (x1 - x0) // 4] = True  # the middle half
    res = occlude_batch(images, boxes, degree=targets, kind="rectangles", region=regions,
                        aim=occ.Aim("legs"), keypoints=kp, generator=_gen(12))  # fmt: skip
    covered = (res.masks & regions).sum((1, 2)) / regions.sum((1, 2))
    assert torch.equal(res.degrees, covered.float())
    assert float(((res.degrees.double() - targets).abs() <= 0.005).double().mean()) >= 0.95
    assert all(a is not None and set(a) <= set(occ.Aim("legs").indices) for a in res.aimed)


# -- the neighbourhood of the joints -------------------------------------------------------------


@pytest.mark.parametrize("name", ["circles", "rectangle", "rectangles", "bars", "mixture"])
def test_joint_radius_measures_the_degree_on_the_joints_neighbourhood(name):
    images, boxes, kp, targets = _batch(60, 13)
    aim = occ.Aim("left_knee")
    res = occlude_batch(images, boxes, degree=targets, kind=name, aim=aim, keypoints=kp,
                        joint_radius=0.4, generator=_gen(9))  # fmt: skip
    assert res.regions is not None
    for i in range(60):
        box = tuple(res.boxes[i].tolist())
        region = aim.region((H, W), kp[i].numpy(), box, radius=0.4)
        assert torch.equal(res.regions[i], torch.from_numpy(region))
        covered = float(res.masks[i][res.regions[i]].double().mean())
        assert math.isclose(float(res.degrees[i]), covered, rel_tol=1e-6)
    big = res.regions.sum((1, 2)) >= 4096
    errors = (res.degrees.double() - targets).abs()[big]
    assert big.sum() >= 40 and float((errors <= 0.005).double().mean()) >= 0.99
    assert bool((res.box_degrees < res.degrees).all())


def test_with_joint_radius_a_sample_with_no_joint_left_is_not_occluded():
    images, boxes, kp, targets = _batch(8, 14)
    kp = kp.clone()
    kp[2, 13, 2] = 0
    kp[5, 13, 0] = math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        res = occlude_batch(images, boxes, degree=targets, kind="circles",
                            aim=occ.Aim("left_knee"), keypoints=kp, joint_radius=0.2,
                            generator=_gen(10))  # fmt: skip
    for i in (2, 5):
        assert res.aimed[i] is None and float(res.degrees[i]) == 0.0
        assert int(res.masks[i].sum()) == 0 and int(res.regions[i].sum()) == 0
    assert all(res.aimed[i] is not None for i in (0, 1, 3, 4, 6, 7))


# -- arguments -----------------------------------------------------------------------------------


def test_bad_arguments_are_refused_by_name():
    images, boxes, kp, _ = _batch(4, 15)
    call = dict(degree=0.3, kind="circles", generator=_gen())
    aim = occ.Aim("legs")
    for bad in (kp[..., 0], kp[..., :1], kp[None], kp.reshape(4, -1)):
        with pytest.raises(ValueError, match=r"keypoints.*\(B, K, 2\) or \(B, K, 3\)"):
            occlude_batch(images, boxes, aim=aim, keypoints=bad, **call)
    with pytest.raises(ValueError, match=r"keypoints.*4"):
        occlude_batch(images, boxes, aim=aim, keypoints=kp[:3], **call)
    with pytest.raises(TypeError, match="keypoints"):
        occlude_batch(images, boxes, aim=aim, keypoints="joints", **call)
    with pytest.raises(TypeError, match="keypoints"):
        occlude_batch(images, boxes, aim=aim, **call)
    for bad in ("legs", {"joints": "legs"}, 3):
        with pytest.raises(TypeError, match=r"aim must be an occluders\.Aim"):
            occlude_batch(images, boxes, aim=bad, keypoints=kp, **call)
    with pytest.raises(ValueError, match="keypoints have 5 rows"):
        occlude_batch(images, boxes, aim=aim, keypoints=kp[:, :5], **call)
    with pytest.raises(ValueError, match=r"joint_radius.*aim"):
        occlude_batch(images, boxes, keypoints=kp, joint_radius=0.1, **call)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="joint_radius"):
            occlude_batch(images, boxes, aim=aim, keypoints=kp, joint_radius=bad, **call)
    with pytest.raises(TypeError, match="joint_radius"):
        occlude_batch(images, boxes, aim=aim, keypoints=kp, joint_radius="0.1", **call)
    region = torch.ones((4, H, W), dtype=torch.bool)
    with pytest.raises(ValueError, match="joint_radius and region"):
        occlude_batch(images, boxes, aim=aim, keypoints=kp, joint_radius=0.1, region=region,
                      **call)  # fmt: skip
    with pytest.raises(TypeError, match="boxes"):
        occlude_batch(images, None, aim=aim, keypoints=kp, joint_radius=0.1, **call)


def test_inputs_are_not_modified():
    images, boxes, kp, targets = _batch(8, 16)
    kp[0, 3, 2] = 0
    kp_np = kp.numpy().copy()
    before = (images.clone(), boxes.clone(), kp.clone(), targets.clone())
    occlude_batch(images, boxes, degree=targets, kind="rectangles", aim=occ.Aim("all"),
                  keypoints=kp, joint_radius=0.2, generator=_gen())  # fmt: skip
    as_array = kp.numpy().copy()
    occlude_batch(images, boxes, degree=targets, kind="circles", aim=occ.Aim("all", jitter=0.1),
                  keypoints=as_array, generator=_gen())  # fmt: skip
    for a, b in zip(before, (images, boxes, kp, targets), strict=True):
        assert torch.equal(a, b)
    assert np.array_equal(as_array, kp_np)


def test_keypoints_as_arrays_lists_and_two_columns():
    images, boxes, kp, targets = _batch(6, 17)
    aim = occ.Aim("arms", jitter=0.05)
    ref = occlude_batch(images, boxes, degree=targets, kind="bars", aim=aim,
                        keypoints=kp[..., :2], generator=_gen(11))  # fmt: skip
    for same in (kp.numpy(), kp.float(), kp.tolist(), kp[..., :2].numpy()):
        res = occlude_batch(images, boxes, degree=targets, kind="bars", aim=aim,
                            keypoints=same, generator=_gen(11))  # fmt: skip
        assert res.aimed == ref.aimed and torch.equal(res.masks, ref.masks)


def test_a_seeded_generator_makes_aimed_calls_reproducible():
    images, boxes, kp, _ = _batch(16, 18)
    aim = occ.Aim(["head", "legs"], jitter=0.05)

    def call(seed):
        return occlude_batch(images, boxes, degree=(0.1, 0.5), kind="mixture", aim=aim,
                             keypoints=kp, generator=_gen(seed))  # fmt: skip

    a, b, c = call(3), call(3), call(4)
    assert a.aimed == b.aimed and torch.equal(a.images, b.images)
    assert torch.equal(a.masks, b.masks) and torch.equal(a.degrees, b.degrees)
    assert a.aimed != c.aimed


def test_an_empty_batch_passes_through():
    images = torch.zeros((0, 3, H, W), dtype=torch.uint8)
    kp = torch.zeros((0, 17, 3))
    res = occlude_batch(images, torch.zeros((0, 4)), degree=0.3, kind="circles",
                        aim=occ.Aim("legs"), keypoints=kp, generator=_gen())  # fmt: skip
    assert res.images.shape == images.shape and res.aimed == ()
    res = occlude_batch(images, [], degree=0.3, kind="rectangles", aim=occ.Aim("legs"),
                        keypoints=np.zeros((0, 17, 2)), joint_radius=0.1)  # fmt: skip
    assert res.masks.shape == (0, H, W) and res.aimed == ()
    with pytest.raises(ValueError, match="keypoints"):
        occlude_batch(images, [], degree=0.3, kind="circles", aim=occ.Aim("legs"),
                      keypoints=torch.zeros((1, 17, 3)))  # fmt: skip


def test_without_an_aim_nothing_is_aimed_and_the_result_class_stays_compatible():
    images, boxes, kp, _ = _batch(3, 19)
    res = occlude_batch(images, boxes, degree=0.2, kind="circles", keypoints=kp, generator=_gen())
    assert res.aimed == (None, None, None)
    fields = {f.name: getattr(res, f.name) for f in dataclasses.fields(res) if f.name != "aimed"}
    again = BatchOcclusion(**fields)
    assert again.aimed == (None, None, None) and torch.equal(again.box_degrees, res.degrees)
    positional = BatchOcclusion(res.images, res.masks, res.degrees, res.boxes, res.targets,
                                res.kinds)  # fmt: skip
    assert positional.aimed == (None, None, None) and positional.regions is None


# -- on a GPU ------------------------------------------------------------------------------------

CUDA = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)"
)


@CUDA
@pytest.mark.parametrize("name", KINDS)
def test_degree_contract_when_aimed_on_cuda(bank_path, name):
    images, boxes, kp, targets = _batch(100, 20)
    aim = occ.Aim(["legs", "head"], jitter=0.02)
    res = occlude_batch(
        images.cuda(), boxes.cuda(), degree=targets.cuda(), kind=_kind(name, bank_path),
        aim=aim, keypoints=kp.cuda(), generator=torch.Generator("cuda").manual_seed(0),
    )  # fmt: skip
    cpu = BatchOcclusion(**{
        f.name: (v.cpu() if isinstance(v := getattr(res, f.name), torch.Tensor) else v)
        for f in dataclasses.fields(res)
    })  # fmt: skip
    errors = _check(cpu, targets)
    assert np.mean(errors <= 0.005) >= 0.99
    for aimed, usable in zip(cpu.aimed, _inside(cpu, kp), strict=True):
        assert aimed is not None and set(aimed) <= {j for j in aim.indices if bool(usable[j])}
    covered = _covered(cpu.masks, kp)
    hits = [bool(covered[i, j]) for i, a in enumerate(cpu.aimed) for j in a[:1]]
    assert np.mean(hits) >= 0.9


@CUDA
def test_joint_radius_on_cuda_gives_the_cpu_regions():
    images, boxes, kp, targets = _batch(20, 21)
    aim = occ.Aim("right_knee")
    on_cpu = occlude_batch(images, boxes, degree=targets, kind="circles", aim=aim, keypoints=kp,
                           joint_radius=0.2, generator=_gen())  # fmt: skip
    on_gpu = occlude_batch(images.cuda(), boxes.cuda(), degree=targets.cuda(), kind="circles",
                           aim=aim, keypoints=kp.cuda(), joint_radius=0.2,
                           generator=torch.Generator("cuda").manual_seed(0))  # fmt: skip
    assert torch.equal(on_gpu.regions.cpu(), on_cpu.regions)
    assert bool(((on_gpu.degrees.cpu().double() - targets).abs() <= 0.005).all())
