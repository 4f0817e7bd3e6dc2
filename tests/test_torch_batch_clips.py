"""occlude_batch on (B, T, C, H, W) clips: one coherent occlusion per clip, exact in every frame."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from bankgen import write_bank

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core.occlusion import keypoints_occluded  # noqa: E402
from occluders.torch import BatchOcclusion, occlude_batch  # noqa: E402
from occluders.torch.batch_clips import BatchClipOcclusion  # noqa: E402
from occluders.video import MOTIONS  # noqa: E402

B, T, H, W = 3, 10, 128, 128
STEP = 2  # the person box's speed, pixels per frame


def _clips(seed: int = 0, b: int = B, t: int = T, dtype=torch.uint8) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.randint(0, 256, (b, t, 3, H, W), generator=g, dtype=torch.uint8)
    return x if dtype == torch.uint8 else (x.to(dtype) / 255).to(dtype)


def _boxes(b: int = B, t: int = T, step: int = STEP) -> torch.Tensor:
    one = [[20 + step * i, 16, 100 + step * i, 112] for i in range(t)]
    return torch.tensor([one] * b, dtype=torch.float64)


def _ellipses(boxes: torch.Tensor) -> torch.Tensor:
    """(B, T, H, W) the ellipse inscribed in each frame's box."""
    yy, xx = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    x0, y0, x1, y1 = (boxes[..., i, None, None] for i in range(4))
    cx, cy, a, b = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    return ((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2 <= 1


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch_clips") / "bank"
    write_bank(path)
    return path


def _kinds(bank_path):
    return {
        "circles": occ.Circles(),
        "rectangle": occ.Rectangle(),
        "rectangles": occ.Rectangles(),
        "bars": occ.Bars(),
        "objects": occ.Objects(bank_path),
        "mixture": occ.Mixture(
            [occ.Circles(), occ.Rectangle(), occ.Bars(), occ.Objects(bank_path)]
        ),
    }


KINDS = ("circles", "rectangle", "rectangles", "bars", "objects", "mixture")


def _run(kind, motion="drift", seed=0, images=None, boxes=None, degree=0.3, **options):
    g = torch.Generator().manual_seed(seed)
    owner = occ.ClipOccluder(kind, motion=motion, **options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", occ.ClipWarning)
        return occlude_batch(
            _clips(seed) if images is None else images,
            _boxes() if boxes is None else boxes,
            degree=degree,
            kind=owner,
            generator=g,
        )


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("name", KINDS)
def test_every_frame_of_every_clip_meets_its_degree(bank_path, name, motion):
    res = _run(_kinds(bank_path)[name], motion)
    assert isinstance(res, BatchClipOcclusion) and isinstance(res, BatchOcclusion)
    assert res.images.shape == (B, T, 3, H, W) and res.masks.shape == (B, T, H, W)
    assert res.degrees.shape == res.targets.shape == res.scales.shape == (B, T)
    assert res.motion == motion and len(res.kinds) == B
    assert float((res.degrees - 0.3).abs().max()) <= 0.005
    boxes = res.boxes
    for b in range(B):
        for t in range(T):
            x0, y0, x1, y1 = boxes[b, t].tolist()
            inside = res.masks[b, t, y0:y1, x0:x1]
            assert math.isclose(
                float(inside.float().mean()), float(res.degrees[b, t]), rel_tol=1e-6
            )
            # The pixels outside the mask are the input's (a segment's soft edge is blended
            # beyond the opaque pixels the mask holds).
            keep = ~res.masks[b, t]
            if name not in ("objects", "mixture"):
                assert torch.equal(res.images[b, t][:, keep], _clips(0)[b, t][:, keep])


@pytest.mark.parametrize("name", KINDS)
def test_the_degree_of_a_region_per_frame(bank_path, name):
    boxes = _boxes()
    region = _ellipses(boxes)
    g = torch.Generator().manual_seed(3)
    owner = occ.ClipOccluder(_kinds(bank_path)[name], motion="drift")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", occ.ClipWarning)
        res = occlude_batch(_clips(), boxes, degree=0.4, kind=owner, generator=g, region=region)
    assert float((res.degrees - 0.4).abs().max()) <= 0.005
    for b in range(B):
        for t in range(T):
            m, r = res.masks[b, t], region[b, t]
            assert math.isclose(float(m[r].float().mean()), float(res.degrees[b, t]), rel_tol=1e-6)
    assert torch.equal(res.regions, region)
    assert not torch.equal(res.box_degrees, res.degrees)


@pytest.mark.parametrize("motion", MOTIONS)
def test_the_group_moves_within_its_speed_bound(motion):
    speed = (1.0, 3.0)
    res = _run(occ.Circles(), motion, speed=speed)
    boxes = res.boxes.double()
    centres = (boxes[..., :2] + boxes[..., 2:]) / 2
    relative = res.offsets - (centres - centres[:, :1])  # the move relative to the box
    steps = (relative[:, 1:] - relative[:, :-1]).norm(dim=-1)
    if motion == "static":
        assert torch.equal(res.offsets, torch.zeros_like(res.offsets))
    else:
        assert float(steps.max()) <= speed[1] + 1e-9
        assert float(steps.max()) > 0


def test_clips_draw_their_own_motions_and_shapes():
    res = _run(occ.Circles(), "drift")
    assert not torch.equal(res.offsets[0], res.offsets[1])
    assert not torch.equal(res.masks[0], res.masks[1])


def test_the_scale_changes_within_its_bound_for_a_smooth_clip():
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.ClipWarning)  # none for a smooth clip
        g = torch.Generator().manual_seed(0)
        owner = occ.ClipOccluder(occ.Rectangles(), motion="drift", max_scale_step=0.25)
        res = occlude_batch(_clips(), _boxes(), degree=0.3, kind=owner, generator=g)
    ratio = res.scales[:, 1:] / res.scales[:, :-1]
    assert float(ratio.max()) <= 1.25 and float(ratio.min()) >= 1 / 1.25


def _jumpy() -> torch.Tensor:
    degree = torch.full((B, T), 0.1, dtype=torch.float64)
    degree[:, T // 2 :] = 0.6
    return degree


def test_a_jump_in_the_schedule_warns_naming_the_clip_and_frame():
    g = torch.Generator().manual_seed(0)
    owner = occ.ClipOccluder(occ.Circles(), motion="static")
    with pytest.warns(occ.ClipWarning, match=rf"\[0, {T // 2}\]") as caught:
        res = occlude_batch(_clips(), _boxes(), degree=_jumpy(), kind=owner, generator=g)
    assert caught[0].filename == __file__  # the caller's line
    assert float((res.degrees - res.targets).abs().max()) <= 0.005  # still met


def test_clamp_holds_the_scale_and_the_degree_falls_out():
    g = torch.Generator().manual_seed(0)
    owner = occ.ClipOccluder(occ.Circles(), motion="static", on_jump="clamp", max_scale_step=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.ClipWarning)
        res = occlude_batch(_clips(), _boxes(), degree=_jumpy(), kind=owner, generator=g)
    ratio = res.scales[:, 1:] / res.scales[:, :-1]
    assert float(ratio.max()) <= 1.1 + 1e-6
    late = res.degrees[:, T // 2 :]
    assert float(late[:, 0].max()) < 0.6 - 0.05  # held below the jump
    for b in range(B):  # the reported degrees are the masks'
        for t in range(T):
            x0, y0, x1, y1 = res.boxes[b, t].tolist()
            got = float(res.masks[b, t, y0:y1, x0:x1].float().mean())
            assert math.isclose(got, float(res.degrees[b, t]), rel_tol=1e-6)


def test_fixed_size_keeps_the_shapes_size_in_pixels():
    boxes = _boxes(step=0)  # a still box: the same shapes cover the same share
    res = _run(occ.Circles(), "drift", boxes=boxes, size="fixed")
    assert abs(float(res.degrees[0, 0]) - 0.3) <= 0.005
    np.testing.assert_allclose(res.scales, res.scales[:, :1].expand(B, T), rtol=1e-6)
    areas = res.masks.flatten(2).sum(-1).double()
    # Circles drifting inside a still box: their pixels change only at the box's edges.
    assert float((areas / areas[:, :1] - 1).abs().max()) < 0.2


@pytest.mark.parametrize(
    "fill", ["random", "mean", "black", "random_per_shape", "noise", "box_mean", "blur"]
)
def test_fills_are_drawn_once_per_clip(fill):
    res = _run(occ.Rectangle(fill=fill), "static", boxes=_boxes(step=0))
    for b in range(B):
        m = res.masks[b]  # (T, H, W)
        both = m.all(0)  # covered in every frame
        assert int(both.sum()) > 100
        painted = res.images[b][:, :, both]  # (T, C, n)
        if fill in ("random", "mean", "black", "random_per_shape", "noise"):
            # The shapes stand still: the same pixels show the same fill in every frame.
            assert torch.equal(painted, painted[:1].expand_as(painted))
    if fill == "random":  # but each clip its own
        colours = [res.images[b, 0][:, res.masks[b, 0]][:, 0].tolist() for b in range(B)]
        assert len({tuple(c) for c in colours}) == B


def test_noise_moves_with_the_shapes():
    res = _run(occ.Rectangle(fill="noise"), "drift", boxes=_boxes(step=0), speed=(2.0, 2.0))
    shifts = torch.round(res.offsets).long()
    for b in range(B):
        for t in range(T - 1):
            dx, dy = (shifts[b, t + 1] - shifts[b, t]).tolist()
            a, c = res.masks[b, t], res.masks[b, t + 1]
            ys, xs = torch.nonzero(a, as_tuple=True)
            ok = (ys + dy >= 0) & (ys + dy < H) & (xs + dx >= 0) & (xs + dx < W)
            ys, xs = ys[ok], xs[ok]
            moved = c[ys + dy, xs + dx]
            assert int(moved.sum()) > 50
            was = res.images[b, t][:, ys[moved], xs[moved]]
            now = res.images[b, t + 1][:, ys[moved] + dy, xs[moved] + dx]
            assert torch.equal(was, now)


def test_objects_keep_their_segment_through_the_clip(bank_path):
    still = _clips()[:, :1].expand(B, T, 3, H, W).clone()  # a segment blends with the scene
    res = _run(occ.Objects(bank_path), "static", images=still, boxes=_boxes(step=0))
    for b in range(B):
        both = res.masks[b].all(0)
        painted = res.images[b][:, :, both]
        assert int(both.sum()) > 50
        assert torch.equal(painted, painted[:1].expand_as(painted))


def test_the_same_generator_seed_gives_the_same_clips_and_the_input_is_kept():
    images = _clips()
    before = images.clone()
    a = _run(occ.Mixture([occ.Circles(), occ.Bars()]), "follow", images=images)
    b = _run(occ.Mixture([occ.Circles(), occ.Bars()]), "follow", images=images)
    assert torch.equal(images, before)
    assert torch.equal(a.images, b.images) and torch.equal(a.masks, b.masks)
    assert a.kinds == b.kinds


@pytest.mark.parametrize("dtype", [torch.float32, torch.uint16])
def test_other_dtypes(dtype):
    res = _run(occ.Circles(fill="noise"), "drift", images=_clips(dtype=dtype))
    assert res.images.dtype == dtype
    assert float((res.degrees - 0.3).abs().max()) <= 0.005


def test_out_receives_the_clips():
    images = _clips()
    out = torch.empty_like(images)
    g = torch.Generator().manual_seed(0)
    res = occlude_batch(images, _boxes(), degree=0.3, kind="circles", generator=g, out=out)
    assert res.images.data_ptr() == out.data_ptr()
    again = occlude_batch(images, _boxes(), degree=0.3, kind="circles",
                          generator=torch.Generator().manual_seed(0))  # fmt: skip
    assert torch.equal(out, again.images)
    assert again.motion == "drift"  # a kind name moves as ClipOccluder's default


def test_out_whose_clip_and_frame_axes_do_not_merge():
    images = _clips()
    out = torch.empty((T, B, 3, H, W), dtype=torch.uint8).transpose(0, 1)
    res = occlude_batch(images, _boxes(), degree=0.3, kind="bars",
                        generator=torch.Generator().manual_seed(1), out=out)  # fmt: skip
    again = occlude_batch(images, _boxes(), degree=0.3, kind="bars",
                          generator=torch.Generator().manual_seed(1))  # fmt: skip
    assert res.images is out and torch.equal(out, again.images)


def test_boxes_as_one_bounding_boxes_per_clip_in_its_own_format():
    from torchvision import tv_tensors

    xyxy = _boxes()
    xywh = xyxy.clone()
    xywh[..., 2:] -= xywh[..., :2]
    per_clip = [tv_tensors.BoundingBoxes(c, format="XYWH", canvas_size=(H, W)) for c in xywh]
    a = occlude_batch(_clips(), per_clip, degree=0.3, kind="bars",
                      generator=torch.Generator().manual_seed(2))  # fmt: skip
    b = occlude_batch(_clips(), xyxy, degree=0.3, kind="bars",
                      generator=torch.Generator().manual_seed(2))  # fmt: skip
    assert torch.equal(a.boxes, b.boxes) and torch.equal(a.masks, b.masks)
    other = [tv_tensors.BoundingBoxes(c, format="XYXY", canvas_size=(H, W + 1)) for c in xyxy]
    with pytest.raises(ValueError, match="canvas_size"):
        occlude_batch(_clips(), other, degree=0.3, kind="bars")
    with pytest.raises(ValueError, match="a list of B of them"):
        occlude_batch(_clips(), per_clip[0], degree=0.3, kind="bars")


def test_p_leaves_clips_unoccluded():
    g = torch.Generator().manual_seed(0)
    images = _clips()
    res = occlude_batch(images, _boxes(), degree=0.3, kind=occ.ClipOccluder("circles", p=0.0),
                        generator=g)  # fmt: skip
    assert res.kinds == ("none",) * B
    assert torch.equal(res.images, images) and not bool(res.masks.any())
    assert bool(torch.isnan(res.scales).all())
    assert torch.equal(res.targets, torch.full((B, T), 0.3))


def test_degree_per_clip_per_frame_range_and_ramp():
    per_clip = torch.tensor([0.1, 0.3, 0.5])
    res = _run(occ.Circles(), degree=per_clip)
    np.testing.assert_allclose(res.targets, per_clip[:, None].expand(B, T))
    per_frame = torch.linspace(0.2, 0.4, T, dtype=torch.float64)[None].expand(B, T)
    res = _run(occ.Circles(), degree=per_frame)
    np.testing.assert_allclose(res.targets, per_frame.float())
    assert float((res.degrees - res.targets).abs().max()) <= 0.005
    res = _run(occ.Circles(), degree=(0.2, 0.5))
    assert bool((res.targets == res.targets[:, :1]).all())  # one draw per clip
    assert len(set(res.targets[:, 0].tolist())) == B
    ramp = occ.Ramp(peak=(0.3, 0.5))
    res = _run(occ.Circles(), degree=ramp)
    peak = res.targets.amax(1, keepdim=True).double()
    np.testing.assert_allclose(res.targets, peak * torch.from_numpy(ramp.profile(T)), rtol=1e-6)
    assert float((res.degrees - res.targets).abs().max()) <= 0.005


def test_zero_degree_frames_are_left_alone():
    degree = torch.full((B, T), 0.3, dtype=torch.float64)
    degree[:, 0] = 0.0
    res = _run(occ.Circles(), degree=degree)
    assert not bool(res.masks[:, 0].any()) and bool(torch.isnan(res.scales[:, 0]).all())
    assert float((res.degrees[:, 1:] - 0.3).abs().max()) <= 0.005


def test_keypoint_flags_per_frame_match_the_masks():
    res = _run(occ.Circles())
    rng = np.random.default_rng(0)
    kp = rng.uniform(-5, W + 5, (B, T, 17, 3))
    kp[0, 0, 0, 0] = np.nan
    flags = res.occluded(torch.from_numpy(kp))
    assert flags.shape == (B, T, 17) and flags.dtype == torch.bool
    for b in range(B):
        want = keypoints_occluded(res.masks[b].numpy(), kp[b])
        assert flags[b].tolist() == want.tolist()
    with pytest.raises(ValueError, match=r"\(B, T, K, D\)"):
        res.occluded(kp[0])


def _walking_knees() -> torch.Tensor:
    """(B, T, 17, 3) COCO keypoints: the left knee (13) low in the box, the others unlabelled."""
    kp = torch.zeros((B, T, 17, 3), dtype=torch.float64)
    boxes = _boxes()
    kp[..., 13, 0] = (boxes[..., 0] + boxes[..., 2]) / 2
    kp[..., 13, 1] = boxes[..., 1] + 0.75 * (boxes[..., 3] - boxes[..., 1])
    kp[..., 13, 2] = 2
    return kp


@pytest.mark.parametrize("name", ["circles", "rectangles", "bars", "objects"])
def test_aimed_clips_start_on_the_first_frame_s_joint(bank_path, name):
    kp = _walking_knees()
    g = torch.Generator().manual_seed(0)
    owner = occ.ClipOccluder(_kinds(bank_path)[name], motion="drift")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", occ.ClipWarning)
        res = occlude_batch(_clips(), _boxes(), degree=0.3, kind=owner, generator=g,
                            aim=occ.Aim("left_knee"), keypoints=kp)  # fmt: skip
    assert float((res.degrees - 0.3).abs().max()) <= 0.005
    for b in range(B):
        assert res.aimed[b] is not None and set(res.aimed[b]) == {13}
        x, y = int(kp[b, 0, 13, 0]), int(kp[b, 0, 13, 1])
        if name != "bars":  # a bar may be thinner than its centre's pixel
            assert bool(res.masks[b, 0, y, x])  # the shapes start on the knee


def test_a_clip_without_its_joint_in_the_first_frame_is_not_aimed():
    kp = _walking_knees()
    kp[1, 0, 13, 2] = 0  # clip 1: the knee not labelled in frame 0
    g = torch.Generator().manual_seed(0)
    res = occlude_batch(_clips(), _boxes(), degree=0.3, kind="circles", generator=g,
                        aim=occ.Aim("left_knee"), keypoints=kp.numpy())  # fmt: skip
    assert res.aimed[1] is None and res.aimed[0] is not None
    assert float((res.degrees - 0.3).abs().max()) <= 0.005


def test_empty_batches_pass_through():
    for b, t in ((0, T), (B, 0)):
        images = torch.zeros((b, t, 3, H, W), dtype=torch.uint8)
        boxes = torch.zeros((b, t, 4)) + torch.tensor([0.0, 0.0, 10.0, 10.0])
        res = occlude_batch(images, boxes, degree=0.3, kind="circles")
        assert res.images.shape == images.shape and res.masks.shape == (b, t, H, W)
        assert res.degrees.shape == (b, t)


def test_bad_arguments_name_themselves():
    images = _clips()
    with pytest.raises(ValueError, match=r"boxes of a clip batch must have shape \(B, T, 4\)"):
        occlude_batch(images, torch.zeros((B, 4)), degree=0.3, kind="circles")
    bad = _boxes().clone()
    bad[1, 4] = torch.tensor([50.0, 50.0, 40.0, 60.0])
    with pytest.raises(ValueError, match=r"boxes\[1, 4\]"):
        occlude_batch(images, bad, degree=0.3, kind="circles")
    with pytest.raises(ValueError, match="region of a clip batch"):
        occlude_batch(images, _boxes(), degree=0.3, kind="circles",
                      region=torch.ones((B, H, W), dtype=torch.bool))  # fmt: skip
    with pytest.raises(ValueError, match=r"degree as a tensor of a clip batch"):
        occlude_batch(images, _boxes(), degree=torch.zeros(T + 1), kind="circles")
    with pytest.raises(ValueError, match="'ramp'"):
        occlude_batch(images, _boxes(), degree="ramps", kind="circles")
    with pytest.raises(ValueError, match=r"keypoints of a clip batch must have shape \(B, T, K"):
        occlude_batch(images, _boxes(), degree=0.3, kind="circles", aim=occ.Aim("all"),
                      keypoints=torch.zeros((B, 17, 3)))  # fmt: skip
    with pytest.raises(TypeError, match="keypoints"):
        occlude_batch(images, _boxes(), degree=0.3, kind="circles", aim=occ.Aim("all"))
    with pytest.raises(TypeError, match="joint_radius"):
        occlude_batch(images, _boxes(), degree=0.3, kind="circles", aim=occ.Aim("all"),
                      keypoints=torch.zeros((B, T, 17, 3)), joint_radius=0.1)  # fmt: skip
    with pytest.raises(ValueError, match="bank="):
        occlude_batch(images, _boxes(), degree=0.3, kind=occ.ClipOccluder("circles"), bank="x")
    with pytest.raises(ValueError, match=r"\(B, T, C, H, W\)"):
        occlude_batch(images[:, :, :, :0], _boxes(), degree=0.3, kind="circles")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
@pytest.mark.parametrize("fill", ["noise", "random_per_shape"])
def test_clips_on_cuda(bank_path, fill):
    device = torch.device("cuda")
    g = torch.Generator(device=device).manual_seed(0)
    owner = occ.ClipOccluder(
        occ.Mixture([occ.Circles(fill=fill), occ.Rectangle(fill=fill), occ.Objects(bank_path)]),
        motion="pass",
    )
    images, boxes = _clips().to(device), _boxes().to(device)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", occ.ClipWarning)
        res = occlude_batch(images, boxes, degree=occ.Ramp(peak=0.4), kind=owner, generator=g,
                            region=_ellipses(_boxes()).to(device))  # fmt: skip
    assert res.images.device.type == res.masks.device.type == res.scales.device.type == "cuda"
    assert float((res.degrees - res.targets).abs().max()) <= 0.005
    flags = res.occluded(torch.zeros((B, T, 17, 3), device=device))
    assert flags.device.type == "cuda" and flags.shape == (B, T, 17)
