"""Numbers reported by the paper, for printing beside our own.

Sárándi, Linder, Arras, Leibe (2018), "How Robust is 3D Human Pose Estimation to Occlusion?",
IROS 2018 workshops, arXiv:1808.09316. Every value here is copied from the paper's LaTeX source;
each constant names the table or section it comes from.
"""

from __future__ import annotations

from .h36m import ACTIONS

PAPER = "Sárándi et al. (2018), arXiv:1808.09316"

# --- Section "Runtime" ------------------------------------------------------------------------

PAPER_FPS = {1: 64.0, 8: 165.0, 64: 204.0}
"""Inference frames per second of the whole pipeline at batch size 1, 8 and 64 (section
"Results", paragraph "Runtime")."""

PAPER_FPS_DEVICE = "NVIDIA GeForce Titan X (Pascal)"
"""The GPU of :data:`PAPER_FPS` and of training (sections "Runtime", "Implementation Details")."""

# --- Section "Experimental Setup": the protocol ------------------------------------------------

PAPER_PROTOCOL: dict[str, object] = {
    "train_subjects": ("S1", "S5", "S6", "S7", "S8"),  # "Dataset"
    "test_subjects": ("S9", "S11"),  # "Dataset"
    "action_agnostic": True,  # "Dataset": one model for all actions
    "train_motion_mm": 30.0,  # "Dataset Subsampling": keep a frame when a joint moved >= 30 mm
    "test_frame_step": 64,  # "Dataset Subsampling": every 64th test frame
    "crop_px": 256,  # "Image Preprocessing": 256 x 256 crops from a virtual camera
    "box_fraction": 0.8,  # "Image Preprocessing": the box's larger side is about 80 % of the crop
    "heatmap": (16, 16, 16),  # "Method": volumetric heatmap for a 256 px image
    "backbone": "ResNet-50v1, ImageNet-pretrained (TF-Slim)",  # "Implementation Details"
    "optimizer": "Adam",  # "Implementation Details"
    "batch_size": 64,  # "Implementation Details"
    "epochs": 40,  # "Implementation Details"
    "training_hours": 24,  # "Implementation Details": approximately, on one Titan X (Pascal)
    "augmentation_p": 0.5,  # "Occlusion-Augmented Training": each augmentation on 50 % of frames
    "degrees": (0.0, 0.7),  # "Synthetic Occlusions": degree of occlusion varied 0-70 %
    "fig5_degrees": (0.1, 0.5),  # Fig. 5 caption: MPJPE averaged over degrees 10-50 %
    "metric": "MPJPE after root alignment, no Procrustes",  # "Evaluation Metrics"
    "known_root_depth": True,  # Table 1 caption and "Baseline Performance"
}
"""The experimental protocol; each entry's comment names its paragraph of "Experimental Setup"
(or the caption it comes from)."""

# --- Table 1 ------------------------------------------------------------------------------------

PAPER_TABLE1_COLUMNS = (
    "Directions", "Discussion", "Eating", "Greeting", "Phoning", "Photo", "Posing", "Purchases",
    "Sitting", "SittingDown", "Smoking", "Waiting", "Walking", "WalkDog", "WalkTogether",
)  # fmt: skip
"""Table 1's action columns in the paper's order (Direct, Discuss, Eat, Greet, Phone, Photo,
Pose, Purch., Sit, SitD, Smoke, Wait, Walk, WalkD, WalkT), then ``Avg``."""

_ROWS = {
    # Prior work, predicting the root depth (above the table's line).
    "Zhou et al. 2016 (CVPR)": "87.4 109.3 87.1 103.2 116.2 139.5 106.9 99.8 124.5 199.2 107.4 118.1 79.4 114.2 97.7 113.0",  # noqa: E501
    "Tekin et al. 2016 (CVPR)": "102.4 147.7 88.8 125.4 118.0 182.7 112.4 129.2 138.9 224.9 118.4 138.8 55.1 126.3 65.8 125.0",  # noqa: E501
    "Zhou et al. 2016 (ECCV)": "91.8 102.4 97.0 98.8 113.4 125.2 90.0 93.8 132.2 159.0 106.9 94.4 79.0 126.0 99.0 107.3",  # noqa: E501
    "Sun et al. 2017 (ICCV)": "90.2 95.5 82.3 85.0 87.1 94.5 87.9 93.4 100.3 135.4 91.4 87.3 78.0 90.4 86.5 92.4",  # noqa: E501
    "Sun et al. 2017 (arXiv)": "63.8 64.0 56.9 64.8 62.1 70.4 59.8 60.1 71.6 91.7 60.9 65.1 51.3 63.2 55.4 64.1",  # noqa: E501
    "Pavlakos et al. 2017 (CVPR)": "67.4 72.0 66.7 69.1 72.0 77.0 65.0 68.3 83.7 96.5 71.7 65.8 59.1 74.9 63.2 71.9",  # noqa: E501
    # Known root depth at test time (below the line).
    "Pavlakos et al. 2017, known root depth": "59.3 64.9 59.4 61.3 65.1 69.0 57.1 60.1 75.1 91.9 64.5 59.6 66.8 53.7 56.8 64.8",  # noqa: E501
    "ours (no occlusion augm.)": "60.2 64.1 55.9 58.3 63.8 69.5 58.8 64.4 67.7 90.8 61.9 59.2 66.0 56.9 50.8 63.3",  # noqa: E501
    "w/ circles augm.": "52.9 58.0 51.8 54.8 56.9 62.6 51.4 55.0 64.7 79.2 56.3 52.5 58.8 47.9 43.0 56.8",  # noqa: E501
    "w/ single rectangle augm.": "52.0 58.6 51.0 53.5 56.1 62.6 51.5 54.2 65.7 71.2 56.1 52.9 58.2 47.8 42.9 56.1",  # noqa: E501
    "w/ rectangles augm.": "51.9 57.9 52.5 54.2 57.3 61.9 51.7 55.2 63.4 76.7 56.5 51.7 58.8 47.8 43.4 56.5",  # noqa: E501
    "w/ bars augm.": "55.0 60.1 54.1 56.4 59.9 64.9 52.4 59.5 67.7 88.7 58.5 54.2 62.4 50.0 45.4 59.6",  # noqa: E501
    "w/ VOC objects augm.": "51.2 58.7 51.7 53.4 56.8 59.3 50.7 52.6 65.5 73.2 56.8 51.4 56.6 47.0 42.4 55.8",  # noqa: E501
    "w/ mixture augm.": "51.3 57.8 52.5 53.8 55.9 58.7 50.9 52.8 66.7 77.1 56.6 51.7 56.6 47.6 42.8 56.1",  # noqa: E501
}


def _row(text: str) -> dict[str, float]:
    values = [float(v) for v in text.split()]
    row = dict(zip(PAPER_TABLE1_COLUMNS, values[:-1], strict=True))
    row["mean_all"] = values[-1]
    return row


PAPER_TABLE1: dict[str, dict[str, float]] = {label: _row(v) for label, v in _ROWS.items()}
"""Every row of Table 1: MPJPE (mm) on Human3.6M per action and the ``Avg`` column, with no
synthetic occlusion at test time, keyed by action name (:data:`pose3d.h36m.ACTIONS`) and
``"mean_all"`` for ``Avg``.

For the paper's own models ``Avg`` is 0.1-0.7 mm above the mean of the 15 action columns, so it
is not the action-wise mean; it is printed in the Avg column (mean over test poses), and the
paper gives no AvgA. The rows are copied as printed, including the ``Walk`` and ``WalkD`` columns
of the rows below the line (where Walk is the larger of the two, unlike above the line).
"""

PAPER_AUGMENTATION_ROWS = {
    "none": "ours (no occlusion augm.)",
    "circles": "w/ circles augm.",
    "rectangle": "w/ single rectangle augm.",
    "rectangles": "w/ rectangles augm.",
    "bars": "w/ bars augm.",
    "objects": "w/ VOC objects augm.",
    "mixture": "w/ mixture augm.",
}
"""Training augmentation kind (``train.py --augment``) -> its row of :data:`PAPER_TABLE1`."""

PAPER_PRIOR_WORK = tuple(list(PAPER_TABLE1)[:7])
"""The rows of other methods (the first six predict the root depth; the seventh knows it)."""

PAPER_CLEAN_MM = {kind: PAPER_TABLE1[label]["mean_all"] for kind, label in PAPER_AUGMENTATION_ROWS.items()}  # fmt: skip  # noqa: E501
"""The paper's clean-test MPJPE (Table 1, Avg) per training augmentation kind."""

assert set(PAPER_TABLE1_COLUMNS) == set(ACTIONS)

PAPER_ROW_CHOICES = ("ours", "all", *PAPER_AUGMENTATION_ROWS)
"""What :func:`paper_rows` can select."""


def paper_rows(which: str = "ours") -> dict[str, dict[str, float]]:
    """Rows of Table 1 to print beside a model's, labelled ``"paper: <row>"``.

    Parameters
    ----------
    which : str
        ``"ours"``: the paper's seven models (baseline and each augmentation); ``"all"``: every
        row, prior work included; a kind of :data:`PAPER_AUGMENTATION_ROWS` (``"none"``,
        ``"circles"``, ...): that model's row only.

    Raises
    ------
    ValueError
        If ``which`` is not one of :data:`PAPER_ROW_CHOICES`.
    """
    if which not in PAPER_ROW_CHOICES:
        raise ValueError(f"which must be one of {', '.join(PAPER_ROW_CHOICES)}; got {which!r}")
    if which == "all":
        labels = list(PAPER_TABLE1)
    elif which == "ours":
        labels = list(PAPER_AUGMENTATION_ROWS.values())
    else:
        labels = [PAPER_AUGMENTATION_ROWS[which]]
    return {f"paper: {label}": dict(PAPER_TABLE1[label]) for label in labels}


__all__ = [
    "PAPER",
    "PAPER_AUGMENTATION_ROWS",
    "PAPER_CLEAN_MM",
    "PAPER_FPS",
    "PAPER_FPS_DEVICE",
    "PAPER_PRIOR_WORK",
    "PAPER_PROTOCOL",
    "PAPER_ROW_CHOICES",
    "PAPER_TABLE1",
    "PAPER_TABLE1_COLUMNS",
    "paper_rows",
]
