"""The ``occluders preview`` subcommand: a grid of occluded versions of an image.

The grids are drawn by :func:`occluders.preview.preview_grid` (rows: kinds, columns: degrees)
and :func:`occluders.preview.pipeline_grid` (a saved albumentations pipeline's outputs).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..kinds.geometric import GEOMETRIC_KINDS
from . import args as cli_args
from .args import CommandError, load_image, progress_enabled


def _fill_label(fill: object) -> str:
    """Return a short row label for a fill: ``blur(sigma=4)`` for its dict form."""
    if isinstance(fill, dict):
        args = ", ".join(f"{k}={v}" for k, v in fill.items() if k != "name")
        return f"{fill.get('name')}({args})"
    return str(fill)


def make_row_occluders(
    names: Sequence[str],
    fill: str | float | dict | Sequence[str | float | dict],
    bank: str | None = None,
) -> list[tuple[str, object]]:
    """Build the preview rows, ``(label, occluder)``, with :func:`occluders.build_occluder`.

    ``fill`` is one fill, or several: then each kind has one row per fill, labelled
    ``"KIND FILL"`` (``objects`` and ``people`` paint their segments, so they have one row).
    ``objects`` needs a segment ``bank`` and ``people`` a people bank; with a bank, the mixture
    includes objects too.
    """
    import occluders as occ

    fills = list(fill) if isinstance(fill, list | tuple) else [fill]
    rows: list[tuple[str, object]] = []
    for name in names:
        if name == "people":  # pastes the bank's people, whatever the fill
            rows.append((name, occ.People(bank) if bank is not None else occ.build_occluder(name)))
            continue
        for f in fills[:1] if name == "objects" else fills:
            label = name if len(fills) == 1 or name == "objects" else f"{name} {_fill_label(f)}"
            rows.append((label, occ.build_occluder(name, bank=bank, fill=f)))
    return rows


def _load_keypoints(path: str) -> np.ndarray:
    from ..preview import load_keypoints

    try:
        return load_keypoints(path)
    except (OSError, ValueError) as e:
        raise CommandError(f"cannot read keypoints {path!r}: {e}") from e


def _load_region(path: str, image: np.ndarray, bbox: Any) -> np.ndarray:
    """Read ``--region``: a mask image of IMAGE's size whose non-zero pixels are the person."""
    from ..core.occluder import prepare_region

    mask = np.asarray(load_image(path))
    region = (mask != 0).any(axis=2) if mask.ndim == 3 else mask != 0
    if region.shape != image.shape[:2]:
        raise CommandError(
            f"--region {path}: the mask must have the image's size {image.shape[1]}x"
            f"{image.shape[0]} (width x height); got {region.shape[1]}x{region.shape[0]}"
        )
    try:
        prepare_region(image, bbox, region)
    except ValueError as e:
        raise CommandError(f"--region {path}: {e}") from None
    return region


def _check_output_directory(out: str) -> None:
    parent = Path(out).parent
    if parent.exists() and not parent.is_dir():
        raise CommandError(f"cannot write {out!r}: {str(parent)!r} is a file, not a directory")
    if not parent.is_dir():
        raise CommandError(f"cannot write {out!r}: the directory {str(parent)!r} does not exist")


def _check_preview_out(args: argparse.Namespace) -> None:
    """Refuse an ``--out`` the grid cannot be written to, before any work is done."""
    from ..atomic import image_format

    out = args.out
    cli_args.refuse_output_onto_input(
        out,
        [
            ("IMAGE", args.image),
            ("--keypoints", args.keypoints),
            ("--region", args.region),
            ("--albumentations", args.albumentations),
            ("--bank", args.bank),
        ],
    )
    _check_output_directory(out)
    if os.path.isdir(out):
        example = os.path.join(out, "preview.png")
        raise CommandError(
            f"cannot write {out!r}: it is a directory (--out takes an image file name, "
            f"e.g. {example!r})"
        )
    image_format(out)


FRAMES = 14
"""Frames of a ``--video`` preview's clips by default."""

DEGREES = [0.1, 0.3, 0.5, 0.7]
"""The preview grid's default degrees, one column each."""

VIDEO_KINDS = ["circles", "rectangles", "bars"]
"""The kinds of ``--video`` previews by default, one column each."""


def _run_video(args: argparse.Namespace, image: np.ndarray, bbox: Any) -> int:
    """Write ``--video``: an animated GIF, rows the motions, columns the kinds."""
    from ..preview import preview_clip, preview_clip_of, write_gif
    from ..video import MOTIONS

    if Path(args.out).suffix.lower() != ".gif":
        raise CommandError(
            f"--video writes an animated GIF: give --out a .gif name; got {args.out!r}"
        )
    refused = [
        name
        for name, given in (
            ("--albumentations", args.albumentations), ("--region", args.region),
            ("--keypoints", args.keypoints), ("--aim", args.aim), ("--samples", args.samples),
        )
        if given is not None
    ]  # fmt: skip
    if refused:
        raise CommandError(f"{', '.join(refused)} do(es) not apply to --video previews")
    kinds = VIDEO_KINDS if args.kinds is None else args.kinds
    for needs_bank in ("objects", "people"):
        if needs_bank in kinds and args.bank is None:
            raise cli_args.bank_needed(f"--kinds {needs_bank}")
    if "people" in kinds:
        raise CommandError("--video: the people kind does not occlude clips; choose another kind")
    cell = 160 if args.cell is None else args.cell
    box = bbox if bbox is not None else (0, 0, image.shape[1], image.shape[0])
    clip, boxes = preview_clip_of(image, box, frames=args.frames, cell=cell)
    degree = 0.3 if args.degrees == DEGREES else args.degrees[0]
    fill = args.fill[0] if isinstance(args.fill, list) else args.fill
    rows = make_row_occluders(kinds, fill, args.bank)
    grids = preview_clip(clip, boxes, rows, MOTIONS, degree, args.seed, show_mask=args.show_mask)
    write_gif(args.out, grids)
    print(
        f"wrote {args.out}: {len(MOTIONS)} motions x {len(rows)} kind(s), {args.frames} frames "
        f"at degree {degree:g}"
    )
    return 0


def _run_preview(args: argparse.Namespace) -> int:
    from ..atomic import write_image
    from ..preview import default_image, pipeline_grid, preview_grid

    _check_preview_out(args)
    if args.image is None:
        image, box = default_image()
        bbox = args.bbox if args.bbox is not None else box
    else:
        image, bbox = load_image(args.image), args.bbox
    if args.video:
        return _run_video(args, image, bbox)
    if args.frames != FRAMES:
        raise CommandError("--frames applies only to --video previews")
    if args.cell is None:
        args.cell = 256
    keypoints = None if args.keypoints is None else _load_keypoints(args.keypoints)
    region = None if args.region is None else _load_region(args.region, image, bbox)
    aim = cli_args.aim_of(args)
    if aim is not None and keypoints is None:
        raise CommandError("--aim centres the occluders on joints of --keypoints: give --keypoints")
    if args.joint_radius is not None and region is not None:
        raise CommandError("--joint-radius measures on the --aim joints: not with --region")
    progress = progress_enabled(args.no_progress)
    if args.albumentations is not None:
        if any(v is not None for v in (args.kinds, args.bank, args.region, args.aim)):
            raise CommandError(
                "--kinds, --bank, --region and --aim do not apply to --albumentations previews"
            )
        from ..preview import load_pipeline

        samples = 4 if args.samples is None else args.samples

        pipeline = load_pipeline(args.albumentations)
        grid = pipeline_grid(
            image,
            pipeline,
            samples=samples,
            seed=args.seed,
            cell=args.cell,
            bbox=bbox,
            keypoints=keypoints,
            show_mask=args.show_mask,
            progress=progress,
        )
        write_image(args.out, grid)
        print(f"wrote {args.out}: {samples} sample(s) of {args.albumentations}")
        return 0
    if args.samples is not None:
        raise CommandError(
            "--samples applies only to --albumentations previews (the kinds grid shows one "
            "cell per kind and degree: choose them with --kinds and --degrees)"
        )
    kinds = args.kinds
    if kinds is None:
        kinds = [*GEOMETRIC_KINDS, *(["objects"] if args.bank else []), "mixture"]
    for needs_bank in ("objects", "people"):
        if needs_bank in kinds and args.bank is None:
            raise cli_args.bank_needed(f"--kinds {needs_bank}")
    rows = make_row_occluders(kinds, args.fill, args.bank)
    grid = preview_grid(
        image,
        bbox,
        rows,
        args.degrees,
        seed=args.seed,
        cell=args.cell,
        show_mask=args.show_mask,
        keypoints=keypoints,
        progress=progress,
        region=region,
        aim=aim,
        joint_radius=args.joint_radius,
    )
    write_image(args.out, grid)
    what = f"{len(rows)} kind(s)" if len(args.fill) == 1 else f"{len(rows)} row(s) of kind and fill"
    print(f"wrote {args.out}: {what} x {len(args.degrees)} degree(s)")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``preview`` subcommand."""
    import occluders as occ

    kinds = [*occ.kind_names(), "mixture"]
    p = subparsers.add_parser(
        "preview",
        help="write a grid of occluded versions of an image (rows: kinds, columns: degrees)",
        description=(
            "Occlude an image with each kind at each degree and write one grid image: rows are "
            "kinds, columns are target degrees, every cell shows the person box and the achieved "
            "degree. With --albumentations, show a saved pipeline's outputs instead. Without "
            "IMAGE, uses scikit-image's astronaut photograph and its person box."
        ),
    )
    p.add_argument("image", nargs="?", metavar="IMAGE", help="image file (default: astronaut)")
    p.add_argument(
        "--bbox",
        nargs=4,
        type=float,
        metavar=("X0", "Y0", "X1", "Y1"),
        help="person box in pixels, x1 and y1 exclusive (default: the whole image, or the "
        "astronaut's box)",
    )
    p.add_argument(
        "--kinds",
        nargs="+",
        default=None,
        choices=kinds,
        metavar="KIND",
        help=f"kinds to show, one row each; choose from {', '.join(kinds)} "
        "(default: the geometric kinds, objects if --bank is given, and their mixture)",
    )
    cli_args.add_bank_option(p, "the objects kind (see `occluders bank from-voc`)")
    cli_args.add_degrees_option(
        p, DEGREES, each="one column each; with --video the first is the clips' (default 0.3)"
    )
    cli_args.add_fill_option(p, several=True)
    cli_args.add_seed_option(p, "the occluders' random draws")
    p.add_argument(
        "--cell",
        type=cli_args.int_at_least(16, maximum=4096),
        default=None,
        help="longer side of each cell in pixels, 16 to 4096 (default: 256; 160 with --video)",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="write an animated GIF of clips instead (--out NAME.gif): the person box drifting "
        "2 pixels per frame over the image, occluded by each motion (rows) and kind (columns: "
        "--kinds, default "
        f"{' '.join(VIDEO_KINDS)}), every frame labelled with its achieved degree",
    )
    p.add_argument(
        "--frames",
        type=cli_args.int_at_least(2, maximum=240),
        default=FRAMES,
        help=f"frames of the --video clips, 2 to 240 (default: {FRAMES})",
    )
    p.add_argument("--out", default="preview.png", help="output image file (default: preview.png)")
    p.add_argument(
        "--show-mask",
        action="store_true",
        help="tint the occluded pixels (the occlusion mask) in magenta",
    )
    p.add_argument(
        "--keypoints",
        metavar="FILE",
        help="keypoints to draw, in pixels of IMAGE: JSON rows [x, y(, v)], a flat COCO list "
        "x1, y1, v1, ..., or an object with 'keypoints'; or CSV lines x,y(,v). Visible ones are "
        "cyan dots, occluded ones red crosses; v = 0 is not drawn",
    )
    p.add_argument(
        "--region",
        metavar="MASK",
        help="a mask image of IMAGE's size whose non-zero pixels are the person: each degree "
        "is then of the mask's pixels, its outline drawn in yellow (the shapes are placed "
        "over --bbox, or over the mask's bounding box)",
    )
    cli_args.add_aim_options(p, "the occluders (with --keypoints)")
    p.add_argument(
        "--albumentations",
        metavar="PIPELINE",
        help="preview a pipeline saved with albumentations.save (.yaml/.yml or .json) instead "
        "of the kinds: the input and --samples outputs, with the person box as its bboxes",
    )
    p.add_argument(
        "--samples",
        type=cli_args.count,
        default=None,
        help="outputs to show with --albumentations (default: 4)",
    )
    cli_args.add_progress_option(p)
    p.set_defaults(func=_run_preview)


__all__ = ["add_parser", "make_row_occluders"]
