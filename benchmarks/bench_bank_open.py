"""Opening a VOC-sized segment bank: ``SegmentBank(path)``, with every check it makes.

Writes a bank of ``--segments`` segments (default 7,000, about the size of a bank extracted from
Pascal VOC 2012 with the paper's rules and every class) with :class:`~occluders.bank.BankWriter`,
segments of random 10-60 px sides (the open time depends on the manifest's row count, not on the
pixels, which opening does not read), then times, their runs taken in turn:

* ``SegmentBank(path)``: reads ``bank.json``, the pixel file's header and the manifest through
  one directory descriptor, parses the manifest and validates every field (vectorised);
* the floor, without any check: ``json.load`` of ``bank.json``, ``csv.reader`` over the manifest
  into lists, and ``numpy.load(..., mmap_mode="r")`` of the pixels.

The CPU column is the median process time of one open (what the open costs when the machine is
shared); the wall times include waiting for a CPU.

    python benchmarks/bench_bank_open.py [--segments 7000] [--repeats 30] [--work DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import load_average

from occluders.bank import BankWriter, SegmentBank


def write_bank(path: Path, n: int, seed: int = 0) -> None:
    """Write ``n`` elliptical segments of random 10-60 px sides to a bank at ``path``."""
    rng = np.random.default_rng(seed)
    with BankWriter(path, "bench", {"segments": n, "seed": seed}) as w:
        for k in range(n):
            h, wd = (int(v) for v in rng.integers(10, 61, 2))
            yy, xx = np.mgrid[:h, :wd]
            inside = ((yy + 0.5 - h / 2) / (h / 2)) ** 2 + ((xx + 0.5 - wd / 2) / (wd / 2)) ** 2
            rgba = np.zeros((h, wd, 4), np.uint8)
            rgba[..., :3] = rng.integers(0, 256, 3, dtype=np.uint8)
            rgba[..., 3] = np.where(inside <= 1, 255, 0)
            x0, y0 = (int(v) for v in rng.integers(0, 400, 2))
            w.add(
                segment_id=f"bench/{k // 3:06d}/{k % 3}",
                image_id=f"{k // 3:06d}",
                object_index=k % 3,
                class_name=f"class{k % 19}",
                box=(x0, y0, x0 + 2 * wd, y0 + 2 * h),
                area=int(4 * (inside <= 1).sum()),
                rgba=rgba,
            )
        w.commit({})


def unchecked(path: Path) -> object:
    """Read the bank's files with no validation: the least an open can do."""
    meta = json.loads((path / "bank.json").read_text(encoding="utf-8"))
    with open(path / "manifest.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    pixels = np.load(path / "pixels.npy", mmap_mode="r")
    return meta, rows, pixels


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=7000)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--work", type=Path, default=None, help="folder for the bank (default: temp)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = (args.work or Path(tmp)) / f"bench_bank_{args.segments}"
        if not (path / "bank.json").is_file():
            t0 = time.perf_counter()
            write_bank(path, args.segments)
            print(f"wrote {path} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        bank = SegmentBank(path)
        size = (path / "pixels.npy").stat().st_size / 2**20
        manifest = (path / "manifest.csv").stat().st_size / 2**20
        runs: dict[str, list[float]] = {"SegmentBank(path)": [], "unchecked read": []}
        cpu: dict[str, list[float]] = {name: [] for name in runs}
        fns = {
            "SegmentBank(path)": lambda: SegmentBank(path),
            "unchecked read": lambda: unchecked(path),
        }
        for fn in fns.values():  # warm-up (page cache, imports)
            fn()
        for _ in range(args.repeats):
            for name, fn in fns.items():
                t0, c0 = time.perf_counter(), time.process_time()
                fn()
                runs[name].append(1e3 * (time.perf_counter() - t0))
                cpu[name].append(1e3 * (time.process_time() - c0))
        print(
            f"# bank of {len(bank)} segments, pixels {size:.1f} MiB, manifest {manifest:.2f} MiB; "
            f"{args.repeats} opens each, in turn; load average {load_average()}"
        )
        print(f"{'wall time':<20} {'median ms':>10} {'min ms':>8} {'max ms':>8} {'CPU ms':>8}")
        for name, ms in runs.items():
            print(
                f"{name:<20} {statistics.median(ms):>10.1f} {min(ms):>8.1f} {max(ms):>8.1f} "
                f"{statistics.median(cpu[name]):>8.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
