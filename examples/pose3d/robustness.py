"""MPJPE against the degree of occlusion (Fig. 4) and the train x test kind matrix (Fig. 5).

Example (one model per training kind; the label is the kind it was trained with)::

    python examples/pose3d/robustness.py --data data/h36m-prepared --bank data/voc-bank \
        --model none=runs/none/model.pt --model objects=runs/objects/model.pt \
        --kinds circles rectangle rectangles bars objects --out results/robustness

Test crops are occluded inside the person box at degrees 0 to 70 % with objects from the
bank's *test* split; seeds come from occluders.robustness, so every model sees the same occlusions.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pose3d.cli import add_device_args, device_and_dtype, fraction, positive_int
from pose3d.robust import TEST_KINDS, crop_samples, robustness
from pose3d.training import load_model

from occluders.robustness import DEFAULT_DEGREES


def model_spec(text: str) -> tuple[str, str]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(
            f"expected LABEL=PATH (e.g. none=runs/none/model.pt); got {text!r}"
        )
    return label, path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--data", required=True, help="directory written by prepare.py")
    p.add_argument(
        "--model",
        type=model_spec,
        action="append",
        required=True,
        metavar="LABEL=PATH",
        help="a model and what it was trained with (repeat)",
    )
    p.add_argument(
        "--kinds",
        nargs="+",
        default=list(TEST_KINDS),
        help="test-time kinds (objects needs --bank)",
    )
    p.add_argument("--bank", help="segment bank directory (its test split is used)")
    p.add_argument("--degrees", type=fraction, nargs="+", default=list(DEFAULT_DEGREES))
    p.add_argument("--every", type=positive_int, default=1, help="use every Nth test crop")
    p.add_argument("--limit", type=positive_int, help="use at most this many test crops")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=positive_int, default=64)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--no-progress", action="store_true")
    add_device_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    device, dtype = device_and_dtype(args)
    models = {label: load_model(path, device) for label, path in args.model}
    sides = {m.config.side for m in models.values()}
    if len(sides) != 1:
        raise SystemExit(f"models were trained on different crop sides {sorted(sides)}")
    samples = crop_samples(args.data, sides.pop(), every=args.every, limit=args.limit)
    result = robustness(
        models,
        samples,
        args.out,
        kinds=args.kinds,
        bank=args.bank,
        degrees=args.degrees,
        seed=args.seed,
        batch_size=args.batch_size,
        device=device,
        dtype=dtype,
        progress=not args.no_progress,
    )
    for label, table in result["tables"].items():
        print(f"== {label}: MPJPE (mm) by test kind and degree, {len(samples)} crops")
        print(table.format("error"))
    m = result["matrix"]
    print(f"== Fig. 5: mean MPJPE over degrees {', '.join(f'{d:.0%}' for d in m.degrees)}")
    print("train \\ test".ljust(14) + "".join(f"{t:>12}" for t in m.test))
    for i, tr in enumerate(m.train):
        print(tr.ljust(14) + "".join(f"{v:>12.1f}" for v in m.values[i]))
    print("wrote " + ", ".join(str(p) for p in result["written"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
