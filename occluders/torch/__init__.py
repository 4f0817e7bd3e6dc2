"""PyTorch integration: a dataset wrapper, DataLoader seeding, and batched device-side occlusion.

Needs PyTorch and torchvision >= 0.23 (``pip install 'occluders[torch]'``); the rest of the
library does not.
"""

try:
    import torch  # noqa: F401
    import torchvision
    from torchvision import tv_tensors
except ImportError as e:  # pragma: no cover - exercised in a subprocess test
    raise ImportError(
        "occluders.torch needs PyTorch and torchvision; install them with: "
        "pip install 'occluders[torch]'"
    ) from e
if not hasattr(tv_tensors, "KeyPoints"):  # pragma: no cover - exercised in a subprocess test
    raise ImportError(
        f"occluders.torch needs torchvision >= 0.23 (for tv_tensors.KeyPoints); found "
        f"{torchvision.__version__}. Upgrade with: pip install 'occluders[torch]'"
    )

from .batch import BatchOcclusion, occlude_batch
from .batch_clips import BatchClipOcclusion
from .batch_people import BatchPeople
from .clips import OccludeClip
from .dataset import (
    DictItems,
    ItemAdapter,
    Occluded,
    OccludedDataset,
    TupleItems,
    default_adapter,
    item_generator,
    item_seed,
    reseed_albumentations,
    worker_init_fn,
)
from .transforms import (
    AIMED_KEY,
    BOX_DEGREE_KEY,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    Occlude,
    PerBoxLabels,
)

__all__ = [
    "AIMED_KEY",
    "BOX_DEGREE_KEY",
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "BatchClipOcclusion",
    "BatchOcclusion",
    "BatchPeople",
    "DictItems",
    "ItemAdapter",
    "Occlude",
    "OccludeClip",
    "Occluded",
    "OccludedDataset",
    "PerBoxLabels",
    "TupleItems",
    "default_adapter",
    "item_generator",
    "item_seed",
    "occlude_batch",
    "reseed_albumentations",
    "worker_init_fn",
]
