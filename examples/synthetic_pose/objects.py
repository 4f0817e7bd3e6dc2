"""A segment bank of generated object cut-outs, the study's stand-in for Pascal VOC objects.

Sárándi et al. (2018) found real object segments the strongest augmentation. VOC cannot be
downloaded everywhere this study runs, so it builds its own bank: textured, shaded, anti-aliased
RGBA cut-outs of five shape classes (smooth blobs, stars, rings, polygons and sticks), written as
PNG files into one folder per class, read with :func:`occluders.folder.extract_folder` (what
``occluders bank from-folder`` runs) and split into train and test objects with
:func:`occluders.bank.split_bank` (``occluders bank split``), so that the objects a model is
tested with are never seen in training. Cut-out ``i`` of seed ``s`` depends only on ``(s, i)``.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import cv2
import numpy as np

from occluders.bank import split_bank
from occluders.folder import extract_folder

from .render import background

CLASSES = ("blob", "star", "ring", "polygon", "stick")
"""Shape classes of the generated cut-outs (one folder each)."""

_SS = 4  # supersampling of the alpha mask
_SHIFT = 4


def _outline(kind: str, rng: np.random.Generator, size: int) -> list[np.ndarray]:
    """Closed contours (float pixel coordinates at the drawing resolution) of one shape."""
    c = size * _SS / 2.0
    r = size * _SS * 0.45
    if kind == "blob":
        t = np.linspace(0, 2 * math.pi, 64, endpoint=False)
        rad = np.ones_like(t)
        for k in (2, 3, 4):
            rad += rng.uniform(0, 0.25 / k * 2) * np.cos(k * t + rng.uniform(0, 2 * math.pi))
        rad = r * rad / rad.max()
        return [np.stack([c + rad * np.cos(t), c + rad * np.sin(t)], 1)]
    if kind == "star":
        n = int(rng.integers(4, 8))
        t = np.linspace(0, 2 * math.pi, 2 * n, endpoint=False) + rng.uniform(0, math.pi)
        rad = np.where(np.arange(2 * n) % 2 == 0, r, r * rng.uniform(0.35, 0.6))
        return [np.stack([c + rad * np.cos(t), c + rad * np.sin(t)], 1)]
    if kind == "ring":
        t = np.linspace(0, 2 * math.pi, 64, endpoint=False)
        e = rng.uniform(0.6, 1.0)
        outer = np.stack([c + r * np.cos(t), c + e * r * np.sin(t)], 1)
        k = rng.uniform(0.35, 0.65)
        inner = np.stack([c + k * r * np.cos(t), c + k * e * r * np.sin(t)], 1)[::-1]
        return [outer, inner]
    if kind == "polygon":
        n = int(rng.integers(3, 8))
        t = np.sort(rng.uniform(0, 2 * math.pi, n))
        rad = r * rng.uniform(0.6, 1.0, n)
        return [np.stack([c + rad * np.cos(t), c + rad * np.sin(t)], 1)]
    if kind == "stick":
        a = rng.uniform(0, math.pi)
        half = rng.uniform(0.12, 0.3) * r
        d = np.array([math.cos(a), math.sin(a)]) * r
        n = np.array([-math.sin(a), math.cos(a)]) * half
        return [np.array([c - d - n, c + d - n, c + d + n, c - d + n])]
    raise ValueError(f"kind must be one of {', '.join(CLASSES)}; got {kind!r}")


def render_cutout(seed: int, index: int) -> tuple[str, np.ndarray]:
    """Render cut-out ``index`` of ``seed``: its class and an (S, S, 4) uint8 RGBA image.

    The colour is a random texture of :func:`render.background` (noise, stripes, checkers or
    clutter), shaded by a linear light gradient; the alpha is the anti-aliased shape.
    """
    rng = np.random.default_rng([seed, index, 7])
    kind = CLASSES[index % len(CLASSES)]
    size = int(rng.integers(24, 65))
    alpha = np.zeros((size * _SS, size * _SS), np.uint8)
    polys = [np.round(p * (1 << _SHIFT)).astype(np.int32) for p in _outline(kind, rng, size)]
    if kind == "ring":
        cv2.fillPoly(alpha, polys[:1], 255, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(alpha, polys[1:], 0, cv2.LINE_AA, _SHIFT)
    else:
        cv2.fillPoly(alpha, polys, 255, cv2.LINE_AA, _SHIFT)
    alpha = cv2.resize(alpha, (size, size), interpolation=cv2.INTER_AREA)
    rgb = background(rng, size).astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    a = rng.uniform(0, 2 * math.pi)
    light = 0.65 + 0.5 * ((xx - 0.5) * math.cos(a) + (yy - 0.5) * math.sin(a))
    rgb = np.clip(rgb * light[..., None], 0, 255).astype(np.uint8)
    return kind, np.dstack([rgb, alpha])


def write_cutouts(folder: str | Path, n: int, seed: int = 0) -> list[Path]:
    """Write ``n`` cut-outs as ``folder/<class>/<index>.png`` (RGBA); return the paths."""
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive int; got {n!r}")
    folder = Path(folder)
    paths = []
    for i in range(n):
        kind, rgba = render_cutout(seed, i)
        path = folder / kind / f"{i:05d}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA)):
            raise OSError(f"could not write {path}")
        paths.append(path)
    return paths


def build_object_bank(
    out: str | Path, n: int = 250, seed: int = 0, test_fraction: float = 0.3
) -> dict[tuple[str, str], int]:
    """Build the study's bank at ``out`` and split it; return the counts per (class, split).

    Equivalent to writing the cut-outs into a folder, then ``occluders bank from-folder FOLDER
    --out OUT`` and ``occluders bank split OUT --test-fraction F --seed S``.
    """
    with tempfile.TemporaryDirectory(prefix="synthetic-cutouts-") as tmp:
        write_cutouts(tmp, n, seed)
        extract_folder(tmp, out, workers=1)
    return split_bank(out, test_fraction=test_fraction, seed=seed)


__all__ = ["CLASSES", "build_object_bank", "render_cutout", "write_cutouts"]
