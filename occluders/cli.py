"""The ``occluders`` command line.

Subcommands register themselves through an ``add_parser(subparsers)`` function in their module;
:data:`SUBCOMMAND_MODULES` lists those modules, in the order ``--help`` shows them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

import numpy as np
from PIL import Image

from .shapes import GEOMETRIC_KINDS

SUBCOMMAND_MODULES = ("occluders.cli", "occluders.bank_cli", "occluders.robustness.cli")
"""Modules whose ``add_parser`` adds a subcommand."""


class CommandError(Exception):
    """An error the command reports as ``occluders: error: ...`` with exit status 2."""


def _load_image(path: str) -> np.ndarray:
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, ValueError) as e:
        raise CommandError(f"cannot read image {path!r}: {e}") from e


def make_row_occluders(
    names: Sequence[str], fill: str | float, bank: str | None = None
) -> list[tuple[str, object]]:
    """Build the preview rows, ``(label, occluder)``, with :func:`occluders.build_occluder`.

    ``objects`` needs a segment ``bank``; with a bank, the mixture includes objects too.
    """
    import occluders as occ

    return [(name, occ.build_occluder(name, bank=bank, fill=fill)) for name in names]


def _fill_arg(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


def _load_keypoints(path: str) -> np.ndarray:
    from .preview import load_keypoints

    try:
        return load_keypoints(path)
    except (OSError, ValueError) as e:
        raise CommandError(f"cannot read keypoints {path!r}: {e}") from e


def _run_preview(args: argparse.Namespace) -> int:
    from .atomic import write_image
    from .preview import default_image, pipeline_grid, preview_grid

    if args.image is None:
        image, box = default_image()
        bbox = args.bbox if args.bbox is not None else box
    else:
        image, bbox = _load_image(args.image), args.bbox
    keypoints = None if args.keypoints is None else _load_keypoints(args.keypoints)
    if args.albumentations is not None:
        if args.kinds is not None or args.bank is not None:
            raise CommandError("--kinds and --bank do not apply to --albumentations previews")
        if args.samples < 1:
            raise CommandError("--samples must be at least 1")
        from .preview import load_pipeline

        pipeline = load_pipeline(args.albumentations)
        grid = pipeline_grid(
            image,
            pipeline,
            samples=args.samples,
            seed=args.seed,
            cell=args.cell,
            bbox=bbox,
            keypoints=keypoints,
            show_mask=args.show_mask,
        )
        write_image(args.out, grid)
        print(f"wrote {args.out}: {args.samples} sample(s) of {args.albumentations}")
        return 0
    kinds = args.kinds
    if kinds is None:
        kinds = [*GEOMETRIC_KINDS, *(["objects"] if args.bank else []), "mixture"]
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
    )
    write_image(args.out, grid)
    print(f"wrote {args.out}: {len(rows)} kind(s) x {len(args.degrees)} degree(s)")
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
    p.add_argument(
        "--bank",
        metavar="BANK",
        help="segment bank directory for the objects kind (see `occluders voc extract`)",
    )
    p.add_argument(
        "--degrees",
        nargs="+",
        type=float,
        default=[0.1, 0.3, 0.5, 0.7],
        metavar="D",
        help="target degrees of occlusion in [0, 1], one column each (default: 0.1 0.3 0.5 0.7)",
    )
    p.add_argument(
        "--fill",
        type=_fill_arg,
        default="black",
        help="fill: black, white, mean, random, noise or a number (default: black)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument(
        "--cell", type=int, default=256, help="longer side of each cell in pixels (default: 256)"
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
        "--albumentations",
        metavar="PIPELINE",
        help="preview a pipeline saved with albumentations.save (.yaml/.yml or .json) instead "
        "of the kinds: the input and --samples outputs, with the person box as its bboxes",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=4,
        help="outputs to show with --albumentations (default: 4)",
    )
    p.set_defaults(func=_run_preview)


def build_parser() -> argparse.ArgumentParser:
    """Return the parser of the ``occluders`` command with every subcommand."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="occluders",
        description="Synthetic-occlusion data augmentation with exact degree-of-occlusion control.",
    )
    parser.add_argument("--version", action="version", version=f"occluders {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if hasattr(args, "cell") and args.cell < 16:
        parser.error("--cell must be at least 16")
    try:
        return args.func(args)
    except (CommandError, ValueError, TypeError, OSError) as e:
        print(f"occluders: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["CommandError", "add_parser", "build_parser", "main"]
