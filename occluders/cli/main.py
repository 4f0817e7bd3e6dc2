"""The parser of the ``occluders`` command and :func:`main`.

Each subcommand lives in a module of this package with an ``add_parser(subparsers)`` function;
:data:`SUBCOMMAND_MODULES` lists those modules, in the order ``--help`` shows them. The modules
are imported when the parser is built, so ``import occluders.cli`` stays light.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .args import CommandError

SUBCOMMAND_MODULES = (
    "occluders.cli.preview",
    "occluders.cli.bank",
    "occluders.cli.robustness",
    "occluders.cli.sensitivity",
)
"""Modules whose ``add_parser`` adds a subcommand."""


def build_parser() -> argparse.ArgumentParser:
    """Return the parser of the ``occluders`` command with every subcommand."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="occluders",
        description="Synthetic-occlusion data augmentation with exact degree-of-occlusion control.",
    )
    parser.add_argument("--version", action="version", version=f"occluders {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(subparsers)
    return parser


def _route(argv: list[str]) -> list[str]:
    """Return ``argv`` with the nested commands whose parsers are flat spelled their way."""
    from .robustness import MERGE_COMMAND

    if argv[:2] == ["robustness", "merge"]:  # a subcommand of robustness, whose DATA is positional
        return [MERGE_COMMAND, *argv[2:]]
    return argv


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default: ``sys.argv[1:]``); return the exit status.

    Errors the command reports (:class:`CommandError`, and ``ValueError``, ``TypeError`` and
    ``OSError`` raised by the library) are printed as ``occluders: error: ...`` on stderr, exit
    status 2; argparse's own errors exit with 2 too.
    """
    parser = build_parser()
    args = parser.parse_args(_route(list(sys.argv[1:] if argv is None else argv)))
    try:
        return args.func(args)
    except (CommandError, ValueError, TypeError, OSError) as e:
        print(f"occluders: error: {e}", file=sys.stderr)
        return 2


__all__ = ["SUBCOMMAND_MODULES", "build_parser", "main"]
