"""Pascal VOC 2012 object segments: reading a devkit (folder or tar) and extracting a bank.

``occluders bank from-voc ROOT --out BANK`` runs :func:`extract_voc`; the defaults are the rules
of Sárándi et al. (2018), each of which :class:`VocRules` can change.
"""

from .annotation import VOC_CLASSES, VocAnnotation, VocObject, parse_annotation
from .devkit import Devkit, open_devkit
from .extract import VocRules, extract_voc

__all__ = [
    "VOC_CLASSES",
    "Devkit",
    "VocAnnotation",
    "VocObject",
    "VocRules",
    "extract_voc",
    "open_devkit",
    "parse_annotation",
]
