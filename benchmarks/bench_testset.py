"""Writing an occluded test set to disk: the library's writer against the plain serial one.

The peer is the straightforward writer, measured in the same run on the same cases: every
image and mask saved one after the other with ``occluders.atomic.write_image`` (Pillow's
default PNG compression), where ``write_test_set`` encodes on a thread pool at zlib level 1.
Both write the same layout (clean images, occluded images, masks, manifest),
from the same seeded cases; the passes are taken in turn.

    python benchmarks/bench_testset.py [--samples 4] [--size 640x480] [--repeats 3]
        [--workers N]

Images are smooth random colour images (16x16 noise upsampled, like photographs in how they
compress), with a person box over 80 % of each side; kinds: the geometric ones; degrees:
0, 0.1, ..., 0.7 (the defaults).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import environment, load_average

from occluders import robustness as rb
from occluders.atomic import write_image


def serial_writer(root: Path, samples: list[rb.Sample]) -> int:
    """The plain writer: every file saved in turn at Pillow's default compression."""
    for sub in ("clean", "images", "masks"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(samples):
        write_image(root / "clean" / f"{i:06d}.png", s.image)
    rows = []
    for case, res in rb.occluded_test_set(samples):
        if case.requested:
            write_image(root / "images" / f"{case.index:06d}.png", res.image)
            write_image(root / "masks" / f"{case.index:06d}.png", res.mask.view(np.uint8) * 255)
        rows.append(case)
    rb.table.write_csv(root / "manifest.csv", ("case",), ((c.index,) for c in rows))
    return len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=4)
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT of the images")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    rng = np.random.default_rng(args.seed)
    box = (w // 10, h // 10, w - w // 10, h - h // 10)
    noise = [rng.integers(0, 256, (16, 16, 3), dtype=np.uint8) for _ in range(args.samples)]
    images = [cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC) for n in noise]
    samples = [rb.Sample(im, box) for im in images]
    n_cases = args.samples * len(rb.GEOMETRIC_KINDS) * len(rb.DEFAULT_DEGREES)
    writers = {
        "serial, Pillow default compression": lambda root: serial_writer(root, samples),
        "write_test_set": lambda root: len(
            rb.write_test_set(root, samples, progress=False, workers=args.workers)
        ),
    }
    times: dict[str, list[float]] = {name: [] for name in writers}
    sizes: dict[str, int] = {}
    print(environment())
    print(f"# {os.cpu_count()} CPUs, load average {load_average()} at the start")
    print(f"# {args.samples} samples of {w}x{h}, {n_cases} cases per pass, {args.repeats} passes")
    for _ in range(args.repeats):
        for name, write in writers.items():
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                assert write(Path(d)) == n_cases
                times[name].append(time.perf_counter() - t0)
                sizes[name] = sum(p.stat().st_size for p in Path(d).rglob("*") if p.is_file())
    base = statistics.median(times["serial, Pillow default compression"])
    print(f"{'writer':<38}{'ms/case':>9}{'std':>7}{'speed-up':>10}{'MB':>8}")
    for name, t in times.items():
        per = [1000 * v / n_cases for v in t]
        print(
            f"{name:<38}{statistics.median(per):>9.1f}{statistics.pstdev(per):>7.1f}"
            f"{base / statistics.median(t):>9.2f}x{sizes[name] / 1e6:>8.1f}"
        )
    print(f"# load average {load_average()} at the end")


if __name__ == "__main__":
    main()
