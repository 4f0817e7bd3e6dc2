"""Numbers reported by the paper, for printing beside our own.

Sárándi, Linder, Arras, Leibe (2018), "How Robust is 3D Human Pose Estimation to Occlusion?",
IROS 2018 workshops, arXiv:1808.09316.

Only numbers that were checked against the paper belong here, each with where it comes from.
"""

from __future__ import annotations

PAPER_FPS = {1: 64.0, 8: 165.0, 64: 204.0}
"""Inference frames per second at batch size 1, 8 and 64 on an NVIDIA Titan X (Pascal), as the
paper reports (quoted in this project's issue 5)."""

PAPER_FPS_DEVICE = "NVIDIA Titan X (Pascal)"

PAPER_TABLE1: dict[str, dict[str, float]] = {}
"""Rows of the paper's Table 1 (MPJPE in mm per action, ``mean_all``/``mean_of_actions``).

Empty in this checkout: the paper's table could not be read where this example was written, and
no number is entered here unchecked. To add a row, copy it from the paper as
``{"Directions": ..., ..., "mean_all": ...}`` under the label the paper uses; ``evaluate.py``
prints every row beside its own.
"""
