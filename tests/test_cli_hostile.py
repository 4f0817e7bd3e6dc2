"""Hostile use of the commands that write files: an --out that is an input, a directory, or unfit.

Every such --out is refused with one line (exit status 2) before any work, and every input is
left byte for byte as it was.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).parent))

import bankgen
import vocgen

from occluders.bank import SegmentBank
from occluders.cli import main


def _run(args, capsys):
    try:
        status = main(args)
    except SystemExit as e:  # argparse errors
        status = e.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _snapshot(root: Path) -> dict[str, bytes | None]:
    """Every entry below ``root`` (hidden ones too) with a file's bytes (None for a directory)."""
    found: dict[str, bytes | None] = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        found[rel] = None if path.is_dir() and not path.is_symlink() else path.read_bytes()
    return found


def _one_line_error(status, out, err, expected):
    assert status == 2
    assert out == ""
    assert err == f"occluders: error: {expected}\n"
    assert "Traceback" not in err


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a preview starts computing its grid."""
    import occluders.preview as preview

    def started(*args, **kwargs):
        raise AssertionError("the preview started its work before refusing --out")

    monkeypatch.setattr(preview, "preview_grid", started)
    monkeypatch.setattr(preview, "pipeline_grid", started)


# -- preview: an --out that is an input ---------------------------------------------------------


def _photo(path: Path) -> None:
    Image.fromarray(np.full((60, 50, 3), 200, np.uint8)).save(path)


@pytest.mark.parametrize("spelling", ["same", "dot", "absolute", "symlink", "hardlink"])
def test_preview_refuses_an_out_that_is_the_input_image(spelling, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _photo(tmp_path / "in.png")
    out = {
        "same": "in.png",
        "dot": "./in.png",
        "absolute": str(tmp_path / "in.png"),
        "symlink": "link.png",
        "hardlink": "hard.png",
    }[spelling]
    if spelling == "symlink":
        os.symlink("in.png", "link.png")
    elif spelling == "hardlink":
        os.link("in.png", "hard.png")
    before = _snapshot(tmp_path)
    status, stdout, err = _run(["preview", "in.png", "--out", out, "--cell", "32"], capsys)
    _one_line_error(
        status,
        stdout,
        err,
        f"--out {out!r} is the same file as IMAGE 'in.png'; choose another --out",
    )
    assert _snapshot(tmp_path) == before  # the photo, the links, and no temporary file


def test_preview_refuses_an_out_that_is_the_keypoint_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("kp.png").write_text("20,30,2\n")  # CSV is read whatever the suffix
    before = _snapshot(tmp_path)
    status, out, err = _run(["preview", "--keypoints", "kp.png", "--out", "./kp.png"], capsys)
    _one_line_error(
        status,
        out,
        err,
        "--out './kp.png' is the same file as --keypoints 'kp.png'; choose another --out",
    )
    assert _snapshot(tmp_path) == before


def test_preview_refuses_an_out_that_is_the_pipeline_file(tmp_path, capsys, monkeypatch):
    import albumentations as A

    from occluders.albumentations import Occlude

    monkeypatch.chdir(tmp_path)
    A.save(A.Compose([Occlude(kind="bars", p=1.0)]), "pipe.png", data_format="json")
    before = _snapshot(tmp_path)
    status, out, err = _run(
        ["preview", "--albumentations", "pipe.png", "--out", str(tmp_path / "pipe.png")], capsys
    )
    _one_line_error(
        status,
        out,
        err,
        f"--out {str(tmp_path / 'pipe.png')!r} is the same file as --albumentations "
        "'pipe.png'; choose another --out",
    )
    assert _snapshot(tmp_path) == before


def test_preview_refuses_an_out_that_is_the_bank(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bankgen.write_bank(tmp_path / "objects.png")  # a bank directory with an image's name
    before = _snapshot(tmp_path)
    status, out, err = _run(
        ["preview", "--bank", "objects.png", "--kinds", "objects", "--out", "objects.png"],
        capsys,
    )
    _one_line_error(
        status,
        out,
        err,
        "--out 'objects.png' is the same directory as --bank 'objects.png'; choose another --out",
    )
    assert _snapshot(tmp_path) == before


# -- preview: an --out that cannot be written, refused before the work ---------------------------


def test_preview_refuses_an_out_that_is_a_directory(tmp_path, capsys, monkeypatch, no_work):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "shots.png").mkdir()
    (tmp_path / "shots.png" / "old.png").write_bytes(b"kept")
    before = _snapshot(tmp_path)
    status, out, err = _run(["preview", "--out", "shots.png"], capsys)
    _one_line_error(
        status,
        out,
        err,
        "cannot write 'shots.png': it is a directory (--out takes an image file name, "
        "e.g. 'shots.png/preview.png')",
    )
    assert ".shots.png." not in err  # not the temporary file's name
    assert _snapshot(tmp_path) == before  # nothing written in it or beside it


@pytest.mark.parametrize(
    ("out", "expected"),
    [
        ("grid.txt", "cannot tell an image format from the file name 'grid.txt'"),
        ("grid", "cannot tell an image format from the file name 'grid'"),
        (
            "missing/grid.png",
            "cannot write 'missing/grid.png': the directory 'missing' does not exist",
        ),
        ("afile/grid.png", "cannot write 'afile/grid.png': 'afile' is a file, not a directory"),
    ],
)
def test_preview_refuses_an_unfit_out_before_any_work(
    out, expected, tmp_path, capsys, monkeypatch, no_work
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    before = _snapshot(tmp_path)
    status, stdout, err = _run(["preview", "--out", out], capsys)
    _one_line_error(status, stdout, err, expected)
    assert _snapshot(tmp_path) == before


def test_an_albumentations_preview_refuses_an_unfit_out_before_loading(
    tmp_path, capsys, monkeypatch, no_work
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out.png").mkdir()
    Path("pipe.json").write_text("not even json")  # loading it would fail with another message
    args = ["preview", "--albumentations", "pipe.json", "--out", "out.png"]
    status, _out, err = _run(args, capsys)
    assert status == 2 and "it is a directory" in err


# -- bank builds: an --out that is an input -----------------------------------------------------


@pytest.fixture(scope="module")
def coco(tmp_path_factory):
    pytest.importorskip("pycocotools")
    return vocgen.make_coco(tmp_path_factory.mktemp("coco"), 3, seed=5)


def test_from_coco_refuses_an_out_that_is_its_images_folder(coco, tmp_path, capsys, monkeypatch):
    instances, _images, _ = coco
    monkeypatch.chdir(tmp_path)
    bankgen.write_bank(tmp_path / "bank")  # given as IMAGES_DIR by mistake, and as --out
    before = _snapshot(tmp_path)
    args = ["bank", "from-coco", str(instances), "bank", "--out", "./bank", "--no-progress"]
    status, out, err = _run(args, capsys)
    _one_line_error(
        status,
        out,
        err,
        "--out './bank' is the same directory as IMAGES_DIR 'bank'; choose another --out",
    )
    assert _snapshot(tmp_path) == before
    assert len(SegmentBank(tmp_path / "bank")) == len(bankgen.SIZES)


def test_from_coco_refuses_an_out_that_is_its_instances_file(coco, tmp_path, capsys):
    instances, images, _ = coco
    before = instances.read_bytes()
    args = ["bank", "from-coco", str(instances), str(images), "--out", str(instances)]
    status, out, err = _run(args, capsys)
    _one_line_error(
        status,
        out,
        err,
        f"--out {str(instances)!r} is the same file as INSTANCES.json {str(instances)!r}; "
        "choose another --out",
    )
    assert instances.read_bytes() == before


def test_from_voc_and_from_folder_refuse_an_out_that_is_their_input(tmp_path, capsys):
    vocgen.make_devkit(tmp_path / "voc", 2, seed=3, special=False)
    root = tmp_path / "voc" / "VOCdevkit" / "VOC2012"
    tar = vocgen.make_tar(tmp_path / "voc", tmp_path / "voc.tar")
    cut = tmp_path / "cut"
    cut.mkdir()
    Image.fromarray(bankgen.disk(10, 10, (1, 2, 3))).save(cut / "a.png")
    before = _snapshot(tmp_path)
    for command, given in (
        (["bank", "from-voc"], root),
        (["bank", "from-voc"], tar),
        (["bank", "from-folder"], cut),
    ):
        status, out, err = _run([*command, str(given), "--out", str(given)], capsys)
        what = "file" if given == tar else "directory"
        label = "ROOT" if command[1] == "from-voc" else "DIR"
        _one_line_error(
            status,
            out,
            err,
            f"--out {str(given)!r} is the same {what} as {label} {str(given)!r}; choose another "
            "--out",
        )
    assert _snapshot(tmp_path) == before


# -- bank builds: an --out that cannot be a bank, refused before the work -----------------------


@pytest.mark.parametrize("target", ["file", "not a bank"])
@pytest.mark.parametrize("command", ["from-voc", "from-coco", "from-folder"])
def test_bank_builds_refuse_an_unfit_out_before_reading_any_input(
    command, target, tmp_path, capsys, monkeypatch
):
    import occluders.coco
    import occluders.folder
    import occluders.voc

    def started(*args, **kwargs):
        raise AssertionError("the build started reading its input before refusing --out")

    for module, name in (
        (occluders.voc, "extract_voc"),
        (occluders.coco, "extract_coco"),
        (occluders.folder, "extract_folder"),
    ):
        monkeypatch.setattr(module, name, started)
    monkeypatch.setattr(occluders.coco, "_mask_utils", lambda: None)  # pycocotools not needed
    out = tmp_path / "out"
    if target == "file":
        out.write_bytes(b"precious")
    else:
        out.mkdir()
        (out / "notes.txt").write_bytes(b"precious")
    (tmp_path / "in").mkdir()
    (tmp_path / "in.json").write_text("{}")
    args = {
        "from-voc": ["bank", "from-voc", str(tmp_path / "in")],
        "from-coco": ["bank", "from-coco", str(tmp_path / "in.json"), str(tmp_path / "in")],
        "from-folder": ["bank", "from-folder", str(tmp_path / "in")],
    }[command]
    before = _snapshot(tmp_path)
    status, stdout, err = _run([*args, "--out", str(out)], capsys)
    if target == "file":
        expected = f"--out {str(out)!r} exists and is not a directory; not replacing it"
    else:
        expected = (
            f"--out {str(out)!r} exists and is not a segment bank (no bank.json naming the "
            "format 'occluders-segment-bank'); refusing to replace it (choose a new directory)"
        )
    _one_line_error(status, stdout, err, expected)
    assert _snapshot(tmp_path) == before


# -- bank builds: an unreadable image is named by its path ---------------------------------------


def test_from_folder_names_an_unidentifiable_file_by_its_path(tmp_path, capsys):
    cut = tmp_path / "cut"
    cut.mkdir()
    Image.fromarray(bankgen.disk(10, 10, (1, 2, 3))).save(cut / "a.png")
    (cut / "bad.png").write_bytes(b"not an image at all")
    args = ["bank", "from-folder", str(cut), "--out", str(tmp_path / "b"), "--no-progress"]
    status, _out, err = _run(args, capsys)
    assert status == 0
    expected = f"cannot identify image file {str(cut / 'bad.png')!r}"
    assert f"  bad.png: unreadable PNG: {expected}\n" in err
    assert "BytesIO" not in err and " at 0x" not in err
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert "BytesIO" not in json.dumps(report)


def test_from_coco_and_voc_name_an_unidentifiable_file_by_its_path(coco, tmp_path):
    from occluders.coco import extract_coco
    from occluders.voc import extract_voc

    instances, images, _ = coco
    copy = tmp_path / "images"
    copy.mkdir()
    for f in images.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    for f in copy.iterdir():
        f.write_bytes(b"not an image at all")
    report = extract_coco(instances, copy, tmp_path / "cb", workers=1)
    unreadable = {f: r for f, r in report.problems if (copy / f).is_file()}
    assert unreadable
    for f, reason in unreadable.items():
        assert reason == f"unreadable image: cannot identify image file {str(copy / f)!r}"

    vocgen.make_devkit(tmp_path / "voc", 2, seed=3, special=False)
    root = tmp_path / "voc" / "VOCdevkit" / "VOC2012"
    for f in (root / "SegmentationObject").iterdir():
        f.write_bytes(b"not an image at all")
    report = extract_voc(root, tmp_path / "vb", workers=1)
    unreadable = {f: r for f, r in report.problems if f.startswith("SegmentationObject/")}
    assert unreadable
    for rel, reason in unreadable.items():
        assert reason == (
            f"unreadable PNG: UnidentifiedImageError: cannot identify image file {rel!r}"
        )
