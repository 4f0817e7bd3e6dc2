"""evaluate's and sensitivity's files, byte for byte: tables, per-case values, maps and notes.

The expected files in ``tests/data/robustness_golden/`` hold the numbers of runs with case
failures (``None`` predictions and images for which ``predict`` raises), joint failures (an
``inf`` keypoint), an unlabelled keypoint, repeats, a mixture, PCK, per-joint rows, the change
and a normalised error. A change to any byte of them is a change users see in their tables.

Write them again (only on purpose) with ``python tests/test_robustness_golden.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from occluders import robustness as rb

GOLDEN = Path(__file__).parent / "data" / "robustness_golden"

H = W = 24
BOX = (2, 3, 22, 21)
KEYPOINTS = np.array([[5.5, 6.5], [12.5, 8.5], [18.5, 10.5], [8.5, 16.5], [15.5, 18.5]])
HEAD = (12, 5)  # x, y: black there, the model finds no person (None)
REFUSE = (4, 19)  # black there, predict raises PredictionFailed for the image
MISS = 3.0

RUNS = {
    "count": {
        "kinds": ("circles", "bars", "mixture"),
        "degrees": (0.0, 0.3, 0.6),
        "repeats": 2,
        "change": True,
        "pck": (0.1, 0.25),
        "per_joint": ["head", "neck", "hand", "hip", "foot"],
        "normalize": "height",
        "bootstrap": 50,
        "seed": 5,
        "batch_size": 4,
    },
    "penalty": {
        "kinds": ("rectangle",),
        "degrees": (0.0, 0.4),
        "repeats": 3,
        "on_failure": "penalty",
        "failure_error": 2.0,
        "pck": 0.2,
        "per_joint": True,
        "bootstrap": 40,
        "seed": 1,
        "batch_size": 5,
    },
}


def samples() -> list[rb.Sample]:
    rng = np.random.default_rng(11)
    out = []
    for i in range(6):
        truth = KEYPOINTS.copy()
        if i == 5:
            truth[4] = np.nan  # unlabelled: no error, no failure
        image = rng.integers(1, 256, (H, W, 3), dtype=np.uint8)
        out.append(rb.Sample(image, BOX, truth, truth))
    return out


def _black(image: np.ndarray, xy: tuple[int, int]) -> bool:
    return bool((image[xy[1], xy[0]] == 0).all())


def predict(images: list[np.ndarray]) -> list[np.ndarray | None]:
    if any(_black(im, REFUSE) for im in images):
        raise rb.PredictionFailed("no person found")  # retried one image at a time
    out: list[np.ndarray | None] = []
    for im in images:
        if _black(im, HEAD):
            out.append(None)
            continue
        hidden = np.array([_black(im, (int(x), int(y))) for x, y in KEYPOINTS])
        pred = KEYPOINTS + np.stack([MISS * hidden, np.zeros(len(KEYPOINTS))], axis=1)
        if hidden[2]:
            pred[2] = np.inf  # a joint failure
        out.append(pred)
    return out


def error(prediction: np.ndarray, sample: rb.Sample) -> np.ndarray:
    return np.linalg.norm(prediction - sample.target, axis=-1)


def write(run: str, directory: Path) -> list[Path]:
    """Evaluate run ``run`` and write its three files into ``directory``."""
    table = rb.evaluate(predict, samples(), error, progress=False, **RUNS[run])
    notes = directory / f"{run}_notes.txt"
    notes.write_text("".join(n + "\n" for n in table.notes), encoding="utf-8")
    return [
        table.to_csv(directory / f"{run}_table.csv"),
        table.cases_to_csv(directory / f"{run}_cases.csv"),
        notes,
    ]


MAPS = {
    "square": {"kind": "square", "size": 0.3, "grid": 4, "seed": 2, "batch_size": 3},
    "disc": {
        "kind": "disc", "size": 0.4, "grid": (3, 5), "on_failure": "penalty", "failure_error": 4.0,
        "normalize": "diagonal", "batch_size": 7,
    },
}  # fmt: skip


def write_map(name: str, directory: Path) -> list[Path]:
    """Compute sensitivity map ``name`` and write its CSV and notes into ``directory``."""
    found = rb.sensitivity(predict, samples(), error, progress=False, **MAPS[name])
    notes = directory / f"sensitivity_{name}_notes.txt"
    notes.write_text("".join(n + "\n" for n in found.notes), encoding="utf-8")
    return [found.to_csv(directory / f"sensitivity_{name}.csv"), notes]


@pytest.mark.parametrize("run", sorted(RUNS))
def test_evaluate_writes_the_expected_files_byte_for_byte(tmp_path, run):
    for path in write(run, tmp_path):
        assert path.read_bytes() == (GOLDEN / path.name).read_bytes(), path.name


@pytest.mark.parametrize("name", sorted(MAPS))
def test_sensitivity_writes_the_expected_files_byte_for_byte(tmp_path, name):
    for path in write_map(name, tmp_path):
        assert path.read_bytes() == (GOLDEN / path.name).read_bytes(), path.name


def test_the_runs_have_what_they_pin():
    # Failures of every sort, repeats, a mixture, PCK and per-joint rows are in the files.
    table = rb.Table.from_csv(GOLDEN / "count_table.csv")
    metrics = set(table.metrics)
    assert {"failure", "failure_joint", "pck@0.1", "pck@0.25", "change"} <= metrics
    assert {"error[head]", "pck@0.1[foot]", "failure_joint[hand]"} <= metrics
    assert table.get("circles", 0.6, "failure").mean > 0
    assert table.get("circles", 0.6, "failure_joint").mean > 0
    cases = (GOLDEN / "count_cases.csv").read_text().splitlines()
    assert any(line.endswith(",1,") or ",1,1," in line for line in cases[1:])  # a repeat
    assert any(line.split(",")[-1] in ("circles", "bars") for line in cases[1:])  # drawn
    assert "failed" in (GOLDEN / "count_notes.txt").read_text()
    assert "error[0]" in rb.Table.from_csv(GOLDEN / "penalty_table.csv").metrics
    for name in MAPS:
        assert "failed" in (GOLDEN / f"sensitivity_{name}_notes.txt").read_text()


if __name__ == "__main__":
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name in sorted(RUNS):
        for written in write(name, GOLDEN):
            print(written, file=sys.stderr)
    for name in sorted(MAPS):
        for written in write_map(name, GOLDEN):
            print(written, file=sys.stderr)
