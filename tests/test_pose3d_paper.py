"""The paper's numbers in the pose example: Table 1, the runtime and the protocol, as printed."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pose3d"
sys.path.insert(0, str(EXAMPLE))

from pose3d import paper  # noqa: E402
from pose3d.h36m import ACTIONS, TEST_FRAME_STEP, TRAIN_MOTION_MM  # noqa: E402
from pose3d.metrics import format_table  # noqa: E402

# The paper's LaTeX source, where a checkout has it beside the repository (shared/paper/).
TEX = Path(__file__).resolve().parents[2] / "shared" / "paper" / "sarandi2018_how_robust.tex"


def test_table1_has_every_row_with_15_actions_and_avg():
    assert len(paper.PAPER_TABLE1) == 14
    for label, row in paper.PAPER_TABLE1.items():
        assert set(row) == {*ACTIONS, "mean_all"}, label
    assert paper.PAPER_CLEAN_MM == {
        "none": 63.3, "circles": 56.8, "rectangle": 56.1, "rectangles": 56.5, "bars": 59.6,
        "objects": 55.8, "mixture": 56.1,
    }  # fmt: skip
    base = paper.PAPER_TABLE1["ours (no occlusion augm.)"]
    assert (base["Directions"], base["SittingDown"], base["WalkTogether"]) == (60.2, 90.8, 50.8)
    assert paper.PAPER_TABLE1["Pavlakos et al. 2017, known root depth"]["mean_all"] == 64.8


def test_every_augmentation_improves_the_clean_error_and_objects_are_best():
    clean = paper.PAPER_CLEAN_MM
    augmented = {k: v for k, v in clean.items() if k != "none"}
    assert all(v < clean["none"] for v in augmented.values())
    assert min(augmented, key=augmented.get) == "objects"
    assert max(augmented, key=augmented.get) == "bars"


def test_runtime_and_protocol():
    assert paper.PAPER_FPS == {1: 64.0, 8: 165.0, 64: 204.0}
    assert "Titan X (Pascal)" in paper.PAPER_FPS_DEVICE
    proto = paper.PAPER_PROTOCOL
    assert proto["train_subjects"] == ("S1", "S5", "S6", "S7", "S8")
    assert proto["test_subjects"] == ("S9", "S11")
    assert proto["test_frame_step"] == TEST_FRAME_STEP == 64
    assert proto["train_motion_mm"] == TRAIN_MOTION_MM == 30.0
    assert (proto["crop_px"], proto["box_fraction"], proto["augmentation_p"]) == (256, 0.8, 0.5)
    assert (proto["optimizer"], proto["batch_size"], proto["epochs"]) == ("Adam", 64, 40)


def test_paper_rows_select_and_refuse():
    assert list(paper.paper_rows("circles")) == ["paper: w/ circles augm."]
    assert len(paper.paper_rows("ours")) == 7
    assert len(paper.paper_rows("all")) == 14
    rows = paper.paper_rows("none")
    rows["paper: ours (no occlusion augm.)"]["Walking"] = 0.0  # a copy: the table is untouched
    assert paper.PAPER_TABLE1["ours (no occlusion augm.)"]["Walking"] == 66.0
    with pytest.raises(ValueError, match="which must be one of ours, all, none"):
        paper.paper_rows("voc")


def test_paper_rows_print_in_the_papers_columns():
    text = format_table(paper.paper_rows("objects"))
    cells = text.splitlines()[1].split()
    assert cells[-2:] == ["55.8", "-"]  # Avg, no AvgA in the paper
    # Our column order differs from the paper's (Photo follows Smoking): keyed by name.
    heads = text.splitlines()[0].split()
    assert cells[-17 + heads.index("Photo")] == "59.3"


@pytest.mark.skipif(not TEX.is_file(), reason="the paper's LaTeX source is not on this machine")
def test_table1_matches_the_latex_source():
    tex = TEX.read_text(encoding="utf-8")
    body = tex[tex.index(r"\begin{tabular}{lrrr") : tex.index(r"\end{tabular}")]
    printed = []
    for line in body.splitlines():
        cells = [c.strip().rstrip("\\").strip() for c in line.split("&")]
        if len(cells) == 17 and re.fullmatch(r"[\d.]+", cells[1]):
            printed.append([float(c) for c in cells[1:]])
    ours = [[*(row[a] for a in paper.PAPER_TABLE1_COLUMNS), row["mean_all"]]
            for row in paper.PAPER_TABLE1.values()]  # fmt: skip
    assert printed == ours
    assert "64, 165, and 204 fps for batch sizes of 1, 8, and 64" in tex


def test_docs_quote_table1_as_paper_py_holds_it():
    docs = (Path(__file__).resolve().parents[1] / "docs" / "pose3d.md").read_text(encoding="utf-8")
    quoted = []
    for line in docs.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 17 and all(re.fullmatch(r"\d+\.\d", c) for c in cells[1:]):
            quoted.append([float(c) for c in cells[1:]])
    ours = [[*(row[a] for a in paper.PAPER_TABLE1_COLUMNS), row["mean_all"]]
            for row in paper.PAPER_TABLE1.values()]  # fmt: skip
    assert quoted == ours
    assert "issue" not in docs.lower()
    assert "issue" not in Path(paper.__file__).read_text(encoding="utf-8").lower()
