"""Every code block of docs/albumentations.md runs, in order, as a reader would run them."""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import re
import shlex
from pathlib import Path

from occluders.cli import main

DOC = Path(__file__).resolve().parent.parent / "docs" / "albumentations.md"
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.M | re.S)


def test_every_code_block_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = BLOCK.findall(DOC.read_text())
    assert [lang for lang, _ in blocks].count("python") >= 5
    namespace = {"__name__": "__main__"}
    for lang, code in blocks:
        if lang == "python":
            exec(compile(code, str(DOC), "exec"), namespace)
        elif lang == "bash":
            for line in code.strip().splitlines():
                argv = shlex.split(line)
                assert argv[0] == "occluders", line
                assert main(argv[1:]) == 0, line
        else:
            raise AssertionError(f"unexpected {lang} block in {DOC.name}")
    assert (tmp_path / "pose.yaml").exists() and (tmp_path / "pose_preview.png").exists()
