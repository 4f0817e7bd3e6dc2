"""Generators of fake segment sources: VOC devkits (folder and tar), COCO json, cut-out folders.

Used by the tests and by ``benchmarks/bench_voc.py``. Every generator returns the ground truth it
drew, so a test can compute the expected segments without re-implementing the extraction.

VOC layout written (as in ``VOCtrainval_11-May-2012.tar``)::

    ROOT/VOCdevkit/VOC2012/Annotations/<id>.xml        1-based inclusive boxes, flags
    ROOT/VOCdevkit/VOC2012/JPEGImages/<id>.jpg
    ROOT/VOCdevkit/VOC2012/SegmentationObject/<id>.png palette PNG: 0 background, i+1 object i,
                                                        255 the void band along boundaries
    ROOT/VOCdevkit/VOC2012/SegmentationClass/<id>.png
    ROOT/VOCdevkit/VOC2012/ImageSets/Segmentation/trainval.txt
"""

from __future__ import annotations

import io
import json
import math
import tarfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

CLASSES = (
    "aeroplane", "bicycle", "bird", "boat", "bottle", "bus", "car", "cat", "chair", "cow",
    "diningtable", "dog", "horse", "motorbike", "person", "pottedplant", "sheep", "sofa", "train",
    "tvmonitor",
)  # fmt: skip


def voc_palette() -> list[int]:
    """The VOC colour map (bit-interleaved), 256 RGB entries flattened."""
    pal = []
    for i in range(256):
        r = g = b = 0
        c = i
        for j in range(8):
            r |= ((c >> 0) & 1) << (7 - j)
            g |= ((c >> 1) & 1) << (7 - j)
            b |= ((c >> 2) & 1) << (7 - j)
            c >>= 3
        pal += [r, g, b]
    return pal


_PALETTE = voc_palette()


@dataclass
class GenObject:
    """One drawn object; ``area`` and ``box`` are measured on the final instance PNG."""

    index: int
    name: str
    difficult: bool = False
    truncated: bool = False
    colour: tuple[int, int, int] = (0, 0, 0)
    area: int = 0
    box: tuple[int, int, int, int] | None = None  # tight, 0-based, exclusive
    in_png: bool = True


@dataclass
class GenImage:
    """One annotation file and what was written for it."""

    image_id: str
    width: int
    height: int
    segmented: bool
    objects: list[GenObject] = field(default_factory=list)
    corrupt: str | None = None  # "truncated_png", "missing_jpeg", "malformed_xml"


def _shape_mask(
    rng: np.random.Generator, h: int, w: int, cx: float, cy: float, r: float, kind: str
) -> np.ndarray:
    m = np.zeros((h, w), np.uint8)
    if kind == "none":
        return m
    if kind == "ellipse":
        axes = (max(int(r), 2), max(int(r * rng.uniform(0.5, 1.0)), 2))
        cv2.ellipse(m, (int(cx), int(cy)), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == "star":
        n = int(rng.integers(5, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = r * rng.uniform(0.45, 1.0, n)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(m, [pts], 1)
    elif kind == "ring":
        cv2.circle(m, (int(cx), int(cy)), max(int(r), 3), 1, -1)
        cv2.circle(m, (int(cx), int(cy)), max(int(r * 0.55), 1), 0, -1)
    else:  # "rect"
        rw, rh = r, r * rng.uniform(0.4, 1.0)
        cv2.rectangle(m, (int(cx - rw), int(cy - rh)), (int(cx + rw), int(cy + rh)), 1, -1)
    return m


def _background(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    small = rng.integers(40, 215, (6, 8, 3), dtype=np.uint8)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def _distinct_colour(rng: np.random.Generator, k: int) -> tuple[int, int, int]:
    hue = (k * 47 + int(rng.integers(0, 20))) % 180
    hsv = np.uint8([[[hue, 230, 235 - 40 * (k % 3)]]])
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].tolist()
    return (r, g, b)


def _render(
    rng: np.random.Generator, im: GenImage, shapes: list[np.ndarray], band: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Paint the instances (later over earlier), add the void band, return (rgb, labels)."""
    h, w = im.height, im.width
    labels = np.zeros((h, w), np.uint8)
    rgb = _background(rng, h, w)
    for obj, m in zip(im.objects, shapes, strict=True):
        labels[m > 0] = obj.index + 1
        rgb[m > 0] = obj.colour
    if band > 0:
        edge = cv2.morphologyEx(labels, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (band, band))
        labels[cv2.dilate(edge.view(np.uint8), kernel) > 0] = 255
    for obj in im.objects:
        m = labels == obj.index + 1
        obj.area = int(m.sum())
        if obj.area:
            x, y, bw, bh = cv2.boundingRect(m.view(np.uint8))
            obj.box = (x, y, x + bw, y + bh)
    return rgb, labels


def _xml(im: GenImage, boxes: list[tuple[int, int, int, int]], malformed: bool = False) -> bytes:
    parts = [
        "<annotation>",
        "<folder>VOC2012</folder>",
        f"<filename>{im.image_id}.jpg</filename>",
        "<source><database>The VOC2008 Database</database></source>",
        f"<size><width>{im.width}</width><height>{im.height}</height><depth>3</depth></size>",
        f"<segmented>{int(im.segmented)}</segmented>",
    ]
    for obj, (x0, y0, x1, y1) in zip(im.objects, boxes, strict=True):
        part = ""
        if obj.name == "person":  # a part inside the object must not count as an object
            part = (
                f"<part><name>head</name><bndbox><xmin>{x0 + 1}</xmin><ymin>{y0 + 1}</ymin>"
                f"<xmax>{x0 + 2}</xmax><ymax>{y0 + 2}</ymax></bndbox></part>"
            )
        parts.append(
            f"<object><name>{obj.name}</name><pose>Unspecified</pose>"
            f"<truncated>{int(obj.truncated)}</truncated>"
            f"<difficult>{int(obj.difficult)}</difficult>"
            f"<bndbox><xmin>{x0 + 1}</xmin><ymin>{y0 + 1}</ymin><xmax>{x1}</xmax>"
            f"<ymax>{y1}</ymax></bndbox>{part}</object>"
        )
    parts.append("</annotation>")
    text = "\n".join(parts)
    if malformed:
        text = text[: len(text) // 2]  # cut mid-element
    return text.encode()


def _png_bytes(labels: np.ndarray, level: int) -> bytes:
    img = Image.fromarray(labels, mode="P")
    img.putpalette(_PALETTE)
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


def _jpeg_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=95)
    return buf.getvalue()


def _random_image(
    rng: np.random.Generator, image_id: str, w: int, h: int, max_objects: int
) -> tuple[GenImage, list[np.ndarray]]:
    im = GenImage(image_id, w, h, segmented=True)
    shapes = []
    n = int(rng.integers(1, max_objects + 1))
    for i in range(n):
        name = str(rng.choice(CLASSES))
        r = float(min(w, h) * math.exp(rng.uniform(math.log(0.07), math.log(0.55))))
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        kind = str(rng.choice(["ellipse", "star", "rect", "ring"], p=[0.4, 0.3, 0.2, 0.1]))
        shapes.append(_shape_mask(rng, h, w, cx, cy, r, kind))
        im.objects.append(
            GenObject(
                i,
                name,
                difficult=bool(rng.random() < 0.1),
                truncated=bool(rng.random() < 0.15),
                colour=_distinct_colour(rng, i),
            )
        )
    return im, shapes


def _special_images(rng: np.random.Generator, w: int, h: int) -> list[tuple[GenImage, list]]:
    """Hand-made cases: rules, overlaps, border objects, small ones and corrupt files."""
    out = []

    def add(image_id: str, specs: list[tuple], segmented: bool = True, corrupt: str | None = None):
        im = GenImage(image_id, w, h, segmented, corrupt=corrupt)
        shapes = []
        for i, (name, flags, cx, cy, r, kind) in enumerate(specs):
            shapes.append(_shape_mask(rng, h, w, cx, cy, r, kind))
            im.objects.append(
                GenObject(
                    i,
                    name,
                    difficult="d" in flags,
                    truncated="t" in flags,
                    colour=_distinct_colour(rng, i),
                    in_png="x" not in flags,
                )
            )
        out.append((im, shapes))

    s = min(w, h)
    # every rule: kept cat, skipped person / difficult dog / truncated car, kept bus
    add(
        "2007_000001",
        [
            ("cat", "", w * 0.25, h * 0.3, s * 0.2, "ellipse"),
            ("person", "", w * 0.7, h * 0.3, s * 0.2, "rect"),
            ("dog", "d", w * 0.3, h * 0.75, s * 0.18, "ellipse"),
            ("car", "t", w * 0.75, h * 0.75, s * 0.18, "rect"),
            ("bus", "", w * 0.5, h * 0.5, s * 0.12, "star"),
        ],
    )
    # overlapping instances: the horse is drawn over half of the sheep
    add(
        "2007_000002",
        [
            ("sheep", "", w * 0.4, h * 0.5, s * 0.3, "ellipse"),
            ("horse", "", w * 0.6, h * 0.5, s * 0.3, "ellipse"),
        ],
    )
    # objects on the image border, and a tiny one under min_area
    add(
        "2007_000003",
        [
            ("boat", "", 0, h * 0.5, s * 0.3, "rect"),
            ("train", "", w - 1, h - 1, s * 0.35, "ellipse"),
            ("bottle", "", w * 0.5, h * 0.2, 9, "ellipse"),
        ],
    )
    # an object listed in the XML with no pixels in the PNG
    add(
        "2007_000004",
        [("sofa", "", w * 0.5, h * 0.5, s * 0.3, "ellipse"), ("chair", "x", 0, 0, 0, "none")],
    )
    add("2007_000005", [("cow", "", w * 0.5, h * 0.5, s * 0.3, "ellipse")], segmented=False)
    add("2007_000006", [("cat", "", w * 0.5, h * 0.5, s * 0.3, "ellipse")], corrupt="truncated_png")
    add("2007_000007", [("dog", "", w * 0.5, h * 0.5, s * 0.3, "ellipse")], corrupt="missing_jpeg")
    add(
        "2007_000008", [("bird", "", w * 0.5, h * 0.5, s * 0.3, "ellipse")], corrupt="malformed_xml"
    )
    return out


def make_devkit(
    root: str | Path,
    n_images: int = 20,
    *,
    seed: int = 0,
    size: tuple[int, int] = (160, 120),
    special: bool = True,
    unsegmented: int = 0,
    max_objects: int = 4,
    png_level: int = 6,
) -> list[GenImage]:
    """Write a VOC-format devkit under ``root/VOCdevkit/VOC2012``; return what was drawn.

    Parameters
    ----------
    root : path
        Parent folder (created).
    n_images : int
        Random segmented images, on top of the special cases.
    seed : int
        Seed of everything drawn.
    size : (int, int)
        Image width and height.
    special : bool
        Add the hand-made cases of :func:`_special_images` (ids 2007_00000k).
    unsegmented : int
        Extra annotation files with ``<segmented>0`` and no image files (like most of VOC).
    max_objects : int
        Most objects in a random image.
    png_level : int
        zlib level of the PNGs.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    voc = Path(root) / "VOCdevkit" / "VOC2012"
    dirs = {
        k: voc / k for k in ("Annotations", "JPEGImages", "SegmentationObject", "SegmentationClass")
    }
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    (voc / "ImageSets" / "Segmentation").mkdir(parents=True, exist_ok=True)
    cases = _special_images(rng, w, h) if special else []
    cases += [_random_image(rng, f"2008_{i:06d}", w, h, max_objects) for i in range(n_images)]
    images = []
    for im, shapes in cases:
        rgb, labels = _render(rng, im, shapes)
        boxes = []
        for obj, m in zip(im.objects, shapes, strict=True):  # XML boxes from the drawn shape
            x, y, bw, bh = cv2.boundingRect(m)
            boxes.append((x, y, x + bw, y + bh) if bw else (0, 0, 1, 1))
            if not obj.in_png:
                obj.area, obj.box = 0, None
        (dirs["Annotations"] / f"{im.image_id}.xml").write_bytes(
            _xml(im, boxes, malformed=im.corrupt == "malformed_xml")
        )
        if im.segmented:
            png = _png_bytes(labels, png_level)
            if im.corrupt == "truncated_png":
                png = png[: len(png) // 2]
            (dirs["SegmentationObject"] / f"{im.image_id}.png").write_bytes(png)
            cls = np.where(labels == 255, 255, 0).astype(np.uint8)
            for obj in im.objects:
                cls[labels == obj.index + 1] = CLASSES.index(obj.name) + 1
            (dirs["SegmentationClass"] / f"{im.image_id}.png").write_bytes(
                _png_bytes(cls, png_level)
            )
        if im.corrupt != "missing_jpeg":
            (dirs["JPEGImages"] / f"{im.image_id}.jpg").write_bytes(_jpeg_bytes(rgb))
        images.append(im)
    for i in range(unsegmented):
        im = GenImage(f"2009_{i:06d}", w, h, segmented=False)
        im.objects = [GenObject(0, str(rng.choice(CLASSES)))]
        (dirs["Annotations"] / f"{im.image_id}.xml").write_bytes(_xml(im, [(1, 1, 20, 20)]))
        images.append(im)
    ids = sorted(im.image_id for im in images if im.segmented)
    (voc / "ImageSets" / "Segmentation" / "trainval.txt").write_text("\n".join(ids) + "\n")
    return images


def make_tar(root: str | Path, tar_path: str | Path) -> Path:
    """Pack ``root/VOCdevkit`` into an uncompressed tar, as the VOC download is."""
    tar_path = Path(tar_path)
    with tarfile.open(tar_path, "w") as tar:
        tar.add(Path(root) / "VOCdevkit", arcname="VOCdevkit")
    return tar_path


def expected_voc(
    images: list[GenImage],
    *,
    exclude: tuple[str, ...] = ("person",),
    keep: tuple[str, ...] | None = None,
    include_difficult: bool = False,
    include_truncated: bool = False,
    min_area: int = 500,
) -> dict[str, GenObject]:
    """The segments a correct extraction keeps: ``segment_id -> GenObject``."""
    out = {}
    for im in images:
        if not im.segmented or im.corrupt:
            continue
        for obj in im.objects:
            if obj.name in exclude or (keep is not None and obj.name not in keep):
                continue
            if (obj.difficult and not include_difficult) or (
                obj.truncated and not include_truncated
            ):
                continue
            if obj.area < max(min_area, 1):
                continue
            out[f"voc2012/{im.image_id}/{obj.index}"] = obj
    return out


# ---------------------------------------------------------------------------------------------
# COCO


def rle_counts(mask: np.ndarray) -> list[int]:
    """Uncompressed COCO RLE counts of a 0/1 mask (column-major runs, starting with zeros)."""
    flat = mask.T.reshape(-1).astype(np.int8)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat[0] == 1:
        runs = [0, *runs]
    return runs


def make_coco(root: str | Path, n_images: int = 6, *, seed: int = 0, size=(160, 120)):
    """Write ``root/instances.json`` and ``root/images/``; return (json, images_dir, truth).

    ``truth`` maps ``annotation index -> (name, mask, iscrowd)`` for every annotation, and the
    json has polygons, uncompressed RLE and compressed RLE (if pycocotools is installed), a
    crowd annotation, a tiny object, a missing image and a corrupt image.
    """
    rng = np.random.default_rng(seed)
    root = Path(root)
    images_dir = root / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    w, h = size
    cats = [{"id": k + 1, "name": n} for k, n in enumerate(("cat", "dog", "person", "car"))]
    data = {"images": [], "annotations": [], "categories": cats}
    truth = {}
    for i in range(n_images + 2):
        file_name = f"{i:012d}.jpg"
        data["images"].append({"id": 100 + i, "file_name": file_name, "width": w, "height": h})
        rgb = _background(rng, h, w)
        for k in range(3):
            cat = cats[(i + k) % 4]
            m = np.zeros((h, w), np.uint8)
            if k == 1 and i == 0:  # tiny object
                cv2.circle(m, (20, 20), 6, 1, -1)
            else:
                cv2.ellipse(
                    m, (int(w * (0.25 + 0.25 * k)), int(h / 2)), (28, 22), 10.0 * k, 0, 360, 1, -1
                )
            rgb[m > 0] = _distinct_colour(rng, k)
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            poly = [c.reshape(-1).astype(float).tolist() for c in contours]
            form = (i + k) % 3
            if form == 0:
                seg = poly
                # pycocotools rasterises polygons on their own rule; take its mask as the truth
            elif form == 1:
                seg = {"size": [h, w], "counts": rle_counts(m)}
            else:
                try:
                    from pycocotools import mask as mu

                    rle = mu.encode(np.asfortranarray(m))
                    seg = {"size": [h, w], "counts": rle["counts"].decode()}
                except ImportError:  # pragma: no cover
                    seg = {"size": [h, w], "counts": rle_counts(m)}
            index = len(data["annotations"])
            crowd = int(i == 1 and k == 0)
            data["annotations"].append(
                {
                    "id": 1000 + index,
                    "image_id": 100 + i,
                    "category_id": cat["id"],
                    "segmentation": seg,
                    "iscrowd": crowd,
                    "area": float(m.sum()),
                    "bbox": [0, 0, 1, 1],
                }
            )
            truth[index] = (cat["name"], m, crowd, file_name, seg)
        if i == n_images:  # missing image
            continue
        if i == n_images + 1:  # corrupt image
            (images_dir / file_name).write_bytes(_jpeg_bytes(rgb)[:200])
            continue
        (images_dir / file_name).write_bytes(_jpeg_bytes(rgb))
    path = root / "instances.json"
    path.write_text(json.dumps(data))
    return path, images_dir, truth


# ---------------------------------------------------------------------------------------------
# Folder of cut-outs


def make_folder(root: str | Path, *, seed: int = 0, n_per_class: int = 3):
    """Write RGBA cut-outs in class folders (and the root); return ``relpath -> rgba`` truth.

    Also writes an RGB PNG without alpha (reported), a fully transparent PNG (skipped) and a
    truncated PNG (reported); those are not in the truth.
    """
    rng = np.random.default_rng(seed)
    root = Path(root)
    truth = {}
    for cls in ("cup", "leaf", ""):
        d = root / cls if cls else root
        d.mkdir(parents=True, exist_ok=True)
        for i in range(n_per_class):
            h, w = int(rng.integers(30, 70)), int(rng.integers(30, 70))
            rgba = np.zeros((h + 10, w + 10, 4), np.uint8)
            rgba[..., :3] = rng.integers(0, 256, 3, dtype=np.uint8)  # garbage under alpha 0
            m = np.zeros((h + 10, w + 10), np.uint8)
            cv2.ellipse(m, ((w + 10) // 2, (h + 10) // 2), (w // 2, h // 2), 0, 0, 360, 255, -1)
            m = cv2.GaussianBlur(m, (5, 5), 0)  # a soft alpha of its own
            rgba[..., 3] = m
            rgba[m > 0, :3] = _distinct_colour(rng, i)
            rel = f"{cls}/obj{i}.png" if cls else f"obj{i}.png"
            Image.fromarray(rgba, mode="RGBA").save(root / rel)
            truth[rel] = rgba
    Image.fromarray(np.full((20, 20, 3), 128, np.uint8)).save(root / "no_alpha.png")
    Image.fromarray(np.zeros((20, 20, 4), np.uint8), mode="RGBA").save(root / "empty.png")
    buf = io.BytesIO()
    Image.fromarray(np.full((40, 40, 4), 200, np.uint8), mode="RGBA").save(buf, format="PNG")
    (root / "cup" / "broken.png").write_bytes(buf.getvalue()[:60])
    return truth
