"""The synthetic robustness study: train a small 3D pose model without and with occlusion
augmentation, then measure both with :mod:`occluders.eval` across kinds and degrees 0-70 %.

Run from the repository root::

    python examples/synthetic_pose/study.py            # the documented run, < 20 min on 2 cores
    python examples/synthetic_pose/study.py --quick    # a smoke run of a few seconds

It writes, under ``--out`` (default: the repository's ``docs/images``), with ``--prefix`` (default
``robustness_synthetic``):

* ``PREFIX_curves.png`` / ``.csv``: Fig. 4 style, MPJPE against the degree, one line per test
  kind, one panel per model;
* ``PREFIX_matrix.png`` / ``.csv``: Fig. 5 style, training (none / augmented) x test kind;
* ``PREFIX_baseline.csv``, ``PREFIX_augmented.csv``: the full tidy tables;
* ``PREFIX_summary.json``: settings, timings, machine load, headline numbers;
* ``synthetic_pose_examples.png`` (not with ``--quick``): test samples, occluded, with the
  ground truth and both models' 2D predictions.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import occluders as occ
from occluders import eval as ev
from occluders.atomic import atomic_path, write_image
from occluders.eval_plots import plot_degree_curves, plot_transfer_matrix
from synthetic_pose.data import PoseSet, make_set, mpjpe_error
from synthetic_pose.model import make_model, predictor, train
from synthetic_pose.skeleton import PARENTS

DOCS_IMAGES = Path(__file__).resolve().parents[2] / "docs" / "images"

TRAIN_KINDS = ("circles", "rectangles")
"""Kinds of the augmentation; bars and the single rectangle are only seen at test time."""


def augmentation(p: float = 0.5) -> occ.RandomOcclusion:
    """The paper's policy: with probability p, occlude a uniform degree in [0, 0.7]."""
    return occ.RandomOcclusion(occ.Mixture(list(TRAIN_KINDS)), degree=(0.0, 0.7), p=p)


def _draw_skeleton(img: np.ndarray, kp: np.ndarray, scale: int, colour: tuple[int, ...]) -> None:
    pts = np.round((kp[:, :2] * scale - 0.5) * 16).astype(np.int32)
    for j, parent in enumerate(PARENTS):
        if parent >= 0:
            cv2.line(img, tuple(pts[j]), tuple(pts[parent]), colour, 1, cv2.LINE_AA, 4)


def example_figure(
    test: PoseSet, models: dict[str, object], path: Path, seed: int, n: int = 4, scale: int = 3
) -> None:
    """Write a grid: rows are samples, columns clean / kinds at 50 %; GT green, models red, blue."""
    kinds = ev.resolve_kinds(None)
    colours = [(230, 40, 40), (40, 90, 255)]
    rows = []
    for i in range(n):
        cells = []
        for label, occluder in [("clean", None), *kinds]:
            img = test.images[i]
            if occluder is not None:
                rng = np.random.default_rng(ev.case_seed(seed, i, label))
                img = occluder(img, tuple(test.boxes[i]), degree=0.5, rng=rng).image
            big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            _draw_skeleton(big, test.keypoints[i], scale, (40, 220, 40))
            for (_, predict), colour in zip(models.items(), colours, strict=False):
                _draw_skeleton(big, predict([img])[0], scale, colour)
            cells.append(np.pad(big, ((2, 2), (2, 2), (0, 0)), constant_values=255))
        rows.append(np.concatenate(cells, 1))
    grid = np.concatenate(rows, 0)
    header = np.full((18, grid.shape[1], 3), 255, np.uint8)
    cell = grid.shape[1] // (1 + len(kinds))
    for c, label in enumerate(["clean", *(f"{k} 50%" for k, _ in kinds)]):
        cv2.putText(header, label, (c * cell + 4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
    write_image(path, np.concatenate([header, grid], 0))


def run(args: argparse.Namespace) -> dict:
    """Run the study; return the summary (also written as JSON)."""
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    prefix = args.prefix
    timings: dict[str, float] = {}

    t = time.perf_counter()
    train_set = make_set(args.train_size, seed=1000 + args.seed)
    test_set = make_set(args.test_size, seed=2000 + args.seed)
    timings["data"] = time.perf_counter() - t

    policies = {"baseline": None, "augmented": augmentation(p=0.5)}
    predictors, logs, tables = {}, {}, {}
    for name, policy in policies.items():
        model = make_model(args.seed)
        logs[name] = train(
            model, train_set, args.steps, batch_size=args.batch_size, lr=args.lr, augment=policy,
            seed=args.seed, progress=not args.no_progress, desc=f"train {name}",
        )  # fmt: skip
        timings[f"train_{name}"] = logs[name].seconds
        predictors[name] = predictor(model)
    samples = test_set.samples()
    for name, predict in predictors.items():
        t = time.perf_counter()
        tables[name] = ev.evaluate(
            predict, samples, mpjpe_error, kinds=ev.GEOMETRIC_KINDS, degrees=ev.DEFAULT_DEGREES,
            seed=args.seed + 3, batch_size=256, progress=not args.no_progress, desc=f"eval {name}",
        )  # fmt: skip
        timings[f"eval_{name}"] = time.perf_counter() - t
        tables[name].to_csv(out / f"{prefix}_{name}.csv")

    t = time.perf_counter()
    plot_degree_curves(
        {"baseline (no occlusion augmentation)": tables["baseline"],
         "augmented (circles + rectangles, p = 0.5)": tables["augmented"]},
        out / f"{prefix}_curves.png", ylabel="MPJPE (mm)",
    )  # fmt: skip
    matrix = ev.transfer_matrix(
        {"none": tables["baseline"], "+".join(TRAIN_KINDS): tables["augmented"]}
    )
    plot_transfer_matrix(matrix, out / f"{prefix}_matrix.png")
    if not args.quick:
        example_figure(test_set, predictors, out / "synthetic_pose_examples.png", args.seed + 3)
    timings["plots"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start

    def headline(table: ev.Table) -> dict:
        return {
            "clean": table.get(ev.GEOMETRIC_KINDS[0], 0.0).mean,
            **{
                f"{kind}@{d:.0%}": table.get(kind, d).mean
                for kind in ev.GEOMETRIC_KINDS
                for d in (0.3, 0.5, 0.7)
            },
            "occluded_joints@50%": {
                k: table.get(k, 0.5, "error_occluded").mean for k in ev.GEOMETRIC_KINDS
            },
            "visible_joints@50%": {
                k: table.get(k, 0.5, "error_visible").mean for k in ev.GEOMETRIC_KINDS
            },
        }

    summary = {
        "command": " ".join(["python", "examples/synthetic_pose/study.py", *args.argv]),
        "settings": {
            k: getattr(args, k)
            for k in ("train_size", "test_size", "steps", "batch_size", "lr", "seed", "threads")
        },
        "train_kinds": list(TRAIN_KINDS),
        "test_kinds": list(ev.GEOMETRIC_KINDS),
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "seconds": {k: round(v, 1) for k, v in timings.items()},
        "final_train_loss_m": {k: v.losses[-1] for k, v in logs.items()},
        "mpjpe_mm": {k: headline(v) for k, v in tables.items()},
    }
    with atomic_path(out / f"{prefix}_summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    for name, table in tables.items():
        print(f"\n== {name}: MPJPE (mm)\n{table.format('error')}")
        print(f"\n== {name}: MPJPE of occluded joints (mm)\n{table.format('error_occluded')}")
    print("\n== train kind x test kind, mean MPJPE over degrees 10-70 % (mm)")
    for i, tr in enumerate(matrix.train):
        cells = "  ".join(
            f"{te} {v:6.1f}" for te, v in zip(matrix.test, matrix.values[i], strict=True)
        )
        print(f"{tr:>20}: {cells}")
    print(
        f"\nseconds: {summary['seconds']}; "
        f"load average {load_start} -> {summary['load_average_end']}"
    )
    return summary


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line; ``--quick`` sets tiny sizes for a smoke run."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train-size", type=int, default=20000, help="training images (default 20000)")
    p.add_argument("--test-size", type=int, default=400, help="test images (default 400)")
    p.add_argument(
        "--steps", type=int, default=2000, help="training steps per model (default 2000)"
    )
    p.add_argument("--batch-size", type=int, default=64, help="batch size (default 64)")
    p.add_argument("--lr", type=float, default=2e-3, help="peak learning rate (default 2e-3)")
    p.add_argument("--seed", type=int, default=0, help="seed of data, models and test set")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument(
        "--out", default=str(DOCS_IMAGES), help="output directory (default: the repo's docs/images)"
    )
    p.add_argument("--prefix", default="robustness_synthetic", help="output file prefix")
    p.add_argument("--quick", action="store_true", help="tiny smoke run (seconds)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    args.argv = argv
    if args.quick:
        args.train_size, args.test_size, args.steps = 128, 16, 12
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    run(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
