"""Throughput and degree precision of the geometric kinds against albumentations' dropouts.

Single-threaded (OpenCV, BLAS and OpenMP pinned to one thread), on 256x256 uint8 RGB crops
with a person box covering 80% of each side, at degree 0.3. Each kind and each peer is timed
over the same images, in the same process, as the median of several passes; the passes of
all transforms are taken in turn (benchmarks/harness.py).

    python benchmarks/bench_kinds.py [--images 500] [--repeats 7] [--degree 0.3]
        [--tolerance 0.002] [--against CHECKOUT]

``--tolerance`` is the controller's stopping tolerance for our kinds (the library's default is
0.002; the contract only asks for 0.005), to show what exactness costs. ``--against`` also
times the kinds of another checkout of the library (a directory holding ``occluders/``, e.g. a
``git worktree`` of an older commit), loaded beside this one and timed in the same passes, so
that two versions are compared under the same load.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from types import ModuleType

import albumentations as A
import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images, time_interleaved

import occluders as occ


def load_checkout(path: str) -> ModuleType:
    """Import the package ``occluders`` of the checkout at ``path`` as ``occluders_other``."""
    package = os.path.join(os.path.abspath(path), "occluders")
    spec = importlib.util.spec_from_file_location(
        "occluders_other", os.path.join(package, "__init__.py"),
        submodule_search_locations=[package],
    )  # fmt: skip
    if spec is None or spec.loader is None:
        raise SystemExit(f"--against: no occluders package in {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["occluders_other"] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tolerance", type=float, default=occ.DEFAULT_TOLERANCE)
    parser.add_argument("--against", metavar="CHECKOUT", help="also time this checkout's kinds")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    images = make_images(args.images, args.seed)
    degree = args.degree

    fns = {}
    errors = {}

    def peer(name, transform):
        transform.set_random_seed(args.seed)
        fns[name] = lambda im, i: transform(image=im)["image"]

    def ours(name, occluder):
        rng = np.random.default_rng(args.seed)
        fns[name] = lambda im, i: occluder(im, BOX, degree=degree, rng=rng).image
        errors[name] = np.array(
            [
                abs(occluder(im, BOX, degree=degree, rng=i).degree - degree)
                for i, im in enumerate(images)
            ]
        )

    fns["copy (floor)"] = lambda im, i: im.copy()
    peer("A.CoarseDropout(num_holes_range=(1, 8))", A.CoarseDropout(num_holes_range=(1, 8), p=1.0))
    peer("A.Erasing()", A.Erasing(p=1.0))
    tol = args.tolerance
    arg = "" if tol == occ.DEFAULT_TOLERANCE else f"tolerance={tol:g}"
    kinds = [cls(tolerance=tol) for cls in (occ.Circles, occ.Rectangle, occ.Rectangles, occ.Bars)]
    for kind in kinds:
        ours(f"occ.{type(kind).__name__}({arg})", kind)
    ours(f"occ.Mixture(all four{', ' + arg if arg else ''})", occ.Mixture(kinds))
    if args.against:
        other = load_checkout(args.against)
        for cls in (other.Circles, other.Rectangle, other.Rectangles, other.Bars):
            ours(f"{args.against}: occ.{cls.__name__}({arg})", cls(tolerance=tol))
    before = load_average()
    timed = time_interleaved(fns, images, args.repeats)
    rows = [(name, *timed[name], errors.get(name)) for name in fns]

    coarse = rows[1][1]
    print(environment())
    print(
        f"# {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, degree {degree}, "
        f"tolerance {tol:g}, median of {args.repeats} passes taken in turn, 1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print(
        "| transform | images/s | ± sd | × CoarseDropout | max abs(degree error) | share ≤ 0.005 |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, rate, sd, errors in rows:
        if errors is None:
            err, share = "–", "–"
        else:
            err, share = f"{errors.max():.4f}", f"{np.mean(errors <= 0.005):.1%}"
        print(f"| {name} | {rate:,.0f} | {sd:,.0f} | {rate / coarse:.2f} | {err} | {share} |")


if __name__ == "__main__":
    main()
