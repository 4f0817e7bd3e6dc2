"""A small volumetric-heatmap 3D pose model (the paper's head on a much smaller backbone) in torch.

Sárándi et al. (2018) put a 1x1 convolution with ``depth x joints`` channels on a ResNet-50 of
output stride 16 (256 px crop -> 16 x 16 x 16 heatmap), decode it with a soft-argmax over the
whole volume, back-project with the known root depth and train with an L1 loss in camera space.
Here the same head and decoding run on a 6-layer dilated residual backbone of output stride 4:
a 64 px crop gives the same 16 x 16 x 16 volume (channel ``c = d * J + j``, depth bins spanning
2 m centred on the root). Loss: L1 of the root-relative camera-frame joints, in metres.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from .data import PoseSet
from .skeleton import N_JOINTS, ROOT


class _Residual(nn.Module):
    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        conv = lambda: nn.Conv2d(  # noqa: E731
            channels, channels, 3, padding=dilation, dilation=dilation, bias=False
        )
        self.body = nn.Sequential(
            conv(),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            conv(),
            nn.BatchNorm2d(channels),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


class VolumetricPose(nn.Module):
    """Images (B, 3, S, S) in [-0.5, 0.5] -> joints (B, J, 3): ``u, v`` (px), ``z - z_root`` (mm).

    Parameters
    ----------
    joints : int
        Number of joints J.
    depth_bins : int
        Heatmap depth D (the paper: 16).
    width : int
        Channels of the backbone.
    depth_range : float
        Depth span of the volume in mm, centred on the root (the paper: 2000).
    """

    stride = 4

    def __init__(
        self,
        joints: int = N_JOINTS,
        depth_bins: int = 16,
        width: int = 64,
        depth_range: float = 2000.0,
    ) -> None:
        super().__init__()
        self.joints, self.depth_bins, self.depth_range = joints, depth_bins, depth_range
        self.backbone = nn.Sequential(
            nn.Conv2d(3, 32, 3, 2, 1, bias=False), nn.BatchNorm2d(32), nn.ReLU(inplace=True),
            nn.Conv2d(32, width, 3, 2, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True),
            *(_Residual(width, d) for d in (1, 2, 4, 2)),
        )  # fmt: skip
        self.head = nn.Conv2d(width, joints * depth_bins, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.head(self.backbone(x))
        return soft_argmax(logits, self.joints, self.depth_bins, self.stride, self.depth_range)


def soft_argmax(
    logits: torch.Tensor, joints: int, depth_bins: int, stride: int, depth_range: float
) -> torch.Tensor:
    """Decode volumetric logits (B, D * J, H, W), channel ``d * J + j``, to (B, J, 3) joints.

    One softmax per joint over its whole (D, H, W) volume; the expected cell indices are mapped
    to pixels (cell ``i`` covers ``[stride * i, stride * (i + 1))``, centre ``(i + 0.5) *
    stride``) and to depth relative to the root (bins spanning ``depth_range`` mm, centred on 0).
    """
    b, _, h, w = logits.shape
    d, j = depth_bins, joints
    p = logits.view(b, d, j, h, w).permute(0, 2, 1, 3, 4).reshape(b, j, -1).softmax(-1)
    p = p.view(b, j, d, h, w)
    ar = lambda n: torch.arange(n, dtype=p.dtype, device=p.device)  # noqa: E731
    x_idx = (p.sum((2, 3)) * ar(w)).sum(-1)
    y_idx = (p.sum((2, 4)) * ar(h)).sum(-1)
    z_idx = (p.sum((3, 4)) * ar(d)).sum(-1)
    u = (x_idx + 0.5) * stride
    v = (y_idx + 0.5) * stride
    z = ((z_idx + 0.5) / d - 0.5) * depth_range
    return torch.stack([u, v, z], -1)


def to_tensor(images: np.ndarray | list[np.ndarray]) -> torch.Tensor:
    """uint8 (B, S, S, 3) images -> float (B, 3, S, S) in [-0.5, 0.5]."""
    x = torch.from_numpy(
        np.ascontiguousarray(np.stack(images) if isinstance(images, list) else images)
    )
    return x.permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


def back_project_torch(
    pred: torch.Tensor, K: torch.Tensor, root_depth: torch.Tensor
) -> torch.Tensor:
    """Batched :func:`data.back_project`: (B, J, 3) ``u, v, z_rel`` -> (B, J, 3) camera mm."""
    fx, fy = K[:, 0, 0, None], K[:, 1, 1, None]
    cx, cy = K[:, 0, 2, None], K[:, 1, 2, None]
    z = root_depth[:, None] + pred[..., 2]
    return torch.stack([(pred[..., 0] - cx) * z / fx, (pred[..., 1] - cy) * z / fy, z], -1)


def pose_loss(pred: torch.Tensor, joints: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Mean L1 distance of root-relative camera-frame joints, in metres (the MeTRo variant)."""
    world = back_project_torch(pred, K, joints[:, ROOT, 2])
    rel = world - world[:, ROOT : ROOT + 1]
    true = joints - joints[:, ROOT : ROOT + 1]
    return (rel - true).abs().mean() / 1000.0


SCHEDULES = ("cosine", "constant")
"""Learning-rate schedules of :func:`train` (after the warm-up)."""


@dataclass
class TrainLog:
    """What a training run did: steps, seconds, and the loss averaged over each tenth of the run."""

    steps: int
    seconds: float
    losses: list[float]


def make_model(seed: int, **kwargs: int) -> VolumetricPose:
    """Build a model whose initial weights depend only on ``seed`` (global torch RNG untouched).

    ``kwargs`` go to :class:`VolumetricPose` (e.g. ``width``).
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return VolumetricPose(**kwargs)


def train(
    model: VolumetricPose,
    data: PoseSet,
    steps: int,
    *,
    batch_size: int = 64,
    lr: float = 2e-3,
    augment: Callable[..., object] | None = None,
    seed: int = 0,
    schedule: str = "cosine",
    progress: bool = True,
    desc: str = "train",
) -> TrainLog:
    """Train ``model`` on ``data`` with AdamW (weight decay 1e-4) and a 1 % linear warm-up.

    ``schedule`` is what follows the warm-up: ``"cosine"`` (decay to 0 at the last step) or
    ``"constant"`` (``lr`` to the end).

    Batches are drawn from one generator (``seed``) and the augmentation from another
    (``seed + 1``), so two runs that differ only in ``augment`` see the same images in the same
    order. ``augment(image, bbox, rng=rng)`` returns an :class:`occluders.Occlusion`
    (e.g. :class:`occluders.RandomOcclusion`).
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}; got {schedule!r}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive int; got {steps!r}")
    batches = np.random.default_rng([seed, 0])
    aug_rng = np.random.default_rng([seed, 1])
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    warm = max(1, steps // 100)

    def factor(k: int) -> float:
        decay = 0.5 * (1.0 + math.cos(math.pi * min(k, steps) / steps))
        return min(1.0, (k + 1) / warm) * (decay if schedule == "cosine" else 1.0)

    sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
    joints_all = torch.from_numpy(data.joints).float()
    K_all = torch.from_numpy(data.K).float()
    model.train()
    losses, chunk = [], []
    start = time.perf_counter()
    for step in tqdm(range(steps), desc=desc, disable=not progress, unit="step"):
        idx = batches.integers(len(data), size=batch_size)
        images = data.images[idx]
        if augment is not None:
            images = np.stack(
                [
                    augment(im, tuple(box), rng=aug_rng).image
                    for im, box in zip(images, data.boxes[idx], strict=True)
                ]
            )
        ti = torch.from_numpy(idx)
        loss = pose_loss(model(to_tensor(images)), joints_all[ti], K_all[ti])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        chunk.append(loss.item())
        if len(chunk) >= max(1, steps // 10) or step == steps - 1:
            losses.append(float(np.mean(chunk)))
            chunk = []
    model.eval()
    return TrainLog(steps, time.perf_counter() - start, losses)


def predictor(model: VolumetricPose) -> Callable[[list[np.ndarray]], np.ndarray]:
    """Wrap a model as ``predict(images) -> (B, 17, 3) array`` for `evaluate`."""

    def predict(images: list[np.ndarray]) -> np.ndarray:
        model.eval()
        with torch.inference_mode():
            return model(to_tensor(images)).double().numpy()

    return predict
