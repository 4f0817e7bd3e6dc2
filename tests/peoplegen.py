"""Small people for the tests: figures with COCO's 17 keypoints, as cut-outs, banks and COCO json.

Each figure is a hard-edged body (a head disk and thick limbs between its keypoints) in a body
colour, with a disk of its own colour around every keypoint, so a keypoint's pixel tells which
keypoint it is. The figures are left-right asymmetric (the person's left side, on the image's
right, is longer), so a flip is visible.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from occluders.bank import BankWriter
from occluders.core.skeletons import COCO

# Keypoint positions as fractions of the figure's width and height, COCO order (the person's
# left is on the image's right, as for a person facing the camera).
LAYOUT = np.array([
    (0.50, 0.115), (0.59, 0.05), (0.41, 0.05), (0.70, 0.10), (0.30, 0.10),
    (0.72, 0.24), (0.28, 0.24), (0.86, 0.40), (0.18, 0.38), (0.90, 0.54), (0.14, 0.50),
    (0.64, 0.56), (0.36, 0.56), (0.68, 0.76), (0.34, 0.74), (0.70, 0.94), (0.33, 0.90),
])  # fmt: skip
LIMBS = ((5, 7), (7, 9), (6, 8), (8, 10), (5, 6), (5, 11), (6, 12), (11, 12), (11, 13),
         (13, 15), (12, 14), (14, 16), (0, 5), (0, 6))  # fmt: skip
DISK = 3.5
"""Radius of each keypoint's colour disk, in the figure's pixels."""


def keypoint_colour(j: int) -> tuple[int, int, int]:
    """The colour of keypoint ``j``'s disk: distinct per keypoint, never the body's."""
    return (20 + 12 * j, 230 - 11 * j, 40 + (53 * j) % 190)


BODY = (128, 128, 128)


def figure(h: int = 160, w: int = 80, pad: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(rgba, keypoints)``: an (h + 2 pad, w + 2 pad) cut-out and its (17, 3) keypoints.

    Keypoints are ``x, y, v`` in the cut-out's pixels (continuous coordinates), all ``v = 2``
    and all well inside the body; transparent pixels are black with alpha 0.
    """
    H, W = h + 2 * pad, w + 2 * pad
    kp = np.zeros((17, 3))
    kp[:, 0] = pad + LAYOUT[:, 0] * w
    kp[:, 1] = pad + LAYOUT[:, 1] * h
    kp[:, 2] = 2
    alpha = np.zeros((H, W), np.uint8)
    rgb = np.zeros((H, W, 3), np.uint8)
    thick = max(int(w * 0.16), 10)
    for a, b in LIMBS:
        pa = (round(float(kp[a, 0]) - 0.5), round(float(kp[a, 1]) - 0.5))
        pb = (round(float(kp[b, 0]) - 0.5), round(float(kp[b, 1]) - 0.5))
        cv2.line(alpha, pa, pb, 255, thick)
    head = (round(float(kp[0, 0]) - 0.5), round(pad + 0.09 * h - 0.5))
    cv2.circle(alpha, head, int(0.3 * w), 255, -1)
    rgb[alpha > 0] = BODY
    yy, xx = np.mgrid[:H, :W]
    for j, (x, y, _) in enumerate(kp):
        disk = (xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 <= DISK**2
        assert (alpha[disk] == 255).all(), f"keypoint {j}: its disk lies inside the body"
        rgb[disk] = keypoint_colour(j)
    return np.dstack([rgb, alpha]), kp


def stored_colour(rgba: np.ndarray, x: float, y: float) -> tuple[int, ...]:
    """The RGB of the stored pixel that holds the point ``(x, y)``."""
    return tuple(int(c) for c in rgba[int(np.floor(y)), int(np.floor(x)), :3])


SIZES = ((160, 80), (120, 56), (140, 90), (100, 60), (150, 70), (130, 64))


def write_people_bank(path: Path, sizes=SIZES, *, images: int | None = None) -> Path:
    """Write a people bank of ``figure``s (one per size) with BankWriter; return its path.

    ``images`` groups the figures into that many source images (for the split); default one
    each.
    """
    n_images = images or len(sizes)
    with BankWriter(path, "test", {"people": True}, skeleton=COCO) as w:
        for k, (h, wd) in enumerate(sizes):
            rgba, kp = figure(h, wd)
            if k == 1:  # an unlabelled and a hidden keypoint
                kp[4] = (np.nan, np.nan, 0)
                kp[10, 2] = 1
            w.add(
                segment_id=f"test/{k}",
                image_id=f"img{k % n_images}",
                object_index=k,
                class_name="person",
                box=(0, 0, rgba.shape[1], rgba.shape[0]),
                area=int((rgba[..., 3] > 0).sum()),
                rgba=rgba,
                keypoints=kp,
            )
        w.commit({})
    return path


def write_cutouts(root: Path, n: int = 4) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """Write ``n`` figure PNGs (with a transparent margin) and a keypoints file.

    Returns the folder, the keypoints file and the keypoints per PNG name (in the PNG's pixels).
    """
    root.mkdir(parents=True, exist_ok=True)
    truth: dict[str, np.ndarray] = {}
    for k in range(n):
        h, w = SIZES[k % len(SIZES)]
        rgba, kp = figure(h, w)
        margin = 5 + 3 * k  # cropped away by the build
        big = np.zeros((rgba.shape[0] + 2 * margin, rgba.shape[1] + margin, 4), np.uint8)
        big[margin : margin + rgba.shape[0], margin:] = rgba
        kp = kp.copy()
        kp[:, 0] += margin
        kp[:, 1] += margin
        name = f"walker{k}.png" if k % 2 == 0 else f"crowd/runner{k}.png"
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(big, "RGBA").save(root / name)
        truth[name] = kp
    entries = {}
    for i, (name, kp) in enumerate(truth.items()):
        # Flat COCO lists for some, rows for the others: both are accepted.
        entries[name] = kp.reshape(-1).tolist() if i % 2 == 0 else kp.tolist()
    keypoints = root.parent / f"{root.name}_keypoints.json"
    keypoints.write_text(json.dumps({"skeleton": "coco", "keypoints": entries}))
    return root, keypoints, truth


def make_coco_people(root: Path, n_images: int = 3, size=(200, 240)):
    """Write a COCO person-keypoints json and its images: figures pasted on a background.

    Per image: two people with keypoints (one as a polygon-free RLE, one as compressed RLE),
    and image 0 also holds a person with no labelled keypoint, a crowd person and a cat.
    Annotation 1 of image 1 has malformed keypoints. Returns ``(json_path, images_dir,
    truth)`` with ``truth[annotation index] = (file_name, keypoints (17, 3) in the image)``
    for the annotations a default build keeps.
    """
    from pycocotools import mask as mask_utils

    images_dir = root / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    H, W = size
    images, anns, truth = [], [], {}
    rng = np.random.default_rng(5)

    def rle(m: np.ndarray, compressed: bool) -> dict:
        enc = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
        if compressed:
            return {"size": [H, W], "counts": enc["counts"].decode()}
        flat = m.astype(np.uint8).flatten(order="F")
        counts, value, run = [], 0, 0
        for px in flat:
            if px == value:
                run += 1
            else:
                counts.append(run)
                value, run = px, 1
        counts.append(run)
        return {"size": [H, W], "counts": counts}

    for i in range(n_images):
        image = np.empty((H, W, 3), np.uint8)
        image[...] = rng.integers(0, 60, 3)
        file_name = f"{i:012d}.jpg"
        placed = []
        for p, (x0, y0) in enumerate(((10, 20), (110, 30))):
            rgba, kp = figure(150, 70)
            h, w = rgba.shape[:2]
            window = image[y0 : y0 + h, x0 : x0 + w]
            on = rgba[..., 3] > 0
            window[on] = rgba[..., :3][on]
            m = np.zeros((H, W), bool)
            m[y0 : y0 + h, x0 : x0 + w] = on
            kp = kp.copy()
            kp[:, 0] += x0
            kp[:, 1] += y0
            if p == 1:
                kp[3] = (0, 0, 0)  # COCO writes an unlabelled keypoint as 0, 0, 0
            placed.append((m, kp, p == 1))
        # PNG-compressed in a .jpg name would confuse no one here: write lossless PNG bytes.
        Image.fromarray(image).save(images_dir / file_name, format="PNG")
        images.append({"id": i + 1, "file_name": file_name, "height": H, "width": W})
        for m, kp, compressed in placed:
            index = len(anns)
            flat = kp.reshape(-1).tolist()
            if i == 1 and compressed:
                flat = flat[:-3]  # malformed: 16 keypoints
            anns.append({"id": index + 1, "image_id": i + 1, "category_id": 1, "iscrowd": 0,
                         "segmentation": rle(m, compressed), "keypoints": flat,
                         "num_keypoints": int((kp[:, 2] > 0).sum())})  # fmt: skip
            if not (i == 1 and compressed):
                truth[index] = (file_name, kp)
        if i == 0:
            m = np.zeros((H, W), bool)
            m[150:190, 200:230] = True
            for extra in (
                {"category_id": 1, "iscrowd": 0, "keypoints": [0] * 51},
                {"category_id": 1, "iscrowd": 1, "keypoints": [0] * 51},
                {"category_id": 2, "iscrowd": 0},
            ):
                anns.append({"id": len(anns) + 1, "image_id": 1, "segmentation": rle(m, True),
                             **extra})  # fmt: skip
    data = {
        "images": images,
        "annotations": anns,
        "categories": [
            {"id": 1, "name": "person", "keypoints": list(COCO.joints),
             "skeleton": [[16, 14], [14, 12]]},
            {"id": 2, "name": "cat"},
        ],
    }  # fmt: skip
    path = root / "person_keypoints.json"
    path.write_text(json.dumps(data))
    return path, images_dir, truth
