"""Empty batches pass through occlude_batch and the torchvision transform, as torchvision's own
transforms let them."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
tv_tensors = pytest.importorskip("torchvision.tv_tensors")

from occluders.torch import Occlude, occlude_batch  # noqa: E402


@pytest.mark.parametrize(
    "boxes",
    [[], torch.zeros((0, 4)), tv_tensors.BoundingBoxes(torch.zeros((0, 4)), format="XYXY",
                                                       canvas_size=(16, 20))],
)  # fmt: skip
@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_an_empty_batch_passes_through_occlude_batch(boxes, dtype):
    images = torch.zeros((0, 3, 16, 20), dtype=dtype)
    res = occlude_batch(images, boxes, degree=(0.1, 0.5), kind="mixture")
    assert res.images.shape == (0, 3, 16, 20) and res.images.dtype == dtype
    assert res.masks.shape == (0, 16, 20) and res.masks.dtype == torch.bool
    assert res.degrees.shape == (0,) and res.targets.shape == (0,)
    assert res.boxes.shape == (0, 4) and res.kinds == ()
    out = torch.empty_like(images)
    assert occlude_batch(images, boxes, degree=0.3, kind="circles", out=out).images is out


def test_an_empty_batch_still_checks_its_arguments():
    images = torch.zeros((0, 3, 16, 20), dtype=torch.uint8)
    with pytest.raises(ValueError, match="degree must be in"):
        occlude_batch(images, [], degree=1.5, kind="circles")
    with pytest.raises(ValueError, match="unknown occluder kind"):
        occlude_batch(images, [], degree=0.3, kind="squares")
    with pytest.raises(ValueError, match=r"boxes must"):
        occlude_batch(images, torch.zeros((2, 4)), degree=0.3, kind="circles")
    with pytest.raises(ValueError, match="C, H and W at least 1"):
        occlude_batch(torch.zeros((0, 0, 16, 20)), [], degree=0.3, kind="circles")


def test_an_empty_batch_passes_through_the_transform():
    t = Occlude(kind="circles", degree=0.5, p=1.0, return_mask=True)
    for empty in (
        tv_tensors.Image(torch.zeros((0, 3, 16, 20), dtype=torch.uint8)),
        tv_tensors.Video(torch.zeros((0, 3, 16, 20), dtype=torch.uint8)),
    ):
        out = t({"image": empty})
        assert out["image"].shape == empty.shape and type(out["image"]) is type(empty)
        assert not out["occlusion_mask"].any()
    with pytest.raises(ValueError, match="C, H and W of at least 1"):
        t({"image": tv_tensors.Image(torch.zeros((3, 0, 20), dtype=torch.uint8))})
