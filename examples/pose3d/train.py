"""Train the paper's 3D pose model on prepared Human3.6M data.

Examples::

    # one GPU, occlusion augmentation with Pascal VOC objects (train split of the bank)
    python examples/pose3d/train.py --data data/h36m-prepared --out runs/objects \
        --occlusion objects --bank data/voc-bank --pretrained resnet50-0676ba61.pth

    # four GPUs (global batch 64 = 16 per GPU)
    torchrun --nproc_per_node 4 examples/pose3d/train.py --data ... --out runs/circles \
        --occlusion circles

Rerunning a command with the same --out resumes from its last checkpoint.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from pose3d.cli import fraction, positive_int
from pose3d.training import OCCLUSION_KINDS, TrainOptions, train


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--data", required=True, help="directory written by prepare.py")
    p.add_argument("--out", required=True, help="run directory (checkpoints, log, model)")
    p.add_argument(
        "--occlusion",
        default="none",
        choices=OCCLUSION_KINDS,
        help="occlusion augmentation kind (mixture: the geometric kinds, plus objects "
        "when --bank is given)",
    )
    p.add_argument("--bank", help="segment bank directory for objects (its train split is used)")
    p.add_argument(
        "--occlusion-p",
        type=fraction,
        default=0.5,
        help="probability of occluding a training crop (paper: 0.5)",
    )
    p.add_argument(
        "--degree",
        type=fraction,
        nargs=2,
        default=(0.0, 0.7),
        metavar=("LO", "HI"),
        help="degree of occlusion drawn uniformly from [LO, HI]",
    )
    p.add_argument("--epochs", type=positive_int, default=40)
    p.add_argument(
        "--batch-size",
        type=positive_int,
        default=64,
        help="global batch size (split across torchrun processes)",
    )
    p.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate")
    p.add_argument("--side", type=positive_int, default=256, help="crop side in pixels")
    p.add_argument(
        "--workers",
        type=int,
        default=min(4, os.cpu_count() or 1),
        help="DataLoader workers per process (default: min(4, CPU cores))",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--pretrained",
        help="torchvision ResNet-50 state_dict file, or 'imagenet' to download "
        "torchvision's weights; default: random init (warned loudly)",
    )
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, ...")
    p.add_argument(
        "--amp",
        default="auto",
        choices=("auto", "off", "bf16", "fp16"),
        help="autocast (auto: bf16 on a GPU, off on the CPU)",
    )
    p.add_argument(
        "--channels-last",
        default="auto",
        choices=("auto", "on", "off"),
        help="channels_last memory format (auto: on a GPU)",
    )
    p.add_argument(
        "--no-augment",
        action="store_true",
        help="no geometric/colour augmentation (occlusion still applies)",
    )
    p.add_argument("--checkpoint-every", type=positive_int, default=1000, help="steps")
    p.add_argument("--log-every", type=positive_int, default=20, help="steps")
    p.add_argument("--max-steps", type=positive_int, help="stop after this many steps in total")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    options = TrainOptions(
        data=args.data,
        out=args.out,
        occlusion=args.occlusion,
        bank=args.bank,
        occlusion_p=args.occlusion_p,
        degree=tuple(args.degree),
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        side=args.side,
        workers=args.workers,
        seed=args.seed,
        pretrained=args.pretrained,
        device=args.device,
        amp=args.amp,
        channels_last=args.channels_last,
        augment=not args.no_augment,
        checkpoint_every=args.checkpoint_every,
        log_every=args.log_every,
        max_steps=args.max_steps,
        progress=not args.no_progress,
    )
    summary = train(options)
    if summary.get("rank", 0) == 0:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
