"""occluders.torch.OccludeClip: a tv_tensors.Video occluded as one coherent clip."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from torchvision import tv_tensors as tv  # noqa: E402

import occluders as occ  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion, keypoints_occluded  # noqa: E402
from occluders.torch import DEGREE_KEY, FLAGS_KEY, OCCLUSION_MASK_KEY, OccludeClip  # noqa: E402
from occluders.torch.ranks import SEED_HIGH  # noqa: E402

T, H, W = 6, 96, 112
BOXES = [(10 + 3 * t, 8, 74 + 3 * t, 88) for t in range(T)]


def _video(dtype=torch.uint8):
    g = torch.Generator().manual_seed(0)
    video = torch.randint(1, 256, (T, 3, H, W), generator=g, dtype=torch.uint8)
    return tv.Video(video if dtype == torch.uint8 else video.to(dtype) / 255)


def _sample(video=None, boxes=BOXES, keypoints=True):
    sample = {"video": _video() if video is None else video}
    if boxes is not None:
        sample["boxes"] = tv.BoundingBoxes(list(boxes), format="XYXY", canvas_size=(H, W))
    if keypoints:
        g = torch.Generator().manual_seed(1)
        points = torch.rand((T, 17, 2), generator=g) * torch.tensor([W, H])
        sample["keypoints"] = tv.KeyPoints(points, canvas_size=(H, W))
        sample["visibility"] = torch.full((T, 17), 2, dtype=torch.int64)
    return sample


def _clip_seed(generator_seed):
    """The clip's seed as OccludeClip draws it from its generator (after p)."""
    g = torch.Generator().manual_seed(generator_seed)
    seed = int(torch.randint(0, SEED_HIGH, (), generator=g, dtype=torch.int64).item())
    rng = np.random.default_rng(seed)
    rng.random()
    return int(rng.integers(0, SEED_HIGH))


def _transform(**options):
    options.setdefault("kind", "circles")
    options.setdefault("degree", 0.3)
    options.setdefault("p", 1.0)
    options.setdefault("return_mask", True)
    return OccludeClip(generator=torch.Generator().manual_seed(options.pop("gseed", 3)), **options)


@pytest.mark.parametrize("kind", ["circles", "rectangles", "bars"])
@pytest.mark.parametrize("motion", ["static", "drift", "pass"])
def test_every_frame_meets_its_degree_in_its_own_box(kind, motion):
    out = _transform(kind=kind, motion=motion)(_sample())
    masks = out[OCCLUSION_MASK_KEY]
    assert isinstance(masks, tv.Mask) and masks.shape == (T, H, W) and masks.dtype == torch.bool
    degrees = out[DEGREE_KEY]
    assert degrees.shape == (T,) and degrees.dtype == torch.float32
    for t in range(T):
        measured = degree_of_occlusion(masks[t].numpy(), BOXES[t])
        assert abs(measured - 0.3) <= 0.005
        assert degrees[t].item() == pytest.approx(measured, abs=1e-6)
    # The occluded pixels, and only those, changed.
    changed = (out["video"] != _sample()["video"]).any(dim=1)
    assert not changed[~masks].any()


def test_the_masks_are_those_of_clip_occluder_with_the_same_seed():
    out = _transform(kind="circles", motion="drift", speed=(2, 3), gseed=11)(_sample())
    frames = _video().permute(0, 2, 3, 1).numpy()
    clipper = occ.ClipOccluder(occ.Circles(), motion="drift", speed=(2, 3))
    direct = clipper(frames, np.array(BOXES), degree=0.3, rng=_clip_seed(11))
    np.testing.assert_array_equal(out[OCCLUSION_MASK_KEY].numpy(), direct.masks)
    np.testing.assert_array_equal(out["video"].permute(0, 2, 3, 1).numpy(), direct.images)


def test_motion_and_speed_reach_the_clip():
    static = _transform(motion="static", kind="rectangle")(_sample(boxes=[BOXES[0]] * T))
    masks = static[OCCLUSION_MASK_KEY].numpy()
    # Fixed in the scene, a fixed box, a constant degree: the same mask in every frame.
    assert all((masks[t] == masks[0]).all() for t in range(T))
    fast = _transform(motion="drift", speed=(6, 6), kind="rectangle")(_sample(boxes=[BOXES[0]] * T))
    moved = fast[OCCLUSION_MASK_KEY].numpy()
    assert any((moved[t] != moved[0]).any() for t in range(1, T))


def test_one_box_is_the_box_of_every_frame():
    out = _transform()(_sample(boxes=[BOXES[2]]))
    for t in range(T):
        assert abs(degree_of_occlusion(out[OCCLUSION_MASK_KEY][t].numpy(), BOXES[2]) - 0.3) <= 0.005


def test_no_boxes_occludes_the_whole_frame():
    out = _transform()(_sample(boxes=None))
    assert np.allclose(out[OCCLUSION_MASK_KEY].float().mean(dim=(1, 2)).numpy(), 0.3, atol=0.005)


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32, torch.float64])
def test_dtype_device_and_leading_axis_are_kept(dtype):
    video = _video(dtype)
    out = _transform()(_sample(video=video))
    assert type(out["video"]) is tv.Video and out["video"].dtype == dtype
    assert out["video"].device == video.device and out["video"].shape == video.shape
    leading = tv.Video(video[None])
    out = _transform()(_sample(video=leading))
    assert out["video"].shape == (1, T, 3, H, W) and out["video"].dtype == dtype
    assert out[OCCLUSION_MASK_KEY].shape == (T, H, W)


def test_keypoint_visibility_is_lowered_per_frame():
    sample = _sample()
    out = _transform(kind="rectangles", degree=0.6)(sample)
    masks = out[OCCLUSION_MASK_KEY].numpy()
    points = sample["keypoints"].numpy()
    expected = np.stack([keypoints_occluded(masks[t], points[t]) for t in range(T)])
    assert expected.any() and not expected.all()
    assert out[FLAGS_KEY].dtype == torch.bool
    np.testing.assert_array_equal(out[FLAGS_KEY].numpy(), expected)
    np.testing.assert_array_equal(out["visibility"].numpy(), np.where(expected, 1, 2))
    assert out["visibility"].dtype == torch.int64
    # A frame's flags are its own mask's: another frame's would differ somewhere.
    others = np.stack([keypoints_occluded(masks[0], points[t]) for t in range(T)])
    assert (others != expected).any()


def test_bool_visibility_becomes_false():
    sample = _sample()
    sample["visibility"] = torch.ones((T, 17), dtype=torch.bool)
    out = _transform(kind="rectangles", degree=0.6)(sample)
    np.testing.assert_array_equal(out["visibility"].numpy(), ~out[FLAGS_KEY].numpy())


def test_p_zero_returns_the_clip_unchanged():
    sample = _sample()
    out = _transform(p=0.0)(sample)
    assert torch.equal(out["video"], sample["video"])
    assert not out[OCCLUSION_MASK_KEY].any() and (out[DEGREE_KEY] == 0).all()
    assert torch.equal(out["visibility"], sample["visibility"])


def test_p_is_drawn_per_clip():
    t = OccludeClip(kind="circles", degree=0.3, p=0.5, generator=torch.Generator().manual_seed(0))
    occluded = [bool((t(_sample())["video"] != _video()).any()) for _ in range(12)]
    assert any(occluded) and not all(occluded)


def test_inputs_are_not_mutated():
    sample = _sample()
    before = {k: v.clone() for k, v in sample.items()}
    _transform(kind="rectangles", degree=0.6)(sample)
    assert set(sample) == set(before)
    for k, v in before.items():
        assert torch.equal(sample[k], v)


def test_same_generator_seed_same_clip():
    a = _transform(gseed=5, motion="follow")(_sample())
    b = _transform(gseed=5, motion="follow")(_sample())
    c = _transform(gseed=6, motion="follow")(_sample())
    assert torch.equal(a["video"], b["video"])
    assert not torch.equal(a["video"], c["video"])
    torch.manual_seed(4)
    d = OccludeClip(kind="circles", degree=0.3, p=1.0)(_sample())
    torch.manual_seed(4)
    e = OccludeClip(kind="circles", degree=0.3, p=1.0)(_sample())
    assert torch.equal(d["video"], e["video"])


def test_a_ramp_degree_per_frame():
    out = _transform(degree=occ.Ramp(peak=0.4, floor=0.8))(_sample())
    degrees = out[DEGREE_KEY].numpy()
    assert degrees[0] == pytest.approx(0.32, abs=0.005)
    assert degrees.max() == pytest.approx(0.4, abs=0.005)


@pytest.mark.parametrize("rows", [2, T + 1])
def test_boxes_not_one_per_frame_are_refused(rows):
    with pytest.raises(ValueError, match="BoundingBoxes"):
        _transform()(_sample(boxes=[BOXES[0]] * rows))


@pytest.mark.parametrize("shape", [(2, T, 3, H, W), (1, 1, T, 3, H, W)])
def test_a_video_of_the_wrong_rank_is_refused(shape):
    with pytest.raises(ValueError, match="Video"):
        _transform()({"video": tv.Video(torch.zeros(shape, dtype=torch.uint8))})


def test_a_sample_without_a_video_is_refused():
    with pytest.raises(TypeError, match="Video"):
        _transform()({"image": tv.Image(torch.zeros((3, H, W), dtype=torch.uint8))})


def test_keypoints_not_per_frame_are_refused():
    sample = _sample()
    sample["keypoints"] = tv.KeyPoints(torch.zeros((17, 2)), canvas_size=(H, W))
    with pytest.raises(ValueError, match="KeyPoints"):
        _transform()(sample)


class _Nothing(occ.Occluder):
    """A kind of one's own, which clips do not take."""

    name = "nothing"

    def layout(self, image, box, rng):
        raise NotImplementedError


@pytest.mark.parametrize(
    ("options", "error", "name"),
    [
        ({"motion": "wobble"}, ValueError, "motion"),
        ({"speed": (3, 1)}, ValueError, "speed"),
        ({"kind": _Nothing()}, TypeError, "kind"),
        ({"p": 2.0}, ValueError, "p"),
        ({"return_mask": 1}, TypeError, "return_mask"),
        ({"visibility": 3}, TypeError, "visibility"),
        ({"degree": "often"}, ValueError, "degree"),
    ],
)
def test_bad_options_are_refused_by_name(options, error, name):
    with pytest.raises(error, match=name):
        OccludeClip(**options)


def test_pickling_keeps_the_options():
    t = OccludeClip(kind="bars", degree=(0.2, 0.4), p=0.7, motion="enter", speed=(2, 5))
    back = pickle.loads(pickle.dumps(t))
    for name in ("kind", "degree", "p", "motion", "speed", "visibility", "return_mask"):
        assert getattr(back, name) == getattr(t, name)
    assert repr(back) == repr(t)
    back.p = 1.0
    out = back(_sample())
    assert (out["video"] != _video()).any()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_cuda_video_stays_on_its_device():
    sample = _sample()
    sample = {k: v.cuda() for k, v in sample.items()}
    out = _transform(kind="rectangles", degree=0.6)(sample)
    for key in ("video", OCCLUSION_MASK_KEY, DEGREE_KEY, FLAGS_KEY, "visibility"):
        assert out[key].is_cuda, key
    for t in range(T):
        assert (
            abs(degree_of_occlusion(out[OCCLUSION_MASK_KEY][t].cpu().numpy(), BOXES[t]) - 0.6)
            <= 0.005
        )
