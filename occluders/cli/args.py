"""Argument types, options, errors and readers that the ``occluders`` subcommands share.

The types raise :class:`argparse.ArgumentTypeError`, so argparse reports them as
``occluders SUBCOMMAND: error: argument --NAME: MESSAGE`` after the subcommand's usage, exit
status 2. An option that several subcommands take is declared once here (``add_*_option``), so
it is spelled, typed and worded alike everywhere.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TextIO

import numpy as np


class CommandError(Exception):
    """An error the command reports as ``occluders: error: ...`` with exit status 2."""


# Pillow modes read as they are: grayscale, RGB, with alpha, 16-bit grayscale.
_AS_IS_MODES = {"L", "LA", "RGB", "RGBA", "I;16", "I;16L", "I;16B"}


def load_image(path: str) -> np.ndarray:
    """Read an image in its own dtype and channels (uint8 or uint16, (H, W) or (H, W, C)).

    Palette images give their colours (RGBA where they have transparency), 1-bit images uint8
    0/255, other modes (CMYK, YCbCr, floating point, ...) RGB.

    Raises
    ------
    CommandError
        If the file cannot be read as an image, or holds 32-bit integers outside 0..65535.
    """
    from PIL import Image

    try:
        with Image.open(path) as im:
            if im.mode in _AS_IS_MODES:
                image = np.asarray(im)
            elif im.mode == "I":  # 16-bit PNGs in some Pillow versions: int32 holding 0..65535
                image = np.asarray(im)
                if image.size and (image.min() < 0 or image.max() > 65535):
                    raise ValueError("32-bit integer images are not supported")
                image = image.astype(np.uint16)
            elif im.mode == "1":
                image = np.asarray(im.convert("L"))
            elif im.mode in ("P", "PA"):  # a palette: its colours (and transparency)
                image = np.asarray(im.convert("RGBA" if "transparency" in im.info else "RGB"))
            else:  # CMYK, YCbCr, HSV, LAB, floating point: shown as RGB
                image = np.asarray(im.convert("RGB"))
    except (OSError, ValueError, Image.DecompressionBombError) as e:
        raise CommandError(f"cannot read image {path!r}: {e}") from e
    return np.ascontiguousarray(image.astype(image.dtype.newbyteorder("=")))


def degree_message(text: str) -> str:
    """Return the message for a requested degree of occlusion outside [0, 1]."""
    return f"a degree must be in [0, 1]; got {text}"


def degree(text: str) -> float:
    """Parse a requested degree of occlusion: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(degree_message(text)) from None
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(degree_message(text))
    return value


def fill(text: str) -> str | float | dict:
    """Parse a fill: a named fill (:data:`occluders.core.fill.FILL_NAMES`), a number, or JSON.

    The JSON object is a parametrised fill's dict form, e.g. ``{"name": "blur", "sigma": 4}``
    (see :func:`occluders.core.fill.parse_fill`); it is checked here and returned as a dict.
    """
    from ..core.fill import FILL_NAMES, parse_fill

    if text in FILL_NAMES:
        return text
    if text.lstrip().startswith("{"):
        try:
            spec = json.loads(text)
            if not isinstance(spec, dict):
                raise ValueError(f"a fill in JSON must be an object; got {text!r}")
            parse_fill(spec)
        except (ValueError, TypeError) as e:
            raise argparse.ArgumentTypeError(f"bad fill {text}: {e}") from None
        return spec
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(
            f"a fill is one of {', '.join(FILL_NAMES)}, a number in the image's units, or a "
            f'JSON object such as \'{{"name": "blur", "sigma": 4}}\'; got {text!r}'
        )
    return value


FILL_HELP = (
    "black, white, mean, box_mean, random, random_per_shape, noise, gaussian, blur, a number "
    'in the image\'s units, or a JSON object such as \'{"name": "normalized", "value": 0}\''
)
"""The ``--fill`` options' description of their values."""


def shard_of(text: str) -> tuple[int, int]:
    """Parse a shard ``I/N``: two decimal integers, ``0 <= I < N`` (shard I of N, from 0)."""
    parts = text.split("/")
    if len(parts) == 2 and all(p.isascii() and p.isdigit() for p in parts):
        i, n = int(parts[0]), int(parts[1])
        if 0 <= i < n:
            return i, n
    raise argparse.ArgumentTypeError(
        f"a shard is I/N with 0 <= I < N (counted from 0, e.g. 0/4 ... 3/4); got {text!r}"
    )


def shard(text: str) -> tuple[int, int] | str:
    """Parse a shard ``I/N`` (see :func:`shard_of`), or ``auto`` (from torchrun's environment)."""
    if text == "auto":
        return text
    try:
        return shard_of(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"{e}, or auto") from None


def int_at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """Return an argument type that parses an integer of at least ``minimum``.

    With ``maximum``, the integer must also be at most that.
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (maximum is not None and value > maximum):
            if maximum is not None:
                what = f"an integer from {minimum} to {maximum}"
            elif minimum == 0:
                what = "a non-negative integer"
            else:
                what = f"an integer of at least {minimum}"
            raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
        return value

    parse.__name__ = "integer"  # how argparse names the type in its own messages
    return parse


seed = int_at_least(0)
"""Parse a random seed: a non-negative integer."""

count = int_at_least(1)
"""Parse a count (a batch size, a number of positions): an integer of at least 1."""

decimals = int_at_least(0)
"""Parse a number of decimals: a non-negative integer."""


def positive_float(text: str) -> float:
    """Parse a positive finite number (a radius, a length)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0 < value < math.inf):
        raise argparse.ArgumentTypeError(f"must be a positive number; got {text}")
    return value


positive_float.__name__ = "number"  # how argparse names the type in its own messages


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-progress`` (bars are shown only when stderr is a terminal)."""
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (one is shown when stderr is a terminal)",
    )


def add_fill_option(
    parser: argparse.ArgumentParser, of: str | None = None, *, several: bool = False
) -> None:
    """Add ``--fill`` (:func:`fill`; default black).

    ``of`` names what is filled, for the help (``"the geometric kinds"``); with ``several``,
    the option takes one or more fills and its value is a list.
    """
    what = "fill" if of is None else f"fill of {of}"
    more = "; several give one row per kind and fill" if several else ""
    parser.add_argument(
        "--fill",
        type=fill,
        nargs="+" if several else None,
        default=["black"] if several else "black",
        metavar="FILL",
        help=f"{what}: {FILL_HELP} (default: black){more}",
    )


def add_seed_option(parser: argparse.ArgumentParser, of: str) -> None:
    """Add ``--seed`` (:data:`seed`, default 0); ``of`` names what it seeds, for the help."""
    parser.add_argument("--seed", type=seed, default=0, help=f"seed of {of} (default: 0)")


def add_degrees_option(
    parser: argparse.ArgumentParser, default: Sequence[float], each: str = ""
) -> None:
    """Add ``--degrees D ...`` (:func:`degree` each) with ``default``.

    ``each`` says what each degree becomes, for the help (``"one column each"``).
    """
    shown = " ".join(f"{d:g}" for d in default)
    if len(default) > 4:
        shown = f"{default[0]:g} {default[1]:g} ... {default[-1]:g}"
    parser.add_argument(
        "--degrees",
        nargs="+",
        type=degree,
        default=list(default),
        metavar="D",
        help=f"requested degrees of occlusion in [0, 1]{', ' + each if each else ''} "
        f"(default: {shown})",
    )


def add_bank_option(parser: argparse.ArgumentParser, of: str) -> None:
    """Add ``--bank BANK``, a segment bank directory; ``of`` says what uses it, for the help."""
    parser.add_argument("--bank", metavar="BANK", help=f"segment bank directory for {of}")


def add_model_options(
    parser: argparse.ArgumentParser, *, predict_required: bool, error_help: str
) -> None:
    """Add DATA, ``--predict``, ``--error`` and ``--with-boxes``: the model and its dataset.

    ``error_help`` lists the errors the command accepts, and its default.
    """
    parser.add_argument("data", metavar="DATA", help="dataset JSON file (format: see below)")
    parser.add_argument(
        "--predict",
        metavar="MODULE:FUNCTION",
        required=predict_required,
        help="the model: FUNCTION(images) -> one prediction per image; MODULE may be a .py path "
        "(FUNCTION defaults to predict)",
    )
    parser.add_argument("--error", metavar="NAME", help=error_help)
    parser.add_argument(
        "--with-boxes", action="store_true", help="call FUNCTION(images, boxes) with the boxes"
    )


def add_batch_size_option(
    parser: argparse.ArgumentParser, default: int | None = 32, shown: str = "32"
) -> None:
    """Add ``--batch-size N`` (at least 1, default 32): images per call of the model.

    A command whose default depends on other options passes ``default=None`` and says what
    it is in ``shown``.
    """
    parser.add_argument(
        "--batch-size", type=count, default=default, help=f"images per call (default: {shown})"
    )


def add_failure_options(parser: argparse.ArgumentParser, units: str) -> None:
    """Add ``--on-failure``, ``--failure-error`` and ``--normalize`` (units: "the table's")."""
    from ..robustness.evaluate import FAILURE_MODES
    from ..robustness.metrics import NORMALIZERS

    parser.add_argument(
        "--on-failure",
        choices=FAILURE_MODES,
        default="count",
        help="a failed prediction (None, all NaN, or PredictionFailed raised): count it and "
        "average the error over the others (default), give it the error --failure-error "
        "(penalty), or stop (raise)",
    )
    parser.add_argument(
        "--failure-error",
        type=float,
        metavar="E",
        help=f"the error of a failed prediction with --on-failure penalty (in {units} units)",
    )
    parser.add_argument(
        "--normalize",
        choices=NORMALIZERS,
        help="divide errors by the box height, the box diagonal or each sample's 'scale'",
    )


def add_out_option(parser: argparse.ArgumentParser, default: str) -> None:
    """Add ``--out DIR`` (default ``./DEFAULT``) and ``--overwrite``: the ``ResultsDir`` rules."""
    parser.add_argument(
        "--out",
        default=default,
        help=f"output directory (default: ./{default}); written by this command only: an "
        "existing one must be empty or hold an earlier run's results",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace --out even if it holds other files (everything in it is removed)",
    )


def add_report_options(
    parser: argparse.ArgumentParser, quiet: str, precision: str = "1, or 3 with --normalize"
) -> None:
    """Add ``--precision``, ``--no-plot`` and ``--quiet``: how results are printed and plotted.

    ``quiet`` says what ``--quiet`` silences, ``precision`` what the default precision is.
    """
    parser.add_argument(
        "--precision",
        type=decimals,
        help=f"decimals of the printed errors (default: {precision})",
    )
    parser.add_argument(
        "--no-plot", action="store_true", help="write no plots (no matplotlib needed)"
    )
    parser.add_argument("--quiet", action="store_true", help=f"no {quiet}")


def add_aim_options(parser: argparse.ArgumentParser, of: str) -> None:
    """Add ``--aim JOINT ...``, ``--skeleton`` and ``--joint-radius R`` (see :func:`aim_of`)."""
    parser.add_argument(
        "--aim",
        nargs="+",
        metavar="JOINT",
        help=f"centre {of} on these joints of the keypoints: indices, joint names (left_knee, "
        "...) or groups (head, torso, arms, left_arm, right_arm, legs, left_leg, right_leg, "
        "all) of --skeleton",
    )
    parser.add_argument(
        "--skeleton",
        choices=("coco", "h36m"),
        default="coco",
        help="the names of --aim's joints: COCO-17 or Human3.6M-17 (default: coco)",
    )
    parser.add_argument(
        "--joint-radius",
        type=positive_float,
        metavar="R",
        help="with --aim: measure each degree on the aimed joints' neighbourhood, discs of R box "
        "heights, instead of the box",
    )


def aim_of(args: argparse.Namespace) -> Any:
    """Return the :class:`occluders.Aim` of ``--aim`` and ``--skeleton`` (None without --aim).

    Raises
    ------
    CommandError
        For ``--joint-radius`` without ``--aim``, or an unknown joint name.
    """
    if args.joint_radius is not None and args.aim is None:
        raise CommandError("--joint-radius measures the degree on the --aim joints: give --aim")
    if args.aim is None:
        return None
    from ..core.aim import Aim

    joints = [int(j) if j.isdigit() else j for j in args.aim]
    try:
        return Aim(joints, skeleton=args.skeleton)
    except ValueError as e:
        raise CommandError(f"--aim: {e}") from None


def bank_needed(what: str) -> CommandError:
    """Return the error for ``what`` (``"--kinds objects"``) given without ``--bank``."""
    return CommandError(
        f"{what} needs --bank BANK, a segment bank directory (make one with "
        "`occluders bank from-voc`, `from-coco` or `from-folder`)"
    )


def check_failure_options(args: argparse.Namespace) -> None:
    """Refuse ``--failure-error`` without ``--on-failure penalty``, and the converse."""
    if (args.failure_error is not None) != (args.on_failure == "penalty"):
        raise CommandError("--on-failure penalty needs --failure-error, and only it takes one")


def progress_enabled(no_progress: bool, stream: TextIO | None = None) -> bool:
    """Return whether to show a progress bar: on a terminal (``stream``, default stderr) only."""
    stream = sys.stderr if stream is None else stream
    if no_progress:
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def refuse_output_onto_input(
    out: str, inputs: Iterable[tuple[str, str | None]], option: str = "--out"
) -> None:
    """Refuse an output path that names the same file or directory as one of the inputs.

    Parameters
    ----------
    out : str
        The output path as the user gave it.
    inputs : iterable of (str, str or None)
        ``(name, path)`` of each input, named as in the usage (``"IMAGE"``, ``"--keypoints"``);
        a None path (an option not given) is skipped.
    option : str
        The output option's name, for the message.

    Raises
    ------
    ValueError
        If ``out`` is an input, however spelled: relative or absolute, through a symbolic link,
        or as another hard link to the same file.
    """
    for name, path in inputs:
        if path is None:
            continue
        try:
            same = os.path.samefile(out, path)
        except (OSError, ValueError):  # one of them is missing (or unnamable): not the same
            same = False
        if same:
            what = "directory" if os.path.isdir(path) else "file"
            raise ValueError(
                f"{option} {out!r} is the same {what} as {name} {path!r}; choose another {option}"
            )


__all__ = [
    "FILL_HELP",
    "CommandError",
    "add_bank_option",
    "add_batch_size_option",
    "add_degrees_option",
    "add_failure_options",
    "add_fill_option",
    "add_model_options",
    "add_out_option",
    "add_progress_option",
    "add_report_options",
    "add_seed_option",
    "bank_needed",
    "check_failure_options",
    "count",
    "decimals",
    "degree",
    "degree_message",
    "fill",
    "int_at_least",
    "load_image",
    "progress_enabled",
    "refuse_output_onto_input",
    "seed",
    "shard",
    "shard_of",
]
