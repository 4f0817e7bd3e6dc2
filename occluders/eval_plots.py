"""Deprecated name of :mod:`occluders.robustness.plots`."""

from __future__ import annotations

import warnings

from .robustness.plots import *  # noqa: F403
from .robustness.plots import __all__ as __all__

warnings.warn(
    "occluders.eval_plots is deprecated; import occluders.robustness.plots instead",
    DeprecationWarning,
    stacklevel=2,
)
