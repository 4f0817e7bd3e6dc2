"""occluders.torch under hostile use: distributed seeding, bad inputs, and one rule everywhere.

The batch, the v2 transform and the dataset wrapper must agree on what they accept (dtypes,
boxes, canvas sizes, layouts, autograd), refuse the rest with a ValueError or TypeError that
names the argument, and give each ``torch.distributed`` rank its own occlusions.
"""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torchvision = pytest.importorskip("torchvision")

from torchvision import tv_tensors as tv  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.torch import (  # noqa: E402
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    DictItems,
    Occlude,
    OccludedDataset,
    occlude_batch,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W = 64, 80
BOX = (8, 6, 72, 58)
POLICY = occ.RandomOcclusion("circles", degree=0.3, p=1.0)
TV_VERSION = tuple(int(v) for v in torchvision.__version__.split("+")[0].split(".")[:2])


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _batch(b=2, dtype=torch.uint8, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(1, 256, (b, 3, H, W), generator=g, dtype=torch.uint8)
    if dtype == torch.uint16:
        images = (images.to(torch.int32) * 257).to(torch.uint16)
    elif dtype != torch.uint8:
        images = images.to(dtype) / 255
    return images, torch.tensor([BOX] * b)


def _sample(boxes=(BOX,), image=None, **extra):
    image = _batch(1)[0][0] if image is None else image
    sample = {"image": tv.Image(image)}
    if boxes is not None:
        sample["boxes"] = tv.BoundingBoxes(list(boxes), format="XYXY", canvas_size=(H, W))
    sample.update(extra)
    return sample


def _occlude(**kwargs):
    kwargs.setdefault("kind", "circles")
    kwargs.setdefault("degree", 0.3)
    kwargs.setdefault("p", 1.0)
    return Occlude(generator=_gen(kwargs.pop("seed", 0)), **kwargs)


# -- distributed ranks draw their own occlusions ----------------------------------------------

_RANK_SCRIPT = textwrap.dedent(
    """
    import datetime, sys
    import torch
    import torch.distributed as dist
    from torch.utils.data import DataLoader, Dataset
    from torch.utils.data.distributed import DistributedSampler
    from torchvision import tv_tensors
    from occluders.torch import Occlude, occlude_batch

    class Images(Dataset):
        def __init__(self, n):
            self.n = n
            self.occlude = Occlude(kind="circles", degree=(0.2, 0.5), p=1.0, return_mask=True)

        def __len__(self):
            return self.n

        def __getitem__(self, i):
            image = tv_tensors.Image(torch.full((3, 24, 24), i, dtype=torch.uint8))
            return self.occlude({"image": image})["occlusion_mask"]

    def masks(rank, workers, context=None):
        torch.manual_seed(0)
        dataset = Images(16)
        sampler = DistributedSampler(dataset, num_replicas=2, rank=rank, shuffle=False)
        loader = DataLoader(
            dataset, batch_size=4, sampler=sampler, num_workers=workers,
            multiprocessing_context=context,
        )
        return torch.cat(list(loader))

    def batch_masks():
        torch.manual_seed(0)
        images = torch.zeros(4, 3, 24, 24, dtype=torch.uint8)
        boxes = torch.tensor([[0, 0, 24, 24]] * 4)
        return occlude_batch(images, boxes, degree=(0.2, 0.5), kind="circles").masks

    if __name__ == "__main__":  # not in workers, where they are spawned
        rank, init, path = int(sys.argv[1]), sys.argv[2], sys.argv[3]
        result = {"single": masks(rank, 0), "single_batch": batch_masks()}
        dist.init_process_group(
            "gloo", init_method=init, rank=rank, world_size=2,
            timeout=datetime.timedelta(seconds=60),
        )
        for workers in (0, 2):
            result[workers] = (masks(rank, workers), masks(rank, workers))
        result["spawn"] = masks(rank, 2, "spawn")  # workers without the process group
        result["batch"] = (batch_masks(), batch_masks())
        dist.barrier()
        dist.destroy_process_group()
        torch.save(result, path)
    """
)


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch without distributed")
def test_each_distributed_rank_draws_its_own_occlusions_reproducibly(tmp_path):
    script = tmp_path / "rank.py"
    script.write_text(_RANK_SCRIPT)
    init = (tmp_path / "rendezvous").as_uri()  # a file store: nothing but localhost
    # The ranks import the occluders this test imported, wherever they come from.
    root = str(Path(occ.__file__).resolve().parents[1])
    path = os.pathsep.join(part for part in (root, os.environ.get("PYTHONPATH")) if part)
    env = {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1"}
    if sys.platform == "linux":
        env.setdefault("GLOO_SOCKET_IFNAME", "lo")  # the loopback, whatever the hostname says
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(rank), init, str(tmp_path / f"rank{rank}.pt")],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for rank in (0, 1)
    ]
    try:
        logs = [p.communicate(timeout=240)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert [p.returncode for p in procs] == [0, 0], logs
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    for workers in (0, 2):
        (a, again_a), (b, again_b) = r0[workers], r1[workers]
        assert a.shape == b.shape == (8, 24, 24)
        assert torch.equal(a, again_a) and torch.equal(b, again_b)  # reproducible per rank
        assert a.any() and b.any()
        # Position by position, the ranks' occlusions differ (the images differ too).
        assert not any(torch.equal(x, y) for x, y in zip(a, b, strict=True)), workers
    # Spawned workers draw as forked ones: they know their rank too.
    assert torch.equal(r0["spawn"], r0[2][0]) and torch.equal(r1["spawn"], r1[2][0])
    # Rank 0 draws what one process does; rank 1 its own stream.
    assert torch.equal(r0[0][0], r0["single"]) and not torch.equal(r1[0][0], r1["single"])
    (a, again_a), (b, again_b) = r0["batch"], r1["batch"]
    assert torch.equal(a, again_a) and torch.equal(b, again_b)
    assert not any(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert torch.equal(a, r0["single_batch"])


# -- channel-last tensors are refused with the numpy path's hint -------------------------------


def test_the_dataset_refuses_a_channel_last_tensor_with_the_hint():
    items = [{"image": torch.zeros(80, 60, 3, dtype=torch.uint8)}]
    with pytest.raises(ValueError, match=r"looks channel-last \(H, W, C\).*permute\(2, 0, 1\)"):
        OccludedDataset(items, POLICY, seed=0)[0]
    # A (C, H, W) tensor of the same pixels is fine.
    out = OccludedDataset([{"image": torch.zeros(3, 80, 60, dtype=torch.uint8)}], POLICY, seed=0)[0]
    assert out["occlusion_mask"].shape == (80, 60)


def test_the_transform_and_the_batch_refuse_channel_last_tensors_alike():
    with pytest.raises(ValueError, match=r"looks channel-last \(H, W, C\)"):
        _occlude()(torch.zeros(80, 60, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"looks channel-last \(B, H, W, C\)"):
        occlude_batch(
            torch.zeros(2, 80, 60, 3, dtype=torch.uint8),
            torch.tensor([[0, 0, 3, 60]] * 2),
            degree=0.3,
            kind="circles",
        )


# -- one rule for a degree list, whatever the batch size ---------------------------------------


@pytest.mark.parametrize("b", [2, 3])
def test_a_degree_list_is_a_range_for_every_batch_size(b):
    images, boxes = _batch(b)
    as_list = occlude_batch(images, boxes, degree=[0.1, 0.6], kind="circles", generator=_gen(1))
    as_tuple = occlude_batch(images, boxes, degree=(0.1, 0.6), kind="circles", generator=_gen(1))
    assert torch.equal(as_list.targets, as_tuple.targets)
    assert torch.equal(as_list.masks, as_tuple.masks)
    assert bool(((as_list.targets >= 0.1) & (as_list.targets <= 0.6)).all())


@pytest.mark.parametrize("b", [2, 3])
def test_per_sample_degrees_are_a_tensor_or_an_array(b):
    images, boxes = _batch(b)
    values = [0.1, 0.6, 0.3][:b]
    for degree in (torch.tensor(values), np.array(values)):
        res = occlude_batch(images, boxes, degree=degree, kind="circles", generator=_gen(1))
        assert torch.allclose(res.targets, torch.tensor(values))


def test_a_degree_list_of_other_than_two_values_is_refused():
    images, boxes = _batch(3)
    with pytest.raises(ValueError, match=r"degree.*range \(lo, hi\).*got 3 values.*\(B,\) tensor"):
        occlude_batch(images, boxes, degree=[0.1, 0.6, 0.3], kind="circles")
    with pytest.raises(ValueError, match=r"shape \(B,\) = \(3,\)"):
        occlude_batch(images, boxes, degree=np.array([0.1, 0.6]), kind="circles")


# -- raw torch and numpy errors become errors that name the argument ---------------------------


def test_out_with_overlapping_memory_is_refused():
    images, boxes = _batch(2)
    expanded = torch.zeros(1, 3, H, W, dtype=torch.uint8).expand(2, -1, -1, -1)
    with pytest.raises(ValueError, match=r"out must not have overlapping memory"):
        occlude_batch(images, boxes, degree=0.3, kind="circles", out=expanded)
    # Strided but not overlapping is fine: a channels-last buffer.
    out = torch.empty_like(images, memory_format=torch.channels_last)
    res = occlude_batch(images, boxes, degree=0.3, kind="circles", out=out, generator=_gen())
    assert res.images is out
    plain = occlude_batch(images, boxes, degree=0.3, kind="circles", generator=_gen())
    assert torch.equal(out, plain.images)


def test_a_complex_visibility_is_refused():
    keypoints = tv.KeyPoints([[20.0, 20.0], [40.0, 30.0]], canvas_size=(H, W))
    visibility = torch.tensor([2, 2], dtype=torch.complex64)
    sample = _sample(keypoints=keypoints, visibility=visibility)
    with pytest.raises(TypeError, match=r"'visibility' must be bool, integer or float.*complex"):
        _occlude(degree=0.9, kind="rectangle")(sample)


def test_set_epoch_beyond_the_shared_int64_is_refused():
    ds = OccludedDataset([{"image": np.zeros((H, W, 3), np.uint8)}], POLICY, seed=0)
    message = r"epoch must be .* below 2\*\*63; got 9223372036854775808"
    with pytest.raises(ValueError, match=message):
        ds.set_epoch(2**63)
    ds.set_epoch(2**63 - 1)
    assert ds.epoch == 2**63 - 1


def test_a_one_tuple_item_is_occluded_over_the_whole_image():
    image = np.full((H, W, 3), 200, np.uint8)
    out = OccludedDataset([(image,)], POLICY, seed=0)[0]
    assert len(out) == 3  # (image, mask, degree): no box was there to keep
    occluded, mask, degree = out
    assert occluded.shape == image.shape and mask.shape == (H, W)
    assert abs(degree - 0.3) <= 0.005 and degree == degree_of_occlusion(mask, (0, 0, W, H))


def test_a_too_short_tuple_item_names_the_missing_position():
    from occluders.torch import TupleItems

    with pytest.raises(ValueError, match=r"TupleItems\(image=2\).*2 values"):
        OccludedDataset([(np.zeros((H, W, 3), np.uint8), None)], POLICY, adapter=TupleItems(2))[0]


@pytest.mark.parametrize("bbox", [[1, 2, 3], (1, 2, 3, 4, 5), "abcd", [1, 2, None, 4]])
def test_an_xywh_box_that_is_not_four_numbers_is_refused(bbox):
    items = [{"image": np.zeros((H, W, 3), np.uint8), "bbox": bbox}]
    ds = OccludedDataset(items, POLICY, seed=0, adapter=DictItems(bbox_format="xywh"))
    with pytest.raises(TypeError, match=r"bbox must be 4 numbers \(x, y, w, h\)"):
        ds[0]


def test_ragged_or_non_numeric_keypoints_are_refused():
    image = np.zeros((H, W, 3), np.uint8)
    ragged = OccludedDataset([{"image": image, "keypoints": [[1, 2], [3]]}], POLICY, seed=0)
    with pytest.raises(ValueError, match=r"keypoints must be .*rectangular"):
        ragged[0]
    strings = OccludedDataset([{"image": image, "keypoints": [["a", "b"]]}], POLICY, seed=0)
    with pytest.raises(TypeError, match=r"keypoints must be numbers; got .*<U1"):
        strings[0]


# -- one behaviour for each across the entry points --------------------------------------------


def test_the_batch_refuses_bounding_boxes_of_another_canvas_as_the_transform_does():
    images, _ = _batch(2)
    boxes = tv.BoundingBoxes([BOX] * 2, format="XYXY", canvas_size=(100, 100))
    message = r"BoundingBoxes have canvas_size \(100, 100\) but the image is \(64, 80\) \(H, W\)"
    with pytest.raises(ValueError, match=message):
        occlude_batch(images, boxes, degree=0.3, kind="circles")
    sample = _sample()
    sample["boxes"] = tv.BoundingBoxes([BOX], format="XYXY", canvas_size=(100, 100))
    with pytest.raises(ValueError, match=message):
        _occlude()(sample)


def test_a_reversed_box_is_refused_everywhere_and_an_empty_one_skipped_by_the_transform():
    reversed_box = (50, 40, 10, 10)
    message = r"boxes\[1\] = \(50\.0, 40\.0, 10\.0, 10\.0\) is reversed"
    with pytest.raises(ValueError, match=message):
        _occlude(people="all", return_mask=True)(_sample(boxes=(BOX, reversed_box)))
    images, _ = _batch(2)
    with pytest.raises(ValueError, match=message):
        occlude_batch(images, torch.tensor([BOX, reversed_box]), degree=0.3, kind="circles")
    with pytest.raises(ValueError, match=r"\(50, 40, 10, 10\) is reversed"):
        POLICY(np.zeros((H, W, 3), np.uint8), reversed_box, rng=0)
    # An empty box, as a crop leaves one, is no person to occlude: the transform skips it.
    out = _occlude(people="all", return_mask=True)(_sample(boxes=(BOX, (30, 20, 30, 40))))
    assert out[DEGREE_KEY].shape == (2,) and out[DEGREE_KEY][1] == 0
    assert abs(out[DEGREE_KEY][0] - 0.3) <= 0.005


def test_images_that_require_grad_are_refused_by_every_entry_point():
    images, boxes = _batch(2, torch.float32)
    images.requires_grad_(True)
    message = r"images require grad.*not differentiable.*detach\(\)"
    with pytest.raises(ValueError, match=message):
        occlude_batch(images, boxes, degree=0.3, kind="circles")
    sample = _sample(image=images[0])
    assert sample["image"].requires_grad
    with pytest.raises(ValueError, match=message):
        _occlude()(sample)
    with pytest.raises(ValueError, match=message):
        OccludedDataset([{"image": images[0]}], POLICY, seed=0)[0]
    # Under no_grad nothing is lost: the result would not require grad anyway.
    with torch.no_grad():
        res = occlude_batch(images, boxes, degree=0.3, kind="circles", generator=_gen())
        out = _occlude()(sample)
    plain = occlude_batch(images.detach(), boxes, degree=0.3, kind="circles", generator=_gen())
    assert torch.equal(res.images, plain.images) and not res.images.requires_grad
    assert not out["image"].requires_grad


def _is_channels_last(t):
    return t.is_contiguous(memory_format=torch.channels_last) and not t.is_contiguous()


@pytest.mark.parametrize("kind", ["circles", "mixture"])
def test_the_batch_returns_the_input_memory_format(kind):
    images, boxes = _batch(3)
    plain = occlude_batch(images, boxes, degree=0.3, kind=kind, generator=_gen(2))
    assert plain.images.is_contiguous()
    strided = images.contiguous(memory_format=torch.channels_last)
    res = occlude_batch(strided, boxes, degree=0.3, kind=kind, generator=_gen(2))
    assert _is_channels_last(res.images)
    assert torch.equal(res.images, plain.images) and torch.equal(res.masks, plain.masks)


def test_the_transform_and_the_dataset_return_the_input_memory_format():
    images, _ = _batch(2)
    contiguous = _occlude()(images)
    assert contiguous.is_contiguous()
    strided = _occlude()(images.contiguous(memory_format=torch.channels_last))
    assert _is_channels_last(strided) and torch.equal(strided, contiguous)
    # A (C, H, W) view of an (H, W, C) buffer, as torch.from_numpy(hwc).permute(2, 0, 1) makes.
    hwc = images[0].permute(1, 2, 0).contiguous()
    chw = hwc.permute(2, 0, 1)
    out = _occlude()(chw)
    assert out.stride() == chw.stride() and torch.equal(out, _occlude()(chw.contiguous()))
    assert _occlude()(chw.contiguous()).is_contiguous()
    item = OccludedDataset([{"image": chw}], POLICY, seed=0)[0]
    assert item["image"].stride() == chw.stride()
    again = OccludedDataset([{"image": chw.contiguous()}], POLICY, seed=0)[0]
    assert again["image"].is_contiguous() and torch.equal(item["image"], again["image"])


@pytest.mark.parametrize("fill", ["black", "white", "mean", "random", "noise", 1000.0])
def test_the_batch_takes_uint16_images_as_the_transform_does(fill):
    images, boxes = _batch(3, torch.uint16)
    kind = occ.Circles(fill=fill)
    res = occlude_batch(images, boxes, degree=0.3, kind=kind, generator=_gen(4))
    floats = images.float() / 65535
    reference = occlude_batch(floats, boxes, degree=0.3, kind=occ.Circles(), generator=_gen(4))
    assert res.images.dtype == torch.uint16 and torch.equal(res.masks, reference.masks)
    keep = ~res.masks[:, None].expand_as(images)
    result = res.images.to(torch.int32)  # torch 2.8 cannot index uint16
    assert torch.equal(result[keep], images.to(torch.int32)[keep])
    painted = result[~keep]
    if fill == "black":
        assert (painted == 0).all()
    elif fill == "white":
        assert (painted == 65535).all()
    elif fill == 1000.0:
        assert (painted == 1000).all()
    elif fill == "mean":
        means = images.to(torch.float64).mean((2, 3), keepdim=True)
        expected = torch.floor(means + 0.5).expand_as(images)[~keep]
        assert torch.equal(painted.to(torch.float64), expected)
    assert ((res.degrees - 0.3).abs() <= 0.005).all()
    # The transform takes the same images: one dtype list for both.
    out = _occlude(kind="circles", fill=fill)(_sample(image=images[0]))
    assert out["image"].dtype == torch.uint16


# -- per-box results through SanitizeBoundingBoxes ---------------------------------------------


def _people_sample():
    # The third person ends up outside the centre crop: SanitizeBoundingBoxes drops it.
    people = [(20, 14, 60, 50), (30, 20, 50, 44), (0, 0, 8, 8)]
    joints = [[[x0 + 2.0, y0 + 2.0], [x1 - 2.0, y1 - 2.0]] for x0, y0, x1, y1 in people]
    return _sample(
        boxes=people,
        keypoints=tv.KeyPoints(joints, canvas_size=(H, W)),
        visibility=torch.full((3, 2), 2),
        labels=torch.tensor([1, 2, 3]),
    )


_SANITIZE_TAKES_IMAGE_MASKS = TV_VERSION >= (0, 25)
"""torchvision < 0.25 indexes every Mask by the kept boxes, which fails for an (H, W) mask."""


@pytest.mark.parametrize(
    "return_mask",
    [
        False,
        pytest.param(
            True,
            marks=pytest.mark.skipif(
                not _SANITIZE_TAKES_IMAGE_MASKS,
                reason="torchvision < 0.25 indexes every Mask by the boxes it keeps",
            ),
        ),
    ],
)
def test_per_box_results_follow_the_boxes_through_sanitize(return_mask):
    from occluders.torch import PerBoxLabels

    sample = _people_sample()
    occlude = _occlude(people="all", return_mask=return_mask, seed=3)
    alone = _occlude(people="all", return_mask=True, seed=3)(sample)
    pipeline = v2.Compose(
        [occlude, v2.CenterCrop((40, 48)), v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels())]
    )
    out = pipeline(sample)
    assert out["boxes"].shape == (2, 4) and torch.equal(out["labels"], torch.tensor([1, 2]))
    if return_mask:
        assert torch.equal(out[DEGREE_KEY], alone[DEGREE_KEY][:2])
        assert out[OCCLUSION_MASK_KEY].shape == (40, 48)
    else:
        assert DEGREE_KEY not in out
    # The flags and the visibility follow the keypoints, which SanitizeBoundingBoxes keeps.
    assert out["keypoints"].shape == (3, 2, 2)
    assert torch.equal(out[FLAGS_KEY], alone[FLAGS_KEY])
    assert out[FLAGS_KEY].shape == out["visibility"].shape == (3, 2)


def test_per_box_labels_takes_more_keys_and_the_target_of_a_pair():
    from occluders.torch import PerBoxLabels

    sample = _occlude(people="all", return_mask=True)(_people_sample())
    image, target = sample.pop("image"), dict(sample)
    target["iscrowd"] = torch.tensor([0, 0, 1])
    found = PerBoxLabels("labels", "iscrowd")((image, target))
    keys = ("labels", "iscrowd", DEGREE_KEY)
    assert len(found) == 3 and all(t is target[k] for t, k in zip(found, keys, strict=True))
    assert PerBoxLabels()({"image": image}) == ()
    # Without boxes the degree is the whole image's, not a per-box entry.
    nobody = tv.BoundingBoxes(torch.zeros(0, 4), format="XYXY", canvas_size=(H, W))
    empty = _sample(boxes=None, labels=torch.zeros(0, dtype=torch.int64))
    empty = _occlude(return_mask=True)({**empty, "boxes": nobody})
    assert empty["boxes"].shape == (0, 4) and empty[DEGREE_KEY].shape == (1,)
    assert PerBoxLabels()(empty) == (empty["labels"],)
    with pytest.raises(TypeError, match=r"PerBoxLabels keys must be str"):
        PerBoxLabels(3)


def test_sanitizing_before_the_transform_works_at_every_torchvision():
    pipeline = v2.Compose(
        [
            v2.CenterCrop((40, 48)),
            v2.SanitizeBoundingBoxes(),
            _occlude(people="all", return_mask=True, seed=3),
        ]
    )
    out = pipeline(_people_sample())
    assert out["boxes"].shape == (2, 4) and out[DEGREE_KEY].shape == (2,)
    assert torch.equal(out["labels"], torch.tensor([1, 2]))
    mask = out[OCCLUSION_MASK_KEY].numpy()
    for box, degree in zip(out["boxes"].tolist(), out[DEGREE_KEY].tolist(), strict=True):
        assert degree == pytest.approx(degree_of_occlusion(mask, tuple(int(v) for v in box)))
