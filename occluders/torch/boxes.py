"""Person boxes given as ``torchvision.tv_tensors.BoundingBoxes``, as pixel boxes.

The library's boxes are ``x0, y0, x1, y1`` in pixels, ``x1`` and ``y1`` exclusive. A
``BoundingBoxes`` tensor carries its own format (``XYXY``, ``XYWH``, ``CXCYWH`` or a rotated
one); it is converted here, once, for the v2 transform and for :func:`occlude_batch` alike,
after the same check that its ``canvas_size`` is the image's.
"""

from __future__ import annotations

import torch
from torchvision import tv_tensors
from torchvision.transforms.v2 import functional as F


def check_canvas(x: torch.Tensor, size: tuple[int, int]) -> None:
    """Refuse ``BoundingBoxes`` or ``KeyPoints`` drawn on a canvas other than the image's.

    Raises
    ------
    ValueError
        If ``x.canvas_size`` is not ``size`` (H, W); the message names both sizes.
    """
    if isinstance(x, tv_tensors.BoundingBoxes | tv_tensors.KeyPoints):
        if tuple(x.canvas_size) != tuple(size):
            raise ValueError(
                f"{type(x).__name__} have canvas_size {tuple(x.canvas_size)} but the image is "
                f"{tuple(size)} (H, W)"
            )


def xyxy_boxes(boxes: torch.Tensor) -> torch.Tensor:
    """Return ``boxes`` as a plain ``(N, 4)`` float64 tensor of ``x0, y0, x1, y1``.

    A ``BoundingBoxes`` tensor is converted from its format; a rotated box is replaced by the
    smallest axis-aligned box holding its corners. Any other tensor is returned as it is.
    """
    if not isinstance(boxes, tv_tensors.BoundingBoxes):
        return boxes
    if tv_tensors.is_rotated_bounding_format(boxes.format):
        corners = F.convert_bounding_box_format(boxes, new_format="XYXYXYXY")
        corners = corners.as_subclass(torch.Tensor).reshape(-1, 4, 2).to(torch.float64)
        return torch.cat([corners.amin(dim=1), corners.amax(dim=1)], dim=1)
    xyxy = F.convert_bounding_box_format(boxes, new_format="XYXY")
    return xyxy.as_subclass(torch.Tensor).reshape(-1, 4).to(torch.float64)
