"""Corrupt, rebuilt and shared banks: every corruption is a BankError, never a crash or a mix."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import bankgen
import numpy as np
import pytest

from occluders.bank import BankError, BankWriteError, SegmentBank, leftovers, split_bank
from occluders.cli import main

CASES = list(bankgen.corruptions())


@pytest.fixture(scope="module")
def good_bank(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    path = tmp_path_factory.mktemp("good") / "bank"
    return path, bankgen.write_bank(path)


def test_the_generator_makes_over_100_distinct_corruptions():
    names = [c[0] for c in CASES]
    assert len(names) >= 100 and len(set(names)) == len(names)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_every_corruption_is_a_bank_error_naming_the_file(good_bank, tmp_path, case):
    _name, file, where, mutate = case
    path = bankgen.copy_bank(good_bank[0], tmp_path / "bank")
    mutate(path)
    with pytest.raises(BankError) as info:
        SegmentBank(path)
    message = str(info.value)
    assert file in message, message
    if where is not None:
        row, column = where
        assert f"row {row} " in message and f"column {column}" in message, message


@pytest.mark.parametrize("case", CASES[::9], ids=[c[0] for c in CASES[::9]])
def test_bank_info_on_a_corrupt_bank_prints_one_line_and_exits_2(good_bank, tmp_path, case, capsys):
    path = bankgen.copy_bank(good_bank[0], tmp_path / "bank")
    case[3](path)
    assert main(["bank", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("occluders: error: ") and err.count("\n") == 1, err


def _run(code: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize("command", ["info", "preview"])
@pytest.mark.parametrize("case", ["width overflows", "pixels an npz", "meta deeply nested"])
def test_cli_on_a_corrupt_bank_in_a_subprocess(good_bank, tmp_path, command, case):
    path = bankgen.copy_bank(good_bank[0], tmp_path / "bank")
    dict((c[0], c[3]) for c in CASES)[case](path)
    argv = ["bank", "info", str(path)] if command == "info" else ["preview", "--bank", str(path)]
    argv += ["--out", str(tmp_path / "p.png")] if command == "preview" else []
    proc = _run("import sys; from occluders.cli import main; sys.exit(main(sys.argv[1:]))", *argv)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "p.png").exists()


# Changes to the pixel file after the bank was opened: the process must survive (no SIGBUS) and
# get a BankError. Run in a subprocess so that a signal fails the test through the exit code.
_CHANGED_AFTER_OPEN = """
    import os, sys
    from occluders.bank import BankError, SegmentBank
    path, how = sys.argv[1], sys.argv[2]
    bank = SegmentBank(path)
    bank[0]
    pixels = os.path.join(path, "pixels.npy")
    size = os.path.getsize(pixels)
    if how == "truncate":
        os.truncate(pixels, 130)
    elif how == "truncate-to-0":
        os.truncate(pixels, 0)
    elif how == "rewrite in place":  # like cp or rsync --inplace: same inode, new bytes
        with open(pixels, "r+b") as f:
            f.seek(200)
            f.write(b"\\x01" * 64)
    elif how == "extend":
        with open(pixels, "ab") as f:
            f.write(b"\\0" * 4096)
    for read in (lambda: bank[3], lambda: list(bank), lambda: bank.read_many([0, 1, 2, 3])):
        try:
            read()
        except BankError as e:
            assert "was rebuilt since it was opened" in str(e) or "ends before" in str(e), e
        else:
            sys.exit(3)
    print("ok")
"""


@pytest.mark.parametrize("how", ["truncate", "truncate-to-0", "rewrite in place", "extend"])
def test_pixels_changed_after_open_give_bank_error_not_a_signal(good_bank, tmp_path, how):
    path = bankgen.copy_bank(good_bank[0], tmp_path / "bank")
    proc = _run(_CHANGED_AFTER_OPEN, str(path), how)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert proc.stdout.strip() == "ok"


# ---------------------------------------------------------------------------------------------
# Rebuilds in place: an opened bank keeps reading its build, or says it was rebuilt


def test_an_open_bank_keeps_reading_its_build_after_a_rebuild(tmp_path):
    path = tmp_path / "bank"
    old = bankgen.write_bank(path, tag=1)
    bank = SegmentBank(path)
    cats = bank.filter(classes="class1")
    new = bankgen.write_bank(path, tag=2, sizes=[(30, 31), (5, 6), (8, 8), (16, 3)])
    assert all(np.array_equal(bank[i], a) for i, a in enumerate(old))
    assert all(np.array_equal(cats.read(i), a) for i, a in enumerate(old))
    fresh = SegmentBank(path)
    assert all(np.array_equal(fresh[i], a) for i, a in enumerate(new))
    assert fresh.meta["build"] != bank.meta["build"]
    # A view pickled from the old build (a spawned DataLoader worker) refuses the new one.
    with pytest.raises(BankError, match="was rebuilt since it was opened"):
        pickle.loads(pickle.dumps(bank))
    assert len(pickle.loads(pickle.dumps(fresh))) == len(new)


def test_a_forked_child_reads_the_build_its_parent_opened(tmp_path):
    path = tmp_path / "bank"
    old = bankgen.write_bank(path, tag=1)
    bank = SegmentBank(path)
    bankgen.write_bank(path, tag=2, sizes=[(30, 31), (5, 6), (8, 8), (16, 3)])
    pid = os.fork()
    if pid == 0:  # pragma: no cover (the child)
        ok = all(np.array_equal(bank.read(i), a) for i, a in enumerate(old))
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


_READER = """
    import sys, time
    import numpy as np
    from occluders.bank import BankError, SegmentBank
    path, seconds = sys.argv[1], float(sys.argv[2])
    opened = mixes = errors = 0
    held = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            bank = SegmentBank(path)
        except BankError as e:
            errors += 1
            continue
        opened += 1
        held = held or bank
        for b in (bank, held):
            for i in range(len(b)):
                rgba, rec = b[i], b.record(i)
                tag = int(rec.class_name[5:])
                # every pixel of a build carries its tag: any mix shows
                if rgba.shape != (rec.height, rec.width, 4) or (rgba[..., 0] != tag % 256).any():
                    mixes += 1
    print(opened, mixes, errors)
"""

_REBUILDER = """
    import sys, time
    sys.path.insert(0, sys.argv[3])
    import bankgen
    path, seconds = sys.argv[1], float(sys.argv[2])
    end, tag = time.monotonic() + seconds, 10
    while time.monotonic() < end:
        tag += 1
        sizes = [(5 + tag % 7, 6 + tag % 5)] * (2 + tag % 3) + [(9, 9)]
        bankgen.write_bank(__import__("pathlib").Path(path), tag=tag, sizes=sizes)
    print(tag - 10)
"""


def test_concurrent_readers_against_in_place_rebuilds_see_no_mix(tmp_path):
    path = tmp_path / "bank"
    bankgen.write_bank(path, tag=10)
    seconds = "3"
    here = str(Path(__file__).parent)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(code), str(path), seconds, here],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for code in (_REBUILDER, _READER, _READER)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    rebuilds = int(outs[0][0])
    assert rebuilds >= 3
    for out, _ in outs[1:]:
        opened, mixes, errors = map(int, out.split())
        assert opened > 0 and mixes == 0, out
        assert errors <= opened  # a rebuild during an open is retried; rarely an error is left
    assert not leftovers(path)


# ---------------------------------------------------------------------------------------------
# --out safety, the marker, leftovers and permissions


@pytest.mark.parametrize(
    "content",
    [
        {"manifest.csv": "my,own,table\n"},
        {"bank.json": '{"format": "something else"}'},
        {"bank.json": "not json"},
        {"notes.txt": "precious"},
        {"sub/deep.txt": "precious"},
    ],
)
def test_out_is_never_touched_unless_it_is_a_bank(tmp_path, content, capsys):
    out = tmp_path / "mine"
    for rel, text in content.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    with pytest.raises(BankWriteError, match="not a segment bank"):
        bankgen.write_bank(out)
    folder = tmp_path / "cut"
    folder.mkdir()
    import cv2

    cv2.imwrite(str(folder / "a.png"), bankgen.disk(10, 10, (1, 2, 3)))
    assert main(["bank", "from-folder", str(folder), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a segment bank" in err
    for rel, text in content.items():
        assert (out / rel).read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut", "mine"]  # nothing left beside


def test_a_bank_holding_other_files_is_not_replaced(tmp_path):
    out = tmp_path / "bank"
    bankgen.write_bank(out)
    (out / "thesis.tex").write_text("precious")
    with pytest.raises(BankWriteError, match="also holds other files"):
        bankgen.write_bank(out, tag=3)
    assert (out / "thesis.tex").read_text() == "precious"
    assert SegmentBank(out).meta["options"] == {"tag": 0}


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_banks_get_the_umasks_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        out = tmp_path / "bank"
        bankgen.write_bank(out)
        bankgen.write_bank(out, tag=1)  # a rebuild
        split_bank(out)
    finally:
        os.umask(old)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~umask
    for name in ("manifest.csv", "pixels.npy", "bank.json", "report.json"):
        assert ((out / name).stat().st_mode & 0o777) == 0o666 & ~umask, name


def test_leftovers_never_open_are_reported_and_removed_by_the_next_build(tmp_path, capsys):
    out = tmp_path / "bank"
    bankgen.write_bank(out)
    dead = 2**22 + 12345  # no such process
    host = __import__("occluders.atomic", fromlist=["_host"])._host()
    partial = tmp_path / f".bank.partial-{host}-{dead}-abcd"
    old = tmp_path / f".bank.old-{host}-{dead}-abcd"
    bankgen.copy_bank(out, partial)
    bankgen.copy_bank(out, old)
    stray = out / f".manifest.csv.{host}-{dead}-abcd"
    stray.write_text("half")
    for p in (partial, old):
        with pytest.raises(BankError, match="leftover of an interrupted build"):
            SegmentBank(p)
    assert len(SegmentBank(out)) == len(bankgen.SIZES)  # the stray manifest is ignored
    assert main(["bank", "info", str(out)]) == 0
    text = capsys.readouterr().out
    for p in (partial, old, stray):
        assert f"{p} (removed by the next build)" in text
    bankgen.write_bank(out, tag=5)
    assert not partial.exists() and not old.exists() and not stray.exists()
    assert leftovers(out) == []


def test_a_bank_moved_aside_by_an_interrupted_rebuild_is_restored(tmp_path):
    out = tmp_path / "bank"
    arrays = bankgen.write_bank(out, tag=4)
    host = __import__("occluders.atomic", fromlist=["_host"])._host()
    old = tmp_path / f".bank.old-{host}-{2**22 + 1}-abcd"
    os.rename(out, old)  # killed between the two renames of a fallback install
    from occluders.bank import BankError, recover

    # Opening reads, never renames: it names the way back and leaves both paths as they are.
    with pytest.raises(BankError, match=r"occluders\.bank\.recover\(path\)"):
        SegmentBank(out)
    assert old.is_dir() and not out.exists()
    assert any("restored" in line for line in recover(out))
    assert all(np.array_equal(SegmentBank(out)[i], a) for i, a in enumerate(arrays))
    assert not old.exists()


def test_a_version_1_bank_still_opens(tmp_path):
    """Banks of format version 1 have no build id; they open and read as before."""
    path = tmp_path / "bank"
    arrays = bankgen.write_bank(path)
    meta = __import__("json").loads((path / "bank.json").read_text())
    del meta["build"]
    meta["version"] = 1
    (path / "bank.json").write_text(__import__("json").dumps(meta))
    raw = (path / "pixels.npy").read_bytes()
    text = f"{{'descr': '|u1', 'fortran_order': False, 'shape': ({len(raw) - 128},), }}"
    body = text.ljust(117) + "\n"
    head = b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body.encode("latin1")
    (path / "pixels.npy").write_bytes(head + raw[128:])
    bank = SegmentBank(path)
    assert bank.meta["version"] == 1
    assert all(np.array_equal(bank[i], a) for i, a in enumerate(arrays))
    assert len(pickle.loads(pickle.dumps(bank))) == len(arrays)
