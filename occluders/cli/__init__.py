"""The ``occluders`` command line: one parser, one module per subcommand.

* :mod:`~occluders.cli.main`: the parser and :func:`main` (the console script);
* :mod:`~occluders.cli.args`: the argument types, options and errors the subcommands share;
* :mod:`~occluders.cli.preview`: ``occluders preview`` (the grids are drawn by
  :mod:`occluders.preview`);
* :mod:`~occluders.cli.bank`: ``occluders bank from-voc | from-coco | from-folder | info |
  merge | split`` (and ``occluders voc extract``, the old spelling of ``bank from-voc``);
* :mod:`~occluders.cli.robustness`: ``occluders robustness`` and ``robustness merge``;
* :mod:`~occluders.cli.sensitivity`: ``occluders sensitivity``.
"""

from __future__ import annotations

import importlib
import warnings

from .args import CommandError
from .main import SUBCOMMAND_MODULES, build_parser, main

# Names of the 0.1.0 module occluders.cli that moved to a subcommand's module.
_MOVED_NAMES = {
    "add_parser": "occluders.cli.preview",
    "make_row_occluders": "occluders.cli.preview",
}


def __getattr__(name: str) -> object:
    new = _MOVED_NAMES.get(name)
    if new is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"occluders.cli.{name} moved to {new}.{name} in occluders 0.2.0; import it from there "
        "(the old name goes in 0.3.0)",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module(new), name)


__all__ = ["SUBCOMMAND_MODULES", "CommandError", "build_parser", "main"]
