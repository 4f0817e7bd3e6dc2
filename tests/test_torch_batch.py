"""occluders.torch.occlude_batch: batched geometric kinds on the tensor's device."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.core.search import MAX_COARSE_EVALS as MAX_EVALS  # noqa: E402
from occluders.torch import BatchOcclusion, occlude_batch  # noqa: E402

KINDS = ["circles", "rectangle", "rectangles", "bars", "mixture"]

CUDA = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)"
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gen(seed: int = 0, device: str = "cpu") -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed)


def _contract_batch(b, seed, device="cpu", h=150, w=170):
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
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-10:]
    assert errors.max() <= 0.02


def _box_degrees(res: BatchOcclusion) -> np.ndarray:
    masks, boxes = res.masks.cpu().numpy(), res.boxes.cpu().numpy()
    return np.array(
        [
            degree_of_occlusion(m, tuple(int(v) for v in b))
            for m, b in zip(masks, boxes, strict=True)
        ]
    )


# -- the degree contract -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_degree_contract_on_cpu_tensors(kind):
    errors = []
    for seed in range(3):
        images, boxes, targets = _contract_batch(100, seed)
        res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(seed))
        errors.append((res.degrees.double() - targets).abs().numpy())
        np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)
    _check_contract(np.concatenate(errors))


@pytest.mark.parametrize("kind", ["rectangles", "circles"])
def test_contract_holds_for_small_boxes_where_a_row_is_a_large_step(kind):
    # In a 64x64 box one row of a rectangle is 1/64 of the box: fine-tuning must split it.
    b = 200
    images = torch.zeros((b, 1, 64, 64), dtype=torch.uint8)
    boxes = torch.tensor([[0, 0, 64, 64]] * b)
    targets = torch.linspace(0.05, 0.7, b, dtype=torch.float64)
    res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(1))
    errors = (res.degrees.double() - targets).abs().numpy()
    _check_contract(errors)
    np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)


def test_tolerance_zero_gets_each_degree_to_the_pixel():
    b = 64
    images = torch.zeros((b, 3, 96, 96), dtype=torch.uint8)
    boxes = torch.tensor([[8, 8, 88, 88]] * b)
    for cls in (occ.Circles, occ.Rectangles, occ.Bars):
        res = occlude_batch(images, boxes, degree=0.3, kind=cls(tolerance=0), generator=_gen(2))
        assert torch.all((res.degrees * 6400 - 1920).abs() <= 0.5 + 1e-3), cls


# -- what comes back ------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
@pytest.mark.parametrize("kind", KINDS)
def test_result_pixels_masks_and_input_untouched(kind, dtype):
    images, boxes, _ = _contract_batch(12, 5)
    if dtype == torch.float32:
        images = images.float() / 255
    before = images.clone()
    res = occlude_batch(images, boxes, degree=0.4, kind=kind, generator=_gen(3))
    assert torch.equal(images, before)
    assert res.images.dtype == dtype and res.images.shape == images.shape
    assert res.images.data_ptr() != images.data_ptr()
    assert res.masks.dtype == torch.bool and res.masks.shape == (12, 150, 170)
    assert res.degrees.shape == (12,) and res.degrees.dtype == torch.float32
    m = res.masks[:, None].expand_as(images)
    assert torch.equal(res.images[~m], images[~m])  # untouched outside the mask
    assert torch.all(res.images[m] == 0)  # black under it
    assert len(res.kinds) == 12
    if kind == "mixture":
        assert set(res.kinds) <= {"circles", "rectangle", "rectangles", "bars"}
    else:
        assert set(res.kinds) == {kind}


def test_rectangles_stay_in_the_box_and_circles_and_bars_may_leave_it():
    images = torch.zeros((40, 1, 120, 120), dtype=torch.uint8)
    boxes = torch.tensor([[30, 30, 90, 90]] * 40)
    inside = torch.zeros((120, 120), dtype=torch.bool)
    inside[30:90, 30:90] = True
    for kind, leaves in (("rectangle", False), ("rectangles", False), ("circles", True),
                         ("bars", True)):  # fmt: skip
        res = occlude_batch(images, boxes, degree=0.5, kind=kind, generator=_gen(4))
        outside = res.masks & ~inside
        assert bool(outside.any()) == leaves, kind


def test_rectangle_is_one_rectangle_of_the_drawn_aspect():
    kind = occ.Rectangle(aspect=(2.0, 2.0))  # height = 2 x width
    images = torch.zeros((30, 1, 200, 200), dtype=torch.uint8)
    res = occlude_batch(images, [[20, 10, 180, 190]] * 30, degree=0.2, kind=kind, generator=_gen(5))
    for m in res.masks.numpy():
        ys, xs = np.nonzero(m)
        w, h = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
        assert m.sum() >= w * h - max(w, h)  # a full rectangle, at most one partial row
        # As the numpy kind: of the heights within 16 of the ideal one, the best area wins.
        assert abs(h - np.sqrt(m.sum() * 2.0)) <= 16.5


def test_layout_parameters_are_read_from_the_occluder():
    images = torch.zeros((30, 1, 160, 160), dtype=torch.uint8)
    boxes = [[20, 20, 140, 140]] * 30
    one = occlude_batch(images, boxes, degree=0.2, kind=occ.Circles(count=1), generator=_gen(6))
    many = occlude_batch(
        images, boxes, degree=0.2, kind=occ.Circles(count=(8, 8), size=(1.0, 1.0)),
        generator=_gen(6),
    )  # fmt: skip

    def components(masks):
        return [cv2.connectedComponents(m.astype(np.uint8))[0] - 1 for m in masks.numpy()]

    assert set(components(one.masks)) == {1}
    assert np.mean(components(many.masks)) > 3
    bars = occlude_batch(images, boxes, degree=0.05, kind=occ.Bars(count=1), generator=_gen(6))
    for m in bars.masks.numpy():  # one straight bar: its pixels lie along a line
        ys, xs = np.nonzero(m)
        pts = np.stack([xs, ys], 1).astype(np.float64)
        evals = np.linalg.eigvalsh(np.cov(pts.T))
        assert evals[1] > 10 * evals[0]


@pytest.mark.parametrize("kind", [occ.Circles(), occ.Rectangles(), occ.Bars()])
def test_shape_statistics_match_the_numpy_kind(kind):
    h, w, box = 140, 160, (20, 25, 140, 125)
    n = 150
    numpy_masks = [kind(np.zeros((h, w), np.uint8), box, degree=0.3, rng=i).mask for i in range(n)]
    res = occlude_batch(
        torch.zeros((n, 1, h, w), dtype=torch.uint8), [box] * n, degree=0.3, kind=kind,
        generator=_gen(7),
    )  # fmt: skip

    def stats(masks):
        out = []
        for m in masks:
            m = np.asarray(m, np.uint8)
            inside = m[box[1] : box[3], box[0] : box[2]].sum()
            ys, xs = np.nonzero(m)
            bbox = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
            out.append(((m.sum() - inside) / inside, m.sum() / bbox))
        return np.mean(out, 0)

    np.testing.assert_allclose(stats(res.masks.numpy()), stats(numpy_masks), atol=0.06)


@pytest.mark.parametrize("fill", ["white", 77, (10, 20, 30), "mean", "random", "noise"], ids=str)
def test_fills(fill):
    images, boxes, _ = _contract_batch(6, 8, h=100, w=100)
    res = occlude_batch(
        images, boxes, degree=0.4, kind=occ.Rectangles(fill=fill), generator=_gen(8)
    )
    for img, out, m in zip(images, res.images, res.masks, strict=True):
        painted = out[:, m]  # (C, covered pixels)
        if fill == "white":
            assert torch.all(painted == 255)
        elif fill == 77:
            assert torch.all(painted == 77)
        elif fill == (10, 20, 30):
            assert painted.T.unique(dim=0).tolist() == [[10, 20, 30]]
        elif fill == "mean":
            mean = torch.floor(img.double().mean((1, 2)) + 0.5)
            assert torch.equal(painted.T.unique(dim=0)[0].double(), mean)
        elif fill == "random":
            assert painted.T.unique(dim=0).shape[0] == 1
        else:
            assert painted.unique().numel() > 100


def test_float_fill_is_in_zero_to_one():
    images = torch.full((4, 3, 80, 80), 0.5)
    res = occlude_batch(images, [[0, 0, 80, 80]] * 4, degree=0.5, kind=occ.Bars(fill="white"))
    assert torch.all(res.images[res.masks[:, None].expand_as(images)] == 1.0)
    with pytest.raises(ValueError, match="fill values must lie in"):
        occlude_batch(images, [[0, 0, 80, 80]] * 4, degree=0.5, kind=occ.Bars(fill=3))


# -- degrees, boxes, seeding ------------------------------------------------------------------


def test_degree_specs():
    images = torch.zeros((50, 1, 100, 100), dtype=torch.uint8)
    boxes = [[10, 10, 90, 90]] * 50
    res = occlude_batch(images, boxes, degree=(0.2, 0.4), kind="circles", generator=_gen(9))
    assert torch.all((res.targets >= 0.2) & (res.targets <= 0.4))
    assert res.targets.unique().numel() == 50
    assert torch.all((res.degrees - res.targets).abs() <= 0.005)
    t = torch.linspace(0, 1, 50)
    res = occlude_batch(images, boxes, degree=t, kind="bars", generator=_gen(9))
    assert res.degrees[0] == 0 and not res.masks[0].any()
    assert res.degrees[-1] == 1.0
    assert torch.all((res.degrees - t).abs() <= 0.005)
    res = occlude_batch(images, boxes, degree=torch.tensor(0.25), kind="rectangle")
    assert torch.all((res.degrees - 0.25).abs() <= 0.005)


@pytest.mark.parametrize(
    ("fmt", "coords"),
    [
        ("XYXY", [[10, 12, 50, 44], [0, 0, 64, 64]]),
        ("XYWH", [[10, 12, 40, 32], [0, 0, 64, 64]]),
        ("CXCYWH", [[30, 28, 40, 32], [32, 32, 64, 64]]),
        ("CXCYWHR", [[30, 28, 40, 32, 0], [32, 32, 64, 64, 0]]),
    ],
)
def test_bounding_boxes_are_read_in_their_format(fmt, coords):
    from torchvision import tv_tensors

    boxes = tv_tensors.BoundingBoxes(
        torch.tensor(coords, dtype=torch.float32), format=fmt, canvas_size=(64, 64)
    )
    images = torch.zeros(2, 3, 64, 64, dtype=torch.uint8)
    res = occlude_batch(images, boxes, degree=0.5, kind="rectangle", generator=_gen())
    assert res.boxes.tolist() == [[10, 12, 50, 44], [0, 0, 64, 64]]
    np.testing.assert_allclose(_box_degrees(res), [0.5, 0.5], atol=0.005)


def test_boxes_are_rounded_and_clipped_per_sample():
    images = torch.zeros((3, 1, 100, 120), dtype=torch.uint8)
    boxes = torch.tensor([[-20.0, -5, 60, 50], [10.4, 20.5, 200, 300], [0, 0, 120, 100]])
    res = occlude_batch(images, boxes, degree=0.3, kind="rectangles", generator=_gen(10))
    assert res.boxes.tolist() == [[0, 0, 60, 50], [10, 21, 120, 100], [0, 0, 120, 100]]
    np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)
    assert torch.all((res.degrees - 0.3).abs() <= 0.005)


def test_a_generator_makes_it_reproducible_and_manual_seed_too():
    images, boxes, _ = _contract_batch(8, 11)
    a = occlude_batch(images, boxes, degree=(0.1, 0.6), kind="mixture", generator=_gen(12))
    b = occlude_batch(images, boxes, degree=(0.1, 0.6), kind="mixture", generator=_gen(12))
    assert torch.equal(a.images, b.images) and a.kinds == b.kinds
    c = occlude_batch(images, boxes, degree=(0.1, 0.6), kind="mixture", generator=_gen(13))
    assert not torch.equal(a.masks, c.masks)
    torch.manual_seed(5)
    d = occlude_batch(images, boxes, degree=0.3, kind="circles")
    torch.manual_seed(5)
    e = occlude_batch(images, boxes, degree=0.3, kind="circles")
    assert torch.equal(d.masks, e.masks)


def test_the_search_is_batched():
    # The controller counts all samples together: the first count covers the whole batch, each
    # later one every sample still searching at once, and the number of counts does not grow
    # with B (no loop over samples).
    from occluders.torch import batch_control

    calls = []
    original = batch_control.count_in_box

    def counting(layout, rows, scale):
        calls.append(scale.shape[0])
        return original(layout, rows, scale)

    batch_control.count_in_box = counting
    try:
        per_batch = {}
        for b in (8, 256):
            calls.clear()
            images, boxes, targets = _contract_batch(b, 14)
            occlude_batch(images, boxes, degree=targets, kind="circles", generator=_gen(14))
            per_batch[b] = list(calls)
    finally:
        batch_control.count_in_box = original
    for b, sizes in per_batch.items():
        assert 1 <= len(sizes) <= MAX_EVALS and sizes[0] == b
        assert sizes == sorted(sizes, reverse=True)  # samples leave the search, none rejoin


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars", "mixture"])
def test_the_search_on_the_device_is_the_search_on_the_host(kind, monkeypatch):
    # On the CPU the controller's arithmetic runs in numpy; on a GPU the very same steps run
    # in torch. Run here with torch, they end on the same scales, masks and counts.
    from occluders.torch import batch, batch_control

    images, boxes, targets = _contract_batch(48, 21)
    host = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(5))
    monkeypatch.setattr(batch, "solve", lambda *args: batch_control._solve(*args, torch))
    device = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(5))
    assert torch.equal(host.masks, device.masks)
    assert torch.equal(host.degrees, device.degrees)
    assert torch.equal(host.images, device.images)


@pytest.mark.parametrize("kind", ["rectangles", "mixture"])
def test_a_bracket_one_step_wide_ends_the_search_with_the_same_result(kind, monkeypatch):
    # Rectangles' coverage is a staircase: a target inside a step is bracketed, then reached
    # by fine-tuning. Stopping once the bracket is one step wide (its ends' levels one
    # apart) gives the very masks that narrowing the bracket to nothing gave, in fewer steps.
    from occluders.torch.batch_layouts import RectLayout

    images, boxes, targets = _contract_batch(96, 31)
    original = RectLayout.count_and_level
    counts = []

    def counting(self, scale):
        counts.append(scale.shape[0])
        return original(self, scale)

    monkeypatch.setattr(RectLayout, "count_and_level", counting)
    stepped = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(8))
    with_levels = len(counts)
    counts.clear()
    monkeypatch.setattr(
        RectLayout, "count_and_level", lambda self, scale: (counting(self, scale)[0], None)
    )
    narrowed = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(8))
    assert torch.equal(stepped.masks, narrowed.masks)
    assert torch.equal(stepped.degrees, narrowed.degrees)
    assert torch.equal(stepped.images, narrowed.images)
    assert with_levels < len(counts), (with_levels, len(counts))


@pytest.mark.parametrize("kind", ["circles", "rectangles", "mixture"])
def test_boxes_and_degrees_that_require_grad_are_read_as_values(kind):
    images, boxes, targets = _contract_batch(8, 41)
    plain = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(2))
    res = occlude_batch(
        images,
        boxes.float().requires_grad_(True),
        degree=targets.clone().requires_grad_(True),
        kind=kind,
        generator=_gen(2),
    )
    assert torch.equal(res.masks, plain.masks) and torch.equal(res.degrees, plain.degrees)
    assert not res.degrees.requires_grad and not res.images.requires_grad


def test_a_mixture_is_sized_by_one_search():
    # Every kind of a mixture is searched together: one controller run for the whole batch.
    from occluders.torch import batch

    solves = []
    original = batch.solve

    def solving(layout, *args):
        solves.append(layout.boxes.shape[0])
        return original(layout, *args)

    batch.solve = solving
    try:
        images, boxes, targets = _contract_batch(64, 21)
        res = occlude_batch(images, boxes, degree=targets, kind="mixture", generator=_gen(21))
    finally:
        batch.solve = original
    assert len(set(res.kinds)) == 4 and solves == [64]


def test_each_kind_of_a_mixture_keeps_its_own_tolerance():
    images = torch.zeros((120, 1, 96, 96), dtype=torch.uint8)
    boxes = torch.tensor([[8, 8, 88, 88]] * 120)  # 6400 pixels
    mix = occ.Mixture([occ.Circles(tolerance=0), occ.Bars(tolerance=0.01)])
    res = occlude_batch(images, boxes, degree=0.3, kind=mix, generator=_gen(16))
    covered = res.degrees.double() * 6400
    circles = torch.tensor([k == "circles" for k in res.kinds])
    assert 0 < int(circles.sum()) < 120
    assert torch.all((covered[circles] - 1920).abs() <= 0.5 + 1e-3)  # to the pixel
    assert torch.all((covered[~circles] - 1920).abs() <= 64 + 1e-3)  # within 1%
    assert bool(((covered[~circles] - 1920).abs() > 0.5).any())  # and not all to the pixel


def test_mixture_weights_are_followed():
    images = torch.zeros((400, 1, 64, 64), dtype=torch.uint8)
    mix = occ.Mixture([occ.Circles(), occ.Bars()], weights=[3, 1])
    res = occlude_batch(images, [[0, 0, 64, 64]] * 400, degree=0.2, kind=mix, generator=_gen(15))
    assert 0.65 < res.kinds.count("circles") / 400 < 0.85


# -- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"images": np.zeros((1, 3, 8, 8))}, TypeError, "images must be a torch.Tensor"),
        ({"images": torch.zeros(3, 8, 8)}, ValueError, r"images must have shape \(B, C, H, W\)"),
        ({"images": torch.zeros(1, 3, 8, 8, dtype=torch.int32)}, TypeError, "images dtype"),
        ({"boxes": torch.zeros(2, 4)}, ValueError, r"boxes must have shape \(B, 4\)"),
        ({"boxes": [[5, 5, 5, 8]]}, ValueError, r"boxes\[0\].*empty"),
        ({"boxes": [[50, 0, 60, 8]]}, ValueError, r"boxes\[0\].*does not overlap"),
        ({"boxes": [[0, 0, float("nan"), 8]]}, ValueError, "not finite"),
        ({"boxes": "box"}, TypeError, "boxes must be"),
        ({"degree": 1.5}, ValueError, r"degree must be in \[0, 1\]"),
        ({"degree": (0.5, 0.2)}, ValueError, "lo <= hi"),
        ({"degree": torch.zeros(3)}, ValueError, r"shape \(B,\)"),
        ({"degree": "half"}, TypeError, "degree must be"),
        ({"kind": "blobs"}, ValueError, "unknown occluder kind"),
        ({"kind": 3}, TypeError, "kind must be a kind name"),
        ({"kind": "objects"}, ValueError, r"^kind='objects': .*segment bank.*Objects\(bank\)"),
        ({"generator": 0}, TypeError, "generator must be a torch.Generator"),
        ({"out": np.zeros((1, 3, 8, 8))}, TypeError, "out must be a torch.Tensor"),
        ({"out": torch.zeros(1, 3, 8, 9)}, ValueError, "out must match the images"),
        ({"out": torch.zeros(1, 3, 8, 8, dtype=torch.float64)}, ValueError, "dtype"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    args = {"images": torch.zeros(1, 3, 8, 8), "boxes": [[0, 0, 8, 8]], "degree": 0.3,
            "kind": "circles", **kwargs}  # fmt: skip
    images, boxes = args.pop("images"), args.pop("boxes")
    with pytest.raises(error, match=match):
        occlude_batch(images, boxes, **args)


@pytest.mark.parametrize("kind", KINDS)
def test_out_receives_the_same_result(kind):
    images, boxes, targets = _contract_batch(16, 8)
    fresh = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(8))
    out = torch.full_like(images, 7)
    res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(8), out=out)
    assert res.images is out
    assert torch.equal(out, fresh.images) and torch.equal(res.masks, fresh.masks)


@pytest.mark.parametrize(
    "kind", ["circles", "rectangle", occ.Rectangles(tolerance=0.0), "bars", "mixture"]
)
def test_autocast_leaves_the_result_and_the_degrees_exact(kind):
    # Under autocast, torch runs matrix products in bfloat16: the counts must not be.
    images, boxes, targets = _contract_batch(12, 9, h=400, w=600)
    boxes[:, 2:] = torch.minimum(boxes[:, :2] + 300, torch.tensor([600.0, 400.0]))
    plain = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(9))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(9))
    assert torch.equal(res.masks, plain.masks) and torch.equal(res.images, plain.images)
    assert torch.equal(res.degrees, plain.degrees)
    np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)


def test_out_may_not_share_storage_with_the_images():
    whole = torch.zeros((4, 3, 8, 8), dtype=torch.uint8)
    for images, out in ((whole, whole), (whole, whole.view(4, 3, 64).view(4, 3, 8, 8)),
                        (whole[:2], whole[2:])):  # fmt: skip
        with pytest.raises(ValueError, match="must not share storage with images"):
            occlude_batch(images, [[0, 0, 8, 8]] * len(images), degree=0.3, kind="circles",
                          out=out)  # fmt: skip
    assert not bool(whole.any())


def test_kinds_without_a_batched_form_are_refused_by_name():
    class Blobs(occ.Occluder):
        name = "blobs"

        def layout(self, rng, box):
            raise NotImplementedError

    with pytest.raises(TypeError, match=r"geometric kinds.*got Blobs"):
        occlude_batch(torch.zeros(1, 3, 8, 8), [[0, 0, 8, 8]], degree=0.3, kind=Blobs())


# -- CUDA -----------------------------------------------------------------------------------------


@CUDA
@pytest.mark.parametrize("kind", KINDS)
def test_degree_contract_on_cuda_tensors(kind):
    images, boxes, targets = _contract_batch(300, 20, device="cuda")
    res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(20, "cuda"))
    assert res.images.device.type == "cuda" and res.masks.device.type == "cuda"
    _check_contract((res.degrees.double() - targets).abs().cpu().numpy())
    np.testing.assert_allclose(res.degrees.cpu().numpy(), _box_degrees(res), rtol=0, atol=1e-7)


@CUDA
def test_a_cpu_generator_is_refused_for_cuda_images():
    with pytest.raises(ValueError, match="generator must be on the images' device"):
        occlude_batch(
            torch.zeros(1, 3, 8, 8, device="cuda"), [[0, 0, 8, 8]], degree=0.3, kind="bars",
            generator=torch.Generator(),
        )  # fmt: skip


# -- Objects on the device ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A small bank of ellipses, stars, rectangles and rings."""
    import vocgen

    from occluders.voc import VocRules, extract_voc

    root = tmp_path_factory.mktemp("torchvoc")
    vocgen.make_devkit(root, 12, seed=3, size=(240, 180), special=False)
    out = root / "bank"
    rules = VocRules(
        include_truncated=True, include_difficult=True, exclude_classes=(), min_area=300
    )
    extract_voc(root, out, rules, workers=1)
    return out


def _red_square_bank(path):
    from occluders.bank import BankWriter

    rgba = np.zeros((40, 40, 4), np.uint8)
    rgba[..., 0] = 255
    rgba[..., 3] = 255
    with BankWriter(path, "test") as w:
        w.add(
            segment_id="r", image_id="r", object_index=0, class_name="red",
            box=(0, 0, 40, 40), area=1600, rgba=rgba,
        )  # fmt: skip
        w.commit()
    return path


def test_objects_meet_the_degree_contract(bank_path):
    kind = occ.Objects(bank_path)
    errors = []
    for seed in range(2):
        images, boxes, targets = _contract_batch(80, 30 + seed, h=72, w=80)
        res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(seed))
        errors.append((res.degrees.double() - targets).abs().numpy())
        np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)
        assert set(res.kinds) == {"objects"}
    _check_contract(np.concatenate(errors))


def test_objects_paste_the_segments_and_leave_other_pixels_alone(bank_path, tmp_path):
    images, boxes, _ = _contract_batch(16, 40, h=90, w=100)
    before = images.clone()
    res = occlude_batch(images, boxes, degree=0.3, kind=occ.Objects(bank_path), generator=_gen(40))
    assert torch.equal(images, before)
    changed = (res.images != images).any(1)
    assert changed[res.masks].float().mean() > 0.9  # occluded pixels show the objects
    # An opaque square about its own size: only a pixel-wide soft edge lies outside the mask.
    red = occ.Objects(_red_square_bank(tmp_path / "red"), count=1)
    res = occlude_batch(images, [[20, 20, 70, 70]] * 16, degree=0.4, kind=red, generator=_gen(4))
    changed = (res.images != images).any(1)
    near = torch.nn.functional.max_pool2d(res.masks[:, None].float(), 5, 1, 2)[:, 0] > 0
    assert not changed[~near].any()


def test_objects_colours_channels_and_bgr(tmp_path):
    red = occ.Objects(_red_square_bank(tmp_path / "red"), count=1)
    images = torch.zeros((8, 3, 96, 96), dtype=torch.uint8)
    boxes = [[16, 16, 80, 80]] * 8
    res = occlude_batch(images, boxes, degree=0.3, kind=red, generator=_gen(41))
    inner = res.images.permute(0, 2, 3, 1)[res.masks]
    assert (inner[:, 0] >= 128).all() and (inner[:, 1:] <= 127).all()
    assert torch.all((res.degrees - 0.3).abs() <= 0.005)
    bgr = occ.Objects(tmp_path / "red", count=1, bgr=True)
    res = occlude_batch(images, boxes, degree=0.3, kind=bgr, generator=_gen(41))
    inner = res.images.permute(0, 2, 3, 1)[res.masks]
    assert (inner[:, 2] >= 128).all() and (inner[:, :2] <= 127).all()
    gray = occlude_batch(
        torch.zeros((4, 1, 96, 96)), boxes[:4], degree=0.3, kind=red, generator=_gen(41)
    )
    v = gray.images[:, 0][gray.masks]
    assert gray.images.dtype == torch.float32 and torch.all((v > 0.14) & (v <= 0.3))


def test_objects_are_resampled_per_footprint_class_with_the_same_result(bank_path, monkeypatch):
    """Grouping a slot's segments by footprint size changes the work, not a pixel."""
    import torch.nn.functional as F

    from occluders.torch import batch_objects

    sampled = []
    grid_sample = F.grid_sample

    def counting(tiles, grid, **kw):
        sampled.append(grid.shape[0] * grid.shape[1] * grid.shape[2])
        return grid_sample(tiles, grid, **kw)

    monkeypatch.setattr(batch_objects.F, "grid_sample", counting)
    kind = occ.Objects(bank_path)
    images, boxes, targets = _contract_batch(40, 45, h=120, w=140)
    runs = {}
    default = batch_objects.FOOTPRINT_RATIO
    for ratio in (default, 1.05, 1e300):  # the default, many classes, one class per slot
        monkeypatch.setattr(batch_objects, "FOOTPRINT_RATIO", ratio)
        sampled.clear()
        for dtype in (torch.uint8, torch.float32):
            batch = images if dtype == torch.uint8 else images.float() / 255
            res = occlude_batch(batch, boxes, degree=targets, kind=kind, generator=_gen(45))
            runs.setdefault(ratio, []).append(res)
        runs[ratio].append(sum(sampled))
    for ratio in (1.05, 1e300):
        for a, b in zip(runs[default][:2], runs[ratio][:2], strict=True):
            assert torch.equal(a.masks, b.masks) and torch.equal(a.images, b.images)
            assert torch.equal(a.degrees, b.degrees)
    # One crop per slot for the whole batch resamples every segment over the largest one's
    # footprint: several times the pixels.
    assert runs[default][2] < 0.6 * runs[1e300][2]
    assert runs[1.05][2] <= runs[default][2]


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_a_channels_last_batch_is_occluded_as_the_contiguous_one(bank_path, dtype):
    images, boxes, _ = _contract_batch(10, 46, h=90, w=100)
    images = images if dtype == torch.uint8 else images.float() / 255
    strided = images.contiguous(memory_format=torch.channels_last)
    for kind in ("circles", "mixture", occ.Objects(bank_path)):
        a = occlude_batch(images, boxes, degree=0.3, kind=kind, generator=_gen(46))
        b = occlude_batch(strided, boxes, degree=0.3, kind=kind, generator=_gen(46))
        assert torch.equal(a.images, b.images) and torch.equal(a.masks, b.masks)
        # The result keeps the input's memory format.
        assert a.images.is_contiguous()
        assert b.images.is_contiguous(memory_format=torch.channels_last)
        assert not b.images.is_contiguous()


def test_uint16_objects_blend_as_the_uint8_ones_at_257_times(bank_path):
    images, boxes, targets = _contract_batch(10, 47, h=90, w=100)
    deep = (images.to(torch.int32) * 257).to(torch.uint16)
    objects = occ.Objects(bank_path)
    for kind in (objects, occ.Mixture([objects, occ.Circles(fill="white")])):
        a = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(47))
        b = occlude_batch(deep, boxes, degree=targets, kind=kind, generator=_gen(47))
        assert b.images.dtype == torch.uint16 and b.kinds == a.kinds
        assert torch.equal(a.masks, b.masks) and torch.equal(a.degrees, b.degrees)
        # Each is its own rounding of the same blend: within half a uint8 step.
        gap = (b.images.to(torch.float64) / 257 - a.images.to(torch.float64)).abs()
        assert gap.max() <= 0.51


def test_objects_under_autocast_give_the_same_result(bank_path):
    images, boxes, targets = _contract_batch(12, 11, h=400, w=600)
    boxes[:, 2:] = torch.minimum(boxes[:, :2] + 300, torch.tensor([600.0, 400.0]))
    kind = occ.Objects(bank_path)
    plain = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(11))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        res = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(11))
    assert torch.equal(res.masks, plain.masks) and torch.equal(res.images, plain.images)
    np.testing.assert_allclose(res.degrees.numpy(), _box_degrees(res), rtol=0, atol=1e-7)


def test_the_atlas_is_uploaded_once_per_bank_and_device(bank_path):
    from occluders.torch.batch_objects import atlas

    kind = occ.Objects(bank_path)
    first = atlas(kind, torch.device("cpu"))
    assert atlas(occ.Objects(bank_path), torch.device("cpu")) is first
    assert first.tiles.dtype == torch.uint8 and first.tiles.shape[:2] == (len(kind.bank), 4)
    assert first.alpha.shape[:2] == (len(kind.bank), 1)
    assert first.ratios.shape == (len(kind.bank), 2)


def test_objects_in_a_mixture_with_geometric_kinds(bank_path):
    mix = occ.Mixture([occ.Objects(bank_path), occ.Circles(fill="white")])
    images, boxes, _ = _contract_batch(30, 42, h=80, w=90)
    res = occlude_batch(images, boxes, degree=0.25, kind=mix, generator=_gen(42))
    assert set(res.kinds) == {"objects", "circles"}
    assert torch.all((res.degrees - 0.25).abs() <= 0.005)
    for i, name in enumerate(res.kinds):
        if name == "circles":
            assert torch.all(res.images[i][:, res.masks[i]] == 255)


def test_objects_write_into_out_alone_and_in_a_mixture(bank_path):
    images, boxes, _ = _contract_batch(12, 44, h=80, w=90)
    for kind in (occ.Objects(bank_path), occ.Mixture([occ.Objects(bank_path), occ.Bars()])):
        fresh = occlude_batch(images, boxes, degree=0.3, kind=kind, generator=_gen(44))
        out = torch.zeros_like(images)
        res = occlude_batch(images, boxes, degree=0.3, kind=kind, generator=_gen(44), out=out)
        assert res.images is out and torch.equal(out, fresh.images)


@CUDA
def test_objects_meet_the_degree_contract_on_cuda_tensors(bank_path):
    images, boxes, targets = _contract_batch(200, 43, device="cuda", h=72, w=80)
    res = occlude_batch(
        images, boxes, degree=targets, kind=occ.Objects(bank_path), generator=_gen(43, "cuda")
    )
    assert res.images.device.type == "cuda"
    _check_contract((res.degrees.double() - targets).abs().cpu().numpy())
    np.testing.assert_allclose(res.degrees.cpu().numpy(), _box_degrees(res), rtol=0, atol=1e-7)
