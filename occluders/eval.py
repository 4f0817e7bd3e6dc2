"""Deprecated name of :mod:`occluders.robustness` (it shadowed the builtin ``eval``).

``from occluders import eval as ev`` keeps working, with a DeprecationWarning, for one release:
import ``occluders.robustness`` instead (``from occluders import robustness as rb``).
"""

from __future__ import annotations

import warnings

from .robustness import *  # noqa: F403
from .robustness import __all__ as __all__
from .robustness.cases import check_seed as _check_seed  # noqa: F401
from .robustness.table import write_csv as _write_csv  # noqa: F401

warnings.warn(
    "occluders.eval is deprecated; import occluders.robustness instead",
    DeprecationWarning,
    stacklevel=2,
)
