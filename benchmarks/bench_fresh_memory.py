"""What a fresh CPU batch costs: filling a new tensor, a numpy-allocated one, or a reused one.

``occlude_batch`` returns a new batch on every call. This times the part of that cost that is
not occlusion at all: copying a batch into memory allocated by ``torch.empty``, into memory
allocated through :func:`occluders.torch.batch_memory.empty` (numpy, which asks Linux for
transparent huge pages for arrays of 4 MiB and more), and into one tensor reused every call.

    python benchmarks/bench_fresh_memory.py [--repeats 15]

Minor page faults per call come from ``getrusage``; a 2 MiB huge page counts as one fault.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import harness  # noqa: F401 (first: pins threads)
import torch
from harness import environment, load_average

from occluders.torch.batch_memory import empty_like


def _faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median milliseconds per call and minor page faults per call."""
    fn()
    times, f0 = [], _faults()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times), (_faults() - f0) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    torch.set_num_threads(1)
    thp = Path("/sys/kernel/mm/transparent_hugepage/enabled")
    print(environment())
    print(
        f"# torch {torch.__version__}, 1 thread, load average {load_average()}, transparent "
        f"huge pages: {thp.read_text().strip() if thp.exists() else 'not on this system'}"
    )
    print(f"# median of {args.repeats} calls")
    print()
    print(
        "| batch | bytes | torch.empty_like + copy | batch_memory.empty_like + copy "
        "| reused + copy |"
    )
    print("|---|---:|---:|---:|---:|")
    for b, dtype in ((64, torch.uint8), (256, torch.uint8), (64, torch.float32)):
        src = torch.zeros((b, 3, 256, 256), dtype=dtype).add_(1)
        reused = torch.empty_like(src)
        cells = []
        for fn in (
            lambda src=src: torch.empty_like(src).copy_(src),
            lambda src=src: empty_like(src).copy_(src),
            lambda src=src, reused=reused: reused.copy_(src),
        ):
            ms, faults = _time(fn, args.repeats)
            cells.append(f"{ms:.1f} ms, {faults:,.0f} faults")
        name = f"{b}x3x256x256 {str(dtype).removeprefix('torch.')}"
        print(f"| {name} | {src.nbytes / 1e6:.1f} MB | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
