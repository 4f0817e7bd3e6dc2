"""Pascal VOC annotation XML: the fields the segment extraction reads."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

VOC_CLASSES = (
    "aeroplane",
    "bicycle",
    "bird",
    "boat",
    "bottle",
    "bus",
    "car",
    "cat",
    "chair",
    "cow",
    "diningtable",
    "dog",
    "horse",
    "motorbike",
    "person",
    "pottedplant",
    "sheep",
    "sofa",
    "train",
    "tvmonitor",
)
"""The 20 object classes of Pascal VOC 2012."""


@dataclass(frozen=True, slots=True)
class VocObject:
    """One ``<object>`` of an annotation.

    Attributes
    ----------
    index : int
        0-based position among the file's ``<object>`` elements; its instance in
        ``SegmentationObject/<id>.png`` has the value ``index + 1``.
    name : str
        Class name.
    difficult, truncated : bool
        The annotation's flags (missing counts as 0).
    """

    index: int
    name: str
    difficult: bool
    truncated: bool


@dataclass(frozen=True, slots=True)
class VocAnnotation:
    """The parts of one ``Annotations/<id>.xml`` file the extraction needs."""

    image_id: str
    segmented: bool
    objects: tuple[VocObject, ...]


class AnnotationError(ValueError):
    """An annotation file that is not well-formed VOC XML."""


def _flag(element: ET.Element, tag: str) -> bool:
    text = element.findtext(tag)
    if text is None or not text.strip():
        return False
    try:
        return int(float(text.strip())) != 0
    except (ValueError, OverflowError):  # not a number, NaN, or +-inf / 1e400
        raise AnnotationError(f"<{tag}> must be 0 or 1; got {text.strip()[:40]!r}") from None


def parse_annotation(data: bytes, image_id: str) -> VocAnnotation:
    """Parse the bytes of a VOC annotation file.

    Only the direct ``<object>`` children of the root count (a person's ``<part>`` elements are
    not objects), in file order.

    Raises
    ------
    AnnotationError
        If the XML is malformed or an object lacks its ``<name>``.
    """
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise AnnotationError(f"malformed XML: {e}") from None
    segmented = _flag(root, "segmented")
    objects = []
    for i, obj in enumerate(root.findall("object")):
        name = (obj.findtext("name") or "").strip()
        if not name:
            raise AnnotationError(f"object {i} has no <name>")
        objects.append(VocObject(i, name, _flag(obj, "difficult"), _flag(obj, "truncated")))
    return VocAnnotation(image_id, segmented, tuple(objects))
