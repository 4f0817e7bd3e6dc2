"""OccludedDataset(clip=True): items whose image is a clip, occluded as one coherent clip."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.utils.data import DataLoader  # noqa: E402
from torchvision import tv_tensors  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.adapters import (  # noqa: E402
    BOX_DEGREE_KEY,
    CLIP_SEED_HIGH,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
)
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.torch import DictItems, OccludedDataset, TupleItems, item_generator  # noqa: E402

T, H, W = 6, 96, 112
CLIP = np.random.default_rng(0).integers(1, 256, (T, H, W, 3), dtype=np.uint8)
BOXES = np.array([(10 + 3 * t, 8, 80 + 3 * t, 90) for t in range(T)], np.float64)
KEYPOINTS = np.concatenate(
    [
        np.random.default_rng(1).uniform(10, 90, (T, 40, 2)),
        np.tile(np.array([2.0] * 30 + [0.0] * 10)[None, :, None], (T, 1, 1)),
    ],
    axis=2,
)


def _box(row):
    return tuple(int(v) for v in row)


def _items(n=1, clip=CLIP, boxes=BOXES, **extra):
    return [{"image": clip, "bbox": boxes, **extra} for _ in range(n)]


def _policy(degree=0.3, p=1.0, kind="circles"):
    return occ.RandomOcclusion(kind, degree=degree, p=p)


def _direct(seed, epoch, index, p, clipper, clip, boxes, degree):
    """What the dataset's stream gives: p, then the clip's seed, then ClipOccluder itself."""
    rng = item_generator(seed, epoch, index)
    if not rng.random() < p:
        return None
    return clipper(clip, boxes, degree=degree, rng=int(rng.integers(0, CLIP_SEED_HIGH)))


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_each_frame_meets_its_degree_in_its_own_box(kind):
    item = OccludedDataset(_items(), _policy(kind=kind), seed=0, clip=True)[0]
    masks, degrees = item[OCCLUSION_MASK_KEY], item[DEGREE_KEY]
    assert masks.shape == (T, H, W) and masks.dtype == np.bool_
    assert degrees.shape == (T,)
    for t in range(T):
        assert degrees[t] == degree_of_occlusion(masks[t], _box(BOXES[t]))
        assert abs(degrees[t] - 0.3) <= 0.005
    assert np.array_equal(item["image"][~masks], CLIP[~masks])
    assert not np.array_equal(item["image"][masks], CLIP[masks])


@pytest.mark.parametrize("motion", ["static", "drift", "enter", "pass", "follow"])
def test_the_masks_are_clip_occluders_with_the_streams_seed(motion):
    ds = OccludedDataset(_items(3), _policy(), seed=11, clip=True, motion=motion, speed=(2, 3))
    ds.set_epoch(4)
    clipper = occ.ClipOccluder(occ.Circles(), motion, (2, 3))
    for index in range(3):
        expected = _direct(11, 4, index, 1.0, clipper, CLIP, BOXES, 0.3)
        item = ds[index]
        assert np.array_equal(item[OCCLUSION_MASK_KEY], expected.masks)
        assert np.array_equal(item["image"], expected.images)
        assert np.array_equal(item[DEGREE_KEY], expected.degrees)


def test_a_degree_range_is_drawn_once_per_clip_by_the_clip_occluder():
    ds = OccludedDataset(_items(), _policy(degree=(0.1, 0.5)), seed=5, clip=True)
    expected = _direct(5, 0, 0, 1.0, occ.ClipOccluder("circles"), CLIP, BOXES, (0.1, 0.5))
    item = ds[0]
    assert np.array_equal(item[OCCLUSION_MASK_KEY], expected.masks)
    assert np.ptp(expected.requested) == 0 and 0.1 <= expected.requested[0] <= 0.5


def test_a_clip_occluder_as_the_occlusion_brings_its_motion_degree_and_p():
    ramp = occ.Ramp(peak=0.4, floor=0.5)
    clipper = occ.ClipOccluder(occ.Bars(), motion="pass", speed=2, degree=ramp, on_jump="ignore")
    ds = OccludedDataset(_items(), clipper, seed=2)  # a ClipOccluder means clips
    assert ds.clip is True
    expected = _direct(2, 0, 0, 1.0, clipper, CLIP, BOXES, ramp)
    item = ds[0]
    assert np.array_equal(item[OCCLUSION_MASK_KEY], expected.masks)
    assert np.all(np.abs(item[DEGREE_KEY] - expected.requested) <= 0.005)
    assert item[DEGREE_KEY].max() > 1.5 * item[DEGREE_KEY].min()  # the ramp, frame by frame

    never = OccludedDataset(_items(), occ.ClipOccluder("circles", degree=0.3, p=0.0), seed=2)
    assert not never[0][OCCLUSION_MASK_KEY].any()


def test_p_is_drawn_per_clip_from_the_items_stream():
    n = 40
    ds = OccludedDataset(_items(n), _policy(p=0.5), seed=9, clip=True)
    occluded = []
    for index in range(n):
        item = ds[index]
        per_frame = item[OCCLUSION_MASK_KEY].any(axis=(1, 2))
        assert per_frame.all() or not per_frame.any()  # a whole clip, or none of it
        expected = item_generator(9, 0, index).random() < 0.5
        assert bool(per_frame.all()) is expected
        if not expected:
            assert np.array_equal(item[DEGREE_KEY], np.zeros(T))
            assert np.array_equal(item["image"], CLIP)
        occluded.append(expected)
    assert 5 < sum(occluded) < n - 5


def test_items_are_the_same_whatever_the_number_of_workers():
    clips = np.random.default_rng(3).integers(0, 256, (8, T, 48, 56, 3), dtype=np.uint8)
    boxes = np.array([(4 + t, 4, 40 + t, 44) for t in range(T)])
    items = [{"image": c, "bbox": boxes, "keypoints": KEYPOINTS[..., :2] / 2} for c in clips]
    ds = OccludedDataset(items, _policy(p=0.7), seed=1, clip=True, to_tensor=True)

    def batches(workers):
        loader = DataLoader(ds, batch_size=3, num_workers=workers)
        return [(b[OCCLUSION_MASK_KEY], b[DEGREE_KEY], b[FLAGS_KEY]) for b in loader]

    serial, parallel = batches(0), batches(2)
    for a, b in zip(serial, parallel, strict=True):
        assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert serial[0][0].shape == (3, T, 48, 56)
    masks = torch.cat([m for m, _, _ in serial])
    assert not torch.equal(masks[0], masks[1])  # every index its own stream
    ds.set_epoch(1)
    assert not torch.equal(ds[0][OCCLUSION_MASK_KEY], masks[0]) or not masks[0].any()


def test_keypoint_flags_per_frame_and_the_visibility_lowered_by_cocos_rule():
    item = OccludedDataset(_items(keypoints=KEYPOINTS), _policy(0.5), seed=0, clip=True)[0]
    flags = item[FLAGS_KEY]
    assert flags.shape == (T, 40) and flags.dtype == np.bool_
    masks = item[OCCLUSION_MASK_KEY]
    for t in range(T):
        expected = occ.keypoints_occluded(masks[t], KEYPOINTS[t])
        assert np.array_equal(flags[t], expected)
    assert flags[:, :30].any()
    lowered = item["keypoints"]
    assert lowered.shape == KEYPOINTS.shape and lowered.dtype == KEYPOINTS.dtype
    v = lowered[..., 2]
    assert (v[:, :30][flags[:, :30]] == 1).all() and (v[:, :30][~flags[:, :30]] == 2).all()
    assert (v[:, 30:] == 0).all()  # unlabelled stays unlabelled
    assert np.array_equal(lowered[..., :2], KEYPOINTS[..., :2])


def test_keypoints_without_visibility_get_flags_only_and_tensors_stay_tensors():
    points = torch.from_numpy(KEYPOINTS[..., :2].copy())
    item = OccludedDataset(_items(keypoints=points), _policy(), seed=0, clip=True)[0]
    assert item["keypoints"] is points
    assert item[FLAGS_KEY].shape == (T, 40)

    visible = torch.from_numpy(KEYPOINTS.astype(np.int64))
    item = OccludedDataset(_items(keypoints=visible), _policy(0.5), seed=0, clip=True)[0]
    lowered = item["keypoints"]
    assert isinstance(lowered, torch.Tensor) and lowered.dtype == torch.int64
    flags = torch.from_numpy(item[FLAGS_KEY])
    assert (lowered[..., 2][flags & (visible[..., 2] > 0)] == 1).all()


def test_one_box_for_every_frame_and_no_box_is_the_whole_frame():
    one = OccludedDataset(_items(boxes=BOXES[:1]), _policy(), seed=0, clip=True)[0]
    for t in range(T):
        assert abs(degree_of_occlusion(one[OCCLUSION_MASK_KEY][t], _box(BOXES[0])) - 0.3) < 0.006
    flat = OccludedDataset(_items(boxes=_box(BOXES[0])), _policy(), seed=0, clip=True)[0]
    assert np.array_equal(flat[OCCLUSION_MASK_KEY], one[OCCLUSION_MASK_KEY])
    whole = OccludedDataset([{"image": CLIP}], _policy(), seed=0, clip=True)[0]
    for t in range(T):
        assert abs(whole[OCCLUSION_MASK_KEY][t].mean() - 0.3) <= 0.005


def test_coco_boxes_per_frame():
    xywh = BOXES.copy()
    xywh[:, 2:] -= xywh[:, :2]
    adapter = DictItems(bbox_format="xywh")
    coco = OccludedDataset(_items(boxes=xywh), _policy(), seed=4, clip=True, adapter=adapter)
    xyxy = OccludedDataset(_items(), _policy(), seed=4, clip=True)
    assert np.array_equal(coco[0][OCCLUSION_MASK_KEY], xyxy[0][OCCLUSION_MASK_KEY])


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_numpy_clips_keep_their_dtype_and_grey_clips_work(dtype):
    clip = (CLIP / 255.0).astype(dtype) if dtype in (np.float32, np.float64) else CLIP.astype(dtype)
    item = OccludedDataset(_items(clip=clip), _policy(), seed=0, clip=True)[0]
    assert item["image"].dtype == dtype and item["image"].shape == clip.shape
    grey = OccludedDataset(_items(clip=clip[..., 0]), _policy(), seed=0, clip=True)[0]
    assert grey["image"].shape == (T, H, W) and grey["image"].dtype == dtype


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32, torch.float16])
def test_tensor_clips_t_c_h_w_keep_dtype_and_a_video_stays_a_video(dtype):
    frames = torch.from_numpy(CLIP).permute(0, 3, 1, 2)
    frames = frames.to(dtype) if dtype == torch.uint8 else (frames / 255).to(dtype)
    for clip in (frames, tv_tensors.Video(frames)):
        item = OccludedDataset(_items(clip=clip), _policy(), seed=0, clip=True)[0]
        out = item["image"]
        assert type(out) is type(clip) and out.dtype == dtype and out.shape == (T, 3, H, W)
        masks = torch.from_numpy(item[OCCLUSION_MASK_KEY])
        assert torch.equal(out.permute(0, 2, 3, 1)[~masks], clip.permute(0, 2, 3, 1)[~masks])
    numpy_item = OccludedDataset(_items(), _policy(), seed=0, clip=True)[0]
    if dtype == torch.uint8:
        assert np.array_equal(item[OCCLUSION_MASK_KEY], numpy_item[OCCLUSION_MASK_KEY])


def test_to_tensor_gives_t_c_h_w_and_bool_and_float_tensors():
    item = OccludedDataset(
        _items(keypoints=KEYPOINTS), _policy(), seed=0, clip=True, to_tensor=True
    )[0]
    plain = OccludedDataset(_items(keypoints=KEYPOINTS), _policy(), seed=0, clip=True)[0]
    assert item["image"].shape == (T, 3, H, W) and item["image"].dtype == torch.uint8
    assert item["image"].is_contiguous()
    assert torch.equal(item["image"].permute(0, 2, 3, 1), torch.from_numpy(plain["image"]))
    assert item[OCCLUSION_MASK_KEY].dtype == torch.bool
    assert item[DEGREE_KEY].dtype == torch.float64 and item[DEGREE_KEY].shape == (T,)
    assert item[FLAGS_KEY].dtype == torch.bool and item[FLAGS_KEY].shape == (T, 40)


def test_inputs_are_not_modified():
    clip, boxes, points = CLIP.copy(), BOXES.copy(), KEYPOINTS.copy()
    tensor = torch.from_numpy(CLIP).permute(0, 3, 1, 2).clone()
    before = tensor.clone()
    items = [
        {"image": clip, "bbox": boxes, "keypoints": points},
        {"image": tensor, "bbox": boxes, "keypoints": points},
    ]
    ds = OccludedDataset(items, _policy(0.5), seed=0, clip=True)
    out = [ds[0], ds[1]]
    assert np.array_equal(clip, CLIP) and np.array_equal(boxes, BOXES)
    assert np.array_equal(points, KEYPOINTS) and torch.equal(tensor, before)
    assert sorted(items[0]) == ["bbox", "image", "keypoints"]
    assert out[0][FLAGS_KEY].any()


def test_tuple_items_append_per_frame_masks_degrees_and_flags():
    items = [(CLIP, BOXES, KEYPOINTS)]
    ds = OccludedDataset(items, _policy(), seed=0, clip=True, adapter=TupleItems(keypoints=2))
    out = ds[0]
    assert len(out) == 6
    image, boxes, lowered, masks, degrees, flags = out
    assert image.shape == CLIP.shape and image.dtype == CLIP.dtype
    assert boxes is BOXES and masks.shape == (T, H, W) and degrees.shape == (T,)
    assert flags.shape == (T, 40) and lowered.shape == KEYPOINTS.shape
    dicts = OccludedDataset(_items(keypoints=KEYPOINTS), _policy(), seed=0, clip=True)[0]
    assert np.array_equal(masks, dicts[OCCLUSION_MASK_KEY])


def test_a_region_per_frame_is_the_degree_and_the_box_degree_comes_too():
    yy, xx = np.mgrid[:H, :W]
    region = np.stack(
        [((xx - 45 - 3 * t) / 25) ** 2 + ((yy - 49) / 35) ** 2 <= 1 for t in range(T)]
    )
    adapter = DictItems(region_key="person")
    items = _items(person=region)
    item = OccludedDataset(items, _policy(), seed=0, clip=True, adapter=adapter)[0]
    masks = item[OCCLUSION_MASK_KEY]
    for t in range(T):
        assert item[DEGREE_KEY][t] == masks[t][region[t]].mean()
        assert abs(item[DEGREE_KEY][t] - 0.3) <= 0.01
        assert item[BOX_DEGREE_KEY][t] == degree_of_occlusion(masks[t], _box(BOXES[t]))


@pytest.mark.parametrize(
    "item, error, match",
    [
        ({"image": CLIP[0], "bbox": BOXES}, ValueError, "image"),  # one frame, not a clip
        ({"image": CLIP[None], "bbox": BOXES}, ValueError, "image"),
        ({"image": torch.zeros(T, H, W), "bbox": BOXES}, ValueError, "image"),
        ({"image": torch.zeros(T, H, W, 3), "bbox": BOXES}, ValueError, "image"),
        ({"image": list(CLIP), "bbox": BOXES}, TypeError, "image"),
        ({"image": CLIP, "bbox": BOXES[:4]}, ValueError, "bbox"),
        ({"image": CLIP, "bbox": np.zeros((T, 3))}, ValueError, "bbox"),
        ({"image": CLIP, "bbox": BOXES, "keypoints": KEYPOINTS[0]}, ValueError, "keypoints"),
        ({"image": CLIP, "bbox": BOXES, "keypoints": KEYPOINTS[:2]}, ValueError, "keypoints"),
        ({"image": CLIP, "bbox": BOXES + 500}, ValueError, "bbox"),
    ],
    ids=[
        "a-frame", "5d-numpy", "3d-tensor", "channels-last-tensor", "a-list", "too-few-boxes",
        "three-columns", "keypoints-of-a-frame", "keypoints-of-two-frames", "box-off-the-frame",
    ],
)  # fmt: skip
def test_bad_items_are_refused_naming_the_argument(item, error, match):
    ds = OccludedDataset([item], _policy(), seed=0, clip=True)
    with pytest.raises(error, match=match):
        ds[0]


@pytest.mark.parametrize(
    "options, error, match",
    [
        ({"clip": 1}, TypeError, "clip"),
        ({"motion": "drift"}, ValueError, "clip=True"),
        ({"speed": 2}, ValueError, "clip=True"),
        ({"clip": True, "motion": "walk"}, ValueError, "motion"),
        ({"clip": True, "speed": -1}, ValueError, "speed"),
        ({"clip": True, "aim": occ.Aim(joints=[0])}, ValueError, "aim"),
        ({"clip": True, "occlusion": occ.RandomOcclusion("circles", degree=lambda r: 0.2)},
         TypeError, "degree"),
        ({"occlusion": occ.ClipOccluder("circles")}, TypeError, "degree"),
        ({"occlusion": occ.ClipOccluder("circles", degree=0.3), "motion": "pass"},
         ValueError, "motion"),
        ({"occlusion": occ.ClipOccluder("circles", degree=0.3), "clip": False},
         ValueError, "clip"),
    ],
    ids=[
        "clip-not-a-bool", "motion-without-clip", "speed-without-clip", "unknown-motion",
        "negative-speed", "aim", "callable-degree", "clip-occluder-without-degree",
        "motion-with-a-clip-occluder", "clip-false-with-a-clip-occluder",
    ],
)  # fmt: skip
def test_bad_options_are_refused_naming_the_argument(options, error, match):
    options = {"occlusion": _policy(), **options}
    occlusion = options.pop("occlusion")
    with pytest.raises(error, match=match):
        OccludedDataset(_items(), occlusion, seed=0, **options)


class _Nothing(occ.Occluder):
    """A kind of one's own, which clips do not take."""

    name = "nothing"

    def layout(self, image, box, rng):
        raise NotImplementedError


def test_kinds_clips_do_not_take_are_refused_naming_the_occlusion():
    with pytest.raises(TypeError, match="occlusion"):
        OccludedDataset(_items(), occ.RandomOcclusion(_Nothing()), seed=0, clip=True)
