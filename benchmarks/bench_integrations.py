"""Throughput of the integrations: Occlude inside A.Compose against albumentations' dropouts.

Single-threaded (OpenCV, BLAS and OpenMP pinned to one thread), on 256x256 uint8 RGB images with
a person box covering 80% of each side and 17 keypoints with a visibility label. Every transform
runs at p=1 inside the same pose pipeline (``A.Compose`` with ``bbox_params`` and
``keypoint_params``), in the same process, over the same images: the median images/second of
several passes. The bare occluder and ``Occlude`` called standalone show what the plug-in and
albumentations' Compose add; ``OccludedDataset`` shows the torch wrapper's cost per item.

    python benchmarks/bench_integrations.py [--images 500] [--repeats 7] [--degree 0.3]
"""

from __future__ import annotations

import argparse

import albumentations as A
import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images, time_interleaved

import occluders as occ
from occluders.albumentations import Occlude

KEYPOINTS = np.random.default_rng(0).uniform(30, 226, (17, 2))


def pose_pipeline(transform, seed: int) -> A.Compose:
    """The pipeline every albumentations transform is timed in."""
    return A.Compose(
        [transform],
        bbox_params=A.BboxParams(format="pascal_voc", label_fields=["labels"]),
        keypoint_params=A.KeypointParams(
            format="xy", label_fields=["visibility"], remove_invisible=False
        ),
        seed=seed,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    images = make_images(args.images, args.seed)
    visibility = np.full(len(KEYPOINTS), 2.0)
    fns = {}

    def in_compose(name, transform):
        pipeline = pose_pipeline(transform, args.seed)

        def fn(im, i):
            return pipeline(
                image=im, bboxes=[BOX], labels=[1], keypoints=KEYPOINTS, visibility=visibility
            )["image"]

        fns[name] = fn

    in_compose("A.Compose([A.NoOp()]) (floor)", A.NoOp(p=1.0))
    in_compose(
        "A.Compose([A.CoarseDropout(num_holes_range=(1, 8))])",
        A.CoarseDropout(num_holes_range=(1, 8), p=1.0),
    )
    in_compose(
        "A.Compose([A.ConstrainedCoarseDropout(bbox_labels=[1])])",
        A.ConstrainedCoarseDropout(num_holes_range=(1, 8), bbox_labels=[1], p=1.0),
    )
    for kind in ("circles", "rectangle", "bars", "mixture"):
        in_compose(
            f'A.Compose([Occlude("{kind}", degree={args.degree})])',
            Occlude(kind=kind, degree=args.degree, p=1.0),
        )

    standalone = Occlude(kind="circles", degree=args.degree, p=1.0, bbox_key="person_box")
    standalone.set_random_seed(args.seed)
    fns[f'Occlude("circles", degree={args.degree}) standalone'] = lambda im, i: standalone(
        image=im, person_box=BOX
    )["image"]
    rng = np.random.default_rng(args.seed)
    circles = occ.Circles()
    fns[f"occ.Circles() bare, degree={args.degree}"] = lambda im, i: (
        circles(im, BOX, degree=args.degree, rng=rng).image
    )
    try:
        from occluders.torch import OccludedDataset
    except ImportError:
        OccludedDataset = None
    if OccludedDataset is not None:
        items = [{"image": im, "bbox": BOX, "keypoints": KEYPOINTS} for im in images]
        ds = OccludedDataset(
            items, occ.RandomOcclusion(circles, degree=args.degree, p=1.0), seed=args.seed
        )
        fns[f"OccludedDataset(circles, degree={args.degree})[i]"] = lambda im, i: ds[i]["image"]

    before = load_average()
    timed = time_interleaved(fns, images, args.repeats)
    rows = [(name, *timed[name]) for name in fns]
    coarse = rows[1][1]
    print(environment())
    print(
        f"# {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, {len(KEYPOINTS)} keypoints, "
        f"degree {args.degree}, median of {args.repeats} passes taken in turn, 1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print("| transform | images/s | ± sd | µs/image | × CoarseDropout |")
    print("|---|---:|---:|---:|---:|")
    for name, rate, sd in rows:
        print(f"| {name} | {rate:,.0f} | {sd:,.0f} | {1e6 / rate:,.0f} | {rate / coarse:.2f} |")


if __name__ == "__main__":
    main()
