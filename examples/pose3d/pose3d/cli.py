"""Command-line helpers shared by the scripts."""

from __future__ import annotations

import argparse

import torch

from .training import amp_dtype, resolve_device


def add_device_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--device`` and ``--amp``."""
    parser.add_argument(
        "--device",
        default="auto",
        help="torch device: auto (a GPU if there is one), cpu, cuda, cuda:1, ...",
    )
    parser.add_argument(
        "--amp",
        default="auto",
        choices=("auto", "off", "bf16", "fp16"),
        help="autocast dtype (auto: bf16 on a GPU that supports it, off on CPU)",
    )


def device_and_dtype(args: argparse.Namespace) -> tuple[torch.device, torch.dtype | None]:
    """The device and autocast dtype the arguments ask for."""
    device = resolve_device(args.device)
    return device, amp_dtype(args.amp, device)


def positive_int(text: str) -> int:
    """argparse type: an int >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1; got {value}")
    return value


def fraction(text: str) -> float:
    """argparse type: a float in [0, 1]."""
    value = float(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1]; got {value}")
    return value
