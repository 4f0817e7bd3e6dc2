"""What each fill costs: images/s of occ.Circles per fill, per image and in batches.

Single-threaded, on the 256x256 uint8 RGB crops of benchmarks/harness.py (person box 80% of each
side), degree 0.3. Per image: ``occ.Circles(fill=...)`` for every fill, beside
``A.CoarseDropout`` with its own fills (0, "random", "random_uniform") in the same run, passes
taken in turn. Batched (with torch installed): ``occlude_batch`` of (B, 3, 256, 256) uint8 CPU
batches, one kind per fill, torch pinned to one thread.

    python benchmarks/bench_fills.py [--images 300] [--repeats 5] [--batch 32] [--batches 6]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time

import albumentations as A
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images, time_interleaved

import occluders as occ
from occluders.core.fill import FILL_NAMES, Normalized

FILLS: list[object] = [*FILL_NAMES, Normalized(0.0)]


def label(fill: object) -> str:
    return repr(fill) if not isinstance(fill, str) else f'"{fill}"'


def per_image(images: list[np.ndarray], repeats: int, degree: float, seed: int) -> None:
    fns = {}
    for name, fill in (("0", 0), ('"random"', "random"), ('"random_uniform"', "random_uniform")):
        t = A.CoarseDropout(num_holes_range=(1, 8), fill=fill, p=1.0)
        t.set_random_seed(seed)
        fns[f"A.CoarseDropout(fill={name})"] = lambda im, i, t=t: t(image=im)["image"]
    for fill in FILLS:
        kind, rng = occ.Circles(fill=fill), np.random.default_rng(seed)
        fns[f"occ.Circles(fill={label(fill)})"] = lambda im, i, k=kind, r=rng: (
            k(im, BOX, degree=degree, rng=r).image
        )
    before = load_average()
    timed = time_interleaved(fns, images, repeats)
    base = timed["A.CoarseDropout(fill=0)"][0]
    black = timed['occ.Circles(fill="black")'][0]
    print(f"## per image: {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, degree {degree}, "
          f"median of {repeats} passes taken in turn, 1 thread")  # fmt: skip
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print("| transform | images/s | ± sd | × CoarseDropout(fill=0) | × black |")
    print("|---|---:|---:|---:|---:|")
    for name, (rate, sd) in timed.items():
        ratio = f"{rate / black:.2f}" if name.startswith("occ.") else "–"
        print(f"| {name} | {rate:,.0f} | {sd:,.0f} | {rate / base:.2f} | {ratio} |")
    print()


def batched(images: list[np.ndarray], batch: int, batches: int, degree: float) -> None:
    import torch

    from occluders.torch import occlude_batch

    torch.set_num_threads(1)
    x = torch.from_numpy(np.stack(images[:batch])).permute(0, 3, 1, 2).contiguous()
    boxes = torch.tensor([BOX] * batch)
    rows = []
    for fill in FILLS:
        kind = occ.Circles(fill=fill)
        g = torch.Generator().manual_seed(0)
        occlude_batch(x, boxes, degree=degree, kind=kind, generator=g)  # warm-up
        rates = []
        for _ in range(batches):
            t0 = time.perf_counter()
            occlude_batch(x, boxes, degree=degree, kind=kind, generator=g)
            rates.append(batch / (time.perf_counter() - t0))
        rows.append((label(fill), statistics.median(rates), statistics.pstdev(rates)))
    black = rows[0][1]
    print(f"## occlude_batch: ({batch}, 3, {SIDE}, {SIDE}) uint8 on the CPU, degree {degree}, "
          f"median of {batches} batches, torch {torch.__version__}, 1 thread")  # fmt: skip
    print()
    print("| occ.Circles fill | images/s | ± sd | × black |")
    print("|---|---:|---:|---:|")
    for name, rate, sd in rows:
        print(f"| {name} | {rate:,.0f} | {sd:,.0f} | {rate / black:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--batches", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    images = make_images(max(args.images, args.batch), args.seed)
    print(environment())
    print()
    per_image(images[: args.images], args.repeats, args.degree, args.seed)
    if importlib.util.find_spec("torch") is not None:
        batched(images, args.batch, args.batches, args.degree)


if __name__ == "__main__":
    main()
