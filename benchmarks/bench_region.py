"""Throughput of the kinds on a region against the same kinds on its box.

Single-threaded, on 256x256 uint8 RGB crops (benchmarks/harness.py) at degree 0.3. The region
is a person-like ellipse inscribed in the benchmarks' person box (about 78% of its pixels);
each kind is timed on the box alone (``bbox=BOX``), on the region alone (``region=``, shapes
placed over the region's bounding box) and on both (``bbox=BOX, region=``), in the same passes,
taken in turn, with albumentations' CoarseDropout as the reference.

    python benchmarks/bench_region.py [--images 300] [--repeats 5] [--degree 0.3]
"""

from __future__ import annotations

import argparse

import albumentations as A
import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images, time_interleaved

import occluders as occ


def person_region() -> np.ndarray:
    """An ellipse inscribed in :data:`harness.BOX`, as a bool (SIDE, SIDE) array."""
    x0, y0, x1, y1 = BOX
    yy, xx = np.mgrid[:SIDE, :SIDE]
    cx, cy, a, b = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    return ((xx + 0.5 - cx) / a) ** 2 + ((yy + 0.5 - cy) / b) ** 2 <= 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    images = make_images(args.images, args.seed)
    region = person_region()
    degree = args.degree

    coarse = A.CoarseDropout(num_holes_range=(1, 8), p=1.0)
    coarse.set_random_seed(args.seed)
    fns = {"A.CoarseDropout(num_holes_range=(1, 8))": lambda im, i: coarse(image=im)["image"]}
    errors: dict[str, np.ndarray] = {}
    kinds = (occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars())
    calls = {
        "box": {"bbox": BOX},
        "region": {"region": region},
        "both": {"bbox": BOX, "region": region},
    }
    for kind in kinds:
        for label, kw in calls.items():
            name = f"occ.{type(kind).__name__}() on the {label}"
            rng = np.random.default_rng(args.seed)

            def fn(im, i, kind=kind, kw=kw, rng=rng):
                return kind(im, degree=degree, rng=rng, **kw).image

            fns[name] = fn
            errors[name] = np.array(
                [abs(kind(im, degree=degree, rng=i, **kw).degree - degree)
                 for i, im in enumerate(images)]
            )  # fmt: skip
    before = load_average()
    timed = time_interleaved(fns, images, args.repeats)
    ref = next(iter(timed.values()))[0]
    print(environment())
    print(
        f"# {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, region: its inscribed "
        f"ellipse ({int(region.sum())} px), degree {degree}, median of {args.repeats} passes "
        f"taken in turn, 1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print("| transform | images/s | ± sd | × CoarseDropout | time / on the box | max abs(error) |")
    print("|---|---:|---:|---:|---:|---:|")
    box_rate = 0.0
    for name, (rate, sd) in timed.items():
        if name.endswith("on the box"):
            box_rate = rate
        slower = f"{box_rate / rate:.2f}" if name in errors else "–"
        err = f"{errors[name].max():.4f}" if name in errors else "–"
        print(f"| {name} | {rate:,.0f} | {sd:,.0f} | {rate / ref:.2f} | {slower} | {err} |")


if __name__ == "__main__":
    main()
