"""occluders.torch.Occlude: the torchvision.transforms.v2 transform."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from PIL import Image  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402
from torchvision import tv_tensors as tv  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

from occluders.adapters import occlude_people  # noqa: E402
from occluders.albumentations import Occlude as AlbumentationsOcclude  # noqa: E402
from occluders.core.occlusion import clip_box, degree_of_occlusion, keypoints_occluded  # noqa: E402
from occluders.core.policy import build_occluder  # noqa: E402
from occluders.torch import DEGREE_KEY, FLAGS_KEY, OCCLUSION_MASK_KEY, Occlude  # noqa: E402

H, W = 96, 128
BOX = (10, 8, 70, 88)  # x0, y0, x1, y1, exclusive ends
LEFT, RIGHT = (4, 8, 60, 88), (68, 8, 124, 88)
TOL = 0.005
GRID = torch.tensor([[x + 0.5, y + 0.5] for y in range(0, H, 4) for x in range(0, W, 4)])


def _pixels(dtype=torch.uint8, shape=(3, H, W), seed=0):
    g = torch.Generator().manual_seed(seed)
    image = torch.randint(1, 256, shape, generator=g, dtype=torch.uint8)
    return image if dtype == torch.uint8 else image.to(dtype) / 255


def _boxes(*boxes):
    return tv.BoundingBoxes(list(boxes), format="XYXY", canvas_size=(H, W), dtype=torch.float32)


def _sample(image=None, boxes=(BOX,), keypoints=GRID, **extra):
    sample = {"image": tv.Image(_pixels() if image is None else image)}
    if boxes is not None:
        sample["boxes"] = _boxes(*boxes)
    if keypoints is not None:
        sample["keypoints"] = tv.KeyPoints(keypoints, canvas_size=(H, W))
    sample.update(extra)
    return sample


def _seeded(seed=0, **kwargs):
    kwargs.setdefault("p", 1.0)
    return Occlude(generator=torch.Generator().manual_seed(seed), **kwargs)


def _mask(out):
    return out[OCCLUSION_MASK_KEY].numpy()


# -- images and the mask ----------------------------------------------------------------------


def test_occludes_the_degree_of_the_box_and_returns_the_mask():
    sample = _sample()
    original = sample["image"].clone()
    out = _seeded(kind="circles", degree=0.3, return_mask=True)(sample)
    assert isinstance(out[OCCLUSION_MASK_KEY], tv.Mask)
    assert out[OCCLUSION_MASK_KEY].dtype == torch.bool and out[OCCLUSION_MASK_KEY].shape == (H, W)
    mask = _mask(out)
    assert abs(degree_of_occlusion(mask, BOX) - 0.3) <= TOL
    assert torch.allclose(out[DEGREE_KEY], torch.tensor([degree_of_occlusion(mask, BOX)]))
    assert type(out["image"]) is tv.Image and out["image"].dtype == torch.uint8
    image = out["image"].permute(1, 2, 0).numpy()
    assert (image[mask] == 0).all()  # black
    assert (image[~mask] == original.permute(1, 2, 0).numpy()[~mask]).all()
    # The input sample is not modified: a new dict, a new image.
    assert set(sample) == {"image", "boxes", "keypoints"} and torch.equal(sample["image"], original)
    assert (
        torch.equal(out["keypoints"], sample["keypoints"])
        and type(out["keypoints"]) is tv.KeyPoints
    )
    assert torch.equal(out["boxes"], sample["boxes"]) and type(out["boxes"]) is tv.BoundingBoxes


def test_it_is_the_numpy_occluder_built_from_the_same_names():
    kwargs = dict(kind=["circles", "bars"], fill="mean", kind_params={"circles": {"count": [2, 3]}})
    t = _seeded(degree=0.4, **kwargs)
    assert repr(t._policy.occluder) == repr(build_occluder(**kwargs))
    assert repr(t._policy.occluder) == repr(AlbumentationsOcclude(**kwargs)._policy.occluder)
    image = _pixels()
    params = t.make_params([tv.Image(image), _boxes(BOX)])
    expected, mask, _ = occlude_people(
        build_occluder(**kwargs), image.permute(1, 2, 0).numpy().copy(), params["steps"]
    )
    out = t.transform(tv.Image(image), params)
    assert np.array_equal(out.permute(1, 2, 0).numpy(), expected)
    assert np.array_equal(params["mask"], mask)


@pytest.mark.parametrize(
    ("fmt", "box"),
    [
        ("XYXY", [10, 8, 70, 88]),
        ("XYWH", [10, 8, 60, 80]),
        ("CXCYWH", [40, 48, 60, 80]),
        ("XYWHR", [10, 8, 60, 80, 0]),
        ("CXCYWHR", [40, 48, 60, 80, 0]),
        ("XYXYXYXY", [10, 8, 70, 8, 70, 88, 10, 88]),
    ],
)
def test_person_box_in_any_format(fmt, box):
    boxes = tv.BoundingBoxes([box], format=fmt, canvas_size=(H, W), dtype=torch.float32)
    out = _seeded(kind="rectangle", degree=0.5, return_mask=True)(
        {"image": tv.Image(_pixels()), "boxes": boxes}
    )
    reference = _seeded(kind="rectangle", degree=0.5, return_mask=True)(_sample(keypoints=None))
    assert torch.equal(out["image"], reference["image"])
    assert abs(degree_of_occlusion(_mask(out), BOX) - 0.5) <= TOL


def test_a_rotated_box_is_occluded_in_its_axis_aligned_hull():
    boxes = tv.BoundingBoxes(
        [[64, 48, 40, 40, 45]], format="CXCYWHR", canvas_size=(H, W), dtype=torch.float32
    )
    out = _seeded(kind="rectangle", degree=0.5, return_mask=True)(
        {"image": tv.Image(_pixels()), "boxes": boxes}
    )
    half = 20 * 2**0.5  # half the diagonal
    hull = (round(64 - half), round(48 - half), round(64 + half), round(48 + half))
    assert abs(degree_of_occlusion(_mask(out), hull) - 0.5) <= TOL


def test_no_boxes_means_the_whole_image_and_boxes_outside_are_skipped():
    out = _seeded(kind="bars", degree=0.2, return_mask=True)(_sample(boxes=None))
    assert abs(degree_of_occlusion(_mask(out), (0, 0, W, H)) - 0.2) <= TOL
    assert out[DEGREE_KEY].shape == (1,)
    out = _seeded(kind="bars", degree=0.2, return_mask=True, people="all")(
        _sample(boxes=[(200, 10, 220, 20), BOX])
    )
    assert out[DEGREE_KEY][0] == 0 and abs(out[DEGREE_KEY][1] - 0.2) <= TOL


@pytest.mark.parametrize("dtype", [torch.uint8, torch.uint16, torch.float32, torch.float64])
def test_plain_tensors_of_each_dtype(dtype):
    image = _pixels(dtype)
    if dtype == torch.uint16:
        image = image.to(torch.int32).mul(257).to(torch.uint16)
    out = _seeded(kind="circles", degree=0.3, fill="white", return_mask=True)(
        {"image": image, "boxes": _boxes(BOX)}
    )
    assert type(out["image"]) is torch.Tensor and out["image"].dtype == dtype
    white = 1.0 if dtype.is_floating_point else float(torch.iinfo(dtype).max)
    mask = torch.from_numpy(_mask(out))
    result = out["image"].double()  # torch 2.8 cannot index uint16
    assert (result[:, mask] == white).all()
    assert torch.equal(result[:, ~mask], image.double()[:, ~mask])


def test_half_precision_and_a_single_channel():
    image = _pixels(torch.float32, shape=(1, H, W)).to(torch.bfloat16)
    out = _seeded(kind="circles", degree=0.3, return_mask=True)(
        {"image": tv.Image(image), "boxes": _boxes(BOX)}
    )
    assert out["image"].dtype == torch.bfloat16 and out["image"].shape == (1, H, W)
    mask = torch.from_numpy(_mask(out))
    assert (out["image"][0][mask] == 0).all() and torch.equal(
        out["image"][0][~mask], image[0][~mask]
    )


def test_unsupported_images_are_refused():
    with pytest.raises(TypeError, match="image tensors must have dtype uint8, uint16, float32"):
        _seeded()({"image": tv.Image(torch.zeros(3, H, W, dtype=torch.int32)), "b": _boxes(BOX)})
    with pytest.raises(ValueError, match="needs an image"):
        _seeded()({"boxes": _boxes(BOX)})
    with pytest.raises(ValueError, match="canvas_size"):
        _seeded()({"image": tv.Image(_pixels(shape=(3, H, W + 1))), "boxes": _boxes(BOX)})


@pytest.mark.parametrize("wrap", [lambda x: x, tv.Image, tv.Video])
def test_every_frame_of_a_batch_or_video_gets_the_same_occlusion(wrap):
    frames = torch.stack([_pixels(seed=s) for s in range(3)])  # (B or T, C, H, W)
    out = _seeded(kind="circles", degree=0.3, fill="mean", return_mask=True)(
        {"image": wrap(frames), "boxes": _boxes(BOX)}
    )
    assert type(out["image"]) is type(wrap(frames)) and out["image"].shape == frames.shape
    mask = torch.from_numpy(_mask(out))
    for i, (frame, original) in enumerate(zip(out["image"], frames, strict=True)):
        assert torch.equal(frame[:, ~mask], original[:, ~mask])
        # Each frame is filled with its own mean, under the same layout.
        alone = _seeded(kind="circles", degree=0.3, fill="mean", return_mask=True)(
            {"image": tv.Image(original), "boxes": _boxes(BOX)}
        )
        assert torch.equal(alone[OCCLUSION_MASK_KEY], out[OCCLUSION_MASK_KEY])
        assert torch.equal(alone["image"], frame), i
    assert not torch.equal(out["image"][0][:, mask], out["image"][2][:, mask])


def test_pil_images():
    image = Image.fromarray(_pixels().permute(1, 2, 0).numpy())
    out = _seeded(kind="rectangle", degree=0.4, return_mask=True)(
        {"image": image, "boxes": _boxes(BOX)}
    )
    assert isinstance(out["image"], Image.Image) and out["image"].size == (W, H)
    assert (np.asarray(out["image"])[_mask(out)] == 0).all()


# -- people -----------------------------------------------------------------------------------


def test_people_all_first_random():
    def degrees(people, seed=0):
        out = _seeded(seed, kind="rectangles", degree=0.3, people=people, return_mask=True)(
            _sample(boxes=[LEFT, RIGHT])
        )
        return [degree_of_occlusion(_mask(out), b) for b in (LEFT, RIGHT)], out

    both, out = degrees("all")
    assert all(abs(d - 0.3) <= TOL for d in both)
    assert torch.allclose(out[DEGREE_KEY], torch.tensor(both, dtype=torch.float32))
    first, _ = degrees("first")
    assert abs(first[0] - 0.3) <= TOL and first[1] == 0
    chosen = set()
    for seed in range(10):
        one, _ = degrees("random", seed)
        assert sorted(one)[0] == 0 and abs(sorted(one)[1] - 0.3) <= TOL
        chosen.add(int(np.argmax(one)))
    assert chosen == {0, 1}
    with pytest.raises(ValueError, match="people must be one of"):
        Occlude(people="both")


# -- keypoints --------------------------------------------------------------------------------


def test_keypoint_flags_come_back_and_keypoints_do_not_move():
    persons = torch.stack([GRID, GRID.flip(0)])  # (2 persons, K, 2)
    sample = _sample(keypoints=persons)
    out = _seeded(kind="circles", degree=0.5, return_mask=True)(sample)
    flags = out[FLAGS_KEY]
    assert flags.dtype == torch.bool and flags.shape == persons.shape[:-1]
    assert flags.any() and not flags.all()
    assert np.array_equal(flags.numpy(), keypoints_occluded(_mask(out), persons.numpy()))
    assert torch.equal(out["keypoints"], sample["keypoints"])


def test_visibility_follows_coco():
    k = len(GRID)
    numeric = torch.tensor([0, 1, 2] * (k // 3) + [2] * (k % 3))
    flags_of = None
    for visibility in (numeric, numeric.numpy(), numeric > 0):
        sample = _sample(visibility=visibility)
        out = _seeded(kind="rectangle", degree=0.6)(sample)
        flags = out[FLAGS_KEY]
        flags_of = flags if flags_of is None else flags_of
        assert torch.equal(flags, flags_of) and flags.any()
        got = torch.as_tensor(out["visibility"])
        given = torch.as_tensor(visibility)
        assert type(out["visibility"]) is type(visibility)
        assert torch.equal(got[~flags], given[~flags])
        if given.dtype == torch.bool:
            assert not got[flags].any()
        else:  # 2 -> 1 (labelled, not visible), 1 stays 1, 0 (not labelled) stays 0
            assert torch.equal(got[flags], given[flags].clamp(max=1))
        assert torch.equal(torch.as_tensor(sample["visibility"]), given)  # not modified
    out = _seeded(kind="rectangle", degree=0.6, occluded_value=0)(_sample(visibility=numeric))
    assert (out["visibility"][out[FLAGS_KEY]] == 0).all()
    with pytest.raises(ValueError, match="'visibility' must have the keypoints' shape"):
        _seeded(kind="rectangle", degree=0.6)(_sample(visibility=numeric[:-1]))


def test_results_go_into_the_target_dict_of_an_image_target_pair():
    target = {"boxes": _boxes(BOX), "keypoints": tv.KeyPoints(GRID, canvas_size=(H, W))}
    image, out = _seeded(kind="circles", degree=0.3, return_mask=True)(tv.Image(_pixels()), target)
    assert {OCCLUSION_MASK_KEY, DEGREE_KEY, FLAGS_KEY} <= set(out) and FLAGS_KEY not in target
    assert (image.permute(1, 2, 0).numpy()[_mask(out)] == 0).all()
    with pytest.raises(ValueError, match="needs a dict"):
        _seeded(return_mask=True)(tv.Image(_pixels()), _boxes(BOX))
    occluded, boxes = _seeded(kind="circles", degree=0.3)(tv.Image(_pixels()), _boxes(BOX))
    assert not torch.equal(occluded, _pixels()) and torch.equal(boxes, _boxes(BOX))


def test_masks_are_painted_only_when_asked():
    labels = tv.Mask(torch.ones(H, W, dtype=torch.uint8))
    out = _seeded(kind="circles", degree=0.3, return_mask=True)(_sample(labels=labels))
    assert torch.equal(out["labels"], labels)
    out = _seeded(kind="circles", degree=0.3, return_mask=True, fill_mask=0)(_sample(labels=labels))
    assert type(out["labels"]) is tv.Mask
    assert torch.equal(out["labels"], torch.from_numpy(~_mask(out)).to(torch.uint8))


def test_two_occludes_add_up():
    pipeline = v2.Compose(
        [
            _seeded(1, kind="rectangle", degree=0.2, return_mask=True),
            _seeded(2, kind="bars", degree=0.2, return_mask=True),
        ]
    )
    out = pipeline(_sample())
    first = _seeded(1, kind="rectangle", degree=0.2, return_mask=True)(_sample())
    assert (_mask(out) >= _mask(first)).all() and _mask(out).sum() > _mask(first).sum()
    assert (out[FLAGS_KEY] >= first[FLAGS_KEY]).all()
    assert out[DEGREE_KEY].item() == pytest.approx(degree_of_occlusion(_mask(out), BOX))


def test_a_later_occlude_updates_the_mask_it_finds_without_return_mask():
    white = torch.full((3, H, W), 255, dtype=torch.uint8)
    first = _seeded(1, kind="rectangle", degree=0.3, return_mask=True)(_sample(white))
    out = _seeded(2, kind="bars", degree=0.3)(first)
    painted = (out["image"] != 255).any(0).numpy()
    assert painted.sum() > _mask(first).sum()
    np.testing.assert_array_equal(_mask(out), painted)
    assert out[DEGREE_KEY].item() == pytest.approx(degree_of_occlusion(painted, BOX))
    np.testing.assert_array_equal(out[FLAGS_KEY].numpy(), keypoints_occluded(painted, GRID.numpy()))


def test_not_applied():
    sample = _sample(visibility=torch.full((len(GRID),), 2))
    out = Occlude(p=0.0, return_mask=True)(sample)
    assert torch.equal(out["image"], sample["image"]) and not _mask(out).any()
    assert not out[FLAGS_KEY].any() and (out["visibility"] == 2).all()
    assert out[DEGREE_KEY].tolist() == [0.0]
    out = Occlude(p=1.0, degree=0.0, return_mask=True)(sample)
    assert torch.equal(out["image"], sample["image"]) and not _mask(out).any()
    torch.manual_seed(0)
    applied = [
        not torch.equal(Occlude(kind="circles", degree=0.3)(sample)["image"], sample["image"])
        for _ in range(200)
    ]
    assert 70 < sum(applied) < 130  # p = 0.5


# -- v2 pipelines -----------------------------------------------------------------------------


def _keypoint_pipeline(occlude, first):
    jitter = v2.ColorJitter(brightness=0.3, contrast=0.3, saturation=0.3)
    geometry = [v2.RandomHorizontalFlip(p=1.0), v2.RandomAffine(degrees=15, translate=(0.1, 0.1))]
    steps = [jitter, occlude, *geometry] if first else [jitter, *geometry, occlude]
    return v2.Compose([*steps, v2.ToDtype(torch.float32, scale=True)])


@pytest.mark.parametrize("first", [True, False])
def test_inside_compose_with_geometric_and_colour_transforms(first):
    occlude = Occlude(kind="circles", degree=0.4, p=1.0, return_mask=True)
    pipeline = _keypoint_pipeline(occlude, first)
    torch.manual_seed(3)
    sample = _sample(visibility=torch.full((len(GRID),), 2))
    out = pipeline(sample)
    assert out["image"].dtype == torch.float32 and type(out["image"]) is tv.Image
    assert type(out[OCCLUSION_MASK_KEY]) is tv.Mask
    mask = out[OCCLUSION_MASK_KEY].as_subclass(torch.Tensor)
    assert mask.dtype == torch.bool and mask.any()
    # The mask moved with the image: the occluded pixels are black wherever they went.
    assert (out["image"].as_subclass(torch.Tensor)[:, mask] == 0).all()
    flags = out[FLAGS_KEY]
    assert torch.equal(out["visibility"], torch.where(flags, 1, 2))
    if not first:  # occluded after the geometry: everything refers to the final image
        box = clip_box(out["boxes"][0].tolist(), (H, W))
        assert abs(degree_of_occlusion(mask.numpy(), box) - 0.4) <= TOL
        expected = keypoints_occluded(mask.numpy(), out["keypoints"].numpy())
        assert np.array_equal(flags.numpy(), expected)
    torch.manual_seed(3)
    again = pipeline(sample)
    assert torch.equal(again["image"], out["image"]) and torch.equal(again[FLAGS_KEY], flags)


# -- seeding ----------------------------------------------------------------------------------


def test_torch_manual_seed_reproduces_and_a_generator_keeps_its_own_stream():
    t = Occlude(kind="mixture", degree=(0.1, 0.6), p=1.0, return_mask=True)
    torch.manual_seed(0)
    a = t(_sample())
    torch.manual_seed(0)
    b = t(_sample())
    c = t(_sample())
    assert torch.equal(a["image"], b["image"]) and not torch.equal(b["image"], c["image"])
    torch.manual_seed(1)
    before = torch.rand(())
    torch.manual_seed(1)
    x = _seeded(7, kind="circles", degree=(0.1, 0.6))(_sample())
    assert torch.equal(torch.rand(()), before)  # the default generator was not used
    y = _seeded(7, kind="circles", degree=(0.1, 0.6))(_sample())
    assert torch.equal(x["image"], y["image"])
    with pytest.raises(TypeError, match=r"generator must be a torch\.Generator"):
        Occlude(generator=np.random.default_rng(0))


class _Samples(torch.utils.data.Dataset):
    """The same image every item, occluded by a v2 transform inside the dataset."""

    def __init__(self, transform, n=4):
        self.transform, self.n, self.image = transform, n, tv.Image(_pixels())

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return self.transform({"image": self.image, "boxes": _boxes(BOX)})[OCCLUSION_MASK_KEY]


def test_dataloader_workers_differ_and_torch_manual_seed_reproduces_them():
    ds = _Samples(Occlude(kind="circles", degree=0.3, p=1.0, return_mask=True))

    def run(seed):
        torch.manual_seed(seed)
        return torch.cat(list(DataLoader(ds, batch_size=1, num_workers=2)))

    first = run(0)
    assert torch.equal(first, run(0))
    assert not torch.equal(first[0], first[1])  # workers 0 and 1 drew their own occlusions
    assert not torch.equal(first, run(1))


def test_pickles_and_repr():
    t = Occlude(kind="circles", degree=(0.1, 0.3), people="all", return_mask=True)
    u = pickle.loads(pickle.dumps(t))
    assert repr(u._policy.occluder) == repr(t._policy.occluder) and u.people == "all"
    assert "people=all" in repr(t) and "kind=circles" in repr(t)
    torch.manual_seed(0)
    a = t(_sample())
    torch.manual_seed(0)
    assert torch.equal(u(_sample())["image"], a["image"])


@pytest.mark.parametrize(
    ("kwargs", "sample", "error", "match"),
    [
        ({}, {"boxes": (BOX, (0, float("nan"), 20, 20))}, ValueError, r"boxes\[1\].*not finite"),
        ({}, {"image": torch.zeros(2, 0, H, W, dtype=torch.uint8)}, ValueError, "C, H and W of at"),
        (
            {"visibility": "vis", "occluded_value": -1},
            {"vis": torch.full((len(GRID),), 2, dtype=torch.uint8)},
            ValueError,
            r"occluded_value=-1 .*'vis'.*uint8.*\[0, 255\]",
        ),
        (
            {"visibility": "vis", "occluded_value": 0.5},
            {"vis": torch.full((len(GRID),), 2)},
            ValueError,
            "occluded_value=0.5 .*int64",
        ),
        (
            {"fill_mask": 0},
            {"seg": tv.Mask(torch.zeros(H, W + 1, dtype=torch.uint8))},
            ValueError,
            r"Mask.*\(96, 129\).*image.*\(96, 128\)",
        ),
        (
            {"fill_mask": 300},
            {"seg": tv.Mask(torch.zeros(H, W, dtype=torch.uint8))},
            ValueError,
            r"fill_mask=300 .*uint8.*\[0, 255\]",
        ),
    ],
)
def test_bad_samples_are_named(kwargs, sample, error, match):
    boxes = sample.pop("boxes", (BOX,))
    image = sample.pop("image", None)
    data = _sample(boxes=boxes, **sample)
    if image is not None:
        data["image"] = tv.Video(image)
    with pytest.raises(error, match=match):
        _seeded(0, kind="rectangle", degree=0.9, **kwargs)(data)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"degree": 1.5}, ValueError, "degree must be in"),
        ({"p": -0.1}, ValueError, "p must be in"),
        ({"kind": "blobs"}, ValueError, "unknown occluder kind 'blobs'"),
        ({"kind": "objects"}, ValueError, "needs a segment bank"),
        ({"kind": 3}, TypeError, "kind must be a kind name"),
        ({"kind": ["circles", 3]}, TypeError, "kind must be a kind name"),
        ({"visibility": 3}, TypeError, "visibility must be a sample key"),
        ({"occluded_value": "1"}, TypeError, "occluded_value must be a number"),
        ({"fill_mask": [1]}, TypeError, "fill_mask must be a number"),
        ({"return_mask": 1}, TypeError, "return_mask must be True or False"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        Occlude(**kwargs)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_tensors_stay_on_their_device():
    sample = {"image": tv.Image(_pixels().cuda()), "boxes": _boxes(BOX).cuda()}
    sample["keypoints"] = tv.KeyPoints(GRID.cuda(), canvas_size=(H, W))
    out = _seeded(kind="circles", degree=0.3, return_mask=True)(sample)
    for key in ("image", OCCLUSION_MASK_KEY, DEGREE_KEY, FLAGS_KEY):
        assert out[key].is_cuda, key
    assert abs(degree_of_occlusion(out[OCCLUSION_MASK_KEY].cpu().numpy(), BOX) - 0.3) <= TOL
