"""Cost per frame of a clip against one image of the same kind.

Single-threaded, on 256x256 uint8 RGB frames (benchmarks/harness.py) with the person box at
80% of each side, degree 0.3. Each kind occludes every image alone (``kind(image, BOX)``) and,
in the same passes taken in turn, clips of ``--frames`` of those images (``ClipOccluder(kind,
"drift")``, the box drifting ``STEP`` pixels per frame). The floor: a clip's frame costs at
most 1.2 times one image (the last column). ``--bank`` adds ``Objects`` of that segment bank.

    python benchmarks/bench_video.py [--images 320] [--frames 16] [--repeats 5] [--bank DIR]
"""

from __future__ import annotations

import argparse
import statistics
import time

import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images

import occluders as occ

STEP = 1
"""How far the clips' person box moves per frame, in pixels (left and right, in turn)."""


def clip_boxes(frames: int) -> np.ndarray:
    """The benchmark box, moving ``STEP`` pixels per frame to the right, then back."""
    x = np.minimum(np.arange(frames), frames - np.arange(frames)) * STEP
    x0, y0, x1, y1 = BOX
    return np.array([(x0 + v - 8, y0, x1 + v - 8, y1) for v in x.tolist()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=320)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", help="a segment bank: also time Objects")
    args = parser.parse_args()
    images = make_images(args.images, args.seed)
    frames = args.frames
    clips = [np.stack(images[i : i + frames]) for i in range(0, len(images) - frames + 1, frames)]
    boxes = clip_boxes(frames)
    kinds: list[occ.Occluder] = [occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars()]
    if args.bank:
        kinds.append(occ.Objects(args.bank))
    degree = args.degree
    singles, per_clip, errors = {}, {}, {}
    for kind in kinds:
        name = type(kind).__name__
        rng = np.random.default_rng(args.seed)
        clipper = occ.ClipOccluder(kind, "drift", speed=(1, 4), on_jump="ignore")

        def one(kind=kind, rng=rng):
            for im in images[: len(clips) * frames]:
                kind(im, BOX, degree=degree, rng=rng)

        def clip(clipper=clipper, rng=rng):
            for c in clips:
                clipper(c, boxes, degree=degree, rng=rng)

        singles[name], per_clip[name] = one, clip
        errors[name] = np.concatenate(
            [np.abs(clipper(c, boxes, degree=degree, rng=i).degrees - degree)
             for i, c in enumerate(clips)]
        )  # fmt: skip
    n = len(clips) * frames
    rates: dict[str, list[float]] = {}
    for name in singles:  # warm-up
        singles[name]()
        per_clip[name]()
    before = load_average()
    for _ in range(args.repeats):
        for name in singles:
            for label, fn in (("image", singles[name]), ("clip", per_clip[name])):
                t0 = time.perf_counter()
                fn()
                rates.setdefault(f"{name} {label}", []).append(n / (time.perf_counter() - t0))
    print(environment())
    print(
        f"# {n} frames {SIDE}x{SIDE} uint8 ({len(clips)} clips of {frames}), box {BOX} moving "
        f"{STEP} px per frame in the clips, motion 'drift' at 1-4 px per frame, degree "
        f"{degree}, median of {args.repeats} passes taken in turn, 1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print("| kind | images/s alone | frames/s in clips | time per frame / per image | "
          "frames within 0.005 | max abs(error) |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    for name in singles:
        alone = statistics.median(rates[f"{name} image"])
        framed = statistics.median(rates[f"{name} clip"])
        e = errors[name]
        print(
            f"| {name} | {alone:,.0f} | {framed:,.0f} | {alone / framed:.2f} | "
            f"{(e <= 0.005).mean():.1%} | {e.max():.4f} |"
        )


if __name__ == "__main__":
    main()
