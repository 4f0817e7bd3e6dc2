"""Image-sized buffers for the batched occluders, allocated so that fresh memory is cheap.

On the CPU, a tensor of a few MiB or more usually comes straight from the operating system
(glibc maps blocks over its threshold, at most 32 MiB, afresh and unmaps them when freed),
and the first write to each 4 KiB page then costs a page fault. numpy asks the kernel for
transparent huge pages for its arrays of 4 MiB and more (``madvise(MADV_HUGEPAGE)`` on Linux,
where ``/sys/kernel/mm/transparent_hugepage/enabled`` allows it), which cuts the faults by up
to 512 times: filling a fresh 50 MB batch took 40 ms from ``torch.empty`` and 9 ms from numpy
(``benchmarks/bench_fresh_memory.py``; docs/torch.md). The large buffers here are therefore
numpy arrays seen as tensors (``torch.from_numpy``: the same memory, an ordinary CPU tensor
whose storage cannot be resized). On other devices, and for dtypes numpy lacks, they are
plain ``torch.empty``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .tensors import is_channels_last

LARGE = 4 << 20
"""Buffers of at least this many bytes are allocated through numpy on the CPU."""

_NUMPY = {
    torch.bool: np.bool_,
    torch.uint8: np.uint8,
    torch.uint16: np.uint16,
    torch.int8: np.int8,
    torch.int16: np.int16,
    torch.int32: np.int32,
    torch.int64: np.int64,
    torch.float16: np.float16,
    torch.float32: np.float32,
    torch.float64: np.float64,
}


def empty(shape: tuple[int, ...], dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Return an uninitialised contiguous tensor, huge-page backed where that helps."""
    np_dtype = _NUMPY.get(dtype)
    size = math.prod(shape) * (np.dtype(np_dtype).itemsize if np_dtype else 1)
    if device.type != "cpu" or np_dtype is None or size < LARGE:
        return torch.empty(shape, dtype=dtype, device=device)
    return torch.from_numpy(np.empty(shape, dtype=np_dtype))


def zeros(shape: tuple[int, ...], dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Return a contiguous tensor of zeros, allocated as :func:`empty`."""
    return empty(shape, dtype, device).zero_()


def empty_like(t: torch.Tensor) -> torch.Tensor:
    """Return an uninitialised tensor of ``t``'s shape, dtype, device and memory format.

    Contiguous, or channels-last where ``t`` is a channels-last (B, C, H, W) batch.
    """
    if is_channels_last(t):
        b, c, h, w = t.shape
        return empty((b, h, w, c), t.dtype, t.device).permute(0, 3, 1, 2)
    return empty(tuple(t.shape), t.dtype, t.device)
