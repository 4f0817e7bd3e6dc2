"""Robustness to occlusion (the paper's Figs. 4 and 5) with :mod:`occluders.robustness`.

The test set is the centred test crops. Each crop is occluded inside its person box at each
target degree by each test-time kind (objects from the segment bank's *test* split), seeded by
:func:`occluders.robustness.case_seed`, and the model's MPJPE is measured per joint, so the toolkit
also splits it into occluded and visible joints. Outputs, per run directory:

* ``table_{model}.csv``: the tidy table of :class:`occluders.robustness.Table` for each model;
* ``fig4_degree.png`` / ``.csv``: MPJPE mean and std against the degree, one panel per model;
* ``fig5_matrix.png`` / ``.csv``: the train kind x test kind matrix, averaged over degrees
  10 to 50 %.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from occluders import robustness as occ_eval
from occluders.robustness.plots import plot_degree_curves, plot_transfer_matrix

from .data import PoseCrops
from .metrics import mpjpe_per_joint
from .model import VolumetricPose, back_project
from .prepared import Annotations
from .training import ensure_objects_kind, objects_occluder

FIG5_DEGREES = (0.1, 0.2, 0.3, 0.4, 0.5)
TEST_KINDS = ("circles", "rectangle", "rectangles", "bars")


def crop_samples(
    data: str | os.PathLike[str],
    side: int,
    *,
    every: int = 1,
    limit: int | None = None,
    subjects: Sequence[str] | None = None,
) -> list[occ_eval.Sample]:
    """The test crops as :class:`occluders.robustness.Sample` objects (held in memory).

    Each sample's ``target`` is a dict with the crop intrinsics ``K``, the root depth and the
    camera-space ``joints``; its ``keypoints`` are the joints projected into the crop.

    Parameters
    ----------
    every : int
        Keep every ``every``-th test example (to make a smaller run).
    limit : int, optional
        Keep at most this many.
    """
    annotations = Annotations(data, split="test", subjects=subjects)
    keep = np.arange(0, len(annotations), max(1, int(every)))[:limit]
    crops = PoseCrops(annotations.subset(keep), side)
    samples = []
    for i in range(len(crops)):
        item = crops[i]
        target = {"K": item["K"], "root_depth": item["root_depth"], "joints": item["joints"]}
        samples.append(
            occ_eval.Sample(item["image"], tuple(item["bbox"].tolist()), item["keypoints"], target)
        )
    return samples


def make_predictor(
    model: VolumetricPose,
    device: torch.device | str = "cpu",
    dtype: torch.dtype | None = None,
) -> Callable[[list[np.ndarray]], list[np.ndarray]]:
    """``predict(images) -> list of (17, 3)`` crop predictions ``u, v, z_rel`` for the toolkit."""
    device = torch.device(device)
    model = model.to(device).eval()

    @torch.inference_mode()
    def predict(images: list[np.ndarray]) -> list[np.ndarray]:
        batch = torch.from_numpy(np.stack(images)).to(device).permute(0, 3, 1, 2)
        if device.type == "cuda":
            batch = batch.contiguous(memory_format=torch.channels_last)
        else:
            batch = batch.contiguous()
        ctx = torch.autocast(device.type, dtype=dtype) if dtype else contextlib.nullcontext()
        with ctx:
            uvz = model.predict_crop(batch)
        return list(uvz.float().cpu().numpy())

    return predict


def joint_errors(prediction: np.ndarray, sample: occ_eval.Sample) -> np.ndarray:
    """Per-joint root-aligned error (mm) of one crop prediction: back-project, then MPJPE."""
    t = sample.target
    cam = back_project(
        torch.as_tensor(prediction, dtype=torch.float64)[None],
        torch.as_tensor(t["K"], dtype=torch.float64)[None],
        torch.as_tensor([float(t["root_depth"])], dtype=torch.float64),
    )[0].numpy()
    return mpjpe_per_joint(cam, t["joints"])


def robustness(
    models: Mapping[str, VolumetricPose],
    samples: Sequence[occ_eval.Sample],
    out: str | os.PathLike[str],
    *,
    kinds: Sequence[str] = TEST_KINDS,
    bank: str | None = None,
    degrees: Sequence[float] = occ_eval.DEFAULT_DEGREES,
    seed: int = 0,
    batch_size: int = 64,
    device: torch.device | str = "cpu",
    dtype: torch.dtype | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate each model on the occluded test crops; write the tables and figures to ``out``.

    Parameters
    ----------
    models : mapping
        ``{label: model}``; the label is what the model was trained with (``"none"``,
        ``"circles"``, ...): the rows of Fig. 5.
    samples : sequence of Sample
        From :func:`crop_samples`.
    kinds : sequence of str
        Test-time kinds; ``"objects"`` needs ``bank`` (its test split is used).
    degrees : sequence of float
        Target degrees (0 to 0.7 by default).

    Returns
    -------
    dict
        ``tables`` ({label: Table}), ``matrix`` (Matrix) and the paths written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if bank is not None:
        ensure_objects_kind()
    if "objects" in kinds:  # objects from the bank's test split
        if bank is None:
            raise ValueError("the objects test kind needs a segment bank (--bank PATH)")
        kinds = {k: objects_occluder(bank, "test") if k == "objects" else k for k in kinds}
    tables: dict[str, occ_eval.Table] = {}
    written: list[Path] = []
    for label, model in models.items():
        table = occ_eval.evaluate(
            make_predictor(model, device, dtype),
            samples,
            error=joint_errors,
            kinds=kinds if isinstance(kinds, dict) else list(kinds),
            degrees=degrees,
            seed=seed,
            bank=bank,
            batch_size=batch_size,
            progress=progress,
            desc=f"robustness {label}",
        )
        tables[label] = table
        written.append(table.to_csv(out / f"table_{label}.csv"))
    written += plot_degree_curves(tables, out / "fig4_degree.png", ylabel="MPJPE (mm)")
    fig5 = [d for d in FIG5_DEGREES if any(abs(d - x) < 1e-9 for x in degrees)]
    matrix = occ_eval.transfer_matrix(tables, degrees=fig5 or None)
    written += plot_transfer_matrix(matrix, out / "fig5_matrix.png")
    return {"tables": tables, "matrix": matrix, "written": written}
