"""Cost per frame of a clip against one image of the same kind.

Single-threaded, on 256x256 uint8 RGB frames (benchmarks/harness.py) with the person box at
80% of each side, degree 0.3. Each kind occludes every image alone (``kind(image, BOX)``) and,
in the same passes taken in turn, clips of ``--frames`` of those images (``ClipOccluder(kind,
"drift")``, the box drifting ``STEP`` pixels per frame). The floor: a clip's frame costs at
most 1.2 times one image (the last column). ``--bank`` adds ``Objects`` of that segment bank.

``--batched`` times ``occluders.torch.occlude_batch`` instead (torch on the CPU, one thread):
``--clips`` clips of ``--frames`` frames as one ``(B, T, C, H, W)`` batch (each clip occluded
as one, ``ClipOccluder(kind, "drift")``) against the same frames as a ``(B * T, C, H, W)``
batch of images with the same boxes, in the same passes, taken in turn.

    python benchmarks/bench_video.py [--images 320] [--frames 16] [--repeats 5] [--bank DIR]
        [--batched [--clips 8]]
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


def print_table(
    columns: tuple[str, str],
    names: list[str],
    rates: dict[str, list[float]],
    errors: dict[str, np.ndarray],
) -> None:
    """Print the markdown table of each kind's median rates as images and as clip frames."""
    print(f"| kind | {columns[0]} | {columns[1]} | time per frame / per image | "
          "frames within 0.005 | max abs(error) |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    for name in names:
        alone = statistics.median(rates[f"{name} image"])
        framed = statistics.median(rates[f"{name} clip"])
        e = errors[name]
        print(
            f"| {name} | {alone:,.0f} | {framed:,.0f} | {alone / framed:.2f} | "
            f"{(e <= 0.005).mean():.1%} | {e.max():.4f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=320)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", help="a segment bank: also time Objects")
    parser.add_argument("--batched", action="store_true", help="time occlude_batch on clips")
    parser.add_argument("--clips", type=int, default=8, help="clips per batch (--batched)")
    args = parser.parse_args()
    if args.batched:
        batched(args)
        return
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
    print_table(("images/s alone", "frames/s in clips"), list(singles), rates, errors)


def batched(args: argparse.Namespace) -> None:
    """The ``--batched`` table: a clip batch's frame against an image batch's image."""
    import warnings

    import torch

    from occluders.torch import occlude_batch

    torch.set_num_threads(1)
    b, frames = args.clips, args.frames
    images = make_images(b * frames, args.seed)
    flat = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous()
    clips = flat.view(b, frames, *flat.shape[1:])
    boxes = torch.from_numpy(np.stack([clip_boxes(frames)] * b)).double()
    kinds: list[occ.Occluder] = [occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars()]
    if args.bank:
        kinds.append(occ.Objects(args.bank))
    degree = args.degree
    calls, errors = {}, {}
    for kind in kinds:
        name = type(kind).__name__
        clipper = occ.ClipOccluder(kind, "drift", speed=(1, 4), on_jump="ignore")
        g = torch.Generator().manual_seed(args.seed)

        def one(kind=kind, g=g):
            return occlude_batch(flat, boxes.view(-1, 4), degree=degree, kind=kind, generator=g)

        def clip(clipper=clipper, g=g):
            return occlude_batch(clips, boxes, degree=degree, kind=clipper, generator=g)

        calls[name] = (one, clip)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            errors[name] = (clip().degrees - degree).abs().flatten().numpy()
    rates: dict[str, list[float]] = {}
    n = b * frames
    for one, clip in calls.values():  # warm-up
        one(), clip()
    before = load_average()
    for _ in range(args.repeats):
        for name, (one, clip) in calls.items():
            for label, fn in (("image", one), ("clip", clip)):
                t0 = time.perf_counter()
                fn()
                rates.setdefault(f"{name} {label}", []).append(n / (time.perf_counter() - t0))
    print(environment())
    print(
        f"# occlude_batch, CPU, 1 thread: {b} clips of {frames} frames {SIDE}x{SIDE} uint8 as "
        f"(B, T, C, H, W) against the same {n} frames as (B * T, C, H, W), box {BOX} moving "
        f"{STEP} px per frame, motion 'drift' at 1-4 px per frame, degree {degree}, median of "
        f"{args.repeats} passes taken in turn"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    print_table(("images/s as images", "frames/s as clips"), list(calls), rates, errors)


if __name__ == "__main__":
    main()
