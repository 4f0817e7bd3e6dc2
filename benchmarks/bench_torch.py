"""Throughput of occluders.torch.occlude_batch against torchvision's and kornia's RandomErasing.

Batches of 256x256 RGB images (uint8 and float32), the person box covering 80% of each side
(harness.BOX) in every sample, degree 0.3 (or, with ``--degree LO HI``, each sample's drawn
uniformly from a range, as in training), on the CPU with one thread and with all threads, or
on a GPU with ``--device cuda``. In the same run, interleaved (pass ``k`` of every row before
pass ``k + 1`` of any, harness-style), the per-image numpy kinds occlude the same images one
by one on one thread: the "per core" reference the batched kinds are compared with.

    python benchmarks/bench_torch.py [--device cpu] [--batch 64 256] [--repeats 5]
        [--threads 1 0] [--degree 0.3 | --degree LO HI] [--bank BANK]

``--threads 0`` means all of torch's threads (``torch.get_num_threads()`` at start-up before
the harness pins it). Peers: ``torchvision.transforms.v2.RandomErasing(p=1)`` called on the
whole batch (one erased region shared by all samples: what a batched call does) and on each
image in turn; ``kornia.augmentation.RandomErasing(p=1)`` on the batch (a region per sample;
float images only; left out where kornia is not installed). Neither peer controls the degree
of occlusion.

Each kind has two rows: ``occlude_batch`` returning a new batch (the default), and with
``out=`` writing every call into one preallocated batch. On the CPU the difference is the cost
of fresh memory: glibc returns freed blocks over 32 MiB (and, depending on what was freed
before, smaller ones) to the operating system, and each new batch then page-faults in again
(in 2 MiB pages where transparent huge pages are enabled: occluders.torch.batch_memory).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

_ALL_THREADS = os.cpu_count() or 1

import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
import torch
from harness import BOX, environment, load_average, make_images

import occluders as occ
from occluders.torch import occlude_batch

KINDS = ("circles", "rectangle", "rectangles", "bars", "mixture")


def _kornia() -> Any:
    """The kornia module, or None where it is not installed (its rows are then left out)."""
    try:
        import kornia
        import kornia.augmentation
    except ImportError:
        return None
    return kornia


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _interleaved(fns: dict, repeats: int, device: torch.device) -> dict[str, tuple[float, float]]:
    """Seconds per call of each ``fn()`` over ``repeats`` passes, the passes taken in turn."""
    for fn in fns.values():  # warm-up
        fn()
    _sync(device)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            _sync(device)
            t0 = time.perf_counter()
            fn()
            _sync(device)
            times[name].append(time.perf_counter() - t0)
    return {n: (statistics.median(t), statistics.pstdev(t)) for n, t in times.items()}


def _rows(
    batch: torch.Tensor,
    boxes: torch.Tensor,
    np_images: list[np.ndarray],
    args: argparse.Namespace,
    gen: torch.Generator,
) -> tuple[dict, dict[str, str]]:
    """The timed calls of one table block, and the numpy row of each kind."""
    from torchvision.transforms import v2

    fns = {}
    out = torch.empty_like(batch)  # the out= rows write every call into this one buffer
    ranged = len(args.degree) == 2  # a range (lo, hi): each sample draws its own degree
    degree = tuple(args.degree) if ranged else args.degree[0]
    for name in KINDS:
        fns[f"occlude_batch kind={name}"] = lambda name=name: occlude_batch(
            batch, boxes, degree=degree, kind=name, generator=gen
        )
        fns[f"occlude_batch kind={name}, out="] = lambda name=name: occlude_batch(
            batch, boxes, degree=degree, kind=name, generator=gen, out=out
        )
    kinds = {
        "circles": occ.Circles(),
        "rectangle": occ.Rectangle(),
        "rectangles": occ.Rectangles(),
        "bars": occ.Bars(),
    }
    kinds["mixture"] = occ.Mixture(list(kinds.values()))
    if args.bank is not None:
        kinds["objects"] = occ.Objects(args.bank)
        fns["occlude_batch kind=Objects(bank)"] = lambda: occlude_batch(
            batch, boxes, degree=degree, kind=kinds["objects"], generator=gen
        )
    rng = np.random.default_rng(args.seed)
    numpy_names = {}
    for name, kind in kinds.items():
        row = numpy_names[name] = f"numpy occ.{type(kind).__name__}, per image, 1 thread"
        fns[row] = lambda kind=kind: [
            kind(im, BOX, degree=float(rng.uniform(*degree)) if ranged else degree, rng=rng)
            for im in np_images
        ]
    erase = v2.RandomErasing(p=1.0)
    fns["v2.RandomErasing on the batch"] = lambda: erase(batch)
    fns["v2.RandomErasing per image"] = lambda: [erase(x) for x in batch]
    if batch.dtype != torch.uint8 and _kornia() is not None:  # kornia erases float images only
        kerase = _kornia().augmentation.RandomErasing(p=1.0).to(batch.device)
        fns["K.RandomErasing on the batch"] = lambda: kerase(batch)
    return fns, numpy_names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--dtype", nargs="+", default=["uint8", "float32"])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--degree", type=float, nargs="+", default=[0.3], help="one degree, or a range LO HI"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", default=None, help="segment bank: adds rows for Objects")
    args = parser.parse_args()
    if len(args.degree) not in (1, 2):
        parser.error("--degree takes one degree or a range LO HI")

    import torchvision

    device = torch.device(args.device)
    kornia = _kornia()
    print(environment())
    print(
        f"# torch {torch.__version__}, torchvision {torchvision.__version__}, "
        + (f"kornia {kornia.__version__}" if kornia is not None else "kornia not installed")
        + f", device {device}"
        + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else "")
        + f", {_ALL_THREADS} CPU threads, load average {load_average()}"
    )
    print(
        f"# 256x256 RGB, box {BOX} in every sample, degree "
        f"{' to '.join(map(str, args.degree))}, median of "
        f"{args.repeats} interleaved passes; images/s = batch size / seconds per batch call"
    )
    print()
    print("| threads | batch | dtype | transform | images/s | ± sd | × numpy per core |")
    print("|---:|---:|---|---|---:|---:|---:|")
    gen = torch.Generator(device=device).manual_seed(args.seed)
    for threads in args.threads:
        n_threads = _ALL_THREADS if threads == 0 else threads
        if device.type == "cpu":
            torch.set_num_threads(n_threads)
        for b in args.batch:
            hwc = make_images(b, args.seed)
            batch_u8 = torch.from_numpy(np.stack(hwc)).permute(0, 3, 1, 2).contiguous().to(device)
            boxes = torch.tensor([BOX] * b, device=device)
            for dtype in args.dtype:
                batch = batch_u8 if dtype == "uint8" else batch_u8.float() / 255
                np_images = hwc if dtype == "uint8" else [im.astype(np.float32) / 255 for im in hwc]
                fns, numpy_names = _rows(batch, boxes, np_images, args, gen)
                timed = _interleaved(fns, args.repeats, device)
                per_core = {name: b / timed[row][0] for name, row in numpy_names.items()}
                for name, (t, sd) in timed.items():
                    rate, spread = b / t, b * sd / (t * t)
                    ratio = ""
                    if name.startswith("occlude_batch"):
                        key = name.split("=")[1].removesuffix(", out")
                        ratio = (
                            f"{rate / per_core['objects' if key == 'Objects(bank)' else key]:.2f}"
                        )
                    print(
                        f"| {n_threads if device.type == 'cpu' else 'GPU'} | {b} | {dtype} | "
                        f"{name} | {rate:,.0f} | {spread:,.0f} | {ratio} |"
                    )
        if device.type != "cpu":
            break  # the thread count does not matter on a GPU


if __name__ == "__main__":
    main()
