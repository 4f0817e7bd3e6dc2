"""Builds and splits killed at every step: the bank is the old one or the new one, never a mix.

Each run is a subprocess whose k-th step of the install (or the split) sends it SIGKILL; k goes
up until a run finishes. After every kill, once ``recover`` has run (as every build runs it), the
bank opens as one of the two builds; no leftover opens as a bank, and the next build or split
removes the leftovers.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import vocgen
from killsteps import INSTALL_STEPS, kill_at

from occluders.bank import BankError, SegmentBank, leftovers, recover, split_bank
from occluders.voc import VocRules, extract_voc

# Besides the install: the bank's own flushes and removals.
_STEPS = (*INSTALL_STEPS, "occluders.bank.writer:fsync_path", "occluders.bank.split:fsync_path")
_STEPS += ("occluders.bank.writer:_discard",)


def _kill_at(k: int, mode: str, argv: list[str]) -> bool:
    return kill_at(k, mode, argv, _STEPS)


def _check_state(out: Path, builds: set[str]) -> None:
    for item in leftovers(out):
        assert not item.active
        if item.path.is_dir():
            with pytest.raises(BankError):
                SegmentBank(item.path)
    recover(out)  # puts back a bank an interrupted fallback install moved aside
    bank = SegmentBank(out)
    assert bank.meta["build"] in builds
    assert len(list(bank)) == len(bank)


@pytest.fixture(scope="module")
def small_devkit(tmp_path_factory):
    root = tmp_path_factory.mktemp("voc")
    vocgen.make_devkit(root, 3, seed=4, special=False)
    return root


@pytest.mark.parametrize("mode", ["exchange", "no-exchange"])
def test_extract_killed_at_every_install_step(small_devkit, tmp_path, mode):
    out = tmp_path / "bank"
    old = extract_voc(small_devkit, out, VocRules(scale=1.0), workers=1)
    assert old.segments > 0
    old_build = SegmentBank(out).meta["build"]
    probe = tmp_path / "probe"
    extract_voc(small_devkit, probe, VocRules(scale=0.5), workers=1)
    new_build = SegmentBank(probe).meta["build"]
    argv = ["bank", "from-voc", str(small_devkit), "--out", str(out), "--workers", "1"]
    argv += ["--scale", "0.5", "--no-progress"]
    kills = 0
    for k in range(1, 40):
        finished = _kill_at(k, mode, argv)
        _check_state(out, {old_build, new_build})
        if finished:
            break
        kills += 1
        if SegmentBank(out).meta["build"] == new_build:  # back to the old bank for the next k
            extract_voc(small_devkit, out, VocRules(scale=1.0), workers=1)
            assert leftovers(out) == []
    else:
        raise AssertionError("the extraction never finished")
    assert kills >= 6
    assert SegmentBank(out).meta["build"] == new_build
    assert leftovers(out) == []


def test_split_killed_at_every_step(small_devkit, tmp_path):
    out = tmp_path / "bank"
    extract_voc(small_devkit, out, VocRules(scale=1.0), workers=1)
    before = (out / "manifest.csv").read_bytes()
    build = SegmentBank(out).meta["build"]
    kills = 0
    for k in range(1, 20):
        finished = _kill_at(k, "exchange", ["bank", "split", str(out), "--seed", "3"])
        _check_state(out, {build})
        manifest = (out / "manifest.csv").read_bytes()
        splits = set(SegmentBank(out).column("split").tolist())
        assert manifest == before or splits <= {"train", "test"}  # the old manifest or the new
        if finished:
            break
        kills += 1
    else:
        raise AssertionError("the split never finished")
    assert kills >= 2
    stray = out / ".manifest.csv.x1y2z3.csv"  # an older version's temporary manifest
    stray.write_text("half")
    split_bank(out, seed=3)
    assert not stray.exists() and leftovers(out) == []
