"""occluders.torch: the dataset wrapper, its adapters, and seeding across DataLoader workers."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import albumentations as A  # noqa: E402
from PIL import Image  # noqa: E402
from torch.utils.data import DataLoader, Subset  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.albumentations import Occlude  # noqa: E402
from occluders.torch import (  # noqa: E402
    DictItems,
    OccludedDataset,
    TupleItems,
    item_generator,
    item_seed,
    reseed_albumentations,
    worker_init_fn,
)

H, W = 48, 40
BOX = (4, 6, 36, 44)
KEYPOINTS = np.array([[x + 0.5, y + 0.5] for y in range(0, H, 3) for x in range(0, W, 3)])


def _image(seed=0):
    return np.random.default_rng(seed).integers(1, 256, (H, W, 3), dtype=np.uint8)


class Items:
    """A tiny map-style dataset of dict items, all with the same image (so results compare)."""

    def __init__(self, n=8):
        self.n = n
        self.image = _image()

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return {"image": self.image, "bbox": BOX, "keypoints": KEYPOINTS, "id": i}


class AlbumentationsItems:
    """A user's dataset with an albumentations pipeline inside, as in albumentations' docs."""

    def __init__(self, n=4, per_item_seed=None):
        self.n = n
        self.image = _image()
        self.per_item_seed = per_item_seed
        self.transform = A.Compose([Occlude(kind="circles", degree=(0.2, 0.5), p=1.0)], seed=0)

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        if self.per_item_seed is not None:
            self.transform.set_random_seed(item_seed(self.per_item_seed, 0, i))
        return self.transform(image=self.image)["image"]


POLICY = occ.RandomOcclusion(occ.Mixture(["circles", "bars"]), degree=(0.2, 0.5), p=1.0)


def _masks(loader):
    return torch.cat([batch["occlusion_mask"] for batch in loader])


# -- the wrapper ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "keypoints",
    [
        np.array([[[5.0, 8.0], [12.0, 20.0], [30.0, 40.0], [20.0, 30.0], [39.5, 47.5]]]),
        np.array([[[5.0, 8.0, 2.0], [20.0, 30.0, 1.0]], [[12.0, 20.0, 2.0], [1.0, 1.0, 0.0]]]),
        np.zeros((0, 3)),
        [],
    ],
)
def test_keypoint_flags_keep_the_keypoints_layout(keypoints):
    # (persons, joints, 2+) as in COCO; an image without annotated joints gets no flags.
    policy = occ.RandomOcclusion("rectangle", degree=0.9, p=1.0)
    items = [{"image": _image(), "bbox": BOX, "keypoints": keypoints}]
    out = OccludedDataset(items, policy, seed=0)[0]
    flags = out["keypoints_occluded"]
    expected = occ.keypoints_occluded(out["occlusion_mask"], keypoints)
    assert flags.dtype == np.bool_ and flags.shape == expected.shape
    assert flags.shape == (np.asarray(keypoints).shape[:-1] if len(keypoints) else (0,))
    np.testing.assert_array_equal(flags, expected)
    if flags.size:
        assert flags.any()


def test_a_kind_name_is_wrapped_in_the_papers_policy():
    ds = OccludedDataset(Items(16), "mixture", seed=0)
    assert isinstance(ds.occlusion, occ.RandomOcclusion) and ds.occlusion.p == 0.5
    assert [k.name for k in ds.occlusion.occluder.kinds] == list(occ.GEOMETRIC_KINDS)
    degrees = np.array([ds[i]["occlusion_degree"] for i in range(16)])
    assert 0 < np.count_nonzero(degrees) < 16 and degrees.max() <= 0.7 + occ.DEFAULT_TOLERANCE


def test_dict_items_are_occluded_in_their_box():
    items = Items(3)
    ds = OccludedDataset(items, occ.RandomOcclusion("circles", degree=0.4, p=1.0), seed=0)
    out = ds[1]
    assert set(out) == {
        "image",
        "bbox",
        "keypoints",
        "id",
        "occlusion_mask",
        "occlusion_degree",
        "keypoints_occluded",
    }
    assert out["id"] == 1 and out["bbox"] == BOX
    mask = out["occlusion_mask"]
    assert mask.dtype == np.bool_ and mask.shape == (H, W)
    assert abs(out["occlusion_degree"] - 0.4) <= occ.DEFAULT_TOLERANCE
    assert out["occlusion_degree"] == occ.degree_of_occlusion(mask, BOX)
    np.testing.assert_array_equal((out["image"] != items.image).any(axis=2), mask)
    np.testing.assert_array_equal(
        out["keypoints_occluded"], occ.keypoints_occluded(mask, KEYPOINTS)
    )
    assert out["keypoints_occluded"].any()
    np.testing.assert_array_equal(items.image, _image())  # the source is not modified


def test_tuple_items_and_xywh_boxes():
    x0, y0, x1, y1 = BOX
    data = [(_image(), (x0, y0, x1 - x0, y1 - y0), KEYPOINTS)]
    adapter = TupleItems(image=0, bbox=1, keypoints=2, bbox_format="xywh")
    ds = OccludedDataset(
        data, occ.RandomOcclusion("rectangle", degree=0.3, p=1.0), seed=0, adapter=adapter
    )
    image, box, kps, mask, degree, flags = ds[0]
    assert (image != data[0][0]).any(axis=2).sum() == mask.sum()
    assert box == data[0][1] and kps is KEYPOINTS
    assert abs(degree - 0.3) <= occ.DEFAULT_TOLERANCE
    assert degree == occ.degree_of_occlusion(mask, BOX)  # the box was read as xywh
    assert not mask[:y0].any() and not mask[:, x1:].any()  # a rectangle stays in its box
    np.testing.assert_array_equal(flags, occ.keypoints_occluded(mask, KEYPOINTS))
    # The default tuple adapter: (image, bbox) in, (image, bbox, mask, degree) out.
    out = OccludedDataset([(_image(), None)], POLICY, seed=0)[0]
    assert len(out) == 4 and out[1] is None and out[2].shape == (H, W)


def test_custom_dict_keys():
    data = [{"img": _image(), "person": np.array(BOX), "joints": KEYPOINTS[:5]}]
    adapter = DictItems(image_key="img", bbox_key="person", keypoints_key="joints", mask_key="m")
    out = OccludedDataset(data, POLICY, seed=0, adapter=adapter)[0]
    assert {"img", "person", "joints", "m", "occlusion_degree", "keypoints_occluded"} == set(out)
    assert out["occlusion_degree"] == occ.degree_of_occlusion(out["m"], BOX)
    with pytest.raises(KeyError, match="no image under 'image'"):
        OccludedDataset(data, POLICY, seed=0)[0]
    with pytest.raises(ValueError, match="bbox_format"):
        DictItems(bbox_format="cxcywh")


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_tensor_images_stay_chw_tensors(dtype):
    chw = torch.from_numpy(_image()).permute(2, 0, 1).contiguous().to(dtype)
    if dtype == torch.float32:
        chw = chw / 255
    out = OccludedDataset([{"image": chw, "bbox": torch.tensor(BOX)}], POLICY, seed=0)[0]
    image = out["image"]
    assert isinstance(image, torch.Tensor) and image.shape == (3, H, W) and image.dtype == dtype
    changed = (image != chw).any(dim=0).numpy()
    np.testing.assert_array_equal(changed, out["occlusion_mask"])
    gray = chw[0]
    out = OccludedDataset([{"image": gray}], POLICY, seed=0)[0]
    assert out["image"].shape == (H, W) and out["occlusion_mask"].any()


def test_pil_images_stay_pil_images():
    pil = Image.fromarray(_image())
    out = OccludedDataset([{"image": pil, "bbox": BOX}], POLICY, seed=0)[0]
    assert isinstance(out["image"], Image.Image) and out["image"].size == (W, H)
    changed = (np.asarray(out["image"]) != _image()).any(axis=2)
    np.testing.assert_array_equal(changed, out["occlusion_mask"])


def test_pil_images_keep_their_mode_where_the_occluders_take_it():
    deep = (_image()[..., 0].astype(np.uint16) * 257 + 7).astype(np.uint16)  # > 255
    out = OccludedDataset([{"image": Image.fromarray(deep), "bbox": BOX}], POLICY, seed=0)[0]
    assert out["image"].mode == "I;16"
    back = np.asarray(out["image"])
    np.testing.assert_array_equal(back[~out["occlusion_mask"]], deep[~out["occlusion_mask"]])
    gray_alpha = Image.fromarray(_image()[..., :2], mode="LA")
    assert OccludedDataset([{"image": gray_alpha}], POLICY, seed=0)[0]["image"].mode == "LA"
    palette = Image.fromarray(_image()).convert("P")
    out = OccludedDataset([{"image": palette, "bbox": BOX}], POLICY, seed=0)[0]
    assert out["image"].mode == "RGB"  # colours, not palette indices, are occluded


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
@pytest.mark.parametrize("to_tensor", [False, True])
def test_half_precision_tensors_come_back_in_their_dtype(dtype, to_tensor):
    chw = torch.from_numpy(_image()).permute(2, 0, 1).to(dtype) / 255
    ds = OccludedDataset([{"image": chw, "bbox": BOX}], POLICY, seed=0, to_tensor=to_tensor)
    out = ds[0]
    assert out["image"].dtype == dtype and out["image"].shape == chw.shape
    changed = (out["image"] != chw).any(0).numpy()
    np.testing.assert_array_equal(changed, out["occlusion_mask"])
    assert abs(out["occlusion_degree"] - occ.degree_of_occlusion(changed, BOX)) < 1e-6


def test_to_tensor_gives_chw_image_and_bool_tensors():
    ds = OccludedDataset(Items(2), POLICY, seed=0, to_tensor=True)
    out = ds[0]
    assert out["image"].shape == (3, H, W) and out["image"].dtype == torch.uint8
    assert out["occlusion_mask"].dtype == torch.bool and out["occlusion_mask"].shape == (H, W)
    assert out["keypoints_occluded"].dtype == torch.bool
    plain = OccludedDataset(Items(2), POLICY, seed=0)[0]
    np.testing.assert_array_equal(out["image"].permute(1, 2, 0).numpy(), plain["image"])
    batch = next(iter(DataLoader(ds, batch_size=2)))
    assert batch["image"].shape == (2, 3, H, W) and batch["occlusion_degree"].shape == (2,)


def test_occlusion_may_be_a_kind_or_an_occluder():
    ds = OccludedDataset(Items(1), "circles", seed=0)
    assert isinstance(ds.occlusion, occ.RandomOcclusion) and ds.occlusion.p == 0.5
    assert ds.occlusion.degree == (0.0, 0.7)
    assert isinstance(OccludedDataset(Items(1), occ.Bars(), seed=0).occlusion.occluder, occ.Bars)
    with pytest.raises(ValueError, match="unknown occluder kind"):
        OccludedDataset(Items(1), "disks")
    with pytest.raises(TypeError, match="map-style"):
        OccludedDataset(iter([1, 2]), POLICY)
    with pytest.raises(TypeError, match="numpy arrays, PIL images"):
        OccludedDataset([{"image": [[1, 2]]}], POLICY, seed=0)[0]
    with pytest.raises(TypeError, match="cannot read an image"):
        OccludedDataset([np.zeros((4, 4))], POLICY, seed=0)[0]


# -- per-item streams -------------------------------------------------------------------------


def test_items_depend_on_seed_epoch_and_index_only():
    ds = OccludedDataset(Items(4), POLICY, seed=3)
    first = [ds[i]["occlusion_mask"] for i in range(4)]
    again = OccludedDataset(Items(4), POLICY, seed=3)
    for i in (3, 1, 0, 2, 1):  # any order, repeated
        np.testing.assert_array_equal(again[i]["occlusion_mask"], first[i])
    np.testing.assert_array_equal(ds[-1]["occlusion_mask"], first[3])
    assert all(not np.array_equal(first[0], m) for m in first[1:])  # same image, new draws
    ds.set_epoch(1)
    assert ds.epoch == 1
    assert all(not np.array_equal(ds[i]["occlusion_mask"], first[i]) for i in range(4))
    other = OccludedDataset(Items(4), POLICY, seed=4)
    assert not np.array_equal(other[0]["occlusion_mask"], first[0])
    with pytest.raises(IndexError):
        ds[4]
    with pytest.raises(ValueError, match="epoch must be a non-negative int"):
        ds.set_epoch(-1)
    with pytest.raises(TypeError, match="epoch must be a non-negative int"):
        ds.set_epoch(1.5)


def test_unseeded_dataset_is_still_consistent_per_item():
    ds = OccludedDataset(Items(2), POLICY)
    np.testing.assert_array_equal(ds[0]["occlusion_mask"], ds[0]["occlusion_mask"])
    assert isinstance(ds.seed, int) and ds.seed >= 0


def test_unseeded_dataset_takes_its_seed_from_torch_manual_seed():
    torch.manual_seed(5)
    a = OccludedDataset(Items(4), POLICY)
    after = torch.rand(())
    torch.manual_seed(5)
    b = OccludedDataset(Items(4), POLICY)
    assert a.seed == b.seed and torch.equal(after, torch.rand(()))
    torch.manual_seed(6)
    assert OccludedDataset(Items(4), POLICY).seed != a.seed


def test_torch_manual_seed_reproduces_an_unseeded_run_with_workers():
    def run(seed):
        torch.manual_seed(seed)
        ds = OccludedDataset(Items(8), POLICY)
        return _masks(DataLoader(ds, batch_size=2, shuffle=True, num_workers=2))

    first, again, other = run(3), run(3), run(4)
    assert torch.equal(first, again)
    assert not torch.equal(first, other)
    masks = [m for m in first]  # eight items with the same image: eight different occlusions
    assert all(not torch.equal(masks[0], m) for m in masks[1:])


def test_item_generator_streams():
    a = item_generator(1, 0, 0).random(4)
    np.testing.assert_array_equal(a, item_generator(1, 0, 0).random(4))
    others = [item_generator(*k).random(4) for k in [(1, 0, 1), (1, 1, 0), (2, 0, 0), (0, 1, 0)]]
    assert all(not np.array_equal(a, b) for b in others)
    assert 0 <= item_seed(1, 2, 3) < 2**32 and item_seed(1, 2, 3) == item_seed(1, 2, 3)
    with pytest.raises(ValueError, match="seed must be"):
        item_generator(-1, 0, 0)
    with pytest.raises(TypeError, match="index must be"):
        item_generator(0, 0, "1")


# -- DataLoader workers -----------------------------------------------------------------------


def test_results_do_not_depend_on_workers_and_runs_match():
    ds = OccludedDataset(Items(8), POLICY, seed=11)
    serial = _masks(DataLoader(ds, batch_size=2, num_workers=0))
    two = _masks(DataLoader(ds, batch_size=2, num_workers=2))
    again = _masks(DataLoader(ds, batch_size=2, num_workers=2))
    assert torch.equal(serial, two) and torch.equal(two, again)
    # Workers 0 and 1 load batches 0 and 1: their items differ though the images are equal.
    flat = two.flatten(1)
    assert len({tuple(m.nonzero().flatten().tolist()) for m in flat}) == 8


def test_set_epoch_reaches_persistent_workers():
    ds = OccludedDataset(Items(4), POLICY, seed=5)
    loader = DataLoader(ds, batch_size=2, num_workers=2, persistent_workers=True)
    epoch0 = _masks(loader)
    ds.set_epoch(1)
    epoch1 = _masks(loader)
    expected1 = torch.stack([torch.from_numpy(ds[i]["occlusion_mask"]) for i in range(4)])
    assert torch.equal(epoch1, expected1)
    assert not torch.equal(epoch0, epoch1)


def _first_two(dataset, **kw):
    loader = DataLoader(dataset, batch_size=1, num_workers=2, **kw)
    return [batch[0] for batch in loader]


def test_albumentations_repeats_across_workers_and_worker_init_fn_fixes_it():
    # albumentations 2.0.8: each worker starts from a copy of the same random state.
    plain = _first_two(AlbumentationsItems())
    assert torch.equal(plain[0], plain[1]) and torch.equal(plain[2], plain[3])
    # worker_init_fn gives each worker its own stream, reproducibly from the loader's seed.
    runs = [
        _first_two(
            AlbumentationsItems(),
            worker_init_fn=worker_init_fn,
            generator=torch.Generator().manual_seed(1),
        )
        for _ in range(2)
    ]
    for a, b in zip(*runs, strict=True):
        assert torch.equal(a, b)
    fixed = runs[0]
    assert not torch.equal(fixed[0], fixed[1]) and not torch.equal(fixed[2], fixed[3])
    other = _first_two(
        AlbumentationsItems(),
        worker_init_fn=worker_init_fn,
        generator=torch.Generator().manual_seed(2),
    )
    assert not torch.equal(other[0], fixed[0])


def test_per_item_albumentations_seeds_do_not_depend_on_workers():
    serial = [b[0] for b in DataLoader(AlbumentationsItems(per_item_seed=3), batch_size=1)]
    parallel = _first_two(AlbumentationsItems(per_item_seed=3))
    for a, b in zip(serial, parallel, strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(serial[0], serial[1])


def test_reseed_albumentations_finds_nested_transforms():
    inner = AlbumentationsItems()
    wrapped = OccludedDataset(Subset(inner, [0, 1]), POLICY, seed=0)
    assert reseed_albumentations(wrapped, 123) == 1
    assert inner.transform.seed == 123 and inner.transform.transforms[0].seed == 123
    assert reseed_albumentations(Items(), 1) == 0
    worker_init_fn(0)  # outside a worker: nothing to do


# -- torch stays optional ---------------------------------------------------------------------

_WITHOUT_TORCH = """
import sys
sys.modules["torch"] = None  # makes `import torch` fail, as if it were not installed
import numpy as np
import occluders as occ
res = occ.Circles()(np.zeros((32, 32), np.uint8), degree=0.25, rng=0)
assert abs(res.degree - 0.25) <= occ.DEFAULT_TOLERANCE
try:
    import occluders.torch
except ImportError as e:
    assert "pip install 'occluders[torch]'" in str(e), e
else:
    raise AssertionError("occluders.torch imported without torch")
print("ok")
"""


def _prints_ok(code: str) -> None:
    """Run ``code`` in a fresh interpreter; it must print ok."""
    env = {**os.environ, "NO_ALBUMENTATIONS_UPDATE": "1"}
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr


def test_core_imports_without_torch():
    _prints_ok(_WITHOUT_TORCH)


def test_importing_the_core_loads_neither_torch_nor_albumentations():
    code = (
        "import sys, occluders; "
        "print(sorted(m for m in ('torch', 'albumentations') if m in sys.modules))"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"


# -- docs/torch.md ----------------------------------------------------------------------------


def test_every_code_block_of_the_torch_page_runs(tmp_path, monkeypatch):
    from docblocks import blocks, run_page

    found = blocks("docs/torch.md")
    assert [lang for lang, _ in found] == ["python"] * len(found) and len(found) >= 4
    monkeypatch.chdir(tmp_path)
    namespace = run_page("docs/torch.md")
    # The namespace is a reference cycle (its functions point back to it). Freed by the cycle
    # collector, a persistent-worker loader shuts down in arbitrary order and its workers wait
    # out their 5 s status timeout; dropping the loaders first shuts them down at once.
    for name in [k for k, v in namespace.items() if isinstance(v, DataLoader)]:
        del namespace[name]


_OLD_TORCHVISION = """
from torchvision import tv_tensors
del tv_tensors.KeyPoints  # as in torchvision before 0.23
try:
    import occluders.torch
except ImportError as e:
    assert "torchvision >= 0.23" in str(e) and "pip install" in str(e), e
else:
    raise AssertionError("occluders.torch imported with a torchvision without KeyPoints")
print("ok")
"""


def test_a_torchvision_without_keypoints_is_named_at_import():
    _prints_ok(_OLD_TORCHVISION)
