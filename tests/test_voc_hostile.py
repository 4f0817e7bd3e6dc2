"""Hostile VOC inputs: each bad file is skipped, named and counted; --strict makes it exit 1."""

from __future__ import annotations

import io
import json
import shutil
import struct
import tarfile
import zlib
from pathlib import Path

import pytest
import vocgen
from PIL import Image

from occluders.bank import SegmentBank, TaskResult, build_bank
from occluders.cli import main


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, list[str]]:
    root = tmp_path_factory.mktemp("voc")
    images = vocgen.make_devkit(root, 4, seed=7, special=False)
    return root, sorted(im.image_id for im in images)


def _copy(clean, tmp_path: Path) -> tuple[Path, Path, list[str]]:
    root, ids = clean
    dst = tmp_path / "voc"
    shutil.copytree(root, dst)
    return dst, dst / "VOCdevkit" / "VOC2012", ids


def _png_declaring(width: int, height: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")


def _jpeg_declaring(width: int, height: int) -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (16, 16), (10, 20, 30)).save(buf, format="JPEG")
    data = bytearray(buf.getvalue())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", height, width)
    return bytes(data)


def _xml_edit(voc: Path, image_id: str, old: str, new: str) -> None:
    path = voc / "Annotations" / f"{image_id}.xml"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def _segmented(voc: Path, image_id: str, value: str) -> None:
    _xml_edit(voc, image_id, "<segmented>1</segmented>", f"<segmented>{value}</segmented>")


def _difficult(voc: Path, image_id: str, value: str) -> None:
    _xml_edit(voc, image_id, "<difficult>0</difficult>", f"<difficult>{value}</difficult>")


def _png(voc: Path, image_id: str) -> None:
    (voc / "SegmentationObject" / f"{image_id}.png").write_bytes(_png_declaring(20000, 10000))


def _jpeg(voc: Path, image_id: str) -> None:
    (voc / "JPEGImages" / f"{image_id}.jpg").write_bytes(_jpeg_declaring(20000, 10000))


CASES = {
    "segmented 1e400": (lambda v, i: _segmented(v, i, "1e400"), "Annotations/{}.xml"),
    "segmented inf": (lambda v, i: _segmented(v, i, "inf"), "Annotations/{}.xml"),
    "segmented nan": (lambda v, i: _segmented(v, i, "nan"), "Annotations/{}.xml"),
    "difficult inf": (lambda v, i: _difficult(v, i, "inf"), "Annotations/{}.xml"),
    "difficult -1e999": (lambda v, i: _difficult(v, i, "-1e999"), "Annotations/{}.xml"),
    "PNG declaring 200 Mpx": (_png, "SegmentationObject/{}.png"),
    "JPEG declaring 200 Mpx": (_jpeg, "JPEGImages/{}.jpg"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_file_is_skipped_named_and_counted(clean, tmp_path, case, capsys):
    root, voc, ids = _copy(clean, tmp_path)
    mutate, rel = CASES[case]
    victim = ids[1]
    mutate(voc, victim)
    out = tmp_path / "bank"
    argv = ["bank", "from-voc", str(root), "--out", str(out), "--workers", "1", "--no-progress"]
    argv += ["--include-difficult", "--include-truncated", "--min-area", "1"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert rel.format(victim) in err and "1 file(s) skipped" in err, err
    report = json.loads((out / "report.json").read_text())
    assert report["problem_files"] == 1
    assert report["problems"][0]["file"] == rel.format(victim)
    kept = {r.image_id for r in SegmentBank(out).records()}
    assert victim not in kept and kept  # the other images are extracted
    shutil.rmtree(out)
    assert main([*argv, "--strict"]) == 1
    assert not out.exists()


def test_unsafe_tar_members_are_skipped_and_reported(clean, tmp_path, capsys):
    root, _ids = clean
    tar_path = tmp_path / "VOCtrainval_11-May-2012.tar"
    vocgen.make_tar(root, tar_path)
    with tarfile.open(tar_path, "a") as tar:
        for name in ("../VOCdevkit/VOC2012/Annotations/evil.xml", "/abs/VOC2012/Annotations/x.xml"):
            info = tarfile.TarInfo(name)
            data = b"<annotation><segmented>1</segmented></annotation>"
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    out = tmp_path / "bank"
    argv = ["bank", "from-voc", str(tar_path), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "../VOCdevkit/VOC2012/Annotations/evil.xml" in err and "unsafe member name" in err
    report = json.loads((out / "report.json").read_text())
    assert report["problem_files"] == 2
    assert len(SegmentBank(out)) > 0
    shutil.rmtree(out)
    assert main([*argv, "--strict"]) == 1


def _flaky(task: int) -> TaskResult:
    if task == 2:
        raise RuntimeError("disk on fire")
    if task == 3:
        raise MemoryError("too big")
    return TaskResult()


@pytest.mark.parametrize("workers", [1, 2])
def test_any_exception_of_a_worker_skips_its_task(tmp_path, workers):
    report = build_bank(tmp_path / "b", "test", [1, 2, 3, 4], _flaky, workers=workers)
    assert report.inputs == 4
    assert report.problems == [
        ("2", "RuntimeError: disk on fire"),
        ("3", "MemoryError: too big"),
    ]
    assert json.loads((tmp_path / "b" / "report.json").read_text())["problem_files"] == 2


def test_a_folder_cutout_declaring_200_mpx_is_skipped(tmp_path, capsys):
    folder = tmp_path / "cut"
    (folder / "cls").mkdir(parents=True)
    Image.new("RGBA", (8, 8), (1, 2, 3, 255)).save(folder / "cls" / "good.png")
    (folder / "cls" / "bomb.png").write_bytes(_png_declaring(20000, 10000))
    out = tmp_path / "bank"
    argv = ["bank", "from-folder", str(folder), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    assert "cls/bomb.png" in capsys.readouterr().err
    assert len(SegmentBank(out)) == 1
    shutil.rmtree(out)
    assert main([*argv, "--strict"]) == 1
