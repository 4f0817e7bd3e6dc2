"""PyTorch integration: a dataset wrapper, DataLoader seeding, and batched device-side occlusion.

Needs PyTorch (``pip install 'occluders[torch]'``); the rest of the library does not.
"""

from .batch import BatchOcclusion, occlude_batch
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
from .transforms import DEGREE_KEY, FLAGS_KEY, OCCLUSION_MASK_KEY, Occlude

__all__ = [
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "BatchOcclusion",
    "DictItems",
    "ItemAdapter",
    "Occlude",
    "Occluded",
    "OccludedDataset",
    "TupleItems",
    "default_adapter",
    "item_generator",
    "item_seed",
    "occlude_batch",
    "reseed_albumentations",
    "worker_init_fn",
]
