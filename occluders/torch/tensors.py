"""Rules the torch entry points share for image tensors, so that they agree on what they take.

:func:`~occluders.torch.occlude_batch`, :class:`~occluders.torch.Occlude` and
:class:`~occluders.torch.OccludedDataset` take the same image dtypes (those of the numpy kinds,
plus float16 and bfloat16), refuse a tensor laid out (H, W, C) with the hint the numpy path gives
for a channel-first array, refuse images that require grad, and return a tensor of the input's
memory format.
"""

from __future__ import annotations

import torch

from ..core.occlusion import CHANNEL_FIRST_LEADING, CHANNEL_FIRST_MAX_CHANNELS

NUMPY_DTYPES = (torch.uint8, torch.uint16, torch.float32, torch.float64)
"""Image dtypes the numpy kinds take as they are."""

WIDENED_DTYPES = (torch.float16, torch.bfloat16)
"""Image dtypes the numpy kinds lack: occluded in float32, returned in their own dtype."""

IMAGE_DTYPES = NUMPY_DTYPES + WIDENED_DTYPES
"""Every image dtype the torch entry points take."""

INTEGER_MAX = {torch.uint8: 255, torch.uint16: 65535}
"""The integer image dtypes and their full intensity (float images span 0..1)."""

_LEADING = {3: "", 4: "B, "}
_PERMUTE = {3: "permute(2, 0, 1)", 4: "permute(0, 3, 1, 2)"}


def check_channels_first(x: torch.Tensor, name: str) -> None:
    """Refuse a tensor whose last three axes look (H, W, C) rather than (C, H, W).

    The mirror of :func:`occluders.core.occlusion.check_image`'s channel-first rule: a last axis 1,
    3
    or 4 long after an axis longer than :data:`~occluders.core.occlusion.CHANNEL_FIRST_MAX_CHANNELS`
    is taken for the channels.

    Raises
    ------
    ValueError
        If ``x`` looks channel-last; the message names ``name`` and the permutation to apply.
    """
    shape = tuple(x.shape)
    if len(shape) < 3:
        return
    if shape[-1] in CHANNEL_FIRST_LEADING and shape[-3] > CHANNEL_FIRST_MAX_CHANNELS:
        lead = _LEADING.get(len(shape), "..., ")
        hint = _PERMUTE.get(len(shape), "movedim(-1, -3)")
        widths = ", ".join(str(n) for n in CHANNEL_FIRST_LEADING[:-1])
        widths += f" or {CHANNEL_FIRST_LEADING[-1]}"
        raise ValueError(
            f"{name} of shape {shape} looks channel-last ({lead}H, W, C); tensor images are "
            f"({lead}C, H, W): pass {name}.{hint} instead (a tensor {widths} pixels wide with "
            f"more than {CHANNEL_FIRST_MAX_CHANNELS} channels is refused by the same rule)"
        )


def check_no_grad(x: torch.Tensor) -> None:
    """Refuse images that require grad while autograd records: their gradient would be lost.

    Raises
    ------
    ValueError
        If ``x.requires_grad`` outside ``torch.no_grad()``.
    """
    if x.requires_grad and torch.is_grad_enabled():
        raise ValueError(
            "images require grad, but occlusion is not differentiable (its masks are drawn, "
            "not computed from the pixels): pass the images detached, x.detach(), or call it "
            "under torch.no_grad()"
        )


def overlaps_itself(x: torch.Tensor) -> bool:
    """Tell whether two elements of ``x`` may share memory (an expanded tensor, say).

    Conservative: axes sorted by stride must each step past everything the inner axes span.
    """
    extent = 1
    for stride, size in sorted((st, n) for st, n in zip(x.stride(), x.shape, strict=True) if n > 1):
        if stride < extent:
            return True
        extent += (size - 1) * stride
    return False


def is_channels_last(x: torch.Tensor) -> bool:
    """Tell whether a 4-D ``x`` is laid out channels-last (and not also contiguous)."""
    return (
        x.ndim == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    )


def like_input(result: torch.Tensor, inpt: torch.Tensor) -> torch.Tensor:
    """Return ``result`` on ``inpt``'s device, in its dtype and memory layout (a plain tensor).

    The layout is ``inpt``'s strides where it is dense and non-overlapping (channels-last, or a
    (C, H, W) view of (H, W, C) memory, stay so), else contiguous: ``torch.preserve_format``.
    """
    plain = inpt.as_subclass(torch.Tensor)
    if (
        result.device == plain.device
        and result.dtype == plain.dtype
        and result.stride() == plain.stride()
    ):
        return result
    return torch.empty_like(plain).copy_(result)


__all__ = [
    "IMAGE_DTYPES",
    "INTEGER_MAX",
    "NUMPY_DTYPES",
    "WIDENED_DTYPES",
    "check_channels_first",
    "check_no_grad",
    "is_channels_last",
    "like_input",
    "overlaps_itself",
]
