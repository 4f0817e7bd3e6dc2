"""The synthetic robustness study: train one small 3D pose model per occlusion augmentation kind
(none, circles, rectangle, rectangles, bars, objects, mixture), then measure each across test kinds
and degrees 0-70 %: the analogue of Sárándi et al. (2018)'s Fig. 4, Fig. 5 and Table 1.

Run from the repository root::

    python examples/synthetic_pose/study.py            # the documented run
    python examples/synthetic_pose/study.py --full     # longer and stronger
    python examples/synthetic_pose/study.py --quick    # a smoke run, into a temporary directory

It writes, under ``--out`` (default: the repository's ``docs/images``; with ``--quick`` a new
temporary directory), with ``--prefix`` (default ``synthetic``):

* ``PREFIX_curves.png`` / ``.csv``: Fig. 4, MPJPE against the degree, one panel per training
  kind, one line per test kind;
* ``PREFIX_matrix.png`` / ``.csv``: Fig. 5, training kind x test kind, mean MPJPE over 10-50 %;
* ``PREFIX_clean.csv``: Table 1's analogue, the unoccluded MPJPE per training kind, beside the
  paper's;
* ``PREFIX_table_KIND.csv``: each model's full tidy table;
* ``PREFIX_summary.json``: settings, timings (wall and CPU), machine load, headline numbers;
* ``PREFIX_examples.png`` (not with ``--quick``): test samples occluded by each kind, with the
  ground truth and two models' 2D predictions.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from occluders.atomic import atomic_path, write_image
from synthetic_pose import robust
from synthetic_pose.augment import TRAIN_KINDS, augmentation
from synthetic_pose.data import PoseSet, hidden_joints, make_set
from synthetic_pose.model import make_model, predictor, train
from synthetic_pose.objects import build_object_bank
from synthetic_pose.skeleton import PARENTS

DOCS_IMAGES = Path(__file__).resolve().parents[2] / "docs" / "images"

PAPER_CLEAN_MM = {
    "none": 63.3, "circles": 56.8, "rectangle": 56.1, "rectangles": 56.5, "bars": 59.6,
    "objects": 55.8, "mixture": 56.1,
}  # fmt: skip
"""The paper's unoccluded MPJPE on Human3.6M per training kind (Table 1, Avg; objects: VOC)."""

SCALES = {
    "default": {"train_size": 1000, "test_size": 400, "steps": 1500, "batch_size": 32,
                "width": 16, "bank_size": 250},
    "full": {"train_size": 2000, "test_size": 600, "steps": 3000, "batch_size": 32,
             "width": 32, "bank_size": 400},
    "quick": {"train_size": 48, "test_size": 6, "steps": 3, "batch_size": 8, "width": 8,
              "bank_size": 20},
}  # fmt: skip
"""Sizes of the documented run, ``--full`` and ``--quick`` (each overridable by its option)."""

QUICK_DEGREES = (0.0, 0.5)
HARD_HIDDEN = 5
"""A test image counts as *self-occluded* when at least this many joints are hidden by nearer
body parts (:func:`data.hidden_joints`; about a fifth of the images)."""


def cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (s)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_kind(
    kind: str, settings: dict, bank: str, train_set: PoseSet, test_set: PoseSet
) -> tuple[dict, robust.Table, list[float], float]:
    """Train the model of one augmentation kind and evaluate it.

    Every model starts from the same weights and sees the same batches (seeds from
    ``settings["seed"]``); only the augmentation differs. Returns the model's weights, its
    table, the training loss per tenth of the run and the training seconds.
    """
    torch.set_num_threads(settings["threads"])
    model = make_model(settings["seed"], width=settings["width"])
    log = train(
        model, train_set, settings["steps"], batch_size=settings["batch_size"],
        lr=settings["lr"], augment=augmentation(kind, bank, p=settings["p"]),
        seed=settings["seed"], progress=settings["progress"], desc=f"train {kind}",
    )  # fmt: skip
    table = robust.evaluate(
        predictor(model), test_set, robust.test_kinds(bank), settings["degrees"],
        seed=settings["seed"] + 3, progress=settings["progress"], desc=f"eval {kind}",
    )  # fmt: skip
    n = min(len(train_set), len(test_set))
    seen = PoseSet(*(v[:n] for v in (train_set.images, train_set.boxes, train_set.joints,
                                     train_set.keypoints, train_set.K)))  # fmt: skip
    train_table = robust.evaluate(predictor(model), seen, robust.test_kinds(None)[:1], (0.0,),
                                  seed=0)  # fmt: skip
    train_clean = float(np.nanmean(robust.clean_errors(train_table, n)))
    return model.state_dict(), table, log.losses, log.seconds, train_clean


def _draw_skeleton(img: np.ndarray, kp: np.ndarray, scale: int, colour: tuple[int, ...]) -> None:
    pts = np.round((kp[:, :2] * scale - 0.5) * 16).astype(np.int32)
    for j, parent in enumerate(PARENTS):
        if parent >= 0:
            cv2.line(img, tuple(pts[j]), tuple(pts[parent]), colour, 1, cv2.LINE_AA, 4)


def example_figure(
    test: PoseSet, models: dict[str, object], kinds: list[tuple], path: Path, seed: int,
    n: int = 4, scale: int = 3,
) -> None:  # fmt: skip
    """Write a grid: rows are samples, columns clean / each test kind at 50 %; ground truth
    green, the first model red, the second blue."""
    colours = [(230, 40, 40), (40, 90, 255)]
    rows = []
    for i in range(n):
        cells = []
        for label, occluder in [("clean", None), *kinds]:
            img = test.images[i]
            if occluder is not None:
                img = robust.occlude(img, tuple(test.boxes[i]), occluder, 0.5, seed, i, label)
            big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            _draw_skeleton(big, test.keypoints[i], scale, (40, 220, 40))
            for predict, colour in zip(models.values(), colours, strict=False):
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


def clean_rows(
    tables: dict[str, robust.Table], test: PoseSet, train_clean: dict[str, float]
) -> dict[str, dict[str, float]]:
    """Table 1's analogue per training kind: unoccluded test MPJPE (mean, std, standard error),
    its mean over the self-occluded test images (:data:`HARD_HIDDEN`), the paired difference to
    the baseline with its standard error, and the unoccluded MPJPE on training images (mm)."""
    hidden = np.array([hidden_joints(test.joints[i], test.K[i]).sum() for i in range(len(test))])
    per = {k: robust.clean_errors(t, len(test)) for k, t in tables.items()}
    base = per.get("none")
    hard = hidden >= HARD_HIDDEN
    out = {}
    for kind, e in per.items():
        diff = e - base if base is not None else np.full_like(e, np.nan)
        out[kind] = {
            "clean_mm": float(e.mean()), "std_mm": float(e.std()),
            "sem_mm": float(e.std() / np.sqrt(len(e))),
            "minus_none_mm": float(diff.mean()),
            "minus_none_sem_mm": float(diff.std(ddof=1) / np.sqrt(len(e))) if len(e) > 1 else 0.0,
            "self_occluded_mm": float(e[hard].mean()) if hard.any() else float("nan"),
            "train_clean_mm": train_clean[kind], "paper_mm": PAPER_CLEAN_MM[kind],
        }  # fmt: skip
    return out


def write_clean_table(path: Path, rows: dict[str, dict[str, float]]) -> None:
    """Write :func:`clean_rows` as CSV, one row per training kind (atomic)."""
    columns = ["clean_mm", "std_mm", "sem_mm", "minus_none_mm", "minus_none_sem_mm",
               "self_occluded_mm", "train_clean_mm", "paper_mm"]  # fmt: skip
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["train_kind", *columns])
        for kind, row in rows.items():
            w.writerow([kind, *(f"{row[c]:.2f}" if c != "paper_mm" else row[c] for c in columns)])


def run(args: argparse.Namespace) -> dict:
    """Run the study; return the summary (also written as JSON)."""
    t_start, c_start = time.perf_counter(), cpu_seconds()
    load_start = os.getloadavg()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    prefix = args.prefix
    timings: dict[str, float] = {}

    t = time.perf_counter()
    bank_dir = tempfile.TemporaryDirectory(prefix="synthetic-bank-")
    bank = str(Path(bank_dir.name) / "bank")
    bank_counts = build_object_bank(bank, n=args.bank_size, seed=args.seed)
    train_set = make_set(args.train_size, seed=1000 + args.seed)
    test_set = make_set(args.test_size, seed=2000 + args.seed)
    timings["data"] = time.perf_counter() - t

    degrees = QUICK_DEGREES if args.quick else robust.DEFAULT_DEGREES
    settings = {
        "seed": args.seed, "width": args.width, "steps": args.steps,
        "batch_size": args.batch_size, "lr": args.lr, "p": args.p, "degrees": degrees,
        "threads": 1 if args.jobs > 1 else args.threads, "progress": not args.no_progress,
    }  # fmt: skip
    t = time.perf_counter()
    results = {}
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
            futures = {
                k: pool.submit(run_kind, k, {**settings, "progress": False}, bank, train_set,
                               test_set)
                for k in args.kinds
            }  # fmt: skip
            results = {k: f.result() for k, f in futures.items()}
    else:
        results = {k: run_kind(k, settings, bank, train_set, test_set) for k in args.kinds}
    timings["train_and_eval"] = time.perf_counter() - t
    tables = {k: r[1] for k, r in results.items()}
    for kind, table in tables.items():
        table.to_csv(out / f"{prefix}_table_{kind}.csv")

    t = time.perf_counter()
    kinds = robust.test_kinds(bank)
    robust.plot_degree_curves(
        {f"trained with {k}": tables[k] for k in args.kinds},
        out / f"{prefix}_curves.png", ylabel="MPJPE (mm)",
    )  # fmt: skip
    fig5 = tuple(d for d in robust.FIG5_DEGREES if d in degrees) or degrees[1:]
    matrix = robust.transfer_matrix(tables, degrees=fig5)
    robust.plot_transfer_matrix(matrix, out / f"{prefix}_matrix.png")
    clean = clean_rows(tables, test_set, {k: r[4] for k, r in results.items()})
    write_clean_table(out / f"{prefix}_clean.csv", clean)
    if not args.quick:
        shown = {}
        for k in ("none", "mixture"):
            if k in results:
                model = make_model(args.seed, width=args.width)
                model.load_state_dict(results[k][0])
                shown[k] = predictor(model)
        example_figure(test_set, shown, kinds, out / f"{prefix}_examples.png", args.seed + 3)
    timings["plots"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start
    bank_dir.cleanup()

    summary = {
        "command": " ".join(["python", "examples/synthetic_pose/study.py", *args.argv]),
        "settings": {
            k: getattr(args, k)
            for k in (
                "train_size",
                "test_size",
                "steps",
                "batch_size",
                "lr",
                "width",
                "p",
                "bank_size",
                "seed",
                "threads",
                "jobs",
            )
        },
        "epochs": round(args.steps * args.batch_size / args.train_size, 1),
        "train_kinds": list(args.kinds),
        "test_kinds": [k for k, _ in kinds],
        "degrees": list(degrees),
        "matrix_degrees": list(fig5),
        "bank_segments": {f"{c}/{s}": n for (c, s), n in sorted(bank_counts.items())},
        "cpu_count": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "seconds": {k: round(v, 1) for k, v in timings.items()},
        "cpu_seconds": round(cpu_seconds() - c_start, 1),
        "train_seconds": {k: round(r[3], 1) for k, r in results.items()},
        "final_train_loss_m": {k: round(r[2][-1], 5) for k, r in results.items()},
        "clean_mm": {k: round(r["clean_mm"], 2) for k, r in clean.items()},
        "clean": clean,
        "paper_clean_mm": {k: PAPER_CLEAN_MM[k] for k in args.kinds},
        "matrix_mm": {
            tr: {
                te: round(float(v), 2) for te, v in zip(matrix.test, matrix.values[i], strict=True)
            }
            for i, tr in enumerate(matrix.train)
        },
    }
    with atomic_path(out / f"{prefix}_summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"\n== train kind x test kind, mean MPJPE over degrees {fig5} (mm)")
    print(f"{'':>12}" + "".join(f"{te:>12}" for te in matrix.test) + f"{'clean':>12}")
    for i, tr in enumerate(matrix.train):
        cells = "".join(f"{v:12.1f}" for v in matrix.values[i])
        print(f"{tr:>12}{cells}{summary['clean_mm'][tr]:12.1f}")
    print(
        f"\nwrote {out}/{prefix}_*; seconds: {summary['seconds']}; CPU seconds "
        f"{summary['cpu_seconds']}; load average {load_start} -> {summary['load_average_end']}"
    )
    return summary


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line; ``--full`` and ``--quick`` change the default sizes."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    scale = p.add_mutually_exclusive_group()
    scale.add_argument("--full", action="store_true", help="longer, stronger run (sizes: full)")
    scale.add_argument(
        "--quick", action="store_true", help="smoke run of seconds, into a temporary directory"
    )
    d = SCALES["default"]
    p.add_argument("--train-size", type=int, help=f"training images (default {d['train_size']})")
    p.add_argument("--test-size", type=int, help=f"test images (default {d['test_size']})")
    p.add_argument("--steps", type=int, help=f"training steps per model (default {d['steps']})")
    p.add_argument("--batch-size", type=int, help=f"batch size (default {d['batch_size']})")
    p.add_argument("--width", type=int, help=f"backbone channels (default {d['width']})")
    p.add_argument("--bank-size", type=int, help=f"generated objects (default {d['bank_size']})")
    p.add_argument("--lr", type=float, default=2e-3, help="peak learning rate (default 2e-3)")
    p.add_argument("--p", type=float, default=0.5, help="augmentation probability (default 0.5)")
    p.add_argument(
        "--kinds", nargs="+", choices=TRAIN_KINDS, default=list(TRAIN_KINDS),
        help="training kinds, one model each (default: all seven)",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of data, models and test set")
    p.add_argument("--jobs", type=int, default=2, help="models trained at once (default 2)")
    p.add_argument("--threads", type=int, default=2, help="torch threads with --jobs 1")
    p.add_argument("--out", help="output directory (default: docs/images; --quick: a temp dir)")
    p.add_argument("--prefix", default="synthetic", help="output file prefix")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    args.argv = argv
    sizes = SCALES["quick" if args.quick else "full" if args.full else "default"]
    for key, value in sizes.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    for key in ("train_size", "test_size", "steps", "batch_size", "width", "bank_size", "jobs"):
        if getattr(args, key) < 1:
            p.error(f"--{key.replace('_', '-')} must be at least 1")
    if args.quick:
        args.jobs = 1
        args.threads = 1
    if args.out is None:
        args.out = tempfile.mkdtemp(prefix="synthetic-study-") if args.quick else str(DOCS_IMAGES)
    args.kinds = list(dict.fromkeys(args.kinds))
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    run(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
