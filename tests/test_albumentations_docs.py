"""Every code block of docs/albumentations.md runs, in order, as a reader would run them."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

from pathlib import Path

from docblocks import blocks, run_page

DOC = Path("docs/albumentations.md")


def test_every_code_block_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = blocks(DOC)
    assert [lang for lang, _ in found].count("python") >= 5
    assert {lang for lang, _ in found} <= {"python", "bash"}
    run_page(DOC, bash=True)
    assert (tmp_path / "pose.yaml").exists() and (tmp_path / "pose_preview.png").exists()
