"""The ``occluders sensitivity`` subcommand: where in the person box occlusion hurts a model.

It reads the same dataset JSON as ``occluders robustness`` (see
:mod:`occluders.cli.robustness`), loads ``--predict`` and ``--error`` the same way, and
follows the same rules for ``OUT`` (:mod:`occluders.cli.output`: checked before the
first prediction, filled aside and put in place in one step) and the same exit statuses: 0 on
success, 1 when every prediction failed, 2 for bad input, 3 when the model's own code raised.

It prints the number of predictions before the first one, then writes ``OUT/sensitivity.csv``
and ``OUT/sensitivity.npz`` (:class:`~occluders.robustness.SensitivityMap`), prints a summary
(the clean error, the cell where the occluder raises the error most, the largest failure
rate), and plots ``OUT/sensitivity.png`` (the map over the first sample's image; its numbers
in ``OUT/sensitivity_plot.csv``) and, for a per-keypoint error, ``OUT/sensitivity_joints.png``
(with ``OUT/sensitivity_joints.csv``).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import args as cli_args
from .args import CommandError
from .robustness import (
    EXIT_ALL_FAILED,
    EXIT_OK,
    EXIT_USER_CODE,
    NORMALIZE_UNITS,
    UNITS,
    UserCodeError,
    _guard,
    load_callable,
    load_dataset,
    source_files,
)

if TYPE_CHECKING:
    from ..robustness.cases import Sample
    from ..robustness.sensitivity import SensitivityMap

FILES = ("sensitivity.csv", "sensitivity.npz")
"""The results written before any plot."""


def _fraction(name: str) -> Callable[[str], float]:
    """Return an argument type that parses a number in (0, 1]."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not 0.0 < value <= 1.0:
            raise argparse.ArgumentTypeError(f"{name} must be a number in (0, 1]; got {text}")
        return value

    parse.__name__ = "number"
    return parse


def _run_sensitivity(args: argparse.Namespace) -> int:
    try:
        return _sensitivity(args)
    except UserCodeError as e:
        print(e.report(), file=sys.stderr)
        return EXIT_USER_CODE


def _check_args(args: argparse.Namespace) -> None:
    """Refuse what a command line can get wrong, in its own terms, before reading anything."""
    cli_args.check_failure_options(args)
    if args.kind == "objects" and args.bank is None:
        raise cli_args.bank_needed("--kind objects")
    if args.kind != "objects" and args.bank is not None:
        raise CommandError(f"--bank applies only to --kind objects, not --kind {args.kind}")
    if args.stride is not None and args.grid is not None:
        raise CommandError("give --stride or --grid, not both")
    if args.grid is not None and len(args.grid) > 2:
        raise CommandError("--grid takes N (N x N positions) or NY NX")


def _sensitivity(args: argparse.Namespace) -> int:
    from ..kinds.objects import Objects
    from ..robustness.metrics import keypoint_error, mpjpe
    from ..robustness.sensitivity import sensitivity, sensitivity_cost
    from .output import ResultsDir

    _check_args(args)
    images: list[Path] = []
    samples = load_dataset(args.data, images)
    progress = not args.quiet and cli_args.progress_enabled(args.no_progress)
    inputs: list[Any] = [args.data, *images]
    if args.bank is not None:
        inputs.append(args.bank)
    loaded = load_callable(args.predict)
    inputs += source_files(loaded)
    predict = _guard(loaded, "predict")
    has_keypoints = all(s.keypoints is not None for s in samples)
    error_name = args.error or "keypoints"
    error: Callable[..., Any]
    if error_name == "keypoints":
        if not has_keypoints:
            raise CommandError(
                "--error keypoints (the default) needs 'keypoints' in every sample; give "
                "--error mpjpe or --error MODULE:FUNCTION"
            )
        error = keypoint_error
    elif error_name == "mpjpe":
        error = mpjpe
    elif error_name == "none":
        raise CommandError(
            "--error none is not available here: a sensitivity map needs an error (keypoints, "
            "mpjpe or MODULE:FUNCTION)"
        )
    else:
        loaded_error = load_callable(error_name, default="error")
        inputs += source_files(loaded_error)
        error = _guard(loaded_error, "error function")
    # The bank is opened (and checked) before the cost line and the first prediction.
    bank = None if args.bank is None else Objects(args.bank, split="test")
    grid = None if args.grid is None else tuple(args.grid)
    cost = sensitivity_cost(len(samples), size=args.size, stride=args.stride, grid=grid)
    # Every check of OUT before the first prediction: a bad --out costs no model time.
    with ResultsDir(args.out, overwrite=args.overwrite, inputs=inputs) as out:
        if not args.quiet:
            print(cost, flush=True)
        smap = sensitivity(
            predict, samples, error, kind=args.kind, size=args.size, stride=args.stride,
            grid=grid, bank=bank, fill=args.fill, batch_size=args.batch_size,
            seed=args.seed, on_failure=args.on_failure, failure_error=args.failure_error,
            normalize=args.normalize, with_boxes=args.with_boxes, progress=progress,
        )  # fmt: skip
        smap.to_csv(out.path("sensitivity.csv"))
        smap.to_npz(out.path("sensitivity.npz"))
        every_failed = bool(smap.clean_failure == 1.0 and (smap.failure == 1.0).all())
        plots = [] if every_failed or args.no_plot else ["sensitivity.png", "sensitivity_plot.csv"]
        if plots and smap.joints:
            plots += ["sensitivity_joints.png", "sensitivity_joints.csv"]
        meta = {
            "command": "sensitivity", "data": str(args.data), "kind": args.kind,
            "size": args.size, "grid": list(smap.shape), "seed": args.seed,
        }  # fmt: skip
        out.install(meta, later=plots)
    unit = NORMALIZE_UNITS.get(args.normalize) or UNITS.get(error_name)
    if not args.quiet or every_failed:
        for note in smap.notes:
            print(note)
        precision = args.precision if args.precision is not None else (3 if args.normalize else 1)
        print(summary(smap, unit, precision))
        print("wrote " + ", ".join(str(out.path(name)) for name in FILES))
    if every_failed:
        print(
            "occluders: error: every prediction failed, so there is no error to map and no "
            "plot; check the model on the clean images first",
            file=sys.stderr,
        )
        return EXIT_ALL_FAILED
    if plots:
        written = _plots(smap, samples[0], out.out, unit)
        if written and not args.quiet:
            print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK


def summary(smap: SensitivityMap, unit: str | None = None, precision: int = 1) -> str:
    """Return a few lines on a map: the clean error, the peak increase and failure rate.

    ``unit`` is the error's unit (e.g. ``"px"``), ``precision`` the decimals of the errors.
    """
    digits = precision
    u = f" {unit}" if unit else ""
    rows, cols = smap.shape
    lines = [
        f"{smap.kind} occluder of size {smap.size:g} (side as a fraction of the square root "
        f"of the box area) at {rows} x {cols} positions, {smap.samples} samples",
        f"clean error: {smap.clean_error:.{digits}f}{u}"
        + (f" ({smap.clean_failure:.1%} failed)" if smap.clean_failure else ""),
    ]
    y, x, rise = smap.peak("increase")
    if math.isfinite(rise):
        r, c = int(abs(smap.y - y).argmin()), int(abs(smap.x - x).argmin())
        lines.append(
            f"largest error increase: {rise:+.{digits}f}{u} (error {smap.error[r, c]:.{digits}f}"
            f"{u}) with the occluder centred at x={x:.3g}, y={y:.3g} of the box (0 is its "
            "left/top edge, 1 its right/bottom edge)"
        )
    fy, fx, rate = smap.peak("failure")
    if math.isfinite(rate) and rate > 0:
        lines.append(f"largest failure rate: {rate:.1%} at x={fx:.3g}, y={fy:.3g} of the box")
    return "\n".join(lines)


def _plots(smap: SensitivityMap, sample: Sample, out: Path, unit: str | None) -> list[Path]:
    from ..robustness.plots import MissingMatplotlib
    from ..robustness.sensitivity_plots import plot_sensitivity, plot_sensitivity_joints

    try:
        written = list(
            plot_sensitivity(
                smap,
                out / "sensitivity.png",
                sample.image,
                sample.bbox,
                unit=unit,
                csv=out / "sensitivity_plot.csv",
            )
        )
        if smap.joints:
            written += plot_sensitivity_joints(smap, out / "sensitivity_joints.png", unit=unit)
    except MissingMatplotlib:
        print(
            "occluders: warning: matplotlib is not installed, so no plots were made "
            "(pip install matplotlib)",
            file=sys.stderr,
        )
        return []
    return written


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sensitivity`` subcommand."""
    from ..robustness.sensitivity import SENSITIVITY_KINDS

    p = subparsers.add_parser(
        "sensitivity",
        help="map where in the person box an occluder raises a model's error",
        description=(
            "Slide one occluder (a square, a disc or an object segment) over a grid of "
            "positions covering each sample's person box, run the model on every occluded "
            "image and on the clean ones, and write the mean error per position (overall and "
            "per joint), the failure rate and a map over the first sample's image."
        ),
        epilog=(
            'DATA is the JSON file of `occluders robustness`: {"samples": [{"image": '
            '"a.jpg", "bbox": [x0, y0, x1, y1], "keypoints": [[x, y], ...]}, ...]}. Exit '
            "status: 0 on success, 1 when every prediction failed, 2 for bad input, 3 when "
            "the model's code raised. See docs/sensitivity.md."
        ),
    )
    cli_args.add_model_options(
        p,
        predict_required=True,
        error_help="keypoints (pixel distance to the sample keypoints; the default), mpjpe "
        "(distance per joint to the sample's target joints), or MODULE:FUNCTION with "
        "FUNCTION(prediction, sample) -> number or one per keypoint",
    )
    p.add_argument(
        "--kind",
        choices=SENSITIVITY_KINDS,
        default="square",
        help="the occluder: a filled square (default), a disc of the same area, or an object "
        "segment from --bank",
    )
    cli_args.add_bank_option(p, "--kind objects (its test split is used)")
    p.add_argument(
        "--size",
        type=_fraction("--size"),
        default=0.2,
        metavar="F",
        help="the occluder's side as a fraction of the square root of the box area, in (0, 1] "
        "(default: 0.2, i.e. 4%% of the box)",
    )
    p.add_argument(
        "--stride",
        type=_fraction("--stride"),
        metavar="F",
        help="step between positions as a fraction of the box width and height: ceil(1/F) "
        "positions per axis (default: half of --size)",
    )
    p.add_argument(
        "--grid",
        nargs="+",
        type=cli_args.count,
        metavar="N",
        help="positions per axis instead of --stride: N, or NY NX",
    )
    cli_args.add_fill_option(p, "the square and disc")
    cli_args.add_seed_option(p, "the random draws")
    cli_args.add_batch_size_option(p)
    cli_args.add_failure_options(p, "the map's")
    cli_args.add_out_option(p, "sensitivity")
    cli_args.add_report_options(p, "progress bar, no cost line and no summary")
    cli_args.add_progress_option(p)
    p.set_defaults(func=_run_sensitivity)


__all__ = ["FILES", "add_parser", "summary"]
