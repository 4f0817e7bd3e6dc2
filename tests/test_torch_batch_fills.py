"""occlude_batch paints every library fill as the per-image kinds define it.

Deterministic fills (numbers, Normalized, mean, box mean, blur) are compared with the per-image
definition pixel by pixel; random ones with their distribution and their structure (one colour
per occlusion or per shape). A fill the batched path does not paint is refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core import fill as F  # noqa: E402
from occluders.torch import occlude_batch  # noqa: E402

TOP = {torch.uint8: 255, torch.uint16: 65535, torch.float32: 1.0, torch.float64: 1.0}
DTYPES = list(TOP)


def batch(dtype, b=4, c=3, h=72, w=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand((b, c, h, w), generator=g, dtype=torch.float64)
    if dtype in (torch.uint8, torch.uint16):
        return torch.floor(x * TOP[dtype]).to(torch.int32).to(dtype)
    return x.to(dtype)


BOXES = torch.tensor([[8, 6, 88, 70], [0, 0, 96, 72], [30, 10, 60, 60], [50, 20, 96, 72]])


def numpy_of(t):
    """(C, H, W) tensor as an (H, W, C) numpy array (uint16 by way of int32)."""
    if t.dtype == torch.uint16:
        return t.to(torch.int32).permute(1, 2, 0).numpy().astype(np.uint16)
    return t.permute(1, 2, 0).numpy()


def occlude(images, fill, kind=occ.Circles, degree=0.4, seed=1):
    g = torch.Generator().manual_seed(seed)
    return occlude_batch(images, BOXES, degree=degree, kind=kind(fill=fill), generator=g)


def as64(t):
    return t.to(torch.int32).double() if t.dtype == torch.uint16 else t.double()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    "fill", ["box_mean", "random_per_shape", "gaussian", "blur", F.Normalized(0.2, 0.5, 0.2),
             F.GaussianNoise(0.5, 0.1), F.Blur(2.0)],
)  # fmt: skip
def test_every_fill_paints_only_under_the_masks(dtype, fill):
    images = batch(dtype)
    before = images.clone()
    res = occlude(images, fill)
    assert torch.equal(images, before)
    keep = ~res.masks[:, None].expand_as(images)
    assert torch.equal(as64(res.images)[keep], as64(images)[keep])
    assert ((res.degrees - 0.4).abs() <= 0.005).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_box_mean_is_each_sample_box_mean(dtype):
    images = batch(dtype)
    res = occlude(images, "box_mean")
    for i, (x0, y0, x1, y1) in enumerate(BOXES.tolist()):
        mean = as64(images[i, :, y0:y1, x0:x1]).mean((1, 2))
        if dtype in (torch.uint8, torch.uint16):
            mean = torch.floor(mean + 0.5)
        got = as64(res.images[i]).permute(1, 2, 0)[res.masks[i]]
        torch.testing.assert_close(got, mean.expand_as(got), rtol=1e-6, atol=0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_normalized_is_the_per_image_value(dtype):
    images = batch(dtype)
    fill = F.Normalized((0.0, 1.0, -1.0))
    res = occlude(images, fill)
    per_image = occ.Circles(fill=fill)(numpy_of(images[0]), (8, 6, 88, 70), degree=0.4, rng=0)
    expected = torch.tensor(per_image.image[per_image.mask][0].astype(np.float64))
    got = as64(res.images[0]).permute(1, 2, 0)[res.masks[0]]
    torch.testing.assert_close(got, expected.expand_as(got), rtol=1e-6, atol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("sigma", [None, 1.5, 4.0, 40.0])  # 40: wider than the image
def test_blur_is_the_per_image_blur(dtype, sigma):
    images = batch(dtype)
    res = occlude(images, F.Blur(sigma), degree=0.6)
    for i, box in enumerate(BOXES.tolist()):
        image = numpy_of(images[i])
        h, w = image.shape[:2]
        region = F.FillArea((0, 0, w, h), tuple(box), np.ones((h, w), np.uint8))
        expected = F.Blur(sigma).paint(image, region, np.random.default_rng(0))
        mask = res.masks[i].numpy()
        got = numpy_of(res.images[i])[mask].astype(np.float64)
        want = expected[mask].astype(np.float64)
        # Integer images: the same sums, rounded once; a tie summed in another order may
        # round the other way. Float images: to float32 precision.
        tol = 1.0 if dtype in (torch.uint8, torch.uint16) else 1e-5
        assert np.abs(got - want).max() <= tol
        if dtype in (torch.uint8, torch.uint16):
            assert np.mean(got != want) < 0.001


def test_random_per_shape_is_one_colour_per_shape_and_several_per_sample():
    images = batch(torch.uint8, b=8)
    g = torch.Generator().manual_seed(3)
    boxes = torch.tensor([[8, 6, 88, 70]] * 8)
    kind = occ.Circles(count=6, fill="random_per_shape")
    res = occlude_batch(images, boxes, degree=0.5, kind=kind, generator=g)
    counts = []
    for i in range(8):
        colours = torch.unique(res.images[i].permute(1, 2, 0)[res.masks[i]], dim=0)
        counts.append(len(colours))
    assert max(counts) >= 4 and min(counts) >= 1 and max(counts) <= 6
    one = occ.Rectangle(fill="random_per_shape")
    res = occlude_batch(images, boxes, degree=0.3, kind=one, generator=g)
    for i in range(8):
        got = res.images[i].permute(1, 2, 0)[res.masks[i]]
        assert (got == got[0]).all()


@pytest.mark.parametrize("kind", [occ.Rectangles(count=4), occ.Bars(count=4)])
def test_random_per_shape_for_rectangles_and_bars(kind):
    images = batch(torch.float32, b=6)
    kind = type(kind)(count=4, fill="random_per_shape")
    res = occlude_batch(images, BOXES.repeat(2, 1)[:6], degree=0.4, kind=kind,
                        generator=torch.Generator().manual_seed(0))  # fmt: skip
    counts = [len(torch.unique(res.images[i].permute(1, 2, 0)[res.masks[i]], dim=0))
              for i in range(6)]  # fmt: skip
    assert max(counts) >= 2 and max(counts) <= 4


@pytest.mark.parametrize("dtype", DTYPES)
def test_gaussian_follows_each_image_statistics(dtype):
    g = torch.Generator().manual_seed(0)
    means = torch.tensor([[0.3, 0.6, 0.5], [0.7, 0.4, 0.5]], dtype=torch.float64)
    stds = torch.tensor([[0.05, 0.1, 0.02], [0.02, 0.05, 0.1]], dtype=torch.float64)
    x = torch.randn((2, 3, 120, 160), generator=g, dtype=torch.float64)
    x = (x * stds[:, :, None, None] + means[:, :, None, None]).clamp(0, 1)
    images = (torch.floor(x * TOP[dtype]).to(torch.int32).to(dtype) if dtype in
              (torch.uint8, torch.uint16) else x.to(dtype))  # fmt: skip
    boxes = torch.tensor([[0, 0, 160, 120]] * 2)
    res = occlude_batch(images, boxes, degree=0.8, kind=occ.Rectangle(fill="gaussian"),
                        generator=g)  # fmt: skip
    for i in range(2):
        got = as64(res.images[i]).permute(1, 2, 0)[res.masks[i]] / TOP[dtype]
        own = as64(images[i]).reshape(3, -1) / TOP[dtype]
        torch.testing.assert_close(got.mean(0), own.mean(1), atol=0.01, rtol=0)
        torch.testing.assert_close(got.std(0), own.std(1), atol=0.005, rtol=0.05)


def test_a_fill_of_ones_own_is_refused_by_name_before_any_work():
    class Mine(F.Fill):
        spec = "mine"

        def pixels(self, image, shape, rng):
            return np.zeros(shape, image.dtype)

    class SubBlur(F.Blur):
        pass

    images = batch(torch.uint8)
    for fill in (Mine(), SubBlur()):
        with pytest.raises(TypeError, match=f"{type(fill).__name__} works with the per-image"):
            occlude(images, fill)
    mixture = occ.Mixture([occ.Circles(), occ.Bars(fill=Mine())])
    with pytest.raises(TypeError, match="Mine works with the per-image"):
        occlude_batch(images, BOXES, degree=0.3, kind=mixture)


def test_fills_in_a_mixture_follow_each_kind():
    images = batch(torch.uint8, b=16)
    boxes = torch.tensor([[8, 6, 88, 70]] * 16)
    mixture = occ.Mixture([occ.Circles(fill="white"), occ.Bars(fill="box_mean")])
    res = occlude_batch(images, boxes, degree=0.3, kind=mixture,
                        generator=torch.Generator().manual_seed(0))  # fmt: skip
    assert set(res.kinds) == {"circles", "bars"}
    for i, kind in enumerate(res.kinds):
        got = res.images[i].permute(1, 2, 0)[res.masks[i]]
        if kind == "circles":
            assert (got == 255).all()
        else:
            mean = torch.floor(images[i, :, 6:70, 8:88].double().mean((1, 2)) + 0.5)
            assert (got.double() == mean).all()


# -- DegreeWarning from the batched path --------------------------------------------------------


def test_occlude_batch_warns_once_for_samples_that_miss_and_names_the_farthest(monkeypatch):
    import dataclasses
    import warnings

    from occluders.torch import batch as batch_module

    images = batch(torch.uint8, b=4)
    real = batch_module.solve

    def loses_two(*args, **kwargs):  # samples 1 and 3 end with nothing drawn
        s = real(*args, **kwargs)
        masks, counts = s.masks.clone(), s.counts.clone()
        masks[[1, 3]] = False
        counts[[1, 3]] = 0.0
        return dataclasses.replace(s, masks=masks, counts=counts)

    monkeypatch.setattr(batch_module, "solve", loses_two)
    with pytest.warns(occ.DegreeWarning) as record:
        occlude_batch(images, BOXES, degree=0.4, kind="circles")
    assert len(record) == 1
    message = str(record[0].message)
    assert "occlude_batch: 2 of 4 samples missed their target degree" in message
    assert "reached 0.0000 instead of 0.4000" in message
    assert "silence with" in message
    assert record[0].filename == __file__  # the user's call, not the library's
    monkeypatch.setattr(batch_module, "solve", real)
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        occlude_batch(images, BOXES, degree=0.4, kind="circles")


def test_tiny_boxes_in_a_batch_end_at_their_closest_count_without_a_warning():
    import warnings

    images = torch.zeros((40, 3, 16, 16), dtype=torch.uint8)
    g = torch.Generator().manual_seed(0)
    for side in (1, 2, 3, 5):
        boxes = torch.tensor([[2, 2, 2 + side, 2 + side]] * 40)
        for kind in ("circles", "rectangle", "rectangles", "bars", "mixture"):
            with warnings.catch_warnings():
                warnings.simplefilter("error", occ.DegreeWarning)
                res = occlude_batch(images, boxes, degree=(0.0, 0.9), kind=kind, generator=g)
            area = side * side
            target = res.targets.double() * area
            covered = res.degrees.double() * area
            closest = (torch.floor(target + 0.5) - target).abs()
            miss = (covered - target).abs() / area
            assert ((miss <= 0.02 + 1e-6) | ((covered - target).abs() <= closest + 1e-6)).all()
