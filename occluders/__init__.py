"""Synthetic-occlusion data augmentation with exact control of the degree of occlusion.

The degree of occlusion is the fraction of a person box's pixels that an occluder covers
(Sárándi et al., "How Robust is 3D Human Pose Estimation to Occlusion?", 2018). Every kind
here hits a requested degree and returns the occlusion mask and the achieved degree.
"""

from . import _moved  # the 0.1.0 import paths, kept for one release
from .bank import SegmentBank
from .core.aim import Aim, joint_region
from .core.control import DEFAULT_TOLERANCE, DegreeWarning
from .core.fill import (
    FILL_NAMES,
    IMAGENET_MEAN,
    IMAGENET_STD,
    Blur,
    Fill,
    FillArea,
    GaussianNoise,
    Normalized,
)
from .core.layout import Bar, Disk, Layout, Rect, Shape
from .core.occluder import Occluder, Occluding, kind_names, make_occluder, register
from .core.occlusion import Occlusion, clip_box, degree_of_occlusion, keypoints_occluded
from .core.policy import Mixture, RandomOcclusion, build_occluder
from .core.skeletons import SKELETONS, Skeleton
from .kinds.geometric import GEOMETRIC_KINDS, Bars, Circles, Rectangle, Rectangles
from .kinds.objects import Objects, Segment
from .kinds.people import PastedPerson, People, PeopleOcclusion
from .video import ClipOccluder, ClipOcclusion, ClipWarning, Ramp, occlude_clip

__version__ = "0.2.0"

__all__ = [
    "DEFAULT_TOLERANCE",
    "FILL_NAMES",
    "GEOMETRIC_KINDS",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "SKELETONS",
    "Aim",
    "Bar",
    "Bars",
    "Blur",
    "Circles",
    "ClipOccluder",
    "ClipOcclusion",
    "ClipWarning",
    "DegreeWarning",
    "Disk",
    "Fill",
    "FillArea",
    "GaussianNoise",
    "Layout",
    "Mixture",
    "Normalized",
    "Objects",
    "Occluder",
    "Occluding",
    "Occlusion",
    "PastedPerson",
    "People",
    "PeopleOcclusion",
    "Ramp",
    "RandomOcclusion",
    "Rect",
    "Rectangle",
    "Rectangles",
    "Segment",
    "SegmentBank",
    "Shape",
    "Skeleton",
    "__version__",
    "build_occluder",
    "clip_box",
    "degree_of_occlusion",
    "joint_region",
    "keypoints_occluded",
    "kind_names",
    "make_occluder",
    "occlude_clip",
    "register",
]


def __getattr__(name: str) -> object:
    # occluders.shapes, occluders.objects, ...: the 0.1.0 submodules, at their new paths.
    if f"{__name__}.{name}" in _moved.MOVED:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")  # warns, through the alias
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
