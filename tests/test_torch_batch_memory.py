"""Buffers of the batched occluders: ordinary tensors whatever memory backs them."""

from __future__ import annotations

import pickle

import pytest

torch = pytest.importorskip("torch")

from occluders.torch import occlude_batch  # noqa: E402
from occluders.torch.batch_memory import LARGE, empty, empty_like, zeros  # noqa: E402

CPU = torch.device("cpu")


@pytest.mark.parametrize("dtype", [torch.uint8, torch.bool, torch.float32, torch.bfloat16])
@pytest.mark.parametrize("shape", [(3, 5), (LARGE // 4 + 7, 2)])
def test_buffers_have_the_shape_dtype_and_device_asked_for(shape, dtype):
    for t in (empty(shape, dtype, CPU), zeros(shape, dtype, CPU)):
        assert t.shape == shape and t.dtype == dtype and t.device == CPU
        assert t.is_contiguous()
    assert not bool(zeros(shape, dtype, CPU).any())
    like = empty_like(torch.ones(shape, dtype=dtype))
    assert like.shape == shape and like.dtype == dtype


def test_two_large_buffers_never_share_memory():
    a, b = empty((LARGE,), torch.uint8, CPU), empty((LARGE,), torch.uint8, CPU)
    a.fill_(1)
    b.fill_(2)
    assert bool((a == 1).all()) and bool((b == 2).all())


def test_a_large_result_batch_is_an_ordinary_tensor():
    images = torch.full((8, 3, 256, 256), 100, dtype=torch.uint8)  # 1.5 MiB in, masks small
    floats = images.float() / 255  # 6 MiB: a large buffer
    boxes = torch.tensor([[20, 20, 236, 236]] * 8)
    g = torch.Generator().manual_seed(0)
    res = occlude_batch(floats, boxes, degree=0.4, kind="circles", generator=g)
    out = res.images
    assert out.nbytes >= LARGE and out.is_contiguous()
    assert out.numpy().shape == (8, 3, 256, 256)  # shares memory with numpy
    again = pickle.loads(pickle.dumps(out))
    assert torch.equal(again, out)
    kept = out.clone()
    out.share_memory_()  # as a DataLoader worker does with what it returns
    assert out.is_shared() and torch.equal(out, kept)
    out.mul_(0.5).add_(0.25)  # in place, as later transforms may do
    assert torch.allclose(out, kept * 0.5 + 0.25)
    assert torch.equal(floats, images.float() / 255)  # the input is untouched
