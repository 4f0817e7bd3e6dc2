"""Controlled experiments behind the study: one training run per call, one JSON line per run.

Each ``trial`` trains one model with one setting and measures its MPJPE (mm) on the clean test
set, on the clean *training* images (the generalisation gap shows whether the model overfits),
and on the test set occluded by each kind at a few degrees. ``table`` gathers the JSON files of
a directory into a markdown table. Run from the repository root, e.g.::

    python examples/synthetic_pose/experiments.py trial --kind circles --train-size 1000 \\
        --steps 1500 --json /tmp/runs/circles.json
    python examples/synthetic_pose/experiments.py table /tmp/runs

Everything a trial draws comes from its seeds (``--seed``: model, batches and augmentation;
``--data-seed``: the training images; the test set is fixed by ``--test-seed``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from occluders.atomic import atomic_path
from synthetic_pose import robust
from synthetic_pose.augment import TRAIN_KINDS, augmentation
from synthetic_pose.data import hidden_joints, make_set
from synthetic_pose.model import SCHEDULES, make_model, predictor, train
from synthetic_pose.objects import build_object_bank

TRIAL_DEGREES = (0.0, 0.1, 0.3, 0.5)
HARD_HIDDEN = 5
"""A clean test image is *self-occluded* when at least this many joints are hidden by nearer body
parts (:func:`data.hidden_joints`; about a fifth of the images)."""
EASY_HIDDEN = 1
"""... and nearly unoccluded when at most this many are."""


def cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (s)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else float("nan")


def trial(args: argparse.Namespace) -> dict:
    """Train and evaluate one setting; return the result row."""
    t0, c0 = time.perf_counter(), cpu_seconds()
    torch.set_num_threads(args.threads)
    bank = Path(args.bank)
    if not (bank / "bank.json").is_file():
        build_object_bank(bank, seed=args.bank_seed)
    train_set = make_set(args.train_size, seed=1000 + args.data_seed)
    test_set = make_set(args.test_size, seed=2000 + args.test_seed)
    policy = augmentation(args.kind, bank, p=args.p, degree=(args.degree_lo, args.degree_hi))
    model = make_model(args.seed, width=args.width)
    log = train(
        model, train_set, args.steps, batch_size=args.batch_size, lr=args.lr, augment=policy,
        seed=args.seed, schedule=args.schedule, progress=False,
    )  # fmt: skip
    predict = predictor(model)
    kinds = robust.test_kinds(bank)
    table = robust.evaluate(predict, test_set, kinds, TRIAL_DEGREES, seed=args.test_seed + 3)
    seen = make_set(min(args.test_size, args.train_size), seed=1000 + args.data_seed)
    train_table = robust.evaluate(predict, seen, kinds[:1], (0.0,), seed=0)
    clean = robust.clean_errors(table, len(test_set))
    hidden = np.array([hidden_joints(test_set.joints[i], test_set.K[i]).sum()
                       for i in range(len(test_set))])  # fmt: skip
    occluded = {
        k: float(np.mean([table.get(k, d).mean for d in TRIAL_DEGREES if d > 0])) for k, _ in kinds
    }
    row = {
        "setting": {
            k: getattr(args, k)
            for k in (
                "kind",
                "train_size",
                "steps",
                "batch_size",
                "lr",
                "schedule",
                "width",
                "p",
                "degree_lo",
                "degree_hi",
                "seed",
                "data_seed",
                "test_seed",
                "test_size",
            )
        },
        "epochs": round(args.steps * args.batch_size / args.train_size, 1),
        "clean_mm": table.get(kinds[0][0], 0.0).mean,
        "clean_sem_mm": table.get(kinds[0][0], 0.0).std / np.sqrt(args.test_size),
        "clean_self_occluded_mm": _mean(clean[hidden >= HARD_HIDDEN]),
        "clean_unoccluded_mm": _mean(clean[hidden <= EASY_HIDDEN]),
        "self_occluded_fraction": float((hidden >= HARD_HIDDEN).mean()),
        "train_clean_mm": train_table.get(kinds[0][0], 0.0).mean,
        "occluded_mm": occluded,
        "occluded_mean_mm": float(np.mean(list(occluded.values()))),
        "final_loss_m": log.losses[-1],
        "wall_s": round(time.perf_counter() - t0, 1),
        "cpu_s": round(cpu_seconds() - c0, 1),
        "threads": args.threads,
        "load_average": os.getloadavg(),
    }
    if args.json:
        with atomic_path(args.json) as tmp:
            Path(tmp).write_text(json.dumps(row) + "\n", encoding="utf-8")
    print(json.dumps(row))
    return row


def _mm(value: float | None, digits: int = 1) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def study_rows(
    directory: str | Path, kinds: Sequence[str] = ("none", "mixture"), prefix: str = "synthetic"
) -> list[dict]:
    """Rows in the trials' format for models of a study run (``study.py --out DIRECTORY``).

    A trial with the study's settings trains the same model (same seeds, data and batches) and
    tests it on the same images; these rows take its numbers from the study's outputs instead of
    training it again. Their CPU time is not known per model (NaN).
    """
    directory = Path(directory)
    summary = json.loads((directory / f"{prefix}_summary.json").read_text(encoding="utf-8"))
    st = summary["settings"]
    rows = []
    for kind in kinds:
        t = robust.load_table(directory / f"{prefix}_table_{kind}.csv")
        occluded = {
            k: float(np.mean([t.get(k, d).mean for d in TRIAL_DEGREES if d > 0])) for k in t.kinds
        }
        clean = summary["clean"][kind]
        rows.append({
            "setting": {"kind": kind, "train_size": st["train_size"], "steps": st["steps"],
                        "batch_size": st["batch_size"], "lr": st["lr"], "schedule": "cosine",
                        "width": st["width"], "p": st["p"] if kind != "none" else 0.5,
                        "degree_lo": 0.0, "degree_hi": 0.7, "seed": st["seed"],
                        "data_seed": st["seed"], "test_seed": st["seed"],
                        "test_size": st["test_size"]},
            "epochs": summary["epochs"], "clean_mm": clean["clean_mm"],
            "clean_sem_mm": clean["sem_mm"], "clean_self_occluded_mm": clean["self_occluded_mm"],
            "train_clean_mm": clean["train_clean_mm"], "occluded_mm": occluded,
            "occluded_mean_mm": float(np.mean(list(occluded.values()))),
            "final_loss_m": summary["final_train_loss_m"][kind],
            "wall_s": summary["train_seconds"][kind], "cpu_s": float("nan"),
        })  # fmt: skip
    return rows


def table(
    directory: str | Path, vary: Sequence[str], extra: Sequence[dict] = (), match: str = "*"
) -> str:
    """Markdown table of the trials in ``directory`` (JSON files matching ``match``) and the
    ``extra`` rows, sorted by the ``vary`` settings."""
    rows = [json.loads(p.read_text()) for p in sorted(Path(directory).glob(f"{match}.json"))]
    rows += list(extra)
    if not rows:
        raise ValueError(f"no trial results (*.json) in {str(directory)!r}")

    def key(r: dict) -> tuple:
        values = [r["setting"][v] for v in vary]
        return (*((0, v, "") if isinstance(v, int | float) else (1, 0, str(v)) for v in values),
                r["setting"]["kind"])  # fmt: skip

    rows.sort(key=key)
    heads = [*vary, "kind", "epochs", "train clean", "test clean (± s.e.)", "clean, self-occl.",
             "occluded 10-50%", "final loss (m)", "wall / CPU (s)"]  # fmt: skip
    out = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in rows:
        s = r["setting"]
        cells = [*(str(s[v]) for v in vary), s["kind"], f"{r['epochs']:g}",
                 f"{r['train_clean_mm']:.1f}", f"{r['clean_mm']:.1f} ± {r['clean_sem_mm']:.1f}",
                 _mm(r.get("clean_self_occluded_mm")), f"{r['occluded_mean_mm']:.1f}",
                 f"{r['final_loss_m']:.4f}",
                 f"{r['wall_s']:.0f} / {_mm(r['cpu_s'], 0)}"]  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("trial", help="train and evaluate one setting")
    t.add_argument("--kind", choices=TRAIN_KINDS, default="none")
    t.add_argument("--train-size", type=int, default=1000)
    t.add_argument("--steps", type=int, default=1500)
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--schedule", choices=SCHEDULES, default="cosine")
    t.add_argument("--width", type=int, default=32)
    t.add_argument("--p", type=float, default=0.5)
    t.add_argument("--degree-lo", type=float, default=0.0)
    t.add_argument("--degree-hi", type=float, default=0.7)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--data-seed", type=int, default=0)
    t.add_argument("--test-seed", type=int, default=0)
    t.add_argument("--test-size", type=int, default=400)
    t.add_argument("--bank", default="/tmp/synthetic_pose_bank")
    t.add_argument("--bank-seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--json", help="write the result row here")
    g = sub.add_parser("table", help="markdown table of a directory of trial results")
    g.add_argument("directory")
    g.add_argument("--vary", nargs="*", default=[], help="setting columns to show first")
    g.add_argument("--match", default="*", help="glob of the JSON names, without .json")
    g.add_argument("--study", help="also the none and mixture models of this study output")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    args = parse_args(argv)
    if args.command == "trial":
        trial(args)
    else:
        extra = study_rows(args.study) if args.study else ()
        print(table(args.directory, args.vary, extra, args.match))
    return 0


if __name__ == "__main__":
    sys.exit(main())
