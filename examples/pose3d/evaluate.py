"""MPJPE of a trained model on the Human3.6M test split, per action (the paper's Table 1).

Example::

    python examples/pose3d/evaluate.py --data data/h36m-prepared --model runs/objects/model.pt

Protocol #1: root-aligned, no Procrustes, all 17 joints (pelvis included), known root depth.
Both overall averages are printed: over all test poses (Avg) and over the actions (AvgA). The
rows of the paper's Table 1 (Sárándi et al. 2018) are printed below the model's: by default its
seven models (--paper ours), or every row (--paper all), or the row of one training kind
(--paper circles, ...). The paper reports Avg only.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from pose3d.cli import add_device_args, device_and_dtype, positive_int
from pose3d.evaluation import evaluate
from pose3d.metrics import format_table, write_table_csv
from pose3d.paper import PAPER_ROW_CHOICES, paper_rows
from pose3d.training import load_model

from occluders.atomic import atomic_path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--data", required=True, help="directory written by prepare.py")
    p.add_argument("--model", required=True, help="model.pt or checkpoint.pt from train.py")
    p.add_argument("--label", default="this model", help="row label in the table")
    p.add_argument("--batch-size", type=positive_int, default=64)
    p.add_argument(
        "--workers",
        type=int,
        default=min(4, os.cpu_count() or 1),
        help="DataLoader workers (default: min(4, CPU cores))",
    )
    p.add_argument("--csv", type=Path, help="write the per-action table here")
    p.add_argument("--predictions", type=Path, help="write predictions and errors (.npz) here")
    p.add_argument(
        "--paper",
        choices=PAPER_ROW_CHOICES,
        default="ours",
        help="rows of the paper's Table 1 to print beside the model's (default: ours, the "
        "paper's seven models; all: every row; a kind: that model's row)",
    )
    p.add_argument("--no-progress", action="store_true")
    add_device_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    device, dtype = device_and_dtype(args)
    model = load_model(args.model, device)
    table, raw = evaluate(
        model,
        args.data,
        batch_size=args.batch_size,
        device=device,
        workers=args.workers,
        dtype=dtype,
        progress=not args.no_progress,
    )
    rows = {args.label: table, **paper_rows(args.paper)}
    print(
        f"MPJPE (mm), {sum(table.counts)} test poses; Avg = mean over poses, "
        "AvgA = mean of action means"
    )
    print(format_table(rows))
    print("(paper: Sárándi et al. 2018, Table 1; no synthetic occlusion at test time)")
    if args.csv:
        write_table_csv(args.csv, table)
    if args.predictions:
        with atomic_path(args.predictions) as tmp, open(tmp, "wb") as f:
            np.savez(f, **raw)
    return 0


if __name__ == "__main__":
    sys.exit(main())
