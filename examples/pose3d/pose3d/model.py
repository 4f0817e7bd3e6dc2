"""The paper's 3D pose network: ResNet-50, a volumetric heatmap, soft-argmax, back-projection.

Architecture (Sárándi et al., 2018): a torchvision ResNet-50 without global pooling and with
its last stage dilated instead of strided (output stride 16), so a 256 x 256 crop gives a 16 x 16
feature map; a 1 x 1 convolution to ``joints x depth`` channels (17 x 16 = 272); channel
``c = d * J + j`` (depth-major, as in Sárándi's code), reshaped to a 16 x 16 x 16 volume per
joint.

Decoding (:func:`soft_argmax3d`, :func:`voxels_to_crop`): one softmax per joint over all its
voxels, the expected voxel index along each axis, then

* ``u = (x + 0.5) * stride``, ``v = (y + 0.5) * stride``: crop pixels, cell centres (the crop
  spans ``[0, side)``; pixel centres at +0.5, see :mod:`pose3d.cameras`);
* ``z_rel = ((z + 0.5) / D - 0.5) * depth_range``: depth relative to the root joint, in mm,
  ``D`` bins spanning ``depth_range`` (2 m) centred on the root.

Back-projection (:func:`back_project`): with the root's true depth ``Z_root`` in the crop camera
(the paper's oracle setting) and the crop intrinsics ``K``, ``Z = Z_root + z_rel`` and
``P = Z * K^-1 [u, v, 1]``: camera-space joints in mm. Training minimises the L1 distance of these
to the ground truth (:func:`pose_loss`); everything is differentiable.
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torchvision
from torch import nn

from .skeleton import N_JOINTS

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class PoseConfig:
    """Hyper-parameters of the network that a checkpoint must reproduce.

    Attributes
    ----------
    joints : int
        Number of joints (17).
    depth_bins : int
        Heatmap bins along depth (16).
    depth_range_mm : float
        Depth covered by the bins, centred on the root (2000 mm).
    side : int
        Crop side in pixels the model is trained on (256; tests use 128).
    """

    joints: int = N_JOINTS
    depth_bins: int = 16
    depth_range_mm: float = 2000.0
    side: int = 256

    def as_dict(self) -> dict[str, Any]:
        """Return the fields as a plain dict (for checkpoints)."""
        return asdict(self)


def resnet50_backbone() -> torchvision.models.ResNet:
    """A randomly initialised torchvision ResNet-50 with its last stage dilated (stride 16)."""
    return torchvision.models.resnet50(
        weights=None, replace_stride_with_dilation=[False, False, True]
    )


class VolumetricPose(nn.Module):
    """ResNet-50 (output stride 16) + 1x1 conv to a volumetric heatmap per joint.

    ``forward(images)`` takes ``(B, 3, H, W)`` RGB images, uint8 (0..255) or float (0..1), and
    returns the heatmap logits ``(B, J, D, H/16, W/16)``. ImageNet normalisation happens inside.
    """

    def __init__(self, config: PoseConfig | None = None) -> None:
        super().__init__()
        self.config = config or PoseConfig()
        self.backbone = resnet50_backbone()
        self.backbone.fc = nn.Identity()  # unused: no global pooling, no classifier
        self.head = nn.Conv2d(2048, self.config.joints * self.config.depth_bins, 1)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), False)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The backbone's last feature map ``(B, 2048, H/16, W/16)``."""
        b = self.backbone
        x = b.maxpool(b.relu(b.bn1(b.conv1(x))))
        return b.layer4(b.layer3(b.layer2(b.layer1(x))))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Return heatmap logits ``(B, J, D, h, w)`` for ``(B, 3, H, W)`` images."""
        x = images.float() / 255 if images.dtype == torch.uint8 else images
        x = (x - self.mean) / self.std
        out = self.head(self.features(x))
        b, _, h, w = out.shape
        J, D = self.config.joints, self.config.depth_bins
        return out.view(b, D, J, h, w).transpose(1, 2)  # channel c = d * J + j

    def stride(self, images: torch.Tensor, logits: torch.Tensor) -> float:
        """Crop pixels per heatmap cell (16 for this backbone)."""
        return images.shape[-1] / logits.shape[-1]

    def predict_crop(self, images: torch.Tensor) -> torch.Tensor:
        """Return ``(B, J, 3)`` float32: crop pixels ``u, v`` and root-relative depth (mm)."""
        logits = self(images)
        idx = soft_argmax3d(logits)
        return voxels_to_crop(
            idx, self.stride(images, logits), self.config.depth_bins, self.config.depth_range_mm
        )

    def predict_camera(
        self, images: torch.Tensor, K: torch.Tensor, root_depth: torch.Tensor
    ) -> torch.Tensor:
        """Return ``(B, J, 3)`` camera-space joints (mm) from crop intrinsics and root depth."""
        return back_project(self.predict_crop(images), K, root_depth)


def soft_argmax3d(logits: torch.Tensor) -> torch.Tensor:
    """Expected voxel index of each joint's heatmap.

    Parameters
    ----------
    logits : torch.Tensor
        ``(B, J, D, H, W)`` heatmap logits.

    Returns
    -------
    torch.Tensor
        ``(B, J, 3)`` float32 expected indices ``(x, y, z)``: x along W, y along H, z along D,
        from one softmax per joint over all ``D * H * W`` voxels (computed in float32).
    """
    if logits.ndim != 5:
        raise ValueError(f"logits must have shape (B, J, D, H, W); got {tuple(logits.shape)}")
    b, j, d, h, w = logits.shape
    p = logits.float().reshape(b, j, -1).softmax(-1).view(b, j, d, h, w)

    def expect(marginal: torch.Tensor) -> torch.Tensor:
        grid = torch.arange(marginal.shape[-1], dtype=marginal.dtype, device=marginal.device)
        return (marginal * grid).sum(-1)

    x = expect(p.sum((2, 3)))
    y = expect(p.sum((2, 4)))
    z = expect(p.sum((3, 4)))
    return torch.stack([x, y, z], dim=-1)


def voxels_to_crop(
    idx: torch.Tensor, stride: float, depth_bins: int, depth_range_mm: float
) -> torch.Tensor:
    """Map expected voxel indices to crop pixels and root-relative depth (mm); see the module."""
    u = (idx[..., 0] + 0.5) * stride
    v = (idx[..., 1] + 0.5) * stride
    z = ((idx[..., 2] + 0.5) / depth_bins - 0.5) * depth_range_mm
    return torch.stack([u, v, z], dim=-1)


def crop_to_voxels(
    uvz: torch.Tensor, stride: float, depth_bins: int, depth_range_mm: float
) -> torch.Tensor:
    """Inverse of :func:`voxels_to_crop`."""
    x = uvz[..., 0] / stride - 0.5
    y = uvz[..., 1] / stride - 0.5
    z = (uvz[..., 2] / depth_range_mm + 0.5) * depth_bins - 0.5
    return torch.stack([x, y, z], dim=-1)


def back_project(uvz: torch.Tensor, K: torch.Tensor, root_depth: torch.Tensor) -> torch.Tensor:
    """Camera-space joints from crop pixels, root-relative depth and the root's true depth.

    Parameters
    ----------
    uvz : torch.Tensor
        ``(B, J, 3)``: ``u, v`` crop pixels, root-relative depth (mm).
    K : torch.Tensor
        ``(B, 3, 3)`` crop intrinsics (zero skew).
    root_depth : torch.Tensor
        ``(B,)`` depth of the root joint in the crop camera (mm).

    Returns
    -------
    torch.Tensor
        ``(B, J, 3)`` joints in the crop camera's frame (mm): ``Z * K^-1 [u, v, 1]``.
    """
    K = K.to(uvz.dtype)
    Z = root_depth.to(uvz.dtype)[:, None] + uvz[..., 2]
    fx, fy = K[:, 0, 0, None], K[:, 1, 1, None]
    cx, cy = K[:, 0, 2, None], K[:, 1, 2, None]
    X = (uvz[..., 0] - cx) / fx * Z
    Y = (uvz[..., 1] - cy) / fy * Z
    return torch.stack([X, Y, Z], dim=-1)


def pose_loss(pred_cam: torch.Tensor, true_cam: torch.Tensor) -> torch.Tensor:
    """Mean absolute error of camera-space joint coordinates, in metres (the L1 loss)."""
    return (pred_cam.float() - true_cam.float()).abs().mean() / 1000.0


def load_backbone_weights(model: VolumetricPose, path: str | os.PathLike[str]) -> None:
    """Load a torchvision ResNet-50 ``state_dict`` file into the backbone (the ``fc`` is ignored).

    Accepts a plain state dict or one under ``"state_dict"`` or ``"model"``, with or without a
    ``"module."`` prefix. Dilation does not change the weights' shapes.

    Raises
    ------
    ValueError
        If the file's keys do not match a ResNet-50 (other than ``fc.*``).
    """
    obj = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(obj, dict):
        for key in ("state_dict", "model"):
            if isinstance(obj.get(key), dict):
                obj = obj[key]
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: not a state_dict")
    state = {k.removeprefix("module."): v for k, v in obj.items()}
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    result = model.backbone.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith("fc.")]
    if missing or result.unexpected_keys:
        raise ValueError(
            f"{path} is not a torchvision ResNet-50 state_dict: missing {missing[:5]}, "
            f"unexpected {list(result.unexpected_keys)[:5]}"
        )


def build_model(config: PoseConfig | None = None, pretrained: str | None = None) -> VolumetricPose:
    """Build the network and initialise its backbone.

    Parameters
    ----------
    config : PoseConfig, optional
    pretrained : str, optional
        A path to a torchvision ResNet-50 ``state_dict`` file; ``"imagenet"`` for torchvision's
        ``IMAGENET1K_V1`` weights (downloads them: needs network access); None for random
        initialisation, with a loud warning (the paper starts from ImageNet weights; expect much
        larger errors without them).
    """
    model = VolumetricPose(config)
    if pretrained is None:
        warn_random_init()
    elif pretrained == "imagenet":
        try:
            weights = torchvision.models.ResNet50_Weights.IMAGENET1K_V1
            state = weights.get_state_dict(progress=True)
        except Exception as e:  # no network: say what to do instead
            raise RuntimeError(
                "could not download torchvision's ImageNet ResNet-50 weights "
                f"({type(e).__name__}: {e}); download resnet50-0676ba61.pth elsewhere and pass "
                "--pretrained PATH"
            ) from e
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        model.backbone.load_state_dict(state, strict=False)
    else:
        load_backbone_weights(model, pretrained)
    return model


def warn_random_init() -> None:
    """Say loudly that the backbone starts from random weights."""
    message = (
        "\n" + "!" * 78 + "\n"
        "!! RANDOM INITIALISATION: no ImageNet weights were given (--pretrained PATH or\n"
        "!! --pretrained imagenet). The paper fine-tunes an ImageNet ResNet-50; errors of a\n"
        "!! randomly initialised model are far larger. Use this only for smoke tests.\n" + "!" * 78
    )
    print(message, file=sys.stderr, flush=True)
    warnings.warn("pose model backbone is randomly initialised", stacklevel=2)
