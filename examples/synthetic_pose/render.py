"""Rendering: textured backgrounds, and people-like figures drawn as shaded limbs in depth order.

A figure is a set of parts (capsules along the bones, a torso quadrilateral, a head disk), each
painted in a flat clothing colour with a lighter stripe along its axis (cylinder-like shading)
and a brightness that falls with depth (nearer parts are brighter). Parts are painted far to
near (painter's algorithm), so nearer limbs hide farther ones. The figure's left limbs are
tinted lighter than its right ones, standing in for the cues (face, clothing) that let a person
tell left from right in a real image. Drawing is done with OpenCV at ``supersample`` times the
output size and reduced with area averaging (anti-aliasing).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .skeleton import Camera

_SHIFT = 4  # OpenCV sub-pixel bits
_ONE = 1 << _SHIFT

# (joint a, joint b, radius in mm, group); groups pick the colour.
LIMBS = (
    (1, 2, 75.0, "r_leg"), (2, 3, 55.0, "r_leg"), (4, 5, 75.0, "l_leg"), (5, 6, 55.0, "l_leg"),
    (11, 12, 50.0, "l_arm"), (12, 13, 40.0, "l_arm"), (14, 15, 50.0, "r_arm"),
    (15, 16, 40.0, "r_arm"), (8, 9, 45.0, "skin"), (1, 4, 80.0, "pants"), (11, 14, 60.0, "shirt"),
    (0, 7, 95.0, "shirt"), (7, 8, 95.0, "shirt"),
)  # fmt: skip
HEAD_RADIUS = 105.0
"""Head radius in mm (a disk around the midpoint of neck_nose and head_top)."""


def _cv(points: np.ndarray, factor: int) -> np.ndarray:
    """Continuous pixel coordinates (pixel c spans [c, c+1)) -> OpenCV fixed-point coordinates.

    OpenCV's point ``p`` is the centre of pixel ``round(p)``; in our convention pixel ``c`` has
    its centre at ``c + 0.5``. At ``factor`` times the resolution, ``u`` becomes ``u * factor``.
    """
    return np.round((points * factor - 0.5) * _ONE).astype(np.int32)


def background(rng: np.random.Generator, size: int) -> np.ndarray:
    """Draw a random textured background: (size, size, 3) uint8.

    One of: smooth coloured noise, stripes at a random angle and frequency, a rotated
    checkerboard, or clutter (random ellipses and lines on a smooth base).
    """
    kind = int(rng.integers(4))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    c0, c1 = rng.uniform(0, 255, (2, 3)).astype(np.float32)
    if kind == 0 or kind == 3:
        cells = int(rng.integers(2, 9))
        low = rng.uniform(0, 255, (cells, cells, 3)).astype(np.float32)
        img = cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC)
    else:
        a = float(rng.uniform(0, math.pi))
        freq = float(rng.uniform(2, 10))
        t = (xx * math.cos(a) + yy * math.sin(a)) * freq
        if kind == 1:
            w = 0.5 + 0.5 * np.sin(2 * math.pi * t)
        else:
            t2 = (-xx * math.sin(a) + yy * math.cos(a)) * freq
            w = ((np.floor(t) + np.floor(t2)) % 2).astype(np.float32)
        img = c0 + w[..., None] * (c1 - c0)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if kind == 3:
        for _ in range(int(rng.integers(3, 9))):
            colour = tuple(float(v) for v in rng.uniform(0, 255, 3))
            centre = tuple(int(v) for v in rng.uniform(0, size, 2))
            if rng.random() < 0.5:
                axes = tuple(int(v) for v in rng.uniform(size / 20, size / 5, 2))
                angle = float(rng.uniform(0, 180))
                cv2.ellipse(img, centre, axes, angle, 0, 360, colour, -1, cv2.LINE_AA)
            else:
                end = tuple(int(v) for v in rng.uniform(0, size, 2))
                thick = int(rng.integers(1, max(2, size // 24)))
                cv2.line(img, centre, end, colour, thick, cv2.LINE_AA)
    return img


def _colours(rng: np.random.Generator) -> dict[str, np.ndarray]:
    shirt, pants = rng.uniform(40, 230, (2, 3))
    skin = np.array([rng.uniform(90, 235)] * 3) * np.array([1.0, 0.82, 0.68])
    lighter = lambda c: np.minimum(255.0, c * 0.6 + 255.0 * 0.4)  # noqa: E731
    return {
        "shirt": shirt,
        "pants": pants,
        "skin": skin,
        "l_arm": lighter(shirt),
        "r_arm": shirt * 0.75,
        "l_leg": lighter(pants),
        "r_leg": pants * 0.75,
    }


def render_figure(
    canvas: np.ndarray,
    joints: np.ndarray,
    camera: Camera,
    rng: np.random.Generator,
    supersample: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Paint a figure onto ``canvas`` (modified in place); return it and the figure's mask.

    Parameters
    ----------
    canvas : numpy.ndarray
        (H * supersample, W * supersample, 3) uint8 background at the drawing resolution.
    joints : numpy.ndarray
        (17, 3) camera-frame joints in mm.
    camera : Camera
        The camera of the *output* resolution.
    rng : numpy.random.Generator
        Draws the clothing colours.
    supersample : int
        Drawing resolution factor.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The canvas and a uint8 mask (255 where the figure is), both at drawing resolution.
    """
    f = float(camera.K[0, 0]) * supersample
    uv = camera.project(joints)
    z = joints[:, 2]
    z_root = float(z[0])
    colours = _colours(rng)
    mask = np.zeros(canvas.shape[:2], np.uint8)
    parts = []  # (depth, draw function)

    def shade(colour: np.ndarray, depth: float) -> tuple[np.ndarray, np.ndarray]:
        k = float(np.clip(0.8 - 0.35 * (depth - z_root) / 1000.0, 0.35, 1.1))
        base = np.clip(colour * k, 0, 255)
        return base, np.clip(base * 0.55 + 255.0 * 0.45 * k, 0, 255)

    for a, b, radius, group in LIMBS:
        depth = 0.5 * (z[a] + z[b])
        r = radius * f / depth
        parts.append((depth, ("limb", a, b, r, colours[group])))
    # Torso: the quadrilateral of the hips and shoulders.
    torso = (1, 4, 11, 14)
    parts.append((float(np.mean(z[list(torso)])) + 1.0, ("torso", torso, colours["shirt"])))
    head = 0.5 * (joints[9] + joints[10])
    hz = float(head[2])
    parts.append(
        (hz, ("head", camera.project(head[None])[0], HEAD_RADIUS * f / hz, colours["skin"]))
    )
    parts.sort(key=lambda p: -p[0])  # far first
    for depth, part in parts:
        if part[0] == "limb":
            _, a, b, r, colour = part
            base, light = shade(colour, depth)
            p = _cv(uv[[a, b]], supersample)
            thick = max(1, round(2 * r))
            for img, c, t in ((canvas, base, thick), (mask, 255, thick)):
                cv2.line(img, tuple(p[0]), tuple(p[1]), _tuple(c), t, cv2.LINE_AA, _SHIFT)
            cv2.line(canvas, tuple(p[0]), tuple(p[1]), _tuple(light), max(1, thick // 3),
                     cv2.LINE_AA, _SHIFT)  # fmt: skip
        elif part[0] == "torso":
            _, idx, colour = part
            base, light = shade(colour, depth)
            quad = _cv(
                uv[[idx[0], idx[1], idx[3], idx[2]]], supersample
            )  # r_hip, l_hip, r_sho, l_sho
            quad = cv2.convexHull(quad)
            cv2.fillConvexPoly(canvas, quad, _tuple(base), cv2.LINE_AA, _SHIFT)
            cv2.fillConvexPoly(mask, quad, 255, cv2.LINE_AA, _SHIFT)
            mid = _cv(np.stack([(uv[1] + uv[4]) / 2, (uv[11] + uv[14]) / 2]), supersample)
            w = max(1, round(60.0 * f / depth))
            cv2.line(canvas, tuple(mid[0]), tuple(mid[1]), _tuple(light), w, cv2.LINE_AA, _SHIFT)
        else:
            _, centre, r, colour = part
            base, light = shade(colour, depth)
            c = _cv(centre[None], supersample)[0]
            rr = max(1, round(r * _ONE))
            cv2.circle(canvas, tuple(c), rr, _tuple(base), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(mask, tuple(c), rr, 255, -1, cv2.LINE_AA, _SHIFT)
    return canvas, mask


def _tuple(c: np.ndarray | float) -> tuple[float, ...] | float:
    return tuple(float(v) for v in c) if np.ndim(c) else float(c)
