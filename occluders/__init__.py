"""Synthetic-occlusion data augmentation with exact control of the degree of occlusion.

The degree of occlusion is the fraction of a person box's pixels that an occluder covers
(Sárándi et al., "How Robust is 3D Human Pose Estimation to Occlusion?", 2018). Every kind
here hits a requested degree and returns the occlusion mask and the achieved degree.
"""

from .bank import SegmentBank
from .control import DEFAULT_TOLERANCE, DegreeWarning
from .layout import Bar, Disk, Layout, Rect, Shape
from .objects import Objects, Segment
from .occluder import Occluder, Occluding, kind_names, make_occluder, register
from .occlusion import Occlusion, clip_box, degree_of_occlusion, keypoints_occluded
from .policy import Mixture, RandomOcclusion, build_occluder
from .shapes import GEOMETRIC_KINDS, Bars, Circles, Rectangle, Rectangles

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_TOLERANCE",
    "GEOMETRIC_KINDS",
    "Bar",
    "Bars",
    "Circles",
    "DegreeWarning",
    "Disk",
    "Layout",
    "Mixture",
    "Objects",
    "Occluder",
    "Occluding",
    "Occlusion",
    "RandomOcclusion",
    "Rect",
    "Rectangle",
    "Rectangles",
    "Segment",
    "SegmentBank",
    "Shape",
    "__version__",
    "build_occluder",
    "clip_box",
    "degree_of_occlusion",
    "keypoints_occluded",
    "kind_names",
    "make_occluder",
    "register",
]
