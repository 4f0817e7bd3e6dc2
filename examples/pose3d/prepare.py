"""Extract the Human3.6M frames of the paper's protocol into the prepared format.

Example::

    python examples/pose3d/prepare.py --root /data/h36m --cameras /data/h36m/metadata.xml \
        --out data/h36m-prepared --workers 8

Resumable: rerun the same command after an interruption. ``--demo`` fabricates a tiny fake
release (a stick figure, four cameras) and prepares it, to try the pipeline without Human3.6M.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pose3d.cli import positive_int
from pose3d.h36m import TEST_SUBJECTS, TRAIN_SUBJECTS
from pose3d.prepared import PrepareOptions, prepare


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--root", type=Path, help="folder holding S1, S5, ... of the release")
    p.add_argument("--cameras", type=Path, help="metadata.xml or camera-parameters.json")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--train-subjects", nargs="+", default=list(TRAIN_SUBJECTS))
    p.add_argument("--test-subjects", nargs="+", default=list(TEST_SUBJECTS))
    p.add_argument("--test-step", type=positive_int, default=64, help="keep every Nth test frame")
    p.add_argument(
        "--motion-mm",
        type=float,
        default=30.0,
        help="adaptive subsampling of training frames: minimum joint motion (mm)",
    )
    p.add_argument(
        "--context", type=float, default=1.6, help="stored square side / person box's larger side"
    )
    p.add_argument(
        "--box-pixels",
        type=positive_int,
        default=256,
        help="downscale so the box's larger side is at most this many pixels",
    )
    p.add_argument("--jpeg-quality", type=int, default=95)
    p.add_argument("--workers", type=positive_int, default=1, help="videos in parallel")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start again if OUT holds a run with other settings",
    )
    p.add_argument(
        "--demo",
        action="store_true",
        help="write a tiny fake release to OUT/demo-release and prepare that",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.demo:
        from pose3d.synthetic import write_release

        args.root = args.out / "demo-release"
        write_release(args.root)
        args.cameras = args.root / "metadata.xml"
        args.train_subjects, args.test_subjects = ["S1"], ["S9", "S11"]
        print(f"wrote a fake release (not Human3.6M) to {args.root}", file=sys.stderr)
    if args.root is None or args.cameras is None:
        parser().error("--root and --cameras are required (or --demo)")
    options = PrepareOptions(
        train_subjects=tuple(args.train_subjects),
        test_subjects=tuple(args.test_subjects),
        test_step=args.test_step,
        train_motion_mm=args.motion_mm,
        context=args.context,
        box_pixels=args.box_pixels,
        jpeg_quality=args.jpeg_quality,
    )
    report = prepare(
        args.root,
        args.cameras,
        args.out / "prepared" if args.demo else args.out,
        options,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
