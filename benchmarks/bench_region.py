"""Throughput of the kinds on a region against the same kinds on its box.

Single-threaded, on 256x256 uint8 RGB crops (benchmarks/harness.py) at degree 0.3. The region
is a person-like ellipse inscribed in the benchmarks' person box (about 78% of its pixels);
each kind is timed on the box alone (``bbox=BOX``), on the region alone (``region=``, shapes
placed over the region's bounding box) and on both (``bbox=BOX, region=``), in the same passes,
taken in turn, with albumentations' CoarseDropout as the reference.

The batched table does the same for ``occluders.torch.occlude_batch`` on a CPU batch of
``--batch`` images (torch on one thread): the box (``boxes``), the region (``region=``, a
``(B, H, W)`` tensor of the ellipse, shapes over its bounding box), both, and a region of two
discs side by side (two runs of pixels on most rows: the count on a region costs more per row
with several runs), each call timed in the same interleaved passes. ``--batched-only`` skips
the per-image table, ``--no-batched`` the batched one; ``--bank`` adds Objects rows.

    python benchmarks/bench_region.py [--images 300] [--repeats 5] [--degree 0.3]
        [--batch 64] [--batched-only | --no-batched] [--bank BANK]
"""

from __future__ import annotations

import argparse
import statistics
import time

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


def two_discs() -> np.ndarray:
    """Two discs side by side in :data:`harness.BOX`, touching: two runs on most rows."""
    x0, y0, x1, y1 = BOX
    yy, xx = np.mgrid[:SIDE, :SIDE]
    r = (x1 - x0) / 4
    cy = (y0 + y1) / 2
    return sum(
        ((xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= r * r).astype(np.uint8)
        for cx in (x0 + r, x1 - r)
    ).astype(bool)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=64, help="batch size of the batched table")
    parser.add_argument("--bank", default=None, help="segment bank: adds Objects rows")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--batched-only", action="store_true", help="skip the per-image table")
    which.add_argument("--no-batched", action="store_true", help="skip the batched table")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if not args.batched_only:
        per_image(args)
    if not args.no_batched:
        batched(args)


def per_image(args: argparse.Namespace) -> None:
    """The per-image table: each kind on the box, on the region and on both."""
    images = make_images(args.images, args.seed)
    region = person_region()
    degree = args.degree

    coarse = A.CoarseDropout(num_holes_range=(1, 8), p=1.0)
    coarse.set_random_seed(args.seed)
    fns = {"A.CoarseDropout(num_holes_range=(1, 8))": lambda im, i: coarse(image=im)["image"]}
    errors: dict[str, np.ndarray] = {}
    kinds: tuple[occ.Occluder, ...] = (occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars())
    if args.bank is not None:
        kinds += (occ.Objects(args.bank),)
    calls = {
        "box": {"bbox": BOX},
        "region": {"region": region},
        "both": {"bbox": BOX, "region": region},
    }
    for kind in kinds:
        for label, kw in calls.items():
            where = "box and region" if label == "both" else f"the {label}"
            name = f"occ.{type(kind).__name__}() on {where}"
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
    print()


def batched(args: argparse.Namespace) -> None:
    """The batched table: occlude_batch on the box, the region, both, and two discs."""
    import torch

    from occluders.torch import occlude_batch

    torch.set_num_threads(1)
    b = args.batch
    hwc = make_images(b, args.seed)
    batch = torch.from_numpy(np.stack(hwc)).permute(0, 3, 1, 2).contiguous()
    boxes = torch.tensor([BOX] * b)
    ellipse = torch.from_numpy(np.stack([person_region()] * b))
    discs = torch.from_numpy(np.stack([two_discs()] * b))
    gen = torch.Generator().manual_seed(args.seed)
    kinds: dict[str, object] = {
        name: name for name in ("circles", "rectangle", "rectangles", "bars", "mixture")
    }
    if args.bank is not None:
        kinds["objects"] = occ.Objects(args.bank)
    calls = {
        "box": {"boxes": boxes},
        "region": {"boxes": None, "region": ellipse},
        "both": {"boxes": boxes, "region": ellipse},
        "two discs": {"boxes": None, "region": discs},
    }
    fns = {}
    errors = {}
    for name, kind in kinds.items():
        for label, kw in calls.items():

            def fn(kind=kind, kw=kw):  # type: ignore[no-untyped-def]
                return occlude_batch(batch, degree=args.degree, kind=kind, generator=gen, **kw)

            fns[(name, label)] = fn
            errors[(name, label)] = float((fn().degrees.double() - args.degree).abs().max())
    for fn in fns.values():  # warm-up
        fn()
    times: dict[tuple[str, str], list[float]] = {key: [] for key in fns}
    before = load_average()
    for _ in range(args.repeats):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
    print(environment())
    print(
        f"# occlude_batch, torch {torch.__version__}, CPU, 1 thread: batches of {b} images "
        f"{SIDE}x{SIDE} uint8 RGB, box {BOX}, region: its inscribed ellipse "
        f"({int(ellipse[0].sum())} px) or two discs ({int(discs[0].sum())} px), degree "
        f"{args.degree}, median of {args.repeats} interleaved passes"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print("| kind | on | ms / batch | ± sd | images/s | time / on the box | max abs(error) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for (name, label), t in times.items():
        median, sd = statistics.median(t), statistics.pstdev(t)
        ratio = median / statistics.median(times[(name, "box")])
        print(
            f"| {name} | {label} | {median * 1e3:.1f} | {sd * 1e3:.1f} | {b / median:,.0f} | "
            f"{ratio:.2f} | {errors[(name, label)]:.4f} |"
        )


if __name__ == "__main__":
    main()
