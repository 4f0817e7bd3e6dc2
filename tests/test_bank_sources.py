"""Other bank sources: COCO instances (polygons, RLE) and folders of RGBA cut-outs."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import vocgen

from occluders.bank import SegmentBank
from occluders.cli import main
from occluders.coco import CocoRules, decode_segmentation, extract_coco
from occluders.folder import FolderRules, extract_folder

pytest.importorskip("pycocotools")


@pytest.fixture(scope="module")
def coco(tmp_path_factory):
    return vocgen.make_coco(tmp_path_factory.mktemp("coco"), 6, seed=2)


def _truth_mask(entry) -> np.ndarray:
    _name, m, _crowd, _file_name, seg = entry
    if isinstance(seg, list):  # pycocotools' polygon rasterisation is the reference
        return decode_segmentation(seg, *m.shape)
    return m


def test_decode_all_forms(coco):
    _, _, truth = coco
    forms = set()
    for entry in truth.values():
        _, m, _, _, seg = entry
        got = decode_segmentation(seg, *m.shape)
        forms.add("polygon" if isinstance(seg, list) else type(seg["counts"]).__name__)
        if isinstance(seg, list):
            assert abs(int(got.sum()) - int(m.sum())) <= 0.1 * m.sum()  # same shape, own rule
        else:
            assert np.array_equal(got, m)  # RLE is exact
    assert forms == {"polygon", "list", "str"}
    with pytest.raises(ValueError):
        decode_segmentation({"size": [3, 3], "counts": [1, 2]}, 4, 4)
    with pytest.raises(ValueError):
        decode_segmentation([[1, 2]], 4, 4)
    with pytest.raises(ValueError):
        decode_segmentation("bogus", 4, 4)


def _expected(truth, rules: CocoRules, images_dir: Path) -> dict[str, int]:
    out = {}
    for index, entry in truth.items():
        name, _m, crowd, file_name, _seg = entry
        if name in rules.exclude_classes or (rules.keep_classes and name not in rules.keep_classes):
            continue
        if crowd and not rules.include_crowd:
            continue
        try:
            ok = len((images_dir / file_name).read_bytes()) > 1000
        except FileNotFoundError:
            ok = False
        if not ok:
            continue
        area = int(_truth_mask(entry).sum())
        if area >= rules.min_area:
            out[f"coco/{Path(file_name).stem}/{index}"] = area
    return out


@pytest.mark.parametrize(
    "rules",
    [
        CocoRules(scale=1.0, border=0, min_area=300),
        CocoRules(include_crowd=True, exclude_classes=()),
    ],
)
def test_extract_coco(coco, tmp_path, rules):
    path, images_dir, truth = coco
    report = extract_coco(path, images_dir, tmp_path / "bank", rules, workers=1)
    bank = SegmentBank(tmp_path / "bank")
    expected = _expected(truth, rules, images_dir)
    got = {r.segment_id: r for r in bank.records()}
    assert {k: r.area for k, r in got.items()} == expected
    for i, r in enumerate(bank.records()):
        name, _m, *_ = truth[r.object_index]
        assert r.class_name == name and r.source == "coco"
        if rules.scale == 1.0:
            mask = _truth_mask(truth[r.object_index])
            x0, y0, x1, y1 = r.box
            assert np.array_equal(bank[i][..., 3] > 0, mask[y0:y1, x0:x1] > 0)
    problems = dict(report.problems)
    assert problems[f"{6:012d}.jpg"] == "missing file"
    assert problems[f"{7:012d}.jpg"].startswith("unreadable image")
    if not rules.include_crowd:
        assert report.skipped["crowd"] == 1
        assert report.skipped["excluded class (person)"] >= 1
        assert report.skipped["smaller than min_area"] >= 1


def test_coco_cli_and_errors(coco, tmp_path, capsys):
    path, images_dir, _ = coco
    out = tmp_path / "b"
    assert main(["bank", "from-coco", str(path), str(images_dir), "--out", str(out),
                 "--workers", "2", "--keep-classes", "cat", "dog"]) == 0  # fmt: skip
    assert set(SegmentBank(out).class_names) <= {"cat", "dog"}
    assert "missing file" in capsys.readouterr().err
    assert main(["bank", "from-coco", str(path), str(images_dir), "--out", str(out),
                 "--keep-classes", "unicorn"]) == 2  # fmt: skip
    assert "not categories" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"images": []}))
    with pytest.raises(ValueError, match="COCO instances"):
        extract_coco(bad, images_dir, tmp_path / "c")
    assert main(["bank", "from-coco", str(path), str(images_dir), "--out", str(tmp_path / "s"),
                 "--strict"]) == 1  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_a_coco_file_name_that_is_not_utf8_is_skipped_and_named(coco, tmp_path):
    path, images_dir, _ = coco
    data = json.loads(Path(path).read_text())
    data["images"][0]["file_name"] = "x\udcff.jpg"  # JSON can escape a lone surrogate
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    report = extract_coco(bad, images_dir, tmp_path / "c", workers=1)
    assert ("x\\xff.jpg", "the file name is not valid UTF-8") in report.problems  # its byte
    assert len(SegmentBank(tmp_path / "c")) > 0


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["categories"][0].pop("id"), r"categories\[0\] .*'id'"),
        (lambda d: d["images"][1].pop("file_name"), r"images\[1\] .*'file_name'"),
        (lambda d: d["images"][0].pop("id"), r"images\[0\] .*'id'"),
        (lambda d: d["images"].__setitem__(0, "x.jpg"), r"images\[0\] must be an object"),
        (lambda d: d["annotations"].__setitem__(2, 7), r"annotations\[2\] must be an object"),
        (
            lambda d: d["annotations"][0].__setitem__("image_id", [1]),
            r"annotations\[0\] .*'image_id'",
        ),
    ],
)
def test_a_malformed_entry_of_a_coco_file_is_named(coco, tmp_path, capsys, edit, match):
    path, images_dir, _ = coco
    data = json.loads(Path(path).read_text())
    edit(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match):
        extract_coco(bad, images_dir, tmp_path / "c")
    assert main(["bank", "from-coco", str(bad), str(images_dir), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "bad.json" in err
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def _non_utf8_copy(path: Path, name: bytes) -> None:
    """Copy ``path`` beside itself under a file name that is not valid UTF-8."""
    with open(os.path.join(os.fsencode(path.parent), name), "wb") as f:
        f.write(path.read_bytes())


@pytest.mark.skipif(sys.platform != "linux", reason="needs a file system that takes any bytes")
def test_a_file_name_that_is_not_utf8_is_skipped_and_named(tmp_path, capsys):
    from PIL import Image

    root = tmp_path / "cuts"
    (root / "cup").mkdir(parents=True)
    rgba = np.zeros((20, 20, 4), np.uint8)
    rgba[4:16, 4:16] = 200
    Image.fromarray(rgba, mode="RGBA").save(root / "cup" / "ok.png")
    _non_utf8_copy(root / "cup" / "ok.png", b"bad\xff.png")
    report = extract_folder(root, tmp_path / "bank", workers=1)
    assert [r.image_id for r in SegmentBank(tmp_path / "bank").records()] == ["cup/ok"]
    assert report.problems == [("cup/bad\\xff.png", "the file name is not valid UTF-8")]
    devkit = tmp_path / "voc"
    vocgen.make_devkit(devkit, 3, seed=1, size=(120, 90), special=False)
    first = sorted((devkit / "VOCdevkit" / "VOC2012" / "Annotations").iterdir())[0]
    _non_utf8_copy(first, b"x\xfe.xml")
    assert main(["bank", "from-voc", str(devkit), "--out", str(tmp_path / "v")]) == 0
    assert "Annotations/x\\xfe.xml" in capsys.readouterr().err
    assert len(SegmentBank(tmp_path / "v")) > 0


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("cutouts")
    return root, vocgen.make_folder(root, seed=4)


def test_extract_folder(folder, tmp_path):
    root, truth = folder
    report = extract_folder(root, tmp_path / "bank", workers=1)
    bank = SegmentBank(tmp_path / "bank")
    got = {r.image_id: (i, r) for i, r in enumerate(bank.records())}
    assert set(got) == {rel[:-4] for rel in truth}
    for rel, rgba in truth.items():
        i, r = got[rel[:-4]]
        assert r.class_name == (rel.split("/")[0] if "/" in rel else "object")
        assert r.object_index == -1 and r.source == "folder"
        ys, xs = np.nonzero(rgba[..., 3])
        assert r.box == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        crop = rgba[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
        assert np.array_equal(bank[i][..., 3], crop[..., 3])  # alpha is the opacity, as given
        visible = crop[..., 3] > 0
        assert np.array_equal(bank[i][..., :3][visible], crop[..., :3][visible])
        assert r.area == int((crop[..., 3] >= 128).sum())
    problems = dict(report.problems)
    assert "no alpha channel" in problems["no_alpha.png"]
    assert problems["cup/broken.png"].startswith("unreadable PNG")
    assert report.skipped == {"no opaque pixel": 1}  # empty.png


def test_folder_options_and_cli(folder, tmp_path, capsys):
    root, _truth = folder
    extract_folder(root, tmp_path / "b", FolderRules(class_name="thing", scale=0.5, border=6))
    bank = SegmentBank(tmp_path / "b")
    assert "thing" in bank.class_names
    full = SegmentBank(tmp_path / "b")
    for i, r in enumerate(full.records()):
        assert full[i].shape[0] == r.height
    assert main(["bank", "from-folder", str(root), "--out", str(tmp_path / "c"), "--workers",
                 "1", "--min-area", "2000"]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert "no_alpha.png" in captured.err
    small = SegmentBank(tmp_path / "c")
    assert all(r.area >= 2000 for r in small.records())
    assert main(["bank", "info", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert f"{len(small)} segments from folder" in out
    assert "2 input file(s) were skipped" in out
    with pytest.raises(FileNotFoundError):
        extract_folder(tmp_path / "none", tmp_path / "d")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"no \.png"):
        extract_folder(tmp_path / "empty", tmp_path / "d")
