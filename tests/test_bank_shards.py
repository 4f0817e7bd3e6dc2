"""Sharded bank builds: shards of a build merge into the bank a single build writes, byte for byte.

:func:`coco_like` also generates the COCO-sized data of the shard benchmark in
``docs/benchmarks.md``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import vocgen

from occluders.bank import (
    BankError,
    BankWriteError,
    MergeError,
    SegmentBank,
    merge_banks,
    split_bank,
)
from occluders.bank.writer import BankWriter
from occluders.cli import main
from occluders.coco import CocoRules, extract_coco
from occluders.folder import FolderRules, extract_folder
from occluders.voc import extract_voc

pytest.importorskip("pycocotools")

COCO_CLASSES = ("person", "car", "chair", "cup", "dog", "bottle", "bird", "book")


def coco_like(
    root: str | Path,
    n_images: int,
    *,
    instances: int = 7,
    size: tuple[int, int] = (640, 480),
    seed: int = 0,
) -> tuple[Path, Path]:
    """Write a COCO-style source: ``root/instances.json`` and ``root/images/``.

    Each ``size`` (width, height) JPEG has ``instances`` polygon objects, ellipses whose radii are
    log-uniform from 6 px to a third of the image (so some fall under the 500-pixel minimum, as
    many COCO objects do); about 30% are ``person`` (COCO's share of its instances).
    Returns ``(instances.json, images folder)``.
    """
    rng = np.random.default_rng(seed)
    root = Path(root)
    images_dir = root / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    w, h = size
    cats = [{"id": k + 1, "name": n} for k, n in enumerate(COCO_CLASSES)]
    data: dict = {"images": [], "annotations": [], "categories": cats}
    xx = np.arange(w)[None, :]
    for i in range(n_images):
        file_name = f"{i:012d}.jpg"
        data["images"].append({"id": i + 1, "file_name": file_name, "width": w, "height": h})
        base = rng.integers(0, 256, 3).astype(np.float32)
        wave = 40 * np.sin(xx[..., None] / (17 + 5 * rng.random(3)))  # smooth, JPEG-friendly
        rgb = np.broadcast_to((base + wave).clip(0, 255), (h, w, 3)).astype(np.uint8)
        for _ in range(instances):
            cat = 1 if rng.random() < 0.3 else int(rng.integers(2, len(cats) + 1))
            r = np.exp(rng.uniform(np.log(6), np.log(min(w, h) / 3), 2)).astype(int)
            centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            m = np.zeros((h, w), np.uint8)
            cv2.ellipse(
                m, centre, (int(r[0]), int(r[1])), float(rng.uniform(0, 180)), 0, 360, 1, -1
            )
            rgb[m > 0] = rng.integers(0, 256, 3, dtype=np.uint8)
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            poly = [c.reshape(-1).astype(float).tolist() for c in contours if len(c) >= 3]
            if not poly:
                continue
            data["annotations"].append(
                {
                    "id": len(data["annotations"]) + 1,
                    "image_id": i + 1,
                    "category_id": cat,
                    "segmentation": poly,
                    "iscrowd": 0,
                    "area": float(m.sum()),
                    "bbox": [0, 0, 1, 1],
                }
            )
        cv2.imwrite(str(images_dir / file_name), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
    path = root / "instances.json"
    path.write_text(json.dumps(data))
    return path, images_dir


def bank_files(path: Path) -> dict[str, bytes]:
    """Every file of a bank directory, by name."""
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


def assert_same_bank(merged: Path, single: Path) -> None:
    """Byte-identical files, and the reader sees the same segments and rows."""
    assert bank_files(merged) == bank_files(single)
    a, b = SegmentBank(merged), SegmentBank(single)
    assert len(a) == len(b) and a.meta == b.meta
    assert list(a.records()) == list(b.records())
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


@pytest.fixture(scope="module")
def coco(tmp_path_factory):
    """A small COCO source with a crowd, a tiny object, a missing and a corrupt image."""
    return vocgen.make_coco(tmp_path_factory.mktemp("coco"), 8, seed=3)


@pytest.fixture(scope="module")
def coco_shards(coco, tmp_path_factory):
    """The single build (2 workers) and its 3 shards (1 worker each)."""
    path, images, _ = coco
    d = tmp_path_factory.mktemp("coco_builds")
    extract_coco(path, images, d / "single", workers=2)
    shards = [d / f"shard{i}" for i in range(3)]
    for i, s in enumerate(shards):
        report = extract_coco(path, images, s, workers=1, shard=(i, 3))
        assert report.shard == (i, 3)
    return d / "single", shards


def test_coco_shards_merge_into_the_single_build(coco_shards, tmp_path):
    single, shards = coco_shards
    report = merge_banks(tmp_path / "merged", shards[::-1])  # any order
    assert_same_bank(tmp_path / "merged", single)
    assert report.as_dict() == json.loads((single / "report.json").read_text())
    assert report.problems and report.skipped["crowd"] == 1  # counted once, not per shard
    assert sum(len(SegmentBank(s)) for s in shards) == len(SegmentBank(single))
    # The split tooling treats the merged bank as the single build.
    copy = shutil.copytree(single, tmp_path / "single")
    for bank in (tmp_path / "merged", copy):
        split_bank(bank, 0.3, seed=1)
    assert bank_files(tmp_path / "merged") == bank_files(copy)
    assert set(SegmentBank(copy).column("split")) == {"train", "test"}


def test_shard_banks_record_which_part_of_which_build_they_are(coco, coco_shards):
    path, _, _ = coco
    single, shards = coco_shards
    files = sorted({im["file_name"] for im in json.loads(path.read_text())["images"]})
    prints = set()
    for i, s in enumerate(shards):
        meta = SegmentBank(s).meta
        assert meta["shard"]["index"] == i and meta["shard"]["count"] == 3
        assert meta["shard"]["tasks"] == len(files)  # every image has an annotation kept
        assert meta["options"] == SegmentBank(single).meta["options"]
        prints.add(meta["shard"]["fingerprint"])
        # Task k is in shard k mod 3: image ids of shard i are files i, i + 3, ...
        stems = {Path(f).stem for f in files[i::3]}
        assert set(SegmentBank(s).column("image_id")) <= stems
        assert (s / "shard.json").is_file()
    assert len(prints) == 1
    assert "shard" not in SegmentBank(single).meta
    assert not (single / "shard.json").exists()


def test_the_assignment_does_not_depend_on_which_images_fail(coco, tmp_path):
    path, images, _ = coco
    extract_coco(path, images, tmp_path / "before", workers=1, shard=(1, 3))
    broken = tmp_path / "images"
    shutil.copytree(images, broken)
    (broken / f"{0:012d}.jpg").unlink()  # task 0, of shard 0
    (broken / f"{3:012d}.jpg").write_bytes(b"not a jpeg")  # task 3, of shard 0
    extract_coco(path, broken, tmp_path / "after", workers=1, shard=(1, 3))
    assert bank_files(tmp_path / "after") == bank_files(tmp_path / "before")


def test_folder_shards_merge_with_the_cli(tmp_path, capsys):
    root = tmp_path / "cutouts"
    vocgen.make_folder(root, seed=5, n_per_class=2)
    common = ["--workers", "1", "--no-progress", "--scale", "0.5", "--border", "4"]
    assert main(["bank", "from-folder", str(root), "--out", str(tmp_path / "single"), *common]) == 0
    shards = []
    for i in range(3):
        out = tmp_path / f"part{i}"
        argv = ["bank", "from-folder", str(root), "--out", str(out), "--shard", f"{i}/3"]
        assert main([*argv, *common]) == 0
        assert f"shard {i} of 3" in capsys.readouterr().out
        shards.append(str(out))
    assert main(["bank", "info", shards[1]]) == 0
    assert "shard 1 of 3" in capsys.readouterr().out
    assert main(["bank", "merge", str(tmp_path / "merged"), *shards, "--no-progress"]) == 0
    assert "merged 3 shard(s)" in capsys.readouterr().out
    assert_same_bank(tmp_path / "merged", tmp_path / "single")


def test_voc_shards_merge_into_the_single_build(tmp_path):
    root = tmp_path / "voc"
    vocgen.make_devkit(root, 6, seed=7, unsegmented=3)
    tar = vocgen.make_tar(root, tmp_path / "voc.tar")
    for name, src in (("dir", root / "VOCdevkit" / "VOC2012"), ("tar", tar)):
        single = tmp_path / f"{name}_single"
        assert main(["bank", "from-voc", str(src), "--out", str(single), "--workers", "1",
                     "--no-progress"]) == 0  # fmt: skip
        shards = []
        for i in range(3):
            out = tmp_path / f"{name}_part{i}"
            assert main(["bank", "from-voc", str(src), "--out", str(out), "--shard", f"{i}/3",
                         "--workers", "1", "--no-progress"]) == 0  # fmt: skip
            shards.append(out)
        merge_banks(tmp_path / f"{name}_merged", shards)
        assert_same_bank(tmp_path / f"{name}_merged", single)


def test_one_shard_of_one_and_empty_shards(tmp_path):
    root = tmp_path / "cutouts"
    vocgen.make_folder(root, seed=6, n_per_class=1)  # 6 PNG files
    extract_folder(root, tmp_path / "single", workers=1)
    extract_folder(root, tmp_path / "whole", workers=1, shard=(0, 1))
    merge_banks(tmp_path / "m1", [tmp_path / "whole"])
    assert_same_bank(tmp_path / "m1", tmp_path / "single")
    parts = [tmp_path / f"p{i}" for i in range(8)]  # more shards than files: some are empty
    for i, p in enumerate(parts):
        extract_folder(root, p, workers=1, shard=(i, 8))
    assert len(SegmentBank(parts[7])) == 0
    merge_banks(tmp_path / "m8", parts)
    assert_same_bank(tmp_path / "m8", tmp_path / "single")


def test_a_coco_sized_generated_source_merges(tmp_path):
    path, images = coco_like(tmp_path / "src", 7, instances=5, size=(200, 150), seed=2)
    extract_coco(path, images, tmp_path / "single", workers=1)
    shards = [tmp_path / f"s{i}" for i in range(3)]
    for i, s in enumerate(shards):
        extract_coco(path, images, s, workers=1, shard=(i, 3))
    merge_banks(tmp_path / "merged", shards)
    assert len(SegmentBank(tmp_path / "single")) > 5
    assert_same_bank(tmp_path / "merged", tmp_path / "single")


# ---------------------------------------------------------------------------------------------
# refusals


def test_merge_refuses_shards_that_are_not_one_build(coco, coco_shards, tmp_path):
    path, images, _ = coco
    single, shards = coco_shards
    other = tmp_path / "other"
    extract_coco(path, images, other, CocoRules(min_area=300), workers=1, shard=(2, 3))
    with pytest.raises(MergeError, match=r"different builds: different settings \(min_area"):
        merge_banks(tmp_path / "m", [*shards[:2], other])
    four = tmp_path / "four"
    extract_coco(path, images, four, workers=1, shard=(3, 4))
    with pytest.raises(MergeError, match=r"shard 3 of 4.*share N"):
        merge_banks(tmp_path / "m", [*shards, four])
    folder = tmp_path / "folder"
    vocgen.make_folder(tmp_path / "cutouts", seed=1, n_per_class=1)
    extract_folder(tmp_path / "cutouts", folder, FolderRules(), workers=1, shard=(2, 3))
    with pytest.raises(MergeError, match="different source 'coco' and 'folder'"):
        merge_banks(tmp_path / "m", [*shards[:2], folder])
    with pytest.raises(MergeError, match=r"missing shard\(s\) 1, 2 of 3 \(got 0\)"):
        merge_banks(tmp_path / "m", shards[:1])
    with pytest.raises(MergeError, match="given twice"):
        merge_banks(tmp_path / "m", [*shards, shards[0]])
    copy = shutil.copytree(shards[0], tmp_path / "copy")
    with pytest.raises(MergeError, match="are both shard 0 of 3"):
        merge_banks(tmp_path / "m", [*shards, copy])
    with pytest.raises(MergeError, match="not a shard bank"):
        merge_banks(tmp_path / "m", [*shards, single])
    with pytest.raises(BankError, match="not a directory"):
        merge_banks(tmp_path / "m", [*shards, tmp_path / "nothing"])
    assert not (tmp_path / "m").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".m.")]


def test_merge_refuses_a_split_shard_and_a_bad_out(coco_shards, tmp_path):
    _, shards = coco_shards
    split = shutil.copytree(shards[1], tmp_path / "split")
    split_bank(split, 0.5)
    with pytest.raises(MergeError, match="has a train/test split"):
        merge_banks(tmp_path / "m", [shards[0], split, shards[2]])
    with pytest.raises(MergeError, match="is the shard bank"):
        merge_banks(shards[0], shards)
    (tmp_path / "notabank").mkdir()
    (tmp_path / "notabank" / "mine.txt").write_text("keep me")
    with pytest.raises(BankWriteError, match="not a segment bank"):
        merge_banks(tmp_path / "notabank", shards)
    assert (tmp_path / "notabank" / "mine.txt").read_text() == "keep me"
    with pytest.raises(TypeError, match="shards"):
        merge_banks(tmp_path / "m", str(shards[0]))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least one"):
        merge_banks(tmp_path / "m", [])


def test_merge_cli_errors_exit_2_with_one_line(coco_shards, tmp_path, capsys):
    single, shards = coco_shards
    names = [str(s) for s in shards]
    assert main(["bank", "merge", str(tmp_path / "m"), names[0], names[2]]) == 2
    assert "missing shard(s) 1 of 3" in capsys.readouterr().err
    assert main(["bank", "merge", str(tmp_path / "m"), *names, str(single)]) == 2
    assert "not a shard bank" in capsys.readouterr().err
    assert main(["bank", "merge", names[0], *names]) == 2
    assert "OUT" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["bank", "merge", str(tmp_path / "file"), *names]) == 2
    assert "OUT" in capsys.readouterr().err and (tmp_path / "file").read_text() == "x"


def test_merge_replaces_a_bank_at_out_atomically(coco_shards, tmp_path, monkeypatch):
    single, shards = coco_shards
    out = shutil.copytree(shards[0], tmp_path / "out")  # a bank: replaced, as builds do
    before = bank_files(out)
    calls = []

    def failing(self, row, data):
        calls.append(row["segment_id"])
        if len(calls) == 3:
            raise OSError("disk full")
        return original(self, row, data)

    original = BankWriter.add_stored
    monkeypatch.setattr(BankWriter, "add_stored", failing)
    with pytest.raises(OSError, match="disk full"):
        merge_banks(out, shards)
    assert bank_files(out) == before  # the old bank, untouched
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]
    monkeypatch.setattr(BankWriter, "add_stored", original)
    merge_banks(out, shards)
    assert_same_bank(out, single)


def test_a_rebuild_replaces_a_shard_bank(coco, coco_shards, tmp_path):
    path, images, _ = coco
    _, shards = coco_shards
    out = shutil.copytree(shards[0], tmp_path / "out")
    extract_coco(path, images, out, workers=1)  # shard.json is a bank file, not a foreign one
    assert "shard" not in SegmentBank(out).meta and not (out / "shard.json").exists()


# ---------------------------------------------------------------------------------------------
# the shard argument


@pytest.mark.parametrize("text", ["3/3", "0/0", "a/b", "1", "-1/3", "1/2/3", "", " 0/2"])
@pytest.mark.parametrize(
    "command",
    [["bank", "from-folder", "DIR"], ["bank", "from-coco", "J", "DIR"], ["bank", "from-voc", "R"]],
)
def test_a_bad_shard_is_an_argparse_error(command, text, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main([*command, "--out", str(tmp_path / "o"), "--shard", text])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "argument --shard" in err and "I/N" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("shard", "error"),
    [
        ((3, 3), ValueError),
        ((0, 0), ValueError),
        ((-1, 2), ValueError),
        ((2, 1), ValueError),
        (("a", "b"), TypeError),
        ((True, 2), TypeError),
        ((0.0, 2), TypeError),
        ((0, 1, 2), TypeError),
        ("0/2", TypeError),
    ],
)
def test_a_bad_shard_is_refused_before_any_work(shard, error, tmp_path):
    missing = tmp_path / "missing"  # the shard is checked before the source is read
    for call in (
        lambda: extract_folder(missing, tmp_path / "o", shard=shard),
        lambda: extract_coco(missing / "x.json", missing, tmp_path / "o", shard=shard),
        lambda: extract_voc(missing, tmp_path / "o", shard=shard),
    ):
        with pytest.raises(error, match="shard"):
            call()
    assert not (tmp_path / "o").exists()


def test_a_shard_record_that_disagrees_with_its_bank_is_refused(coco_shards, tmp_path):
    _, shards = coco_shards
    bad = shutil.copytree(shards[1], tmp_path / "bad")
    record = json.loads((bad / "shard.json").read_text())
    record["task_segments"][0] += 1
    (bad / "shard.json").write_text(json.dumps(record))
    with pytest.raises(BankError, match=r"shard\.json: task_segments add up to"):
        merge_banks(tmp_path / "m", [shards[0], bad, shards[2]])
    os.unlink(bad / "shard.json")
    with pytest.raises(BankError, match=r"shard\.json' is missing"):
        merge_banks(tmp_path / "m", [shards[0], bad, shards[2]])
