"""PyTorch integration: a dataset wrapper that occludes each item, and DataLoader seeding.

Needs PyTorch (``pip install 'occluders[torch]'``); the rest of the library does not.
"""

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
    "DictItems",
    "ItemAdapter",
    "Occlude",
    "Occluded",
    "OccludedDataset",
    "TupleItems",
    "default_adapter",
    "item_generator",
    "item_seed",
    "reseed_albumentations",
    "worker_init_fn",
]
