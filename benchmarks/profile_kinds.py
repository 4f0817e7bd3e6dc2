"""Where the time of one call of each geometric kind goes, stage by stage, on one thread.

The stages of :meth:`occluders.Occluder.__call__` are run one after the other, as the call runs
them, each timed with :func:`time.perf_counter`: validation (image, box, degree, rng), the
layout (the kind's random draws and its shapes), the controller (:func:`~occluders.core.
control.solve`: its rasterisations of the box, how many per call, and the rest of the
search), compositing the fill, and building the result. Same images, box and degree as
``bench_kinds.py``; times are medians over the calls, in microseconds. The controller's
rasterisations are timed inside :func:`~occluders.core.control.solve`; the shapes' extent,
which it computes after its search, is timed again on its own, after each call, and is part
of the solve column.

    python benchmarks/profile_kinds.py [--images 500] [--degree 0.3]
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import albumentations as A
import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, environment, make_images

import occluders as occ
from occluders.core import control
from occluders.core.fill import composite
from occluders.core.occluder import prepare_call, shape_indices
from occluders.core.occlusion import Occlusion, box_area


def _rasterisations() -> list[float]:
    """Time every rasterisation of the controller; returns the list of seconds it appends to."""
    spent: list[float] = []
    for name in ("render", "render_fine"):
        original = getattr(control._Canvas, name)

        @functools.wraps(original)
        def timed(self, *args, _original=original):
            t0 = time.perf_counter()
            out = _original(self, *args)
            spent.append(time.perf_counter() - t0)
            return out

        setattr(control._Canvas, name, timed)
    return spent


def profile(
    kind: occ.Occluder, images: list[np.ndarray], degree: float, seed: int, spent: list[float]
) -> dict:
    """Per-stage median times (microseconds) and rasterisations per call of ``kind``.

    ``spent`` is the list :func:`_rasterisations` appends each rasterisation's time to.
    """
    stages: dict[str, list[float]] = {
        k: []
        for k in (
            "validate", "layout", "solve", "raster", "extent", "composite", "result", "total",
        )
    }  # fmt: skip
    evaluations = []
    rng = np.random.default_rng(seed)
    for image in images:
        t0 = time.perf_counter()
        im, box, deg, gen = prepare_call(image, BOX, degree, rng)
        t1 = time.perf_counter()
        layout = kind.layout(gen, box)
        t2 = time.perf_counter()
        del spent[:]
        mask = np.zeros(im.shape[:2], np.uint8)
        solution = control.solve(layout, box, deg, kind.tolerance, mask)
        t3 = time.perf_counter()
        extent = solution.extent
        shapes = (
            None
            if extent is None
            else functools.partial(shape_indices, layout, solution, extent, mask)
        )
        out = composite(im, mask, extent, kind._fill, gen, box=box, shapes=shapes)
        t4 = time.perf_counter()
        Occlusion(out, mask.view(np.bool_), solution.covered / box_area(box), box, deg, kind.name)
        t5 = time.perf_counter()
        for key, dt in zip(
            ("validate", "layout", "solve", "composite", "result", "total"),
            (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0),
            strict=True,
        ):
            stages[key].append(dt * 1e6)
        stages["raster"].append(sum(spent) * 1e6)
        evaluations.append(len(spent))
        # The extent of the shapes, which solve() computes after its search, timed on its own.
        t6 = time.perf_counter()
        control._extent(layout, solution.scale, solution.fine_scale, mask.shape)
        stages["extent"].append((time.perf_counter() - t6) * 1e6)
    med = {k: statistics.median(v) if v else 0.0 for k, v in stages.items()}
    med["evals_mean"] = float(np.mean(evaluations))
    med["evals_max"] = float(np.max(evaluations))
    med["per_raster"] = med["raster"] / max(med["evals_mean"], 1e-9)
    return med


def peer_time(images: list[np.ndarray], seed: int) -> float:
    """Median microseconds of one ``A.CoarseDropout(num_holes_range=(1, 8))`` call."""
    transform = A.CoarseDropout(num_holes_range=(1, 8), p=1.0)
    transform.set_random_seed(seed)
    times = []
    for image in images:
        t0 = time.perf_counter()
        transform(image=image)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=500)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    images = make_images(args.images, args.seed)
    kinds = [occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars()]
    spent = _rasterisations()
    for kind in kinds:  # warm-up
        for image in images[:20]:
            kind(image, BOX, degree=args.degree, rng=0)
    peer_time(images[:20], args.seed)
    print(environment())
    print(f"# {len(images)} images, box {BOX}, degree {args.degree}, 1 thread; median µs per call")
    print(f"# A.CoarseDropout(num_holes_range=(1, 8)): {peer_time(images, args.seed):.1f} µs")
    print()
    print(
        "| kind | total | validate | layout | solve | of which rasterising "
        "| rasterisations (mean, max) | µs each | extent | composite | result |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for kind in kinds:
        m = profile(kind, images, args.degree, args.seed, spent)
        print(
            f"| {kind.name} | {m['total']:.1f} | {m['validate']:.1f} | {m['layout']:.1f} "
            f"| {m['solve']:.1f} | {m['raster']:.1f} | {m['evals_mean']:.2f}, "
            f"{m['evals_max']:.0f} | {m['per_raster']:.1f} "
            f"| {m['extent']:.1f} | {m['composite']:.1f} "
            f"| {m['result']:.1f} |"
        )


if __name__ == "__main__":
    main()
