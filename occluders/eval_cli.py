"""Deprecated name of :mod:`occluders.robustness.cli`."""

from __future__ import annotations

import warnings

from .robustness.cli import *  # noqa: F403
from .robustness.cli import __all__ as __all__
from .robustness.metrics import keypoint_error as keypoint_error

warnings.warn(
    "occluders.eval_cli is deprecated; import occluders.robustness.cli instead",
    DeprecationWarning,
    stacklevel=2,
)
