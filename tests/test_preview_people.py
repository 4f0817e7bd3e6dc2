"""occluders preview --kinds people, and the people figure of docs/people.md."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import peoplegen as pg
import pytest
from bankgen import write_bank
from docblocks import blocks

import occluders as occ
from occluders.cli import main
from occluders.preview import preview_grid

ROOT = Path(__file__).resolve().parents[1]
GREEN = np.array([40, 200, 60])


def _count(image, colour, tol=30):
    return int((np.abs(image.astype(int) - colour).max(axis=2) <= tol).sum())


def test_the_pasted_peoples_visible_keypoints_are_drawn(tmp_path):
    bank = pg.write_people_bank(tmp_path / "bank")
    image = np.full((160, 160, 3), 128, np.uint8)
    box = (20, 10, 140, 150)
    keypoints = np.array([[80.0, 40.0, 2]])
    people = occ.People(bank)
    with_kp = preview_grid(image, box, [("p", people)], [0.4], cell=160, keypoints=keypoints)
    without = preview_grid(image, box, [("p", people)], [0.4], cell=160)
    res = people(image, box, degree=0.4, rng=np.random.default_rng((0, 0, 0)))
    assert any((p.keypoints[:, 2] == 2).any() for p in res.pasted)
    assert _count(with_kp, GREEN) > _count(without, GREEN)


def test_cli_previews_people_and_needs_a_people_bank(tmp_path, capsys):
    people_bank = pg.write_people_bank(tmp_path / "people")
    out = tmp_path / "grid.png"
    assert main(["preview", "--kinds", "people", "--bank", str(people_bank), "--out", str(out),
                 "--cell", "64", "--no-progress"]) == 0  # fmt: skip
    assert cv2.imread(str(out)) is not None
    assert main(["preview", "--kinds", "people", "--out", str(out)]) == 2
    assert "--bank" in capsys.readouterr().err
    objects = tmp_path / "objects"
    write_bank(objects)
    assert main(["preview", "--kinds", "people", "--bank", str(objects), "--out", str(out)]) == 2
    assert "people bank" in capsys.readouterr().err


def test_the_docs_people_figure_is_made_as_the_docs_say(monkeypatch):
    (code,) = [code for lang, code in blocks("docs/people.md") if lang == "py"]
    monkeypatch.chdir(ROOT)  # the block reads docs/images and writes to a temporary directory
    namespace: dict = {}
    exec(compile(code, "docs/people.md", "exec"), namespace)
    out = namespace["out"]
    assert not out.is_relative_to(ROOT)
    made = cv2.imread(str(out / "preview_people.jpg"))
    shown = cv2.imread(str(ROOT / "docs/images/preview_people.jpg"))
    assert made.shape == shown.shape
    assert np.abs(made.astype(int) - shown.astype(int)).mean() < 3  # JPEG, the same grid
    bank = occ.SegmentBank(out / "bank")
    assert len(bank) == 1 and bank.skeleton.name == "coco"
    np.testing.assert_allclose(
        bank.keypoints(0)[:11, 2], namespace["keypoints"][:11, 2]
    )  # her visibilities, kept


@pytest.fixture(autouse=True)
def _no_writes_to_docs():
    before = sorted((p.name, p.stat().st_mtime_ns) for p in (ROOT / "docs/images").iterdir())
    yield
    after = sorted((p.name, p.stat().st_mtime_ns) for p in (ROOT / "docs/images").iterdir())
    assert before == after
