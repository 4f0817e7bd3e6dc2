"""PyTorch data sets of pose crops, with the paper's augmentation and seeded occlusion.

Reproducibility: item ``index`` of epoch ``epoch`` is a function of ``(seed, epoch, index)``
only. Its geometric and appearance augmentation draws from
``occluders.torch.item_generator(augmentation seed, epoch, index)`` and its occlusion from
:class:`occluders.torch.OccludedDataset` (the same helper with the base seed). So the result does
not depend on the number of DataLoader workers or on which worker or rank loads it, and since a
``DistributedSampler`` gives each rank different indices, every rank and worker gets its own,
reproducible occlusion stream.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from occluders.torch import Occluded, OccludedDataset, item_generator, worker_init_fn

from .augment import Augmentation
from .crops import DEFAULT_BOX_FRACTION, DEFAULT_PAD_MM, crop_camera, person_box, reproject_image
from .h36m import ACTIONS
from .prepared import Annotations
from .skeleton import ROOT, flip_permutation

_ACTION_INDEX = {a: i for i, a in enumerate(ACTIONS)}


def augmentation_seed(seed: int) -> int:
    """The base seed of the geometric/appearance stream, independent of the occlusion stream."""
    return int(np.random.SeedSequence([int(seed), 0x41554721]).generate_state(1, np.uint64)[0])


class PoseCrops(Dataset):
    """Virtual-camera crops of prepared examples, with their 3D labels.

    Items are dicts of numpy arrays (the default collate makes tensors):

    ================  ==================  ===============================================
    key               shape, dtype        meaning
    ================  ==================  ===============================================
    image             (S, S, 3) uint8     the RGB crop
    bbox              (4,) float32        person box in crop pixels (x0, y0, x1, y1)
    keypoints         (17, 2) float32     joints projected into the crop (pixels)
    joints            (17, 3) float32     joints in the crop camera's frame (mm)
    K                 (3, 3) float32      crop intrinsics
    root_depth        () float32          depth of the pelvis in the crop camera (mm)
    index             () int64            example index in ``annotations``
    action            () int64            index into :data:`pose3d.h36m.ACTIONS`
    occlusion_degree  () float32          achieved degree of occlusion (0 here)
    ================  ==================  ===============================================

    Parameters
    ----------
    annotations : Annotations
    side : int
        Crop side in pixels (256 in the paper).
    augmentation : Augmentation, optional
        Training augmentation; None for test crops (centred, no zoom, no flip).
    seed : int
        Base seed of the augmentation stream (see the module docstring).
    box_fraction, pad_mm : float
        See :func:`pose3d.crops.crop_camera` and :func:`pose3d.crops.person_box`.
    """

    def __init__(
        self,
        annotations: Annotations,
        side: int = 256,
        augmentation: Augmentation | None = None,
        seed: int = 0,
        box_fraction: float = DEFAULT_BOX_FRACTION,
        pad_mm: float = DEFAULT_PAD_MM,
    ) -> None:
        self.annotations = annotations
        self.side = int(side)
        self.augmentation = augmentation
        self.seed = int(seed)
        self.box_fraction = float(box_fraction)
        self.pad_mm = float(pad_mm)
        self._flip = flip_permutation()
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()

    @property
    def epoch(self) -> int:
        """The epoch, part of every augmented item's seed."""
        return int(self._epoch.item())

    def set_epoch(self, epoch: int) -> None:
        """Set the epoch (reaches persistent workers through shared memory)."""
        self._epoch.fill_(int(epoch))

    def __len__(self) -> int:
        return len(self.annotations)

    def __getitem__(self, index: int) -> dict[str, Any]:
        """Return the crop and labels of example ``index``."""
        ann = self.annotations
        image = ann.image(index)
        camera = ann.camera(index)
        world = ann["joints"][index].astype(np.float64)
        box = ann["box"][index]
        aug = self.augmentation
        if aug is not None:
            rng = item_generator(augmentation_seed(self.seed), self.epoch, index)
            g = aug.geometry(rng)
            crop = crop_camera(
                camera,
                box,
                self.side,
                self.box_fraction,
                zoom=g.zoom,
                roll=g.roll,
                shift=g.shift,
                flip=g.flip,
            )
        else:
            crop = crop_camera(camera, box, self.side, self.box_fraction)
        pixels = reproject_image(image, camera, crop, (self.side, self.side))
        joints = crop.world_to_camera(world)
        if aug is not None:
            if g.flip:
                joints = joints[self._flip]
            pixels = aug.appearance(pixels, int(rng.integers(0, 2**32)))
        return {
            "image": pixels,
            "bbox": person_box(joints, crop, self.pad_mm).astype(np.float32),
            "keypoints": crop.project_camera(joints).astype(np.float32),
            "joints": joints.astype(np.float32),
            "K": crop.K.astype(np.float32),
            "root_depth": np.float32(joints[ROOT, 2]),
            "index": np.int64(index),
            "action": np.int64(_ACTION_INDEX[str(ann["action"][index])]),
            "occlusion_degree": np.float32(0.0),
        }


class CropItems:
    """:class:`occluders.torch.OccludedDataset` adapter for :class:`PoseCrops` items.

    Reads the crop, its person box and keypoints; writes the occluded crop and the achieved
    degree (the mask is dropped: nothing downstream needs it, and it would be collated).
    """

    def read(self, item: Mapping[str, Any]) -> tuple[Any, Any, Any]:
        """Return ``(image, bbox, keypoints)``."""
        return item["image"], tuple(float(v) for v in item["bbox"]), item["keypoints"]

    def write(self, item: Mapping[str, Any], result: Occluded) -> dict[str, Any]:
        """Return a new item with the occluded image and its degree."""
        out = dict(item)
        out["image"] = result.image
        out["occlusion_degree"] = np.float32(result.degree)
        return out


def training_set(
    annotations: Annotations,
    side: int,
    augmentation: Augmentation,
    occlusion: Any | None,
    seed: int,
) -> Dataset:
    """The training data set: augmented crops, then (if given) the occlusion policy.

    Parameters
    ----------
    occlusion : occluders.RandomOcclusion or None
        Applied to each crop inside its person box (None: no occlusion augmentation).
    seed : int
        Base seed of both streams.
    """
    crops = PoseCrops(annotations, side, augmentation, seed)
    if occlusion is None:
        return crops
    return OccludedDataset(crops, occlusion, seed=seed, adapter=CropItems())


def worker_init(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: one OpenCV thread per worker, then the library's helper.

    :func:`occluders.torch.worker_init_fn` gives albumentations transforms a stream per worker;
    the items here are seeded per index anyway (see the module docstring).
    """
    cv2.setNumThreads(1)
    worker_init_fn(worker_id)


def set_epoch(dataset: Dataset, epoch: int) -> None:
    """Call ``set_epoch`` on the data set and the data set it wraps, if any."""
    for ds in (dataset, getattr(dataset, "dataset", None)):
        if ds is not None and hasattr(ds, "set_epoch"):
            ds.set_epoch(epoch)
