"""Synthetic-occlusion data augmentation with exact control of the degree of occlusion.

The degree of occlusion is the fraction of a person box's pixels that an occluder covers
(Sárándi et al., "How Robust is 3D Human Pose Estimation to Occlusion?", 2018). Every kind
here hits a requested degree and returns the occlusion mask and the achieved degree.
"""

from .control import DEFAULT_TOLERANCE
from .layout import Bar, Disk, Layout, Rect, Shape
from .occluder import Occluder, kind_names, make_occluder, register
from .occlusion import Occlusion, clip_box, degree_of_occlusion
from .policy import Mixture, RandomOcclusion
from .shapes import Bars, Circles, Rectangle, Rectangles

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_TOLERANCE",
    "Bar",
    "Bars",
    "Circles",
    "Disk",
    "Layout",
    "Mixture",
    "Occluder",
    "Occlusion",
    "RandomOcclusion",
    "Rect",
    "Rectangle",
    "Rectangles",
    "Shape",
    "__version__",
    "clip_box",
    "degree_of_occlusion",
    "kind_names",
    "make_occluder",
    "register",
]
