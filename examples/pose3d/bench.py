"""Inference speed of the pose model: images/second at batch 1, 8 and 64.

Examples::

    python examples/pose3d/bench.py                      # the GPU if there is one, else the CPU
    python examples/pose3d/bench.py --device cpu --min-time 5
    python examples/pose3d/bench.py --device cuda --bf16

Times the whole forward pass of random 256 x 256 uint8 crops: normalisation, ResNet-50, head and
soft-argmax decoding (the weights do not matter for speed, so they are random). On a GPU it uses
channels_last and cuDNN autotuning, and synchronises before reading the clock. The paper reports
64, 165 and 204 images/s at batch 1, 8 and 64 on an NVIDIA Titan X (Pascal).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from pose3d.cli import positive_int
from pose3d.model import PoseConfig, VolumetricPose
from pose3d.paper import PAPER_FPS, PAPER_FPS_DEVICE
from pose3d.training import resolve_device

from occluders.atomic import atomic_path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--device", default="auto", help="auto (GPU if any), cpu, cuda, cuda:1, ...")
    p.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[1, 8, 64])
    p.add_argument("--side", type=positive_int, default=256, help="crop side in pixels")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast")
    p.add_argument(
        "--min-time",
        type=float,
        default=2.0,
        help="seconds per timed repeat (at least one forward pass)",
    )
    p.add_argument("--repeats", type=positive_int, default=3)
    p.add_argument("--warmup", type=positive_int, default=2, help="untimed passes per batch size")
    p.add_argument("--threads", type=positive_int, help="torch CPU threads (default: torch's)")
    p.add_argument("--json", type=Path, help="also write the results here")
    return p


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@torch.inference_mode()
def bench(
    device: torch.device,
    batch_sizes: list[int],
    side: int = 256,
    bf16: bool = False,
    min_time: float = 2.0,
    repeats: int = 3,
    warmup: int = 2,
) -> list[dict]:
    """Return one dict per batch size: median and best images/s over ``repeats``."""
    torch.manual_seed(0)
    model = VolumetricPose(PoseConfig(side=side)).to(device).eval()
    cuda = device.type == "cuda"
    if cuda:
        model = model.to(memory_format=torch.channels_last)
        torch.backends.cudnn.benchmark = True
    ctx = (
        (lambda: torch.autocast(device.type, dtype=torch.bfloat16))
        if bf16
        else (contextlib.nullcontext)
    )
    results = []
    for b in batch_sizes:
        x = torch.randint(0, 256, (b, 3, side, side), dtype=torch.uint8, device=device)
        if cuda:
            x = x.contiguous(memory_format=torch.channels_last)
        for _ in range(warmup):
            with ctx():
                model.predict_crop(x)
        sync(device)
        rates = []
        for _ in range(repeats):
            n, start = 0, time.perf_counter()
            while True:
                with ctx():
                    model.predict_crop(x)
                n += 1
                sync(device)
                elapsed = time.perf_counter() - start
                if elapsed >= min_time:
                    break
            rates.append(n * b / elapsed)
        results.append(
            {
                "batch": b,
                "images_per_s": statistics.median(rates),
                "best_images_per_s": max(rates),
                "repeats": repeats,
            }
        )
    return results


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    if device.type == "cuda":
        name = torch.cuda.get_device_name(device)
    else:
        name = f"CPU ({platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        name += f"{torch.get_num_threads()} torch threads)"
        if args.device == "auto":
            print("no GPU found: timing the CPU", file=sys.stderr)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    results = bench(
        device, args.batch_sizes, args.side, args.bf16, args.min_time, args.repeats, args.warmup
    )
    dtype = "bf16 autocast" if args.bf16 else "float32"
    print(
        f"device: {name}; {dtype}; crop {args.side}x{args.side}; torch {torch.__version__}; "
        f"1-min load average before the run {load:.2f}"
    )
    print(f"{'batch':>6} {'images/s':>10} {'best':>10}   paper ({PAPER_FPS_DEVICE})")
    for r in results:
        paper = PAPER_FPS.get(r["batch"])
        paper_text = f"{paper:.0f}" if paper is not None else "-"
        print(
            f"{r['batch']:>6} {r['images_per_s']:>10.2f} {r['best_images_per_s']:>10.2f}"
            f"   {paper_text}"
        )
    if args.json:
        text = json.dumps(
            {"device": name, "dtype": dtype, "side": args.side, "load": load, "results": results},
            indent=2,
        )
        with atomic_path(args.json) as tmp:
            tmp.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
