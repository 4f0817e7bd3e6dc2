"""Throughput of the kinds aimed at joints against the same kinds on the box.

Single-threaded, on 256x256 uint8 RGB crops (benchmarks/harness.py) at degree 0.3. The person
is a standing COCO-17 skeleton filling the benchmarks' person box (80% of each side); each
kind is timed on the box (``bbox=BOX``) and aimed at the legs (``aim=Aim("legs", jitter=0.05),
keypoints=``), in the same passes, taken in turn. ``--bank`` adds ``Objects`` of that segment
bank. The floor: an aimed call costs at most 1.5 times the box call (the last column); the
script exits with status 1 if a kind is slower than that.

``--batched`` times ``occluders.torch.occlude_batch`` instead: batches of ``--batch`` (64)
such crops on the CPU with one torch thread, each kind on the boxes and aimed at the legs
(``aim=``, ``keypoints=`` of shape (B, 17, 3)), the two taken in turn in the same passes,
with the same floor.

    python benchmarks/bench_aim.py [--images 300] [--repeats 5] [--degree 0.3] [--bank DIR]
    python benchmarks/bench_aim.py --batched [--batch 64] [--repeats 9] [--bank DIR]
"""

from __future__ import annotations

import argparse
import sys

import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, make_images, time_interleaved

import occluders as occ

FLOOR = 1.5
"""Most an aimed call may cost, in units of the same kind's call on the box."""

# A standing person facing the camera, in relative box coordinates (COCO-17 order).
PERSON = np.array([
    (0.50, 0.08), (0.53, 0.06), (0.47, 0.06), (0.56, 0.08), (0.44, 0.08),
    (0.65, 0.20), (0.35, 0.20), (0.75, 0.35), (0.25, 0.35), (0.85, 0.48),
    (0.15, 0.48), (0.60, 0.55), (0.40, 0.55), (0.62, 0.75), (0.38, 0.75),
    (0.63, 0.95), (0.37, 0.95),
])  # fmt: skip


def keypoints() -> np.ndarray:
    """The person's (17, 3) keypoints in :data:`harness.BOX`, all visible."""
    x0, y0, x1, y1 = BOX
    xy = PERSON * (x1 - x0, y1 - y0) + (x0, y0)
    return np.concatenate([xy, np.full((17, 1), 2.0)], axis=1)


def _report(
    timed: dict[str, tuple[float, float]], errors: dict[str, np.ndarray], unit: str
) -> None:
    """Print the table (the aimed rows after their box rows); exit 1 past the floor."""
    print(f"| transform | {unit}/s | ± sd | max abs(error) | time / on the box |")
    print("|---|---:|---:|---:|---:|")
    box_rate, slow = 0.0, []
    for name, (rate, sd) in timed.items():
        if name.endswith("on the box"):
            box_rate, ratio = rate, "–"
        else:
            ratio = f"{box_rate / rate:.2f}"
            if box_rate / rate > FLOOR:
                slow.append(name)
        print(f"| {name} | {rate:,.1f} | {sd:,.1f} | {errors[name].max():.4f} | {ratio} |")
    if slow:
        print(f"\nslower than {FLOOR}x the box call: {', '.join(slow)}")
        sys.exit(1)


def batched(args: argparse.Namespace) -> None:
    """Time ``occlude_batch`` on the boxes and aimed at the legs, batches of ``args.batch``."""
    import statistics
    import time

    import torch

    from occluders.torch import occlude_batch

    torch.set_num_threads(1)
    b = args.batch
    images = make_images(b, args.seed)
    batch = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous()
    boxes = torch.tensor([BOX] * b)
    kp = torch.from_numpy(np.stack([keypoints()] * b))
    aim = occ.Aim("legs", jitter=0.05)
    kinds: list[object] = ["circles", "rectangle", "rectangles", "bars", "mixture"]
    if args.bank:
        kinds.append(occ.Objects(args.bank))
    calls = {"on the box": {}, "aimed at the legs": {"aim": aim, "keypoints": kp}}
    fns, errors = {}, {}
    for kind in kinds:
        label = kind if isinstance(kind, str) else type(kind).__name__
        for what, kw in calls.items():
            name = f"occlude_batch kind={label}, B={b} {what}"
            gen = torch.Generator().manual_seed(args.seed)

            def fn(kind=kind, kw=kw, gen=gen):
                return occlude_batch(batch, boxes, degree=args.degree, kind=kind, generator=gen,
                                     **kw)  # fmt: skip

            fns[name] = fn
            errors[name] = (fn().degrees.double() - args.degree).abs().numpy()
    times: dict[str, list[float]] = {name: [] for name in fns}
    before = load_average()
    for _ in range(args.repeats):  # pass k of every row before pass k + 1 of any
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    print(environment())
    print(
        f"# batches of {b} images {SIDE}x{SIDE} uint8 on the CPU, box {BOX}, degree "
        f"{args.degree}, aimed: {aim!r}, median of {args.repeats} passes taken in turn, "
        f"1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    timed = {}
    for name, t in times.items():
        rates = [1.0 / x for x in t]
        timed[name] = (1.0 / statistics.median(t), statistics.pstdev(rates))
    _report(timed, errors, "batches")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=None, help="passes (default 5; 9 batched)")
    parser.add_argument("--degree", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", help="a segment bank: also time Objects")
    parser.add_argument("--batched", action="store_true", help="time occlude_batch instead")
    parser.add_argument("--batch", type=int, default=64, help="the batch size with --batched")
    args = parser.parse_args()
    if args.batched:
        args.repeats = args.repeats or 9
        batched(args)
        return
    args.repeats = args.repeats or 5
    images = make_images(args.images, args.seed)
    kp = keypoints()
    aim = occ.Aim("legs", jitter=0.05)
    degree = args.degree

    kinds: list[occ.Occluding] = [occ.Circles(), occ.Rectangle(), occ.Rectangles(), occ.Bars()]
    if args.bank:
        kinds.append(occ.Objects(args.bank))
    kinds.append(occ.Mixture(list(kinds)))
    calls = {"on the box": {}, "aimed at the legs": {"aim": aim, "keypoints": kp}}
    fns, errors = {}, {}
    for kind in kinds:
        for label, kw in calls.items():
            name = f"occ.{type(kind).__name__}() {label}"
            rng = np.random.default_rng(args.seed)

            def fn(im, i, kind=kind, kw=kw, rng=rng):
                return kind(im, BOX, degree=degree, rng=rng, **kw).image

            fns[name] = fn
            errors[name] = np.array(
                [abs(kind(im, BOX, degree=degree, rng=i, **kw).degree - degree)
                 for i, im in enumerate(images)]
            )  # fmt: skip
    before = load_average()
    timed = time_interleaved(fns, images, args.repeats)
    print(environment())
    print(
        f"# {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, degree {degree}, aimed: "
        f"{aim!r}, median of {args.repeats} passes taken in turn, 1 thread"
    )
    print(f"# load average before: {before}; after: {load_average()}")
    print()
    _report(timed, errors, "images")


if __name__ == "__main__":
    main()
