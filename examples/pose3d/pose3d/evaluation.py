"""Test-set predictions and the Human3.6M MPJPE table (the paper's Table 1)."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from .data import PoseCrops
from .h36m import ACTIONS
from .metrics import ActionTable, action_table, mpjpe
from .model import VolumetricPose, back_project
from .prepared import Annotations


@torch.inference_mode()
def predict(
    model: VolumetricPose,
    dataset: Dataset,
    *,
    batch_size: int = 64,
    device: torch.device | str = "cpu",
    workers: int = 0,
    dtype: torch.dtype | None = None,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Predict camera-space joints for every item of a :class:`~pose3d.data.PoseCrops` set.

    Returns
    -------
    dict
        ``pred`` and ``true`` ``(N, 17, 3)`` float64 joints in the crop cameras' frames (mm),
        ``action`` ``(N,)`` action names, ``index`` ``(N,)`` example indices.
    """
    device = torch.device(device)
    model = model.to(device).eval()
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers)
    preds, trues, actions, indices = [], [], [], []
    for batch in tqdm(loader, desc="predict", unit="batch", disable=not progress):
        images = batch["image"].to(device).permute(0, 3, 1, 2)
        if device.type == "cuda":
            images = images.contiguous(memory_format=torch.channels_last)
        else:
            images = images.contiguous()
        ctx = torch.autocast(device.type, dtype=dtype) if dtype else contextlib.nullcontext()
        with ctx:
            uvz = model.predict_crop(images)
        cam = back_project(uvz.float(), batch["K"].to(device), batch["root_depth"].to(device))
        preds.append(cam.double().cpu().numpy())
        trues.append(batch["joints"].double().numpy())
        actions.extend(ACTIONS[int(a)] for a in batch["action"])
        indices.append(batch["index"].numpy())
    return {
        "pred": np.concatenate(preds),
        "true": np.concatenate(trues),
        "action": np.asarray(actions, dtype=np.str_),
        "index": np.concatenate(indices),
    }


def evaluate(
    model: VolumetricPose,
    data: str,
    *,
    subjects: Any = None,
    batch_size: int = 64,
    device: torch.device | str = "cpu",
    workers: int = 0,
    dtype: torch.dtype | None = None,
    progress: bool = True,
) -> tuple[ActionTable, dict[str, np.ndarray]]:
    """MPJPE per action on the prepared test split (centred crops, no augmentation, no occlusion).

    Returns
    -------
    (ActionTable, dict)
        The table and the raw predictions of :func:`predict` (plus ``mpjpe`` per pose).
    """
    annotations = Annotations(data, split="test", subjects=subjects)
    if len(annotations) == 0:
        raise ValueError(f"{data} has no test examples")
    dataset = PoseCrops(annotations, model.config.side)
    out = predict(
        model,
        dataset,
        batch_size=batch_size,
        device=device,
        workers=workers,
        dtype=dtype,
        progress=progress,
    )
    out["mpjpe"] = mpjpe(out["pred"], out["true"])
    return action_table(out["mpjpe"], out["action"]), out
